"""The comparison does not hinge on the velocity estimator: whichever estimator all three controllers
share, the proposed law beats both baselines in stage-2 RMS error and in chattering, in both cases.

A representative subset of the scan's candidates (maglev.experiment.scan.CANDIDATES), seed 0, full 40 s
runs (48 runs, about 20 s): both ends of both families (svf:20, svf:200, fo:1ms, fo:10ms), the
estimators each controller and all three are given by the selection procedure (svf:30, fo:3ms,
fo:5ms), and svf:120, where the scan finds the baselines at their best among the filters. What is
asserted is the paper's claim, not which estimator wins the scan."""
import pytest

from maglev.experiment import estimators, scan

SUBSET = ("svf:20", "svf:30", "svf:120", "svf:200", "fo:1ms", "fo:3ms", "fo:5ms", "fo:10ms")
BASELINES = ("nftsmc1", "nftsmc2")


def test_subset_is_drawn_from_the_scan_and_covers_the_choices():
    assert set(SUBSET) <= set(scan.CANDIDATES)
    assert set(estimators.DEFAULT_ESTIMATORS.values()) | {estimators.COMMON_ESTIMATOR} <= set(SUBSET)


@pytest.mark.parametrize("case", [1, 2])
@pytest.mark.parametrize("spec", SUBSET)
def test_proposed_beats_both_baselines_under_a_shared_estimator(spec, case):
    m = {law: scan.run_one(law, spec, case, seed=0) for law in ("proposed",) + BASELINES}
    assert all(r["aborted"] is None for r in m.values()), m
    p = m["proposed"]
    for b in BASELINES:
        assert p["rms_stage2_m"] < m[b]["rms_stage2_m"], (b, p, m[b])
        assert p["chattering_v_per_s"] < m[b]["chattering_v_per_s"], (b, p, m[b])
