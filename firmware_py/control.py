"""Sliding surfaces and control laws: the proposed law (24)-(26) and the baselines NFTSMC1 (38)/(47)
and NFTSMC2 (39)/(48), per axis, and their maglev and n-axis (manipulator) forms.

Every axis computes w = Delta_hat - x_r'' + N(x_e, x_e') + R(s), where s' = x_e'' + N is the surface
derivative (22) and R is the reaching part; the input is then u_d = -(1/a(x)) (b_n(x) + w), with the
switching terms inside the bracket for all three laws (DESIGN.md section 6.2). For the maglev
a = -Gamma_hat/h^2, b_n = g and u = sqrt(u_d) (eqs 41, 47, 48); for the arm a = M_hat^-1 (eq 34).

Step-path rules: plain floats, attributes preallocated in __init__, no container or object created
in step(); the only allocation is the exception raised on a non-finite input.
"""
import math

from firmware_py.fmath import BIG, XE_FLOOR, reaching
from firmware_py.libm import exp as _exp
from firmware_py.libm import pw as _pw
from firmware_py.observer import Ftdo

_sqrt = math.sqrt   # IEEE-754 correctly rounded: the same bits on every target

PROPOSED = "proposed"
NFTSMC1 = "nftsmc1"
NFTSMC2 = "nftsmc2"
LAWS = (PROPOSED, NFTSMC1, NFTSMC2)


class StepInputError(ValueError):
    """A controller input was NaN or infinite: refused rather than propagated into the state."""


def _refuse(name, value):
    raise StepInputError("controller step: input %s is not finite (%r); output not computed" % (name, value))


class NftsmSurface:
    """Non-singular fast terminal surface (19) (also NFTSMC2's surface in 39/48) and the terms of its
    derivative (22): s' = x_e'' + n."""

    def __init__(self, alpha, beta, eta, mu, omega, eps):
        self.a2, self.b2 = 2.0 * alpha, 2.0 * beta
        self.eta, self.mu, self.omega = eta, mu, omega
        self.ce, self.cm = eta * eps, mu * eps
        self.ae, self.bm = 2.0 * alpha * eta, 2.0 * beta * mu
        self.n = 0.0

    def eval(self, xe, xed):
        if xe > BIG:
            xe = BIG
        elif xe < -BIG:
            xe = -BIG
        if xed > BIG:
            xed = BIG
        elif xed < -BIG:
            xed = -BIG
        ax = xe if xe >= 0.0 else -xe
        # Logistic weights of (19) as sigmoids r = 1/(1+e^{-k(|x|-eps)}); both exponents are <= k*eps,
        # so neither can overflow. e^{-z}/(1+e^{-z})^2 of (22) is r(1-r).
        r1 = 1.0 / (1.0 + _exp(self.ce - self.eta * ax))
        r2 = 1.0 / (1.0 + _exp(self.cm - self.mu * ax))
        wa = self.a2 * r1
        wb = self.b2 * (1.0 - r2)
        pw = _pw(ax, self.omega)
        pm1 = pw / (ax if ax > XE_FLOOR else XE_FLOOR)            # guarded |x_e|^(omega-1)
        self.n = xed * (wa + self.ae * r1 * (1.0 - r1) * ax        # (22)
                        + wb * self.omega * pm1 - self.bm * r2 * (1.0 - r2) * pw)
        return xed + wa * xe + (wb * pw if xe >= 0.0 else -wb * pw)   # (19)


class LinearSurface:
    """NFTSMC1's surface s = x_e' + alpha x_e + beta sig(x_e)^omega (38)/(47); s' = x_e'' + n."""

    def __init__(self, alpha, beta, omega):
        self.alpha, self.beta, self.omega = alpha, beta, omega
        self.bw = beta * omega
        self.n = 0.0

    def eval(self, xe, xed):
        if xe > BIG:
            xe = BIG
        elif xe < -BIG:
            xe = -BIG
        if xed > BIG:
            xed = BIG
        elif xed < -BIG:
            xed = -BIG
        ax = xe if xe >= 0.0 else -xe
        pw = _pw(ax, self.omega)
        self.n = (self.alpha + self.bw * pw / (ax if ax > XE_FLOOR else XE_FLOOR)) * xed
        return xed + self.alpha * xe + (self.beta * pw if xe >= 0.0 else -self.beta * pw)


class Axis:
    """One axis of any of the three laws: w = Delta_hat - x_r'' + n + R(s).

    R(s) is the reaching law (26) for the proposed law, Lambda s + (Delta* + nu) sgn(s) for the
    baselines, whose Delta_hat is 0 (they have no observer)."""

    def __init__(self, surface, observer=None, reach=None, lam=0.0, k_sw=0.0):
        self.surface = surface
        self.observer = observer
        if observer is None:
            self.lam, self.k_sw = lam, k_sw
        else:
            self.alpha2, self.beta2, self.phi2, self.lambda2 = reach
        self.s = 0.0
        self.delta_hat = 0.0
        # Telemetry: the adaptive gain of the proposed law, the fixed switching gain Delta* + nu otherwise.
        self.delta_star = k_sw if observer is None else observer.delta_star

    def reset(self):
        self.s = 0.0
        self.delta_hat = 0.0
        if self.observer is not None:
            self.observer.reset()
            self.delta_star = self.observer.delta_star

    def eval(self, x, xd, xr, xrd, xrdd, nominal):
        """``nominal`` = a(x) u + b_n(x) over the period that just ended (applied input)."""
        s = self.surface.eval(x - xr, xd - xrd)
        self.s = s
        obs = self.observer
        if obs is None:
            r = self.lam * s + (self.k_sw if s > 0.0 else (-self.k_sw if s < 0.0 else 0.0))
            return -xrdd + self.surface.n + r
        dhat = obs.update(xd, nominal)
        self.delta_hat = dhat
        self.delta_star = obs.delta_star
        return dhat - xrdd + self.surface.n + reaching(s, self.alpha2, self.beta2, self.phi2, self.lambda2)  # (25)+(26)


def build_axis(spec):
    """An Axis from a plain spec (kind, surface_args, observer_args, observer_form, reach, lam, k_sw), as
    made by firmware_py.params.axis_spec: only numbers and strings, so a target without dataclasses
    (MicroPython) builds exactly the same objects from the same numbers."""
    kind, surface_args, observer_args, form, reach, lam, k_sw = spec
    surface = NftsmSurface(*surface_args) if kind == "nftsm" else LinearSurface(*surface_args)
    if observer_args is None:
        return Axis(surface, lam=lam, k_sw=k_sw)
    return Axis(surface, observer=Ftdo(*observer_args, form=form), reach=reach)


class MaglevController:
    """Maglev form (41): a = -Gamma_hat/h^2, b_n = g, u = sqrt(max(u_d, 0)) clamped to 0..u_max.

    ``step(h, h_dot, h_r, h_r', h_r'')`` returns the voltage to apply. The observer of the proposed law
    is fed the applied voltage: by default the one this step returned, or whatever the caller stores in
    ``u_applied`` before the next step (e.g. the DAC's read-back)."""

    def __init__(self, law, axis, dt, gamma_hat, g, u_max):
        self.law = law
        self.axis = axis
        self.dt = dt
        self.gamma_hat = gamma_hat
        self.inv_gamma = 1.0 / gamma_hat
        self.g = g
        self.u_max = u_max
        self.reset()

    def reset(self):
        self.axis.reset()
        self.u_applied = 0.0
        self.u_d = 0.0
        self.h_prev2 = 1.0
        self.s = 0.0
        self.delta_hat = 0.0
        self.delta_star = self.axis.delta_star

    def step(self, h, hd, hr, hrd, hrdd):
        if not (h - h == 0.0):
            _refuse("h", h)
        if not (hd - hd == 0.0):
            _refuse("h_dot", hd)
        if not (hr - hr == 0.0 and hrd - hrd == 0.0 and hrdd - hrdd == 0.0):
            _refuse("reference", hr if hr - hr != 0.0 else (hrd if hrd - hrd != 0.0 else hrdd))
        ax = self.axis
        u0 = self.u_applied
        g = self.g
        w = ax.eval(h, hd, hr, hrd, hrdd, g - self.gamma_hat * u0 * u0 / self.h_prev2)
        h2 = h * h
        ud = h2 * self.inv_gamma * (g + w)                                       # (24)
        u = _sqrt(ud) if ud > 0.0 else 0.0
        if u > self.u_max:
            u = self.u_max
        self.u_d = ud
        self.u_applied = u
        self.h_prev2 = h2 if h2 > 0.0 else 1e-12
        self.s = ax.s
        self.delta_hat = ax.delta_hat
        self.delta_star = ax.delta_star
        return u


class ArmController:
    """n-axis form with a(x) = M_hat^-1 (34): tau = -M_hat (b_n + w), (38), (39) and (24) per axis.

    The observer's nominal acceleration over the period, a tau + b_n, is then simply -w of the
    previous step (the arm has no torque limit, so applied = designed)."""

    def __init__(self, law, axes, dt):
        self.law = law
        self.axes = axes
        self.n = len(axes)
        self.dt = dt
        self.tau = [0.0] * self.n
        self.w = [0.0] * self.n
        self.nominal = [0.0] * self.n
        self.s = [0.0] * self.n
        self.delta_hat = [0.0] * self.n
        self.delta_star = [0.0] * self.n
        self.reset()

    def reset(self):
        for i in range(self.n):
            self.axes[i].reset()
            self.tau[i] = self.w[i] = self.nominal[i] = self.s[i] = self.delta_hat[i] = 0.0
            self.delta_star[i] = self.axes[i].delta_star

    def step(self, q, qd, qr, qrd, qrdd, m_hat, b_n):
        n = self.n
        for i in range(n):
            if not (q[i] - q[i] == 0.0 and qd[i] - qd[i] == 0.0):
                _refuse("q[%d]/qd[%d]" % (i, i), q[i] if q[i] - q[i] != 0.0 else qd[i])
            ax = self.axes[i]
            self.w[i] = b_n[i] + ax.eval(q[i], qd[i], qr[i], qrd[i], qrdd[i], self.nominal[i])
            self.nominal[i] = b_n[i] - self.w[i]
            self.s[i] = ax.s
            self.delta_hat[i] = ax.delta_hat
            self.delta_star[i] = ax.delta_star
        for i in range(n):
            acc = 0.0
            row = m_hat[i]
            for j in range(n):
                acc += row[j] * self.w[j]
            self.tau[i] = -acc
        return self.tau
