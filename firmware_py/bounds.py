"""Settling-time bounds (8), (10), (21), (30), (31), computed honestly (docs/paper-notes.md, item 4).

The paper's delta in (8), (21), (31) is omega. Each function returns a ``Bound``: ``seconds`` is a
bound that the derivation really supports (or None), ``printed`` the paper's formula evaluated as
printed, and ``note`` says where they differ:

* (8)/(21): the log term ln(|q0|/eps)/alpha is the time of the first phase, from |q0| down to eps.
  When |q0| <= eps there is no first phase; the printed formula then adds a negative number and is not
  a bound (it can even be negative). The honest bound is |q0|^(1-omega) / (beta (1-omega)), the
  second phase started at |q0|. With Table 2, eps = 1 (in SI units) so every millimetre-size error
  lies in this case (docs/paper-notes.md, item 5).
* (10)/(30): the phase |q| < 1 of Lemma 2 takes exactly ln(1 + alpha/beta) / (alpha (1-lambda)); the
  printed formula divides by beta instead. That is still a bound when alpha >= beta (as in Tables 1
  and 2), and is flagged as too small when alpha < beta.

Host-side analysis only: not on the step path.
"""
import math

from .fmath import epsilon_of


class Bound:
    def __init__(self, seconds, printed, note=""):
        self.seconds = seconds
        self.printed = printed
        self.note = note

    @property
    def vacuous(self):
        return bool(self.note)

    def __repr__(self):
        return "Bound(seconds=%r, printed=%r, note=%r)" % (self.seconds, self.printed, self.note)


def lemma1_bound(q0, alpha, beta, omega):
    """Eq (8) for the dynamics (7) from q(0) = q0 (also (21) with the surface gains)."""
    eps = epsilon_of(alpha, beta, omega)
    a = abs(q0)
    tail = eps ** (1.0 - omega) / (beta * (1.0 - omega))
    if a == 0.0:
        return Bound(0.0, None, "q(0) = 0: already settled; the printed formula takes ln(0)")
    printed = (math.log(a) - math.log(eps)) / alpha + tail
    if a <= eps:
        honest = a ** (1.0 - omega) / (beta * (1.0 - omega))
        return Bound(honest, printed,
                     "|q(0)| = %.4g <= epsilon = %.4g: the log term is negative and the printed "
                     "formula is no bound; the second phase from |q(0)| gives %.4g s" % (a, eps, honest))
    return Bound(printed, printed)


def lemma2_bound(alpha, beta, phi, lam):
    """Eq (10) for the dynamics (9) (also (30) with the reaching-law gains)."""
    first = 1.0 / ((alpha + beta) * (phi - 1.0))
    printed = first + math.log(1.0 + alpha / beta) / (beta * (1.0 - lam))
    exact = first + math.log(1.0 + alpha / beta) / (alpha * (1.0 - lam))
    if printed < exact:
        return Bound(exact, printed,
                     "alpha < beta: the printed formula (divided by beta) is below the exact time of the "
                     "|q| < 1 phase; %.4g s is the bound the integral gives" % exact)
    return Bound(printed, printed)


def surface_bound(xe0, gains):
    """Eq (21): time on the sliding surface (19) from x_e(0), given ProposedGains-like gains."""
    return lemma1_bound(xe0, gains.alpha1, gains.beta1, gains.omega1)


def reaching_bound(gains):
    """Eq (30): time to reach s = 0 once the observer has converged."""
    return lemma2_bound(gains.alpha2, gains.beta2, gains.phi2, gains.lambda2)


def total_bound(xe0, gains):
    """Eq (31) = (30) + (21)."""
    r = reaching_bound(gains)
    s = surface_bound(xe0, gains)
    note = "; ".join(n for n in (r.note, s.note) if n)
    printed = None if (r.printed is None or s.printed is None) else r.printed + s.printed
    return Bound(r.seconds + s.seconds, printed, note)
