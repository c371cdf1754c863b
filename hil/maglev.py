"""The maglev plant (paper eq 40), its disturbance schedules (eqs 42, 44) and the emulated PCI-1711 rig.

Plant: h'' = g - Gamma*u^2/h^2 + d(t), h = ball distance below the magnet face (positive down, m), u
the coil voltage (V), Gamma the TRUE gain (the controller only knows Gamma_hat). The ball rests on a
stand at h_stand and cannot pass the magnet face at h_min; both are perfectly inelastic stops. The
actuator saturates at 0..u_max inside the plant, whatever arrives. An optional first-order coil lag
(time constant coil_tau, 0 = off = the paper's model) sits between the applied and the effective
voltage.

Rig: lockstep. One AO write on the coil channel = one ZOH period integrated (fixed-step RK4, `substeps`
per period) = one new sensor sample, held until the next write (sample-and-hold, so reading it any
number of times never changes the noise sequence). The truth (true h, true lumped uncertainty, ...)
is beside the data path for the experiment's logger; the controller never reads it.

The per-period path (MaglevPlant.step, MaglevRig.step/read_ai_code/write_ao_code) uses plain floats
and `math` only: budget <= 8 us per 1 ms period for plant + sensor.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

# PCI-1711 ranges, as comedi's comedi_get_range lists them (index = range number).
AI_RANGES = ((-10.0, 10.0), (-5.0, 5.0), (-2.5, 2.5), (-1.25, 1.25), (-0.625, 0.625))
AO_RANGES = ((0.0, 5.0), (0.0, 10.0))
AI_CHANNELS = 16
AO_CHANNELS = 2
AO_MAXDATA = 4095
AO_V_MAX = max(hi for _, hi in AO_RANGES)   # no coil voltage past the card's widest AO range
# RK4 steps per period: far more than any accuracy needs, and each one costs per-period budget.
MAX_SUBSTEPS = 1000

_NOISE_BLOCK = 4096  # noise drawn this many at a time, so a period costs no numpy call


# --------------------------------------------------------------------------------------- parameters

def _check_real(cls_name: str, name: str, value, *, condition: str, ok) -> float:
    """Coerce a real number (TOML gives ints for whole numbers) and test `ok`; ValueError names it."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{cls_name}.{name}: must be a real number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or not ok(x):
        raise ValueError(f"{cls_name}.{name}: must satisfy {condition}, got {value!r}")
    return x


def _check_int(cls_name: str, name: str, value, *, condition: str, ok) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{cls_name}.{name}: must be an integer, {condition}, got {value!r}")
    n = int(value)
    if not ok(n):
        raise ValueError(f"{cls_name}.{name}: must satisfy {condition}, got {value!r}")
    return n


class _FromDict:
    @classmethod
    def from_dict(cls, mapping):
        """Build from a TOML table; unknown keys and bad values raise ValueError naming the key."""
        if not isinstance(mapping, Mapping):
            raise ValueError(f"{cls.__name__}: expected a table of parameters, got {type(mapping).__name__}")
        valid = [f.name for f in dataclasses.fields(cls)]
        for key in mapping:
            if key not in valid:
                raise ValueError(f"{cls.__name__}: unknown parameter {key!r}; valid ones: {', '.join(valid)}")
        try:
            return cls(**mapping)
        except TypeError as exc:  # e.g. a non-string key
            raise ValueError(f"{cls.__name__}: {exc}") from exc


@dataclasses.dataclass(frozen=True)
class PlantParams(_FromDict):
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
            object.__setattr__(self, f, _check_real(name, f, getattr(self, f), **pos))
        object.__setattr__(self, "u_max", _check_real(
            name, "u_max", self.u_max, condition=f"0 < u_max <= {AO_V_MAX:g} V (the PCI-1711 AO range)",
            ok=lambda x: 0.0 < x <= AO_V_MAX))
        hs = self.h_stand
        object.__setattr__(self, "h_min", _check_real(
            name, "h_min", self.h_min, condition=f"0 < h_min < h_stand ({hs})", ok=lambda x: 0.0 < x < hs))
        hm = self.h_min
        object.__setattr__(self, "h0", _check_real(
            name, "h0", self.h0, condition=f"h_min ({hm}) <= h0 <= h_stand ({hs})", ok=lambda x: hm <= x <= hs))
        object.__setattr__(self, "v0", _check_real(name, "v0", self.v0, condition="finite", ok=lambda x: True))
        object.__setattr__(self, "coil_tau", _check_real(
            name, "coil_tau", self.coil_tau, condition=">= 0 (0 = no coil lag)", ok=lambda x: x >= 0.0))
        object.__setattr__(self, "substeps", _check_int(
            name, "substeps", self.substeps, condition=f"1 <= substeps <= {MAX_SUBSTEPS}",
            ok=lambda n: 1 <= n <= MAX_SUBSTEPS))
        object.__setattr__(self, "disturbance_scale", _check_real(
            name, "disturbance_scale", self.disturbance_scale, condition=">= 0 (1 = the paper's amplitude)",
            ok=lambda x: x >= 0.0))


@dataclasses.dataclass(frozen=True)
class SensorParams(_FromDict):
    """Position sensor V = offset_v + gain_v_per_m*h + noise, read by an ai_bits ADC (PCI-1711: 12)."""

    gain_v_per_m: float = 200.0
    offset_v: float = -2.6
    noise_v: float = 2e-3
    ai_bits: int = 12

    def __post_init__(self):
        name = type(self).__name__
        # A sensor whose voltage falls with h is a real wiring option, so only zero gain is refused.
        object.__setattr__(self, "gain_v_per_m", _check_real(
            name, "gain_v_per_m", self.gain_v_per_m, condition="!= 0", ok=lambda x: x != 0.0))
        object.__setattr__(self, "offset_v", _check_real(
            name, "offset_v", self.offset_v, condition="finite", ok=lambda x: True))
        object.__setattr__(self, "noise_v", _check_real(
            name, "noise_v", self.noise_v, condition=">= 0 (standard deviation, V)", ok=lambda x: x >= 0.0))
        object.__setattr__(self, "ai_bits", _check_int(
            name, "ai_bits", self.ai_bits, condition="1 <= ai_bits <= 24", ok=lambda n: 1 <= n <= 24))


# ------------------------------------------------------------------------------------- disturbance

_W1 = math.pi / 10.0


#: When each case's disturbance switches on (stage 2 begins), in s: a property of the case.
DISTURBANCE_ONSET_S = {0: None, 1: 20.0, 2: 20.0}


def disturbance(case: int, t: float, t_switch: float = DISTURBANCE_ONSET_S[1], scale: float = 1.0) -> float:
    """External disturbance d(t) in m/s^2, added to h''; zero before t_switch (stage 1); ``scale``
    times the paper's amplitude (PlantParams.disturbance_scale)."""
    if case == 1:
        return (2.0 * scale) * math.sin(math.pi * t / 5.0) if t >= t_switch else 0.0  # eq (42)
    if case == 2:
        if t < t_switch:
            return 0.0
        return scale * (math.sin(math.pi * t / 10.0) + 0.8 * math.sin(math.pi * t / 5.0)
                        + 0.8 * math.sin(2.0 * math.pi * t / 5.0))  # eq (44)
    if case == 0:
        return 0.0
    raise ValueError(f"disturbance case must be 0, 1 or 2, got {case!r}")


def _check_case(case) -> int:
    if isinstance(case, bool) or not isinstance(case, numbers.Integral) or case not in (0, 1, 2):
        raise ValueError(f"disturbance case must be 0, 1 or 2, got {case!r}")
    return int(case)


# ------------------------------------------------------------------------------------------- plant

class MaglevPlant:
    """Eq (40) with the true Gamma, hard stops, input saturation and optional coil lag.

    State: h (m), h_dot (m/s) and, if coil_tau > 0, u_coil (effective coil voltage, V).
    `update` is the python-control style vector field; `step` is the fast fixed-step integrator.
    """

    def __init__(self, params: PlantParams | None = None, case: int = 0, t_switch: float = 20.0):
        if params is None:
            params = PlantParams()
        if not isinstance(params, PlantParams):
            raise ValueError(f"MaglevPlant: params must be a PlantParams, got {type(params).__name__}")
        self.params = params
        self.case = _check_case(case)
        self.t_switch = _check_real("MaglevPlant", "t_switch", t_switch, condition="finite", ok=lambda x: True)
        self.state_names = ("h", "h_dot", "u_coil") if params.coil_tau > 0.0 else ("h", "h_dot")
        n = params.substeps
        # Read once per period rather than one dataclass attribute at a time.
        self._consts = (params.u_max, n, params.g, params.gamma, params.h_min, params.h_stand, params.coil_tau)
        # Stage j of a period sits at t + j*dt/(2n): 2n+1 distinct instants (k2, k3 share the midpoint).
        self._cbuf = [0.0] * (2 * n + 1)   # g + d at each instant
        self._gbuf = [0.0] * (2 * n + 1)   # Gamma*u_coil^2 at each instant
        self._lag_dt = None                # dt the coil-lag factors were computed for
        self._lag_e = [1.0] * (2 * n + 1)
        self._rot_dt = None                # half-substep the disturbance rotation was computed for
        self._rot_c = 1.0
        self._rot_s = 0.0
        self.reset()

    def reset(self) -> None:
        p = self.params
        self.h = p.h0
        self.h_dot = p.v0
        self.u_coil = 0.0
        self.u_applied = 0.0
        self._settle()

    def _settle(self) -> None:
        """Apply the stops to the current state (a v0 into a stop is lost, as on the rig)."""
        p = self.params
        if self.h >= p.h_stand:
            self.h = p.h_stand
            if self.h_dot > 0.0:
                self.h_dot = 0.0
        elif self.h <= p.h_min:
            self.h = p.h_min
            if self.h_dot < 0.0:
                self.h_dot = 0.0

    def saturate(self, volts: float) -> float:
        """The amplifier's limits 0..u_max, always; NaN goes to 0 V (safe state)."""
        if not volts > 0.0:
            return 0.0
        return volts if volts < self.params.u_max else self.params.u_max

    def acceleration(self, t: float, h: float, h_dot: float, u_eff: float, d: float | None = None) -> float:
        """True h'' at a state, with the stops' contact force: resting on a stop with the net force
        into it, the ball does not accelerate. `d` saves recomputing disturbance(case, t)."""
        p = self.params
        if d is None:
            d = disturbance(self.case, t, self.t_switch, p.disturbance_scale)
        hf = h if h > p.h_min else p.h_min
        a = p.g - p.gamma * u_eff * u_eff / (hf * hf) + d  # eq (40)
        if (h >= p.h_stand and h_dot >= 0.0 and a > 0.0) or (h <= p.h_min and h_dot <= 0.0 and a < 0.0):
            return 0.0
        return a

    def update(self, t, x, u, params=None):
        """python-control style dx/dt = f(t, x, u): x = [h, h_dot(, u_coil)], u = [volts] or volts.

        `params` (a mapping) may override PlantParams fields for this call. Returns a list.
        """
        plant = self
        if params:
            plant = MaglevPlant(dataclasses.replace(self.params, **params), self.case, self.t_switch)
        p = plant.params
        try:
            volts = float(u[0])
        except TypeError:
            volts = float(u)
        volts = plant.saturate(volts)
        h, h_dot = float(x[0]), float(x[1])
        u_eff = float(x[2]) if p.coil_tau > 0.0 else volts
        acc = plant.acceleration(t, h, h_dot, u_eff)
        dh = 0.0 if acc == 0.0 and _at_stop(p, h, h_dot) else h_dot  # resting on a stop
        if p.coil_tau > 0.0:
            return [dh, acc, (volts - u_eff) / p.coil_tau]
        return [dh, acc]

    def step(self, volts: float, dt: float, t: float) -> None:
        """Advance the state from t to t+dt with `volts` held (ZOH), fixed-step RK4, `substeps` steps."""
        umax, n, g, gam, hmin, hstand, tau = self._consts
        u = volts if volts > 0.0 else 0.0  # NaN -> 0 V too
        if u > umax:
            u = umax
        self.u_applied = u
        hs = dt / n
        hh = 0.5 * hs
        h6 = hs / 6.0
        cb = self._cbuf
        gb = self._gbuf
        m = 2 * n + 1

        # g + d(t) at the stage instants (eqs 42, 44). The scale is folded into each term's
        # coefficient, so that at 1.0 every product, and so every bit, is the unscaled one.
        case = self.case
        k = self.params.disturbance_scale
        ts = self.t_switch
        if case == 0 or t + dt < ts:
            if cb[0] != g or cb[m - 1] != g:
                for j in range(m):
                    cb[j] = g
        elif t >= ts:
            # Every term is a harmonic of x = pi*t/10: rotate one (sin x, cos x) pair from instant to
            # instant instead of calling sin at each of them.
            x = _W1 * t
            s = math.sin(x)
            c = math.cos(x)
            if self._rot_dt != hh:
                self._rot_c = math.cos(_W1 * hh)
                self._rot_s = math.sin(_W1 * hh)
                self._rot_dt = hh
            cr = self._rot_c
            sr = self._rot_s
            if case == 1:
                a = 4.0 * k
                for j in range(m):
                    cb[j] = g + a * s * c  # 2 sin(2x)
                    s, c = s * cr + c * sr, c * cr - s * sr
            else:
                a2 = 0.8 * k
                a4 = 1.6 * k
                for j in range(m):
                    s2 = 2.0 * s * c
                    cb[j] = g + k * s + a2 * s2 + a4 * s2 * (c * c - s * s)  # sin x + 0.8 sin 2x + 0.8 sin 4x
                    s, c = s * cr + c * sr, c * cr - s * sr
        else:  # the one period that straddles t_switch
            for j in range(m):
                cb[j] = g + disturbance(case, t + j * hh, ts, k)

        # Gamma*u_eff^2 at the stage instants; the coil lag with u held is solved exactly (stable for
        # any tau/dt), so RK4 only integrates the mechanics.
        if tau > 0.0:
            e = self._lag_e
            if dt != self._lag_dt:
                for j in range(m):
                    e[j] = math.exp(-j * hh / tau)
                self._lag_dt = dt
            du = self.u_coil - u
            for j in range(m):
                uc = u + du * e[j]
                gb[j] = gam * uc * uc
            self.u_coil = u + du * e[m - 1]
        else:
            gu = gam * u * u
            if gb[0] != gu or gb[m - 1] != gu:
                for j in range(m):
                    gb[j] = gu
            self.u_coil = u

        h = self.h
        v = self.h_dot
        j = 0
        for _ in range(n):
            c0 = cb[j]
            c1 = cb[j + 1]
            c2 = cb[j + 2]
            g1 = gb[j + 1]
            a1 = c0 - gb[j] / (h * h)
            v1 = v + hh * a1
            hx = h + hh * v
            if hx < hmin:  # a stage point past the face: the force is the one at the face
                hx = hmin
            a2 = c1 - g1 / (hx * hx)
            v2 = v + hh * a2
            hx = h + hh * v1
            if hx < hmin:
                hx = hmin
            a3 = c1 - g1 / (hx * hx)
            v3 = v + hs * a3
            hx = h + hs * v2
            if hx < hmin:
                hx = hmin
            a4 = c2 - gb[j + 2] / (hx * hx)
            h += h6 * (v + 2.0 * (v1 + v2) + v3)
            v += h6 * (a1 + 2.0 * (a2 + a3) + a4)
            # Perfectly inelastic stops: position clamped, velocity into the stop zeroed.
            if h >= hstand:
                h = hstand
                if v > 0.0:
                    v = 0.0
            elif h <= hmin:
                h = hmin
                if v < 0.0:
                    v = 0.0
            j += 2
        self.h = h
        self.h_dot = v


def _at_stop(p: PlantParams, h: float, h_dot: float) -> bool:
    return (h >= p.h_stand and h_dot >= 0.0) or (h <= p.h_min and h_dot <= 0.0)


# --------------------------------------------------------------------------------------------- rig

class Truth(NamedTuple):
    """The emulator's truth at a sample instant (beside the data path; for scoring only).

    u_applied is the voltage the plant received over the period that ended at t (after saturation);
    delta_true = the free-flight lumped uncertainty (Gamma_hat*u_applied^2 - Gamma*u_coil^2)/h^2 + d, the
    stops' contact forces excluded (MaglevRig.truth).
    """

    t: float
    h: float
    h_dot: float
    delta_true: float
    u_applied: float
    d: float


def ai_code(volts: float, range_index: int, maxdata: int = 4095) -> int:
    """comedi_from_phys for a PCI-1711 AI range: clamp(round((v-lo)/(hi-lo)*maxdata), 0, maxdata)."""
    lo, hi = AI_RANGES[_range(range_index, AI_RANGES, "AI")]
    return _from_phys(volts, lo, hi, maxdata)


def ai_volts(code: int, range_index: int, maxdata: int = 4095) -> float:
    """comedi_to_phys for a PCI-1711 AI range: lo + code*(hi-lo)/maxdata."""
    lo, hi = AI_RANGES[_range(range_index, AI_RANGES, "AI")]
    return lo + _code(code, maxdata, "AI") * (hi - lo) / maxdata


def ao_code(volts: float, range_index: int) -> int:
    """The AO code a driver writes for `volts` (comedi_from_phys on the PCI-1711 AO range)."""
    lo, hi = AO_RANGES[_range(range_index, AO_RANGES, "AO")]
    return _from_phys(volts, lo, hi, AO_MAXDATA)


def ao_volts(code: int, range_index: int) -> float:
    """The DAC output for an AO code (comedi_to_phys on the PCI-1711 AO range)."""
    lo, hi = AO_RANGES[_range(range_index, AO_RANGES, "AO")]
    return lo + _code(code, AO_MAXDATA, "AO") * ((hi - lo) / AO_MAXDATA)  # as MaglevRig.write_ao_code


def _from_phys(volts, lo, hi, maxdata):
    # Round half up, as comedilib does (not Python's round-half-even); the same float operations as
    # MaglevRig.read_ai_code, so both give the same code for the same volts.
    x = (volts - lo) * (maxdata / (hi - lo)) + 0.5
    if not x >= 1.0:  # NaN reads as the bottom code
        return 0
    if x >= maxdata:
        return maxdata
    return int(x)


def _range(index, table, what):
    if isinstance(index, bool) or not isinstance(index, numbers.Integral) or not 0 <= index < len(table):
        raise ValueError(f"{what} range index must be an integer 0..{len(table) - 1}, got {index!r}")
    return int(index)


def _code(code, maxdata, what):
    if isinstance(code, bool) or not isinstance(code, numbers.Integral) or not 0 <= code <= maxdata:
        raise ValueError(f"{what} code must be an integer 0..{maxdata}, got {code!r}")
    return int(code)


def _channel(ch, count, what):
    if isinstance(ch, bool) or not isinstance(ch, numbers.Integral) or not 0 <= ch < count:
        raise ValueError(f"{what} channel must be an integer 0..{count - 1}, got {ch!r}")
    return int(ch)


class MaglevRig:
    """The emulated rig: plant + sensor + PCI-1711 AI/AO conversions, lockstep, deterministic.

    rig.t is the time of the held sample. step(volts) holds volts (saturated 0..u_max by the plant)
    for dt, advances to t+dt and takes the next sample. write_ao_code on the coil channel converts the
    code to volts like the card's DAC, then steps; on the other AO channel it only records the volts.
    """

    def __init__(self, plant: PlantParams | None = None, sensor: SensorParams | None = None, case: int = 1,
                 seed: int = 0, dt: float = 1e-3, ai_channel: int = 0, ao_channel: int = 0,
                 t_switch: float = 20.0):
        if sensor is None:
            sensor = SensorParams()
        if not isinstance(sensor, SensorParams):
            raise ValueError(f"MaglevRig: sensor must be a SensorParams, got {type(sensor).__name__}")
        self.plant = MaglevPlant(plant, case, t_switch)
        self.plant_params = self.plant.params
        self.sensor_params = sensor
        self.case = self.plant.case
        self.dt = _check_real("MaglevRig", "dt", dt, condition="> 0", ok=lambda x: x > 0.0)
        self.ai_channel = _channel(ai_channel, AI_CHANNELS, "MaglevRig: AI")
        self.ao_channel = _channel(ao_channel, AO_CHANNELS, "MaglevRig: AO")
        self.seed = _seed(seed)
        self.ai_maxdata = (1 << sensor.ai_bits) - 1
        # Per range index: (lo, maxdata/(hi-lo)) so a read is one subtract, one multiply, one round.
        self._ai_lut = tuple((lo, self.ai_maxdata / (hi - lo)) for lo, hi in AI_RANGES)
        self._ao_lut = tuple((lo, (hi - lo) / AO_MAXDATA) for lo, hi in AO_RANGES)
        self.ao_out_volts = [0.0] * AO_CHANNELS   # last volts each DAC output is driving
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0, ball on h0 at v0, coil 0 V, noise streams restarted (from `seed` if given)."""
        if seed is not None:
            self.seed = _seed(seed)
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
        try:
            lo, q = self._ao_lut[range_index]
        except (IndexError, TypeError):
            lo = None
        if lo is None or range_index < 0:
            raise ValueError(f"AO range index must be 0 (0..5 V) or 1 (0..10 V), got {range_index!r}")
        if code.__class__ is not int or not 0 <= code <= AO_MAXDATA:
            code = _code(code, AO_MAXDATA, "AO")
        volts = lo + code * q
        if channel == self.ao_channel and channel.__class__ is int:
            self.ao_out_volts[channel] = volts
            self.step(volts)
        else:
            self.ao_out_volts[_channel(channel, AO_CHANNELS, "AO")] = volts

    def read_ai_code(self, channel: int, range_index: int) -> int:
        """The held sample of `channel` through the 12-bit ADC at `range_index` (0..4 = +-10..+-0.625 V)."""
        try:
            lo, k = self._ai_lut[range_index]
        except (IndexError, TypeError):
            lo = None
        if lo is None or range_index < 0:
            raise ValueError(f"AI range index must be an integer 0..4, got {range_index!r}")
        if channel == self.ai_channel and channel.__class__ is int:
            v = self.sensor_volts
        else:
            v = self._aux_sample(_channel(channel, AI_CHANNELS, "AI"))
        x = (v - lo) * k + 0.5  # round half up, as comedilib
        if x < 1.0:
            return 0
        c = int(x)
        md = self.ai_maxdata
        return c if c < md else md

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


def _seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"MaglevRig: seed must be a non-negative integer, got {seed!r}")
    return int(seed)
