"""Finite-time disturbance observer, eqs (11)-(12), with the dual-layer adaptive gain (17)-(18).

One observer per axis. It is discretised at the controller's fixed dt with explicit Euler, every
derivative taken from the state at the start of the period.

The sliding variable varpi has two forms (DESIGN.md section 6.1):

* ``PROOF`` (default): varpi = Delta_hat - Delta, the quantity the proof (14)-(16) works with. It is
  formed from the one-period increment of v_tilde plus the N3 terms, i.e. the first line of (12)
  without its integral: varpi_k = (v~_k - v~_{k-1})/dt + N3(v~_{k-1}). With (11) this equals
  Delta_hat - (x2_k - x2_{k-1})/dt + a u + b_n, the estimate minus the uncertainty measured over the
  period, and (12) then drives it to zero in finite time when Delta* > |dDelta/dt|.
* ``LITERAL``: (12) as printed, varpi integrated. Then d(varpi)/dt = Delta_hat - Delta, so the
  estimation error is driven by the integral of itself through a relay: an undamped oscillator that
  does not converge (tests/firmware/test_observer.py shows both).
"""
from firmware_py.fmath import BIG, fal
from firmware_py.libm import exp, pw

PROOF = 0
LITERAL = 1


class Ftdo:
    def __init__(self, dt, alpha3, beta3, eta3, mu3, omega3, eps3,
                 alpha4, beta4, eta4, mu4, omega4, eps4,
                 delta0, delta_d, psi0, rho, k0, k1, kappa, theta,
                 delta_star0=0.0, delta_hat0=0.0, delta1_0=0.0, xi0=0.0, form=PROOF):
        self.dt = dt
        self.inv_dt = 1.0 / dt
        # N3 of (11) and N4 of (12) are eq (7)'s right-hand side: 2a r(eta) q + 2b f(mu) sig(q)^w with
        # the logistic weights r = 1/(1+e^{-eta(|q|-eps)}), f = 1/(1+e^{mu(|q|-eps)}); the products
        # are precomputed once here.
        self.a3, self.b3, self.e3, self.m3, self.w3 = 2.0 * alpha3, 2.0 * beta3, eta3, mu3, omega3
        self.ce3, self.cm3 = eta3 * eps3, mu3 * eps3
        self.a4, self.b4, self.e4, self.m4, self.w4 = 2.0 * alpha4, 2.0 * beta4, eta4, mu4, omega4
        self.ce4, self.cm4 = eta4 * eps4, mu4 * eps4
        self.delta0, self.delta_d, self.psi0 = delta0, delta_d, psi0
        self.rho_dt, self.inv_k0, self.k1, self.kappa, self.theta = rho * dt, 1.0 / k0, k1, kappa, theta
        self.literal = form == LITERAL
        self.init = (delta_star0, delta_hat0, delta1_0, xi0)
        self.reset()

    def reset(self):
        self.delta_star, self.delta_hat, self.delta1, self.xi = self.init
        self.v = 0.0          # estimate of x2, eq (11)
        self.v_tilde = 0.0    # v - x2
        self.varpi = 0.0
        self.primed = False

    def update(self, x2, nominal):
        """One period: ``x2`` is the velocity measured now, ``nominal`` = a(x) u + b_n(x) over the
        period that just ended, with the input that was really applied. Returns Delta_hat for the
        coming period."""
        if not self.primed:
            # v starts at the first measured velocity, so v_tilde(0) = 0.
            self.v = x2
            self.primed = True
            return self.delta_hat
        dt = self.dt
        vt0 = self.v_tilde
        dhat = self.delta_hat
        dstar = self.delta_star
        xi = self.xi

        a = vt0 if vt0 >= 0.0 else -vt0
        if a > BIG:
            a = BIG
        e = exp(self.ce3 - self.e3 * a)            # <= e^{eta eps}: cannot overflow
        z = self.m3 * a - self.cm3
        if z <= 0.0:
            f = 1.0 / (1.0 + exp(z))
        else:
            f = exp(-z)
            f = f / (1.0 + f)
        n3 = self.a3 * a / (1.0 + e) + self.b3 * f * pw(a, self.w3)
        if vt0 < 0.0:
            n3 = -n3
        v = self.v + dt * (nominal + dhat - n3)                                    # (11)
        vt = v - x2
        if self.literal:
            w = self.varpi + (vt - vt0) + dt * n3                                  # (12), integrated
        else:
            w = (vt - vt0) * self.inv_dt + n3                                      # (14): Dhat - D

        a = w if w >= 0.0 else -w
        if a > BIG:
            a = BIG
        e = exp(self.ce4 - self.e4 * a)
        z = self.m4 * a - self.cm4
        if z <= 0.0:
            f = 1.0 / (1.0 + exp(z))
        else:
            f = exp(-z)
            f = f / (1.0 + f)
        n4 = self.a4 * a / (1.0 + e) + self.b4 * f * pw(a, self.w4)
        if w > 0.0:
            sw = 1.0
        elif w < 0.0:
            sw = -1.0
            n4 = -n4
        else:
            sw = 0.0

        psi = dstar - (xi if xi >= 0.0 else -xi) * self.inv_k0 - self.k1         # (18)
        self.xi = xi + self.rho_dt * fal(-dstar * sw - xi, self.kappa, self.theta)  # (18)
        d1 = self.delta1
        if psi > 0.0:
            dstar_new = dstar - dt * (self.delta0 + d1)                            # (17), layer 1
            if psi > self.psi0:
                self.delta1 = d1 + dt * self.delta_d * psi                         # (17), layer 2
        elif psi < 0.0:
            dstar_new = dstar + dt * (self.delta0 + d1)
            if psi < -self.psi0:
                self.delta1 = d1 - dt * self.delta_d * psi
        else:
            dstar_new = dstar
        # Delta* is a gain: explicit Euler may step it just below 0 when k1 is tiny; keep it a gain.
        self.delta_star = dstar_new if dstar_new > 0.0 else 0.0
        self.delta_hat = dhat - dt * (n4 + dstar * sw)                             # (12)
        self.v = v
        self.v_tilde = vt
        self.varpi = w
        return self.delta_hat
