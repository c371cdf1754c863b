"""The emulated rig: the plant behind a PCI-1711, lockstep and deterministic.

One AO write on the coil channel = one ZOH period integrated (MaglevPlant.step, `substeps` RK4 steps
per period) = one new sensor sample, held until the next write (sample-and-hold, so reading it any
number of times never changes the noise sequence). The card's ADC and DAC are maglev.hil.card's
conversions, the ones the drivers use. The truth (maglev.hil.truth) is beside the data path for the
experiment's logger; the controller never reads it.

The per-period path (step, read_ai_code, write_ao_code) uses plain floats and `math` only: budget
<= 8 us per 1 ms period for plant + sensor.
"""
from __future__ import annotations

import numpy as np

from . import checks
from .card import (AI_CHANNELS, AI_RANGES, AO_CHANNELS, AO_MAXDATA, AO_RANGES, check_channel, check_code,
                   check_range, from_phys, to_phys)
from .checks import real
from .disturbance import DISTURBANCE_ONSET_S, disturbance
from .params import PlantParams, SensorParams
from .plant import MaglevPlant
from .truth import Truth

_NOISE_BLOCK = 4096  # noise drawn this many at a time, so a period costs no numpy call


def _range(table, index, what: str):
    """(lo, hi) of a range index, at the cost of one lookup when the index is good (the per-period path)."""
    try:
        if index >= 0:
            return table[index]
    except (IndexError, TypeError):
        pass
    return table[check_range(index, table, what)]   # raises, naming the valid indexes


class MaglevRig:
    """The emulated rig: plant + sensor + PCI-1711 AI/AO conversions, lockstep, deterministic.

    rig.t is the time of the held sample. step(volts) holds volts (saturated 0..u_max by the plant)
    for dt, advances to t+dt and takes the next sample. write_ao_code on the coil channel converts the
    code to volts like the card's DAC, then steps; on the other AO channel it only records the volts.
    """

    def __init__(self, plant: PlantParams | None = None, sensor: SensorParams | None = None, case: int = 1,
                 seed: int = 0, dt: float = 1e-3, ai_channel: int = 0, ao_channel: int = 0,
                 t_switch: float = DISTURBANCE_ONSET_S[1]):
        if sensor is None:
            sensor = SensorParams()
        if not isinstance(sensor, SensorParams):
            raise ValueError(f"MaglevRig: sensor must be a SensorParams, got {type(sensor).__name__}")
        self.plant = MaglevPlant(plant, case, t_switch)
        self.plant_params = self.plant.params
        self.sensor_params = sensor
        self.case = self.plant.case
        self.dt = real("MaglevRig", "dt", dt, condition="> 0", ok=lambda x: x > 0.0)
        self.ai_channel = check_channel(ai_channel, AI_CHANNELS, "MaglevRig: AI")
        self.ao_channel = check_channel(ao_channel, AO_CHANNELS, "MaglevRig: AO")
        self.seed = checks.seed("MaglevRig", seed)
        self.ai_maxdata = (1 << sensor.ai_bits) - 1
        self.ao_out_volts = [0.0] * AO_CHANNELS   # last volts each DAC output is driving
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0, ball on h0 at v0, coil 0 V, noise streams restarted (from `seed` if given)."""
        if seed is not None:
            self.seed = checks.seed("MaglevRig", seed)
        self.plant.reset()
        self._k = 0
        self.t = 0.0
        self._rng = np.random.Generator(np.random.PCG64(self.seed))
        # Other AI channels draw from an independent stream, so reading them never shifts the sensor's.
        self._aux_rng = np.random.Generator(np.random.PCG64(self.seed).jumped())
        self._noise = []
        self._ni = 0
        self._aux_noise = []
        self._aux_ni = 0
        self._aux_held = [0.0] * AI_CHANNELS
        self._aux_k = [-1] * AI_CHANNELS
        for i in range(AO_CHANNELS):
            self.ao_out_volts[i] = 0.0
        self._sample()

    def _sample(self) -> None:
        """Sample-and-hold the sensor: V = offset + gain*h + noise, held until the next period."""
        i = self._ni
        noise = self._noise
        if i >= len(noise):
            noise = self._noise = (self._rng.standard_normal(_NOISE_BLOCK) * self.sensor_params.noise_v).tolist()
            i = 0
        sp = self.sensor_params
        self.sensor_volts = sp.offset_v + sp.gain_v_per_m * self.plant.h + noise[i]
        self._ni = i + 1

    def step(self, volts: float) -> None:
        """Hold `volts` for one period (the plant saturates it), then take the next sample."""
        self.plant.step(volts, self.dt, self.t)
        k = self._k + 1
        self._k = k
        self.t = k * self.dt  # no accumulated rounding: t_k = k*dt
        self._sample()

    def write_ao_code(self, channel: int, code: int, range_index: int) -> None:
        """DAC code -> volts like the PCI-1711 (0..5 V or 0..10 V); the coil channel then steps."""
        lo, hi = _range(AO_RANGES, range_index, "AO")
        if code.__class__ is not int or not 0 <= code <= AO_MAXDATA:
            code = check_code(code, AO_MAXDATA, "AO")
        volts = to_phys(code, lo, hi, AO_MAXDATA)
        if channel == self.ao_channel and channel.__class__ is int:
            self.ao_out_volts[channel] = volts
            self.step(volts)
        else:
            self.ao_out_volts[check_channel(channel, AO_CHANNELS, "AO")] = volts

    def read_ai_code(self, channel: int, range_index: int) -> int:
        """The held sample of `channel` through the 12-bit ADC at `range_index` (0..4 = +-10..+-0.625 V)."""
        lo, hi = _range(AI_RANGES, range_index, "AI")
        if channel == self.ai_channel and channel.__class__ is int:
            v = self.sensor_volts
        else:
            v = self._aux_sample(check_channel(channel, AI_CHANNELS, "AI"))
        return from_phys(v, lo, hi, self.ai_maxdata)

    def _aux_sample(self, channel: int) -> float:
        """An unconnected input: 0 V + noise, also sampled once per period."""
        if self._aux_k[channel] != self._k:
            i = self._aux_ni
            if i >= len(self._aux_noise):
                self._aux_noise = (self._aux_rng.standard_normal(_NOISE_BLOCK)
                                   * self.sensor_params.noise_v).tolist()
                i = 0
            self._aux_held[channel] = self._aux_noise[i]
            self._aux_ni = i + 1
            self._aux_k[channel] = self._k
        return self._aux_held[channel]

    @property
    def truth(self) -> Truth:
        """The truth at the held sample's instant t.

        delta_true is the lumped uncertainty of the free-flight model, the Delta the controllers'
        nominal model h'' = g - Gamma_hat u^2/h^2 + Delta leaves out: Delta = (Gamma_hat u_applied^2 -
        Gamma u_coil^2)/h^2 + d(t), i.e. (Gamma_hat - Gamma) u^2/h^2 + d without coil lag. The stops'
        contact forces are excluded: they are not an uncertainty of (40) but a constraint (on the
        stand the ball's true h'' is 0, which with the nominal g would read as Delta = -9.81 m/s^2 at
        t = 0 and jump to the free-flight value at lift-off). So Delta_true is one definition from the
        first period on, and continuous through lift-off.
        """
        pl = self.plant
        p = pl.params
        t = self.t
        h = pl.h
        u = pl.u_applied
        uc = pl.u_coil
        d = disturbance(self.case, t, pl.t_switch, p.disturbance_scale)
        hf = h if h > p.h_min else p.h_min        # as MaglevPlant.acceleration
        return Truth(t, h, pl.h_dot, (p.gamma_nominal * u * u - p.gamma * uc * uc) / (hf * hf) + d, u, d)
