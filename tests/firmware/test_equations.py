"""Each equation of the step path against the independent numpy transcription in paper_np.py."""
import math

import numpy as np
import pytest

import paper_np as P
from maglev.firmware import fmath
from maglev.firmware.control import LinearAxis, NftsmAxis
from maglev.firmware.fmath import epsilon_of
from maglev.firmware.params import TABLE1, TABLE2, make_axis

RNG = np.random.default_rng(20261212)
# Errors and rates spanning the rig (um..mm, mm/s..m/s) and beyond (up to 1e2).
XS = np.concatenate([RNG.normal(0, 1, 400) * 10.0 ** RNG.uniform(-7, 2, 400), [0.0, 1.0, -1.0]])
VS = RNG.normal(0, 1, XS.size) * 10.0 ** RNG.uniform(-5, 1, XS.size)

SURFACE_GAINS = [(5.0, 5.0, 0.2, 1.4, 0.8), (5.0, 5.0, 0.9, 1.2, 0.8), (3.0, 7.0, 0.5, 2.0, 0.6)]


def nftsm(a, b, eta, mu, w):
    """The surface (19)/(22) alone: an NftsmAxis without observer (NFTSMC2's form)."""
    return NftsmAxis(1e-3, (a, b, eta, mu, w, epsilon_of(a, b, w)), lam=1.0, k_sw=1.0)


def close(a, b, rtol=1e-11, atol=1e-13):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=rtol, atol=atol)


def test_sig_and_sgn():
    for p in (0.5, 0.8, 1.6):
        close([fmath.sig(x, p) for x in XS], P.sig(XS, p))
    assert [fmath.sgn(x) for x in (-2.0, 0.0, 3.0)] == [-1.0, 0.0, 1.0]


@pytest.mark.parametrize("a,b,eta,mu,w", SURFACE_GAINS)
def test_logistic_weights_and_eq7(a, b, eta, mu, w):
    e = epsilon_of(a, b, w)
    ax = np.abs(XS)
    close([2 * a * fmath.logistic_rise(x, eta, e) for x in ax], 2 * a / (1 + np.exp(-eta * (ax - e))))
    close([2 * b * fmath.logistic_fall(x, mu, e) for x in ax], 2 * b / (1 + np.exp(mu * (ax - e))))
    close([fmath.lemma1_rate(x, a, b, eta, mu, w, e) for x in XS], P.rate7(XS, a, b, eta, mu, w))


@pytest.mark.parametrize("a,b,eta,mu,w", SURFACE_GAINS)
def test_surface_19_and_derivative_22(a, b, eta, mu, w):
    sf = nftsm(a, b, eta, mu, w)
    nz = XS != 0.0  # (22) as printed is singular at 0; the guard is tested separately
    s, n = [], []
    for xe, xed in zip(XS[nz], VS[nz]):
        sf.eval(xe, xed, 0.0, 0.0, 0.0, 0.0)
        s.append(sf.s)
        n.append(sf.n)
    close(s, P.surface19(XS[nz], VS[nz], a, b, eta, mu, w))
    close(n, P.terms22(XS[nz], VS[nz], a, b, eta, mu, w), rtol=1e-10)


def test_surface_47():
    a, b, w = 5.0, 5.0, 0.8
    sf = LinearAxis((a, b, w), 1.0, 1.0)
    nz = XS != 0.0
    s, n = [], []
    for xe, xed in zip(XS[nz], VS[nz]):
        sf.eval(xe, xed, 0.0, 0.0, 0.0, 0.0)
        s.append(sf.s)
        n.append(sf.n)
    close(s, P.surface47(XS[nz], VS[nz], a, b, w))
    close(n, P.terms47(XS[nz], VS[nz], a, b, w))


@pytest.mark.parametrize("phi,lam", [(1.6, 0.8), (1.7, 0.6)])
def test_reaching_law_26_with_exponent_switch(phi, lam):
    s_values = np.concatenate([XS, [1.0, -1.0, 0.999999, 1.000001]])
    close([fmath.reaching(s, 50.0, 10.0, phi, lam) for s in s_values], P.reach26(s_values, 50.0, 10.0, phi, lam))
    # The exponents themselves (Lemma 2 / eq 26), including the |s| = 1 midpoint.
    q = np.array([2.0, 0.5, 1.0, 1e-9, 1e9])
    close([fmath.switch_exponents_hi(x, phi) for x in q], (phi + 1) / 2 + (phi - 1) * np.sign(q - 1) / 2, rtol=1e-15)
    close([fmath.switch_exponents_lo(x, phi, lam) for x in q],
          (phi + lam) / 2 + (phi - lam) * np.sign(q - 1) / 2, rtol=1e-15)


def test_fal_18():
    for kappa, theta in ((0.8, 0.7), (0.9, 0.7), (0.5, 0.1)):
        lin = fmath.fal_gain(kappa, theta)
        close([fmath.fal(e, kappa, theta, lin) for e in XS], P.fal18(XS, kappa, theta))


@pytest.mark.parametrize("preset", [TABLE2["proposed"], TABLE1["proposed"]])
def test_observer_update_11_12_17_18(preset):
    """One observer period from random states equals the numpy transcription of (11), (12), (17), (18)
    discretised with explicit Euler and varpi = increment/dt + N3 (the proof form), N3 included: the
    step forms varpi without N3, which cancels (firmware_py/control.py), so they agree to rounding."""
    g = preset
    dt = 1e-3
    n = 300
    vt0 = RNG.normal(0, 1, n) * 10.0 ** RNG.uniform(-5, 1, n)
    v0 = RNG.normal(0, 0.1, n)
    x2_0 = v0 - vt0                                              # the previous period's velocity
    x2 = x2_0 + RNG.normal(0, 1e-3, n)
    nominal = RNG.normal(0, 5, n)
    dhat = RNG.normal(0, 3, n)
    dstar = RNG.uniform(0, 5, n)
    xi = RNG.normal(0, 3, n)
    d1 = RNG.uniform(0, 2, n)
    got = np.zeros((n, 5))
    for i in range(n):
        ob = make_axis("proposed", g, dt)
        ob.primed = True
        ob.x2_prev, ob.delta_hat, ob.delta_star, ob.xi, ob.delta1 = x2_0[i], dhat[i], dstar[i], xi[i], d1[i]
        ob.eval(0.0, x2[i], 0.0, 0.0, 0.0, nominal[i])
        got[i] = ob.delta_hat, ob.delta_star, ob.xi, ob.delta1, ob.varpi
    n3 = P.rate7(vt0, g.alpha3, g.beta3, g.eta3, g.mu3, g.omega3)
    assert np.ptp(n3) > 1.0                                      # N3 is far from negligible here
    v1 = v0 + dt * (nominal + dhat - n3)                         # (11)
    vt1 = v1 - x2
    w = (vt1 - vt0) / dt + n3                                    # (12) first line, not integrated
    psi = dstar - np.abs(xi) / g.k0 - g.k1                       # (18)
    xi1 = xi + dt * g.rho * P.fal18(-dstar * np.sign(w) - xi, g.kappa, g.theta)
    d1_1 = d1 + dt * np.where(np.abs(psi) > g.psi0, g.delta_d * np.abs(psi), 0.0)   # (17)
    dstar1 = np.maximum(dstar - dt * (g.delta0 + d1) * np.sign(psi), 0.0)
    dhat1 = dhat + dt * (-P.rate7(w, g.alpha4, g.beta4, g.eta4, g.mu4, g.omega4) - dstar * np.sign(w))  # (12)
    close(got[:, 4], w, rtol=1e-8, atol=1e-9)  # increment/dt amplifies rounding of v
    close(got[:, 0], dhat1, rtol=1e-9, atol=1e-10)
    close(got[:, 1], dstar1)
    close(got[:, 2], xi1)
    close(got[:, 3], d1_1)


def test_guard_of_the_singular_power_and_huge_inputs():
    """|x_e|^(omega-1) at x_e = 0, huge errors and huge velocities: finite everywhere, and equal to the
    printed formula evaluated at the 1 nm floor where the guard acts."""
    for sf in (nftsm(5.0, 5.0, 0.2, 1.4, 0.8), LinearAxis((5.0, 5.0, 0.8), 1.0, 1.0),
               make_axis("proposed", TABLE2["proposed"], 1e-3)):
        for xe, xed in ((0.0, 0.0), (0.0, 1.0), (0.0, -1e300), (1e300, 1e300), (-1e300, 1e300),
                        (1e-300, 1.0), (5e-324, -3.0), (1e12, 0.0), (0.0, 1e12)):
            w = sf.eval(xe, xed, 0.0, 0.0, 0.0, 0.0)
            assert math.isfinite(sf.s) and math.isfinite(sf.n) and math.isfinite(w), (type(sf).__name__, xe, xed)
    # Above the floor the guard is the printed formula; at 0 the singular factor is replaced by 0 and
    # in between it rises linearly to XE_FLOOR^(omega-1), never beyond.
    sf = LinearAxis((5.0, 5.0, 0.8), 1.0, 1.0)
    sf.eval(2 * fmath.XE_FLOOR, 1.0, 0.0, 0.0, 0.0, 0.0)
    close(sf.n, P.terms47(np.array([2 * fmath.XE_FLOOR]), np.array([1.0]), 5.0, 5.0, 0.8)[0])
    sf.eval(0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    assert sf.n == 5.0
    cap = 5.0 + 5.0 * 0.8 * fmath.XE_FLOOR ** -0.2
    for xe in np.linspace(0, fmath.XE_FLOOR, 11):
        sf.eval(xe, 1.0, 0.0, 0.0, 0.0, 0.0)
        assert 5.0 <= sf.n <= cap * (1 + 1e-12)
    assert all(math.isfinite(fmath.lemma1_rate(q, 3.0, 3.0, 0.8, 1.2, 0.8, 1.0)) for q in (1e300, -1e300, 5e-324))
    assert all(math.isfinite(fmath.reaching(s, 50.0, 10.0, 1.6, 0.8)) for s in (1e300, -1e300))
