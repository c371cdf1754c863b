"""Scalar building blocks of the paper, in plain ``math`` (MicroPython-portable, no allocation).

Every function takes and returns plain floats. The logistic weights are written with one exponential
each, in a form that cannot overflow for any finite argument (the paper's e^{mu(|x|-eps)} overflows a
double for |x| > ~700/mu, e.g. a huge observer error during a transient).
"""
from .libm import exp as _exp
from .libm import pw

# Inputs of the surfaces and observers are clipped to +-BIG before any power or exponential: far beyond
# any physical error (m, m/s, rad) but small enough that every product below stays finite.
BIG = 1.0e6
# |x_e|^(omega-1) (eqs 22, 25, 47, 48) is singular at x_e = 0. It is computed as |x_e|^omega / max(|x_e|,
# XE_FLOOR): exact above the floor; below it the factor falls linearly to 0 at x_e = 0, so it is
# continuous, bounded by XE_FLOOR^(omega-1) (63 for omega = 0.8) and costs no second power. 1 nm is
# four orders below the rig's 12 um sensor step, so the guard never shapes a measured error.
XE_FLOOR = 1.0e-9


def sgn(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def sig(x, p):
    """sig(x)^p = |x|^p sgn(x) (used from eq 7 on)."""
    if x > 0.0:
        return pw(x, p)
    if x < 0.0:
        return -pw(-x, p)
    return 0.0


def clip(x, lim=BIG):
    return lim if x > lim else (-lim if x < -lim else x)


def logistic_rise(q_abs, eta, eps):
    """1 / (1 + e^{-eta(|q| - eps)}): the weight of the linear term of eq (7) is 2 alpha times this."""
    z = eta * (q_abs - eps)
    if z >= 0.0:
        return 1.0 / (1.0 + _exp(-z))
    e = _exp(z)
    return e / (1.0 + e)


def logistic_fall(q_abs, mu, eps):
    """1 / (1 + e^{mu(|q| - eps)}): the weight of the power term of eq (7) is 2 beta times this."""
    return 1.0 - logistic_rise(q_abs, mu, eps)


def lemma1_rate(q, alpha, beta, eta, mu, omega, eps):
    """Right-hand side of eq (7) without its minus sign; also the N3 (11) and N4 (12) terms.
    The two weights are logistic_rise/logistic_fall, written out here because this runs twice per
    control period."""
    a = q if q >= 0.0 else -q
    if a > BIG:
        a = BIG
    z = eta * (a - eps)
    if z >= 0.0:
        rise = 1.0 / (1.0 + _exp(-z))
    else:
        e = _exp(z)
        rise = e / (1.0 + e)
    z = mu * (a - eps)
    if z <= 0.0:
        fall = 1.0 / (1.0 + _exp(z))
    else:
        e = _exp(-z)
        fall = e / (1.0 + e)
    r = 2.0 * alpha * rise * a + 2.0 * beta * fall * pw(a, omega)
    return r if q >= 0.0 else -r


def switch_exponents_hi(q_abs, phi):
    """eta of Lemma 2 / eq (26): (phi+1)/2 + (phi-1)/2 sgn(|q|-1), i.e. phi above 1, 1 below, the mean at 1
    (written by branch so the exponents are exact, not rounded sums)."""
    if q_abs > 1.0:
        return phi
    if q_abs < 1.0:
        return 1.0
    return (phi + 1.0) / 2.0


def switch_exponents_lo(q_abs, phi, lam):
    """mu of Lemma 2 / eq (26): (phi+lambda)/2 + (phi-lambda)/2 sgn(|q|-1)."""
    if q_abs > 1.0:
        return phi
    if q_abs < 1.0:
        return lam
    return (phi + lam) / 2.0


def reaching(s, alpha, beta, phi, lam):
    """u_r of eq (26) (= minus the right-hand side of Lemma 2, eq 9): alpha sig(s)^eta + beta sig(s)^mu,
    with the exponents switched at |s| = 1. At |s| = 1 every exponent gives |s|^p = 1, so the three
    branches of sgn(|s|-1) reduce to two without changing a bit of the result."""
    a = s if s >= 0.0 else -s
    if a > BIG:
        a = BIG
    if a > 1.0:
        r = alpha * pw(a, phi) + beta * pw(a, phi)
    else:
        r = alpha * a + beta * pw(a, lam)
    return r if s >= 0.0 else -r


def fal_gain(kappa, theta):
    """The slope 1/theta^(1-kappa) of fal's linear part (constant for given gains: precompute it)."""
    return 1.0 / pw(theta, 1.0 - kappa)


def fal(e, kappa, theta, lin):
    """Han's fal filter function, eq (18); ``lin`` = fal_gain(kappa, theta)."""
    if e > theta:
        return pw(e, kappa)
    if e < -theta:
        return -pw(-e, kappa)
    return e * lin


def epsilon_of(alpha, beta, omega):
    """eps = (beta/alpha)^(1/(1-omega)) of eqs (7), (11), (12), (19), (48)."""
    return pw(beta / alpha, 1.0 / (1.0 - omega))
