"""Velocity estimators: the spec grammar, each estimator's behaviour on known signals, the --estimator
option, and the selection procedure's arithmetic (which candidate wins on the rig is the scan's
output, docs/results.md, and is not held here)."""
import math

import pytest

from maglev.firmware.differentiator import (FilteredDifference, FirstOrderDifference, Levant, make_estimator,
                                        spec_of)
from maglev.experiment import estimators, scan
from maglev.cli import UsageError
from maglev.cli import main as cli

DT = 1e-3


@pytest.mark.parametrize("spec,cls,attr,value,canonical", [
    ("svf:40", FilteredDifference, "cutoff_hz", 40.0, "svf:40"),
    (" SVF:120.0 ", FilteredDifference, "cutoff_hz", 120.0, "svf:120"),
    ("svf:37.5", FilteredDifference, "cutoff_hz", 37.5, "svf:37.5"),
    ("fo:5ms", FirstOrderDifference, "tau", 0.005, "fo:5ms"),
    ("fo:0.005", FirstOrderDifference, "tau", 0.005, "fo:5ms"),
    ("fo:0.005s", FirstOrderDifference, "tau", 0.005, "fo:5ms"),
    ("fo:2.5ms", FirstOrderDifference, "tau", 0.0025, "fo:2.5ms"),
    ("levant:100", Levant, "L", 100.0, "levant:100"),
])
def test_spec_grammar_builds_the_named_estimator(spec, cls, attr, value, canonical):
    est = make_estimator(spec, DT)
    assert type(est) is cls and getattr(est, attr) == value and est.dt == DT
    assert spec_of(est) == canonical
    again = make_estimator(canonical, DT)          # the canonical text rebuilds the same filter
    assert type(again) is cls and getattr(again, attr) == value


def test_spec_of_direct_constructions_and_strangers():
    assert spec_of(FilteredDifference(DT, 40.0)) == "svf:40"
    assert spec_of(FirstOrderDifference(DT, 0.01)) == "fo:10ms"
    assert spec_of(FilteredDifference(DT, 0.1 + 0.2)) == "svf:0.30000000000000004"   # %g would lose it
    with pytest.raises(ValueError, match="valid forms"):
        spec_of(object())


@pytest.mark.parametrize("bad,why", [
    ("svf", "KIND:PARAMETER"), ("svf:", "KIND:PARAMETER"), ("svf:40:1", "KIND:PARAMETER"),
    ("svf:abc", "not a number"), ("svf:-40", "positive"), ("svf:0", "positive"), ("svf:inf", "positive"),
    ("fo:nanms", "positive"), ("kalman:3", "unknown kind"), ("", "KIND:PARAMETER"), (40, "a spec is a string"),
])
def test_bad_specs_name_the_spec_and_the_valid_forms(bad, why):
    with pytest.raises(ValueError) as exc:
        make_estimator(bad, DT)
    msg = str(exc.value)
    assert repr(bad) in msg and why in msg and "svf:HZ" in msg and "fo:TAUms" in msg and "levant:L" in msg


def test_filtered_difference_on_a_ramp_and_a_sine():
    """On a ramp the velocity settles 0.52 % low (the zero-order hold of the newest sample, documented
    in firmware_py/differentiator.py); a sine's velocity comes out with the filter's gain."""
    d = make_estimator("svf:40", DT)
    v = [d.step(0.02 + 0.003 * k * DT) for k in range(2000)]
    assert v[-1] == pytest.approx(0.003 * (1 - 0.00525), rel=1e-4)
    d = make_estimator("svf:40", DT)
    w = 2 * math.pi * 2.0
    est = [d.step(math.sin(w * k * DT)) for k in range(4000)]
    amp = max(abs(x) for x in est[2000:])
    assert amp == pytest.approx(w / (1 + (w / (2 * math.pi * 40.0)) ** 2) * (1 - 0.0052), rel=1e-3)


def test_first_order_difference_is_exact_on_a_ramp_and_has_its_time_constant():
    d = make_estimator("fo:5ms", DT)
    v = [d.step(0.02 + 0.003 * k * DT) for k in range(200)]
    assert v[0] == 0.0
    # A difference held over the period: v_k = 0.003 (1 - a^k), a = e^{-dt/tau}.
    assert v[5] == pytest.approx(0.003 * (1 - math.exp(-5 * DT / 0.005)), rel=1e-9)
    assert v[-1] == pytest.approx(0.003, rel=1e-12)


def test_levant_is_exact_on_a_smooth_noise_free_signal():
    d = make_estimator("levant:10", 1e-4)
    for k in range(50000):
        t = k * 1e-4
        v = d.step(0.5 * t * t + t)
    assert v == pytest.approx(5.0 + 1.0, rel=1e-3)


@pytest.mark.parametrize("spec", ["svf:40", "fo:5ms", "levant:100"])
def test_reset_forgets_the_past(spec):
    d = make_estimator(spec, DT)
    xs = [0.02 + 1e-4 * math.sin(0.01 * k) for k in range(300)]
    first = [d.step(x) for x in xs]
    d.reset()
    assert [d.step(x) for x in xs] == first


@pytest.mark.parametrize("bad", [dict(dt=0.0), dict(dt=1e-3, cutoff_hz=-1.0)])
def test_constructor_parameters_are_validated(bad):
    with pytest.raises(ValueError, match="needs dt > 0"):
        FilteredDifference(**bad)


def test_estimator_option_one_spec_or_per_controller():
    laws = ("proposed", "nftsmc1", "nftsmc2")
    assert estimators.parse_estimator_option("svf:80.0", laws) == dict.fromkeys(laws, "svf:80")
    got = estimators.parse_estimator_option("nftsmc1=fo:0.005, proposed=svf:40", laws)
    assert got == {"proposed": "svf:40", "nftsmc1": "fo:5ms", "nftsmc2": estimators.DEFAULT_ESTIMATORS["nftsmc2"]}
    assert estimators.parse_estimator_option("fo:3ms", ("nftsmc2",)) == {"nftsmc2": "fo:3ms"}
    for text, needle in (("pid=svf:40", "CONTROLLER=SPEC"), ("proposed=svf:40,proposed=fo:5ms", "twice"),
                         ("proposed=svf:x", "not a number"), ("svf", "valid forms")):
        with pytest.raises(UsageError, match=needle):
            estimators.parse_estimator_option(text, laws)


def test_defaults_are_valid_canonical_specs_for_every_controller():
    assert set(estimators.DEFAULT_ESTIMATORS) == {"proposed", "nftsmc1", "nftsmc2"}
    for spec in estimators.DEFAULT_ESTIMATORS.values():
        assert estimators.canonical(spec) == spec
    assert all(estimators.canonical(c) == c for c in scan.CANDIDATES)


def test_selection_arithmetic_on_made_up_scores():
    """Steps 4 and 5 of the procedure on numbers chosen so that each rule decides: the per-controller
    minimum, ties to the earlier candidate, the common choice by mean normalised score, and an
    aborted run (infinity) never chosen."""
    cands = ("a", "b", "c")
    scores = {"p": {"a": 1.0, "b": 2.0, "c": 1.0},          # tie a/c: a
              "q": {"a": 9.0, "b": 3.0, "c": 4.0},
              "r": {"a": math.inf, "b": 5.0, "c": 6.0}}
    summary = {law: {c: {"score": v} for c, v in d.items()} for law, d in scores.items()}
    per, common, crit = scan.select(summary, cands)
    assert per == {"p": "a", "q": "b", "r": "b"}
    assert crit["a"] == math.inf
    assert crit["b"] == pytest.approx((2.0 + 1.0 + 1.0) / 3)
    assert crit["c"] == pytest.approx((1.0 + 4 / 3 + 6 / 5) / 3)
    assert common == "c"          # within a third of every controller's best; b doubles p's error


def test_scan_command_runs_a_small_procedure_and_writes_json(tmp_path, capsys):
    out = tmp_path / "scan.json"
    assert cli(["estimators", "scan", "--cases", "1", "--seeds", "0", "--candidates", "svf:40,fo:5ms",
                "--duration", "23", "--out", str(out)]) == 0
    import json
    doc = json.loads(out.read_text())
    assert doc["procedure"]["candidates"] == ["svf:40", "fo:5ms"] and len(doc["runs"]) == 2 * 3
    assert set(doc["per_controller"]) == {"proposed", "nftsmc1", "nftsmc2"}
    assert doc["common"] in ("svf:40", "fo:5ms")
    for table in ("per_controller", "common"):
        rows = doc["tables"][table]["1"]
        assert rows["proposed"]["rms_stage2_ratio_vs_proposed"] is None
        assert rows["nftsmc1"]["rms_stage2_ratio_vs_proposed"] == pytest.approx(
            rows["nftsmc1"]["rms_stage2_m"] / rows["proposed"]["rms_stage2_m"])
    text = capsys.readouterr().out
    assert "per-controller choice" in text and "| nftsmc2 |" in text


@pytest.mark.parametrize("argv,needle", [
    (["--cases", "3"], "case '3'"), (["--seeds", "x"], "seed 'x'"), (["--candidates", "svf:0"], "positive"),
    (["--controllers", "pid"], "'pid'"), (["--cases", "1,1"], "repeated"), (["--duration", "0"], "--duration"),
    (["--duration", "21"], "stage 2"),
])
def test_scan_refusals_are_one_line_usage_errors(capsys, argv, needle):
    assert cli(["estimators", "scan", *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_estimators_without_action_is_a_usage_error(capsys):
    assert cli(["estimators"]) == 2
    assert "maglev estimators scan" in capsys.readouterr().err
