"""Control laws (24)-(26), (47), (48), (38), (39); applied input; input refusal; gain validation."""
import math

import numpy as np
import pytest

import paper_np as P
from maglev.firmware.control import StepInputError
from maglev.firmware.params import (TABLE1, TABLE2, GainError, MaglevModel, Nftsmc1Gains, ProposedGains,
                                make_arm_controller, make_maglev_controller)

RNG = np.random.default_rng(7)
GH, G, UMAX = 1.36884e-3, 9.81, 4.5


def samples(n=200):
    h = RNG.uniform(0.008, 0.026, n)
    hd = RNG.normal(0, 0.05, n)
    hr = 0.015 + RNG.uniform(-0.0025, 0.0025, n)
    hrd = RNG.normal(0, 0.001, n)
    hrdd = RNG.normal(0, 0.001, n)
    return h, hd, hr, hrd, hrdd


def first_step(law, *x):
    c = make_maglev_controller(law, 1e-3)
    u = c.step(*x)
    return u, c


def test_nftsmc1_eq47():
    g = TABLE2["nftsmc1"]
    h, hd, hr, hrd, hrdd = samples()
    xe, xed = h - hr, hd - hrd
    s = P.surface47(xe, xed, g.alpha, g.beta, g.omega)
    ud = h**2 / GH * (G - hrdd + P.terms47(xe, xed, g.alpha, g.beta, g.omega) + g.Lambda * s + (g.delta_star + g.nu) * np.sign(s))
    u_ref = np.clip(np.sqrt(np.maximum(ud, 0)), 0, UMAX)
    got = [first_step("nftsmc1", *x) for x in zip(h, hd, hr, hrd, hrdd)]
    np.testing.assert_allclose([c.u_d for _, c in got], ud, rtol=1e-11)
    np.testing.assert_allclose([u for u, _ in got], u_ref, rtol=1e-11)
    np.testing.assert_allclose([c.s for _, c in got], s, rtol=1e-11, atol=1e-15)


def test_nftsmc2_eq48():
    g = TABLE2["nftsmc2"]
    h, hd, hr, hrd, hrdd = samples()
    xe, xed = h - hr, hd - hrd
    s = P.surface19(xe, xed, g.alpha, g.beta, g.eta, g.mu, g.omega)
    ud = h**2 / GH * (G - hrdd + P.terms22(xe, xed, g.alpha, g.beta, g.eta, g.mu, g.omega)
                      + g.Lambda * s + (g.delta_star + g.nu) * np.sign(s))
    got = [first_step("nftsmc2", *x) for x in zip(h, hd, hr, hrd, hrdd)]
    np.testing.assert_allclose([c.u_d for _, c in got], ud, rtol=1e-10)


def test_proposed_eq24_26_first_step_uses_delta_hat0():
    g = TABLE2["proposed"].replace(delta_hat0=0.7)
    h, hd, hr, hrd, hrdd = samples()
    xe, xed = h - hr, hd - hrd
    s = P.surface19(xe, xed, g.alpha1, g.beta1, g.eta1, g.mu1, g.omega1)
    ueq = G + 0.7 - hrdd + P.terms22(xe, xed, g.alpha1, g.beta1, g.eta1, g.mu1, g.omega1)   # (25)
    ur = P.reach26(s, g.alpha2, g.beta2, g.phi2, g.lambda2)                                 # (26)
    ud = h**2 / GH * (ueq + ur)                                                             # (24), a = -Gh/h^2
    got = []
    for x in zip(h, hd, hr, hrd, hrdd):
        c = make_maglev_controller("proposed", 1e-3, gains=g)
        c.step(*x)
        got.append(c.u_d)
    np.testing.assert_allclose(got, ud, rtol=1e-10)


def test_observer_sees_the_applied_voltage():
    """u_d far above 4.5^2 is clamped; the observer's nominal acceleration uses 4.5 V, and a read-back
    stored in u_applied before the next step replaces it."""
    c = make_maglev_controller("proposed", 1e-3)
    u = c.step(0.026, 0.0, 0.015, 0.0, -100.0)
    assert c.u_d > UMAX**2 and u == UMAX and c.u_applied == UMAX
    ob = c.axis
    c.step(0.026, 0.0, 0.015, 0.0, -100.0)
    # varpi = nominal + Delta_hat - (x2_k - x2_{k-1})/dt with the applied 4.5 V and the same velocity.
    assert ob.varpi == pytest.approx((G - GH * UMAX**2 / 0.026**2) + TABLE2["proposed"].delta_hat0, rel=1e-12)
    c2 = make_maglev_controller("proposed", 1e-3)
    c2.step(0.026, 0.0, 0.015, 0.0, 0.0)
    c2.u_applied = 1.0
    c2.step(0.026, 0.0, 0.015, 0.0, 0.0)
    assert c2.axis.varpi == pytest.approx(G - GH * 1.0 / 0.026**2 + TABLE2["proposed"].delta_hat0, rel=1e-12)


def test_negative_ud_gives_zero_volts():
    u, c = first_step("nftsmc1", 0.010, -1.0, 0.015, 0.0, 50.0)
    assert c.u_d < 0 and u == 0.0


@pytest.mark.parametrize("law", ["proposed", "nftsmc1", "nftsmc2"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("pos", range(5))
def test_non_finite_inputs_are_refused(law, bad, pos):
    c = make_maglev_controller(law, 1e-3)
    c.step(0.02, 0.0, 0.015, 0.0, 0.0)
    before = (c.u_applied, c.delta_hat, c.delta_star, c.s)
    x = [0.02, 0.0, 0.015, 0.0, 0.0]
    x[pos] = bad
    with pytest.raises(StepInputError, match="not finite"):
        c.step(*x)
    assert (c.u_applied, c.delta_hat, c.delta_star, c.s) == before   # state untouched
    assert math.isfinite(c.step(0.02, 0.0, 0.015, 0.0, 0.0))


def test_reset_restores_initial_behaviour():
    c = make_maglev_controller("proposed", 1e-3)
    xs = [(0.026 - 1e-4 * k, -0.01, 0.015, 0.0, 0.0) for k in range(50)]
    first = [c.step(*x) for x in xs]
    c.reset()
    assert [c.step(*x) for x in xs] == first


@pytest.mark.parametrize("law", ["proposed", "nftsmc1", "nftsmc2"])
def test_arm_law_matches_numpy(law):
    """tau = -M_hat (b_n + w) per (24)/(38)/(39), with the switching terms inside the bracket."""
    g = TABLE1[law]
    n = 3
    ctrl = make_arm_controller(law, 1e-3, n=n)
    q, qd, qr, qrd, qrdd = (RNG.normal(0, 0.3, n) for _ in range(5))
    A = RNG.normal(0, 1, (n, n))
    m_hat = A @ A.T + n * np.eye(n)
    b_n = RNG.normal(0, 2, n)
    tau = ctrl.step(q, qd, qr, qrd, qrdd, m_hat.tolist(), b_n.tolist())
    xe, xed = q - qr, qd - qrd
    if law == "nftsmc1":
        s = P.surface47(xe, xed, g.alpha, g.beta, g.omega)
        w = -qrdd + P.terms47(xe, xed, g.alpha, g.beta, g.omega) + g.Lambda * s + (g.delta_star + g.nu) * np.sign(s)
    elif law == "nftsmc2":
        s = P.surface19(xe, xed, g.alpha, g.beta, g.eta, g.mu, g.omega)
        w = -qrdd + P.terms22(xe, xed, g.alpha, g.beta, g.eta, g.mu, g.omega) + g.Lambda * s + (g.delta_star + g.nu) * np.sign(s)
    else:
        s = P.surface19(xe, xed, g.alpha1, g.beta1, g.eta1, g.mu1, g.omega1)
        w = g.delta_hat0 - qrdd + P.terms22(xe, xed, g.alpha1, g.beta1, g.eta1, g.mu1, g.omega1) + P.reach26(s, g.alpha2, g.beta2, g.phi2, g.lambda2)
    np.testing.assert_allclose(tau, -m_hat @ (b_n + w), rtol=1e-10)
    np.testing.assert_allclose(ctrl.s, s, rtol=1e-11)


@pytest.mark.parametrize("change,needle", [
    (dict(omega1=1.0), "omega1 = 1.0 violates the condition 0 < omega1 < 1"),
    (dict(omega3=0.0), "omega3"),
    (dict(phi2=1.0), "phi2 = 1.0 violates the condition phi2 > 1"),
    (dict(lambda2=1.2), "lambda2"),
    (dict(alpha1=-5.0), "alpha1 = -5.0 violates the condition alpha1 > 0"),
    (dict(k0=0.0), "k0"),
    (dict(rho=math.nan), "rho = nan: must be a finite number"),
    (dict(beta4="3"), "beta4 = '3'"),
    (dict(mu1=1e3), "mu1*epsilon"),
])
def test_invalid_gains_name_parameter_and_condition(change, needle):
    with pytest.raises(GainError) as e:
        TABLE2["proposed"].replace(**change)
    assert needle in str(e.value)


def test_unknown_keys_and_bad_dt_are_refused():
    with pytest.raises(GainError, match="unknown ProposedGains key.*'alpha9'.*valid keys: alpha1"):
        ProposedGains.from_dict({"alpha9": 1.0})
    with pytest.raises(GainError, match="unknown Nftsmc1Gains key"):
        Nftsmc1Gains.from_dict({"eta": 0.2})
    for dt in (0.0, -1e-3, math.nan, "1e-3"):
        with pytest.raises(GainError, match="dt > 0"):
            make_maglev_controller("proposed", dt)
    with pytest.raises(GainError, match="unknown controller 'pid'"):
        make_maglev_controller("pid", 1e-3)
    with pytest.raises(GainError, match="gamma_hat"):
        MaglevModel(gamma_hat=0.0)
    with pytest.raises(GainError, match="observer_form"):
        make_maglev_controller("proposed", 1e-3, observer_form="integrated")


def test_presets_are_the_papers_tables():
    t2, t1 = TABLE2["proposed"], TABLE1["proposed"]
    assert (t2.alpha2, t2.beta2, t2.phi2, t2.lambda2, t2.delta_d, t2.k0) == (50.0, 10.0, 1.6, 0.8, 5.0, 0.8)
    assert (t1.alpha3, t1.omega3, t1.delta_d, t1.k0, t1.k1, t1.kappa) == (6.0, 0.7, 20.0, 0.4, 3.0, 0.9)
    assert (TABLE2["nftsmc1"].Lambda, TABLE1["nftsmc1"].Lambda, TABLE1["nftsmc2"].delta_star) == (50.0, 5.0, 13.0)


@pytest.mark.parametrize("form", ["proof", "literal"])
def test_eq11_gains_change_no_output_bit(form):
    """(11)'s N3 cancels in varpi (firmware_py/control.py): other (11) gains, the same bits of u, u_d,
    Delta_hat, Delta* and s over the golden trace's 4000 recorded positions (lift-off included)."""
    import golden
    from maglev.firmware.differentiator import FilteredDifference
    from maglev.firmware.reference import Reference

    h, _ = golden.load()
    base = TABLE2["proposed"].replace(observer_form=form)
    other = base.replace(alpha3=40.0, beta3=0.5, eta3=3.0, mu3=0.3, omega3=0.3)

    def run(gains):
        c = make_maglev_controller("proposed", golden.DT, gains=gains)
        d, r = FilteredDifference(golden.DT, golden.CUTOFF_HZ), Reference(golden.CASE)
        out = []
        for k, x in enumerate(h.tolist()):
            u = c.step(x, d.step(x), r.eval(k * golden.DT), r.rd, r.rdd)
            out.append((u, c.u_d, c.delta_hat, c.delta_star, c.s))
        return np.array(out)

    a, b = run(base), run(other)
    assert np.ptp(a[:, 2]) > 0.5                      # the observer moves: the comparison means something
    assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("law", ["nftsmc1", "nftsmc2"])
def test_baselines_expose_no_estimate(law):
    """The baselines have no observer: Delta_hat is NaN (so a log cannot mistake it for an estimate of
    0), from construction, through steps and after reset, and u stays finite."""
    c = make_maglev_controller(law, 1e-3)
    assert math.isnan(c.delta_hat)
    for k in range(20):
        assert math.isfinite(c.step(0.026 - 1e-4 * k, -0.01, 0.015, 0.0, 0.0))
        assert math.isnan(c.delta_hat)
    c.reset()
    assert math.isnan(c.delta_hat)
    arm = make_arm_controller(law, 1e-3, n=3)
    arm.step([0.1] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3, [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], [0.0] * 3)
    assert all(math.isnan(x) for x in arm.delta_hat) and all(math.isfinite(x) for x in arm.tau)


@pytest.mark.parametrize("law", ["nftsmc1", "nftsmc2"])
def test_baseline_logs_carry_nan_delta_hat(law):
    """Through the ControlPeriod's log row: the Delta_hat column is NaN for a baseline, every row."""
    from maglev.firmware.period import LOG_COLUMNS
    from maglev.experiment.core import run_controller

    log = run_controller(law, case=1, duration=0.5, seed=0)
    assert np.isnan(log[:, LOG_COLUMNS.index("Delta_hat")]).all()
    assert np.isfinite(log[:, LOG_COLUMNS.index("u")]).all()
