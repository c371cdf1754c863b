"""The maglev plant (paper eq 40): h'' = g - Gamma*u^2/h^2 + d(t), with its stops, saturation and coil lag.

h is the ball's distance below the magnet face (positive down, m), u the coil voltage (V), Gamma the
TRUE gain (the controller only knows Gamma_hat), d the case's disturbance (maglev.hil.disturbance).
The ball rests on a stand at h_stand and cannot pass the magnet face at h_min; both are perfectly
inelastic stops. The actuator saturates at 0..u_max inside the plant, whatever arrives. An optional
first-order coil lag (time constant coil_tau, 0 = off = the paper's model) sits between the applied
and the effective voltage.

MaglevPlant.step is the per-period path: plain floats and `math` only (budget <= 8 us per 1 ms
period for plant + sensor).
"""
from __future__ import annotations

import dataclasses
import math

from .checks import real
from .disturbance import DISTURBANCE_ONSET_S, W1, check_case, disturbance
from .params import PlantParams


class MaglevPlant:
    """Eq (40) with the true Gamma, hard stops, input saturation and optional coil lag.

    State: h (m), h_dot (m/s) and, if coil_tau > 0, u_coil (effective coil voltage, V).
    `update` is the python-control style vector field; `step` is the fast fixed-step integrator.
    """

    def __init__(self, params: PlantParams | None = None, case: int = 0, t_switch: float = DISTURBANCE_ONSET_S[1]):
        if params is None:
            params = PlantParams()
        if not isinstance(params, PlantParams):
            raise ValueError(f"MaglevPlant: params must be a PlantParams, got {type(params).__name__}")
        self.params = params
        self.case = check_case(case)
        self.t_switch = real("MaglevPlant", "t_switch", t_switch)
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
            x = W1 * t
            s = math.sin(x)
            c = math.cos(x)
            if self._rot_dt != hh:
                self._rot_c = math.cos(W1 * hh)
                self._rot_s = math.sin(W1 * hh)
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
