"""The emulated rig's parameters: the plant of eq (40) and the position sensor, both frozen and checked.

They are the [plant] and [sensor] sections of a rig file (maglev.drivers.rig); each refuses unknown keys
and values outside its physics with a ValueError naming the field (maglev.hil.checks).
"""
from __future__ import annotations

import dataclasses

from .card import AI_BITS, AO_V_MAX
from .checks import FromDict, integer, real

# RK4 steps per period: far more than any accuracy needs, and each one costs per-period budget.
MAX_SUBSTEPS = 1000


@dataclasses.dataclass(frozen=True)
class PlantParams(FromDict):
    """Plant eq (40) and rig defaults; SI units.

    gamma is the plant's true Gamma = sigma*K^2/m, gamma_nominal the controller's Gamma_hat (used only
    to report the true lumped uncertainty). mass and k_amp are the paper's m and K, kept for the
    record: the dynamics use the lumped gamma.
    """

    g: float = 9.81
    gamma: float = 1.34557e-3
    gamma_nominal: float = 1.36884e-3
    mass: float = 0.02
    k_amp: float = 1.05
    h_stand: float = 0.026
    h_min: float = 0.002
    h0: float = 0.026
    v0: float = 0.0
    u_max: float = 4.5
    coil_tau: float = 0.0
    substeps: int = 4
    disturbance_scale: float = 1.0

    def __post_init__(self):
        name = type(self).__name__
        pos = dict(condition="> 0", ok=lambda x: x > 0.0)
        for f in ("g", "gamma", "gamma_nominal", "mass", "k_amp", "h_stand"):
            object.__setattr__(self, f, real(name, f, getattr(self, f), **pos))
        object.__setattr__(self, "u_max", real(
            name, "u_max", self.u_max, condition=f"0 < u_max <= {AO_V_MAX:g} V (the PCI-1711 AO range)",
            ok=lambda x: 0.0 < x <= AO_V_MAX))
        hs = self.h_stand
        object.__setattr__(self, "h_min", real(
            name, "h_min", self.h_min, condition=f"0 < h_min < h_stand ({hs})", ok=lambda x: 0.0 < x < hs))
        hm = self.h_min
        object.__setattr__(self, "h0", real(
            name, "h0", self.h0, condition=f"h_min ({hm}) <= h0 <= h_stand ({hs})", ok=lambda x: hm <= x <= hs))
        object.__setattr__(self, "v0", real(name, "v0", self.v0))
        object.__setattr__(self, "coil_tau", real(
            name, "coil_tau", self.coil_tau, condition=">= 0 (0 = no coil lag)", ok=lambda x: x >= 0.0))
        object.__setattr__(self, "substeps", integer(
            name, "substeps", self.substeps, condition=f"1 <= substeps <= {MAX_SUBSTEPS}",
            ok=lambda n: 1 <= n <= MAX_SUBSTEPS))
        object.__setattr__(self, "disturbance_scale", real(
            name, "disturbance_scale", self.disturbance_scale, condition=">= 0 (1 = the paper's amplitude)",
            ok=lambda x: x >= 0.0))


@dataclasses.dataclass(frozen=True)
class SensorParams(FromDict):
    """Position sensor V = offset_v + gain_v_per_m*h + noise, read by an ai_bits ADC (the PCI-1711 has 12)."""

    gain_v_per_m: float = 200.0
    offset_v: float = -2.6
    noise_v: float = 2e-3
    ai_bits: int = AI_BITS

    def __post_init__(self):
        name = type(self).__name__
        # A sensor whose voltage falls with h is a real wiring option, so only zero gain is refused.
        object.__setattr__(self, "gain_v_per_m", real(
            name, "gain_v_per_m", self.gain_v_per_m, condition="!= 0", ok=lambda x: x != 0.0))
        object.__setattr__(self, "offset_v", real(name, "offset_v", self.offset_v))
        object.__setattr__(self, "noise_v", real(
            name, "noise_v", self.noise_v, condition=">= 0 (standard deviation, V)", ok=lambda x: x >= 0.0))
        object.__setattr__(self, "ai_bits", integer(
            name, "ai_bits", self.ai_bits, condition="1 <= ai_bits <= 24", ok=lambda n: 1 <= n <= 24))
