"""The three control laws per axis, and their maglev and n-axis (manipulator) forms.

Every axis computes w = Delta_hat - x_r'' + n + R(s), where s' = x_e'' + n is the surface derivative
((22) or the derivative of (47)) and R the reaching part; the input is then
u_d = -(1/a(x)) (b_n(x) + w), with the switching terms inside the bracket for all three laws
(docs/paper-notes.md, item 2). For the maglev a = -Gamma_hat/h^2, b_n = g, u = sqrt(u_d) (41, 47, 48); for
the arm a = M_hat^-1 (34).

* ``NftsmAxis``: the NFTSM surface (19)/(22) with either the proposed law's finite-time disturbance
  observer (11)-(12), dual-layer adaptive gain (17)-(18) and reaching law (26), or, without the
  observer, NFTSMC2's switching terms (39)/(48), whose surface is (19) with its own gains.
* ``LinearAxis``: NFTSMC1 (38)/(47).

The step is written as firmware is: one flat method per law, constants precomputed and unpacked from
one tuple, no function call per equation. (With one object or function per equation, calls and
attribute traffic were a third of the proposed step's time.) So fal (18) and the reaching law (26)
appear here written out, beside their reference forms fmath.fal and fmath.reaching, which the
Lemma simulations use and the tests hold both against. Plain floats only; every state is an
attribute created in __init__, and eval() creates no container or object.

The observer's sliding variable varpi has two forms (docs/paper-notes.md, item 1):

* ``PROOF`` (default): varpi = Delta_hat - Delta, the quantity the proof (14)-(16) works with, formed
  from the one-period increment of v_tilde plus the N3 terms (the first line of (12) without its
  integral): varpi_k = (v~_k - v~_{k-1})/dt + N3(v~_{k-1}). (12) drives it to zero in finite time
  when Delta* > |dDelta/dt|.
* ``LITERAL``: (12) as printed, varpi integrated. Then d(varpi)/dt = Delta_hat - Delta: the estimation
  error is driven by its own integral through a relay, an undamped oscillator that does not converge
  (tests/firmware/test_convergence.py shows both).

Eq (11)'s N3 term cancels in varpi, in both forms. With v_k = v_{k-1} + dt (nominal + Delta_hat - N3)
(11) and v~ = v - x2, the increment v~_k - v~_{k-1} is dt (nominal + Delta_hat - N3) - (x2_k - x2_{k-1}),
and both forms add N3 back: varpi_k = nominal + Delta_hat - (x2_k - x2_{k-1})/dt (proof) and
varpi_k = varpi_{k-1} + dt (nominal + Delta_hat) - (x2_k - x2_{k-1}) (literal). The observer state v
then feeds nothing but N3, so the gains of (11) (alpha3, beta3, eta3, mu3, omega3) have no effect on
u, Delta_hat or any output, in exact arithmetic and here bit for bit: the step forms varpi from these
cancelled expressions (v, v~ and N3 are not computed; tests/firmware/test_equations.py holds the
cancelled form against (11)-(12) transcribed with N3, and test_control.py shows the (11) gains
changing no output bit). The paper's (11) gains stay in ProposedGains, validated, for the record.
"""
import math

from .fmath import BIG, XE_FLOOR, clip, fal_gain
from .libm import exp, pw

_sqrt = math.sqrt   # IEEE-754 correctly rounded: the same bits on every target

PROPOSED = "proposed"
NFTSMC1 = "nftsmc1"
NFTSMC2 = "nftsmc2"
LAWS = (PROPOSED, NFTSMC1, NFTSMC2)
PROOF = 0
LITERAL = 1
_NAN = float("nan")


class StepInputError(ValueError):
    """A controller input was NaN or infinite: refused rather than propagated into the state."""


def _refuse(name, value):
    raise StepInputError("controller step: input %s is not finite (%r); output not computed" % (name, value))


class NftsmAxis:
    """One axis on the NFTSM surface (19): the proposed law when ``observer`` is given, else NFTSMC2.

    surface  = (alpha1, beta1, eta1, mu1, omega1, eps1)                       of (19)
    observer = (alpha4, beta4, eta4, mu4, omega4, eps4,                       of (12)
                Delta0, Delta_d, psi0, rho, k0, k1, kappa, theta)             of (17)-(18), or None
    reach    = (alpha2, beta2, phi2, lambda2)                                 of (26)
    lam, k_sw: Lambda and Delta* + nu of (39)/(48) (NFTSMC2 only)
    init     = (Delta*(0), Delta_hat(0), Delta_1(0), xi(0))                   (docs/paper-notes.md, item 7)
    """

    def __init__(self, dt, surface, observer=None, form=PROOF, reach=(1.0, 1.0, 2.0, 0.5), lam=0.0, k_sw=0.0,
                 init=(0.0, 0.0, 0.0, 0.0)):
        alpha, beta, eta, mu, omega, eps = surface
        # The logistic weights of (19) as sigmoids r = 1/(1+e^{-k(|x|-eps)}): both exponents below
        # are <= k eps, so neither can overflow; e^{-z}/(1+e^{-z})^2 of (22) is r(1-r).
        self.ks = (2.0 * alpha, 2.0 * beta, eta, mu, omega, eta * eps, mu * eps, 2.0 * alpha * eta, 2.0 * beta * mu)
        self.has_observer = observer is not None
        self.lam, self.k_sw = lam, k_sw
        self.kr = reach
        if observer is not None:
            (alpha4, beta4, eta4, mu4, omega4, eps4, delta0, delta_d, psi0, rho, k0, k1, kappa, theta) = observer
            # N4 of (12) has eq (7)'s form 2a r q + 2b f sig(q)^w with r = 1/(1+e^{-eta(|q|-eps)}),
            # f = 1/(1+e^{mu(|q|-eps)}). (11)'s N3 cancels in varpi (module docstring): not needed.
            self.ko = (dt, 1.0 / dt,
                       2.0 * alpha4, 2.0 * beta4, eta4, mu4, omega4, eta4 * eps4, mu4 * eps4,
                       delta0, delta_d, psi0, rho * dt, 1.0 / k0, k1, kappa, theta, fal_gain(kappa, theta))
        self.literal = form == LITERAL
        self.init = init
        self.reset()

    def reset(self):
        self.s = 0.0
        self.n = 0.0
        if self.has_observer:
            self.delta_star, self.delta_hat, self.delta1, self.xi = self.init
        else:
            # No observer: nothing is estimated (logged as NaN, never computed with).
            self.delta_star, self.delta_hat, self.delta1, self.xi = self.k_sw, _NAN, 0.0, 0.0
        self.x2_prev = 0.0    # the velocity of the previous period, for varpi
        self.varpi = 0.0
        self.primed = False

    def eval(self, x, xd, xr, xrd, xrdd, nominal):
        """One period. ``nominal`` = a(x) u + b_n(x) over the period that just ended, with the input
        that was really applied (the observer's model of x2'). Returns w."""
        a2s, b2s, eta, mu, omega, ce, cm, ae, bm = self.ks
        xe = x - xr
        xed = xd - xrd
        if xe > BIG:
            xe = BIG
        elif xe < -BIG:
            xe = -BIG
        if xed > BIG:
            xed = BIG
        elif xed < -BIG:
            xed = -BIG
        ax = xe if xe >= 0.0 else -xe
        r1 = 1.0 / (1.0 + exp(ce - eta * ax))
        r2 = 1.0 / (1.0 + exp(cm - mu * ax))
        q2 = 1.0 - r2
        wa = a2s * r1
        wb = b2s * q2
        p = pw(ax, omega)
        pm1 = p / (ax if ax > XE_FLOOR else XE_FLOOR)              # guarded |x_e|^(omega-1)
        n = xed * (wa + ae * r1 * (1.0 - r1) * ax + wb * omega * pm1 - bm * r2 * q2 * p)           # (22)
        s = xed + wa * xe + (wb * p if xe >= 0.0 else -wb * p)                                      # (19)
        self.s = s
        self.n = n
        if not self.has_observer:
            k = self.k_sw
            return -xrdd + n + (self.lam * s + (k if s > 0.0 else (-k if s < 0.0 else 0.0)))       # (48)/(39)
        if not self.primed:
            # (11)'s v starts at the first measured velocity (v_tilde(0) = 0): varpi needs one period.
            self.x2_prev = xd
            self.primed = True
            dhat = self.delta_hat
        else:
            (dt, inv_dt, a4, b4, e4, m4, w4, ce4, cm4,
             delta0, delta_d, psi0, rho_dt, inv_k0, k1, kappa, theta, fal_lin) = self.ko
            dhat = self.delta_hat
            dstar = self.delta_star
            xi = self.xi
            if self.literal:
                w = self.varpi + dt * (nominal + dhat) - (xd - self.x2_prev)          # (11)-(12), integrated
            else:
                w = nominal + dhat - (xd - self.x2_prev) * inv_dt                   # (11)-(12), (14): Dhat - D
            self.x2_prev = xd
            a = w if w >= 0.0 else -w
            if a > BIG:
                a = BIG
            z = m4 * a - cm4
            if z <= 0.0:
                f = 1.0 / (1.0 + exp(z))
            else:
                f = exp(-z)
                f = f / (1.0 + f)
            n4 = a4 * a / (1.0 + exp(ce4 - e4 * a)) + b4 * f * pw(a, w4)
            if w > 0.0:
                sw = 1.0
            elif w < 0.0:
                sw = -1.0
                n4 = -n4
            else:
                sw = 0.0
            psi = dstar - (xi if xi >= 0.0 else -xi) * inv_k0 - k1                # (18)
            e = -dstar * sw - xi                                                   # (18): fal(e), as fmath.fal
            if e > theta:
                e = pw(e, kappa)
            elif e < -theta:
                e = -pw(-e, kappa)
            else:
                e = e * fal_lin
            self.xi = xi + rho_dt * e
            d1 = self.delta1
            if psi > 0.0:
                dstar_new = dstar - dt * (delta0 + d1)                             # (17), layer 1
                if psi > psi0:
                    self.delta1 = d1 + dt * delta_d * psi                          # (17), layer 2
            elif psi < 0.0:
                dstar_new = dstar + dt * (delta0 + d1)
                if psi < -psi0:
                    self.delta1 = d1 - dt * delta_d * psi
            else:
                dstar_new = dstar
            # Delta* is a gain: explicit Euler may step it just below 0 when k1 is tiny; keep it a gain.
            self.delta_star = dstar_new if dstar_new > 0.0 else 0.0
            dhat = dhat - dt * (n4 + dstar * sw)                                   # (12)
            self.delta_hat = dhat
            self.varpi = w
        # (26), as fmath.reaching: exponents phi, phi above |s| = 1 and 1, lambda below (equal at 1).
        a2, b2, phi2, lam2 = self.kr
        a = s if s >= 0.0 else -s
        if a > BIG:
            a = BIG
        if a > 1.0:
            ur = a2 * pw(a, phi2) + b2 * pw(a, phi2)
        else:
            ur = a2 * a + b2 * pw(a, lam2)
        return dhat - xrdd + n + (ur if s >= 0.0 else -ur)                         # (25) + (26)


class LinearAxis:
    """NFTSMC1 (38)/(47): s = x_e' + alpha x_e + beta sig(x_e)^omega, n = (alpha + beta omega
    |x_e|^(omega-1)) x_e', R = Lambda s + (Delta* + nu) sgn(s). No observer: Delta_hat is NaN
    (telemetry only: nothing estimated, and nothing computes with it)."""

    has_observer = False
    delta_hat = float("nan")

    def __init__(self, surface, lam, k_sw):
        self.alpha, self.beta, self.omega = surface
        self.bw = self.beta * self.omega
        self.lam, self.k_sw = lam, k_sw
        self.delta_star = k_sw      # telemetry: the fixed switching gain Delta* + nu
        self.reset()

    def reset(self):
        self.s = 0.0
        self.n = 0.0

    def eval(self, x, xd, xr, xrd, xrdd, nominal):
        xe = clip(x - xr)
        xed = clip(xd - xrd)
        ax = xe if xe >= 0.0 else -xe
        p = pw(ax, self.omega)
        n = (self.alpha + self.bw * p / (ax if ax > XE_FLOOR else XE_FLOOR)) * xed
        s = xed + self.alpha * xe + (self.beta * p if xe >= 0.0 else -self.beta * p)
        self.s = s
        self.n = n
        k = self.k_sw
        return -xrdd + n + (self.lam * s + (k if s > 0.0 else (-k if s < 0.0 else 0.0)))


def build_axis(spec):
    """An axis from a plain spec ("nftsm" | "linear", constructor arguments), as made by
    maglev.firmware.params.axis_spec: only numbers and strings, so a target without dataclasses
    (MicroPython) builds exactly the same objects from the same numbers."""
    kind, args = spec
    return NftsmAxis(*args) if kind == "nftsm" else LinearAxis(*args)


def _refuse_inputs(h, hd, hr, hrd, hrdd):
    for name, value in (("h", h), ("h_dot", hd), ("h_r", hr), ("h_r'", hrd), ("h_r''", hrdd)):
        if value - value != 0.0:
            _refuse(name, value)
    raise StepInputError("controller step: inputs (%r, %r, %r, %r, %r) sum beyond the double range" % (h, hd, hr, hrd, hrdd))


class MaglevController:
    """Maglev form (41): a = -Gamma_hat/h^2, b_n = g, u = sqrt(max(u_d, 0)) clamped to 0..u_max.

    ``step(h, h_dot, h_r, h_r', h_r'')`` returns the voltage to apply. The observer of the proposed law
    is fed the applied voltage: by default the one this step returned, or whatever the caller stores in
    ``u_applied`` before the next step (e.g. the DAC's read-back). Telemetry (``s``, ``delta_hat``,
    ``delta_star``) is read from the axis when asked, so the step does not copy it."""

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

    @property
    def s(self):
        return self.axis.s

    @property
    def delta_hat(self):
        return self.axis.delta_hat

    @property
    def delta_star(self):
        return self.axis.delta_star

    def step(self, h, hd, hr, hrd, hrdd):
        # x - x is 0 for every finite x and NaN otherwise: one test for all five inputs (a finite sum
        # that overflows is refused too: no physical input is near 1e308).
        x = h + hd + hr + hrd + hrdd
        if x - x != 0.0:
            _refuse_inputs(h, hd, hr, hrd, hrdd)
        u0 = self.u_applied
        g = self.g
        w = self.axis.eval(h, hd, hr, hrd, hrdd, g - self.gamma_hat * u0 * u0 / self.h_prev2)
        h2 = h * h
        ud = h2 * self.inv_gamma * (g + w)                                       # (24)
        u = _sqrt(ud) if ud > 0.0 else 0.0
        if u > self.u_max:
            u = self.u_max
        self.u_d = ud
        self.u_applied = u
        self.h_prev2 = h2 if h2 > 0.0 else 1e-12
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
            self.tau[i] = self.w[i] = self.nominal[i] = self.s[i] = 0.0
            self.delta_hat[i] = self.axes[i].delta_hat
            self.delta_star[i] = self.axes[i].delta_star

    def step(self, q, qd, qr, qrd, qrdd, m_hat, b_n):
        n = self.n
        for i in range(n):
            if not (q[i] - q[i] == 0.0 and qd[i] - qd[i] == 0.0):
                _refuse("q[%d]/qd[%d]" % (i, i), q[i] if q[i] - q[i] != 0.0 else qd[i])
            ax = self.axes[i]
            w = ax.eval(q[i], qd[i], qr[i], qrd[i], qrdd[i], self.nominal[i])
            self.w[i] = b_n[i] + w
            self.nominal[i] = -w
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
