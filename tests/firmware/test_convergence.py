"""Lemma 1 (7) and Lemma 2 (9) against their bounds (8) and (10); the observer erratum (docs/paper-notes.md, item 1)."""
import math

import numpy as np
import pytest

from maglev.firmware import bounds
from maglev.firmware import fmath
from maglev.firmware.params import TABLE1, TABLE2, make_axis


def settle_time(rate, q0, dt=1e-5, t_max=20.0, tol=1e-7):
    """Integrate q' = -rate(q) (RK4) until |q| < tol * max(1, |q0|)."""
    q, t = q0, 0.0
    thr = tol * max(1.0, abs(q0))
    while abs(q) >= thr:
        k1 = -rate(q)
        k2 = -rate(q + dt / 2 * k1)
        k3 = -rate(q + dt / 2 * k2)
        k4 = -rate(q + dt * k3)
        q += dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
        assert t < t_max, f"did not settle from q0={q0}"
    return t


@pytest.mark.parametrize("gains", [(5.0, 5.0, 0.2, 1.4, 0.8), (2.0, 3.0, 0.8, 1.2, 0.7)])
@pytest.mark.parametrize("q0", [1e-3, 0.5, -3.0, 40.0])
def test_lemma1_settles_before_bound_8(gains, q0):
    a, b, eta, mu, w = gains
    eps = fmath.epsilon_of(a, b, w)
    t = settle_time(lambda q: fmath.lemma1_rate(q, a, b, eta, mu, w, eps), q0)
    bound = bounds.lemma1_bound(q0, a, b, w)
    assert t < bound.seconds, (t, bound)
    # The printed formula is reported as vacuous exactly when |q0| <= eps (negative log term).
    assert bound.vacuous == (abs(q0) <= eps)


def test_lemma1_printed_formula_can_be_negative_and_is_flagged():
    b = bounds.lemma1_bound(1e-12, 5.0, 5.0, 0.8)   # eps = 1: ln(1e-12) / 5 = -5.5 s
    assert b.printed < 0 and b.vacuous and b.seconds > 0
    assert "no bound" in b.note


@pytest.mark.parametrize("gains", [(50.0, 10.0, 1.6, 0.8), (5.0, 5.0, 1.7, 0.6), (1.0, 8.0, 1.5, 0.5)])
@pytest.mark.parametrize("q0", [0.01, -0.9, 5.0, -1e3])
def test_lemma2_settles_before_bound_10(gains, q0):
    a, b, phi, lam = gains
    t = settle_time(lambda q: fmath.reaching(q, a, b, phi, lam), q0, dt=1e-5 if abs(q0) < 10 else 1e-6)
    bound = bounds.lemma2_bound(a, b, phi, lam)
    assert t < bound.seconds, (t, bound)


def test_lemma2_printed_formula_flagged_when_alpha_below_beta():
    assert not bounds.lemma2_bound(50.0, 10.0, 1.6, 0.8).vacuous
    b = bounds.lemma2_bound(1.0, 8.0, 1.5, 0.5)
    assert b.vacuous and b.printed < b.seconds


def test_total_bound_31_is_30_plus_21():
    g = TABLE2["proposed"]
    tot = bounds.total_bound(0.011, g)
    assert tot.seconds == pytest.approx(bounds.reaching_bound(g).seconds + bounds.surface_bound(0.011, g).seconds)
    assert tot.vacuous  # 11 mm < eps = 1 m in SI units (docs/paper-notes.md, item 5)


def known_delta(t):
    # Bounded, |dDelta/dt| <= 0.4 pi + 0.9 = 2.16 < what the adaptive gain reaches.
    return 0.5 + 2.0 * math.sin(0.2 * math.pi * t) + 0.3 * math.sin(3.0 * t)


def run_observer(gains, form, t_end=30.0, dt=1e-3):
    """x1' = x2, x2' = nominal + Delta(t) with a stabilising nominal input; the observer sees the exact x2
    at each sample and the nominal acceleration held over each period."""
    # The proposed law's axis; its surface sees x = x_r = 0 and does not affect the observer.
    ob = make_axis("proposed", gains.replace(observer_form=form), dt)
    x1, x2, nominal = 0.1, 0.0, 0.0
    n = int(round(t_end / dt))
    err = np.empty(n)
    sub = 10
    h = dt / sub
    for k in range(n):
        t = k * dt
        ob.eval(0.0, x2, 0.0, 0.0, 0.0, nominal)
        err[k] = ob.delta_hat - known_delta(t)
        nominal = -4.0 * x1 - 2.0 * x2
        for i in range(sub):  # RK4 with the input held (zero-order hold)
            ti = t + i * h
            a1 = nominal + known_delta(ti)
            a2 = nominal + known_delta(ti + h / 2)
            a4 = nominal + known_delta(ti + h)
            x1 += h * x2 + h * h / 6 * (a1 + 2 * a2)
            x2 += h / 6 * (a1 + 4 * a2 + a4)
    return np.arange(n) * dt, err


@pytest.mark.parametrize("preset,t_conv", [(TABLE2["proposed"], 0.6), (TABLE1["proposed"], 0.2)])
def test_observer_proof_form_converges(preset, t_conv):
    """Measured: |Delta_hat - Delta| < 0.05 from 0.46 s (Table 2) / 0.09 s (Table 1) on, and below
    0.02 m/s^2 (the discrete relay step Delta* dt plus lag) for the rest of the 30 s run."""
    t, err = run_observer(preset, "proof")
    late = t >= t_conv
    assert np.max(np.abs(err[late])) < 0.05
    assert np.max(np.abs(err[t >= 2.0])) < 0.02


@pytest.mark.parametrize("preset", [TABLE2["proposed"], TABLE1["proposed"]])
def test_observer_literal_form_does_not_converge(preset):
    """Eq (12) integrated as printed: the error is an undamped relay oscillation that grows (measured
    on Table 2: max |err| 1.5 in [1, 2) s, 8 in [10, 20) s, 14 in [20, 30) s)."""
    t, err = run_observer(preset, "literal")
    windows = [np.max(np.abs(err[(t >= a) & (t < b)])) for a, b in ((1, 2), (10, 20), (20, 30))]
    assert windows[0] > 0.5                      # never converged
    assert windows[2] > 2 * windows[0]           # and grows
    assert np.mean(np.abs(err[t >= 20])) > 1.0
