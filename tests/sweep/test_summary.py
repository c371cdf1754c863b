"""summary.json from rows whose metrics are chosen by hand: the statistics, the beats and lead
fractions over runs and over plants, and how failed runs count."""
from __future__ import annotations

import math

import pytest

from helpers import write_spec
from maglev.sweeps.point import make_row
from maglev.sweeps.spec import load_sweep
from maglev.sweeps.stats import format_summary, summarize

SPEC = "[sweep]\nduration = 1.0\nseeds = 2\ndraws = 2\n[perturb]\nmass = { pct = 10 }\n"


def metrics(rms2, chat):
    return {"convergence_time_s": 0.1, "rms_error_m": {"stage1": 1e-5, "stage2": rms2},
            "max_error_m": {"stage1": 2e-5, "stage2": rms2 and 2 * rms2}, "chattering_v_per_s": chat,
            "saturation_fraction": 0.0, "observer_rms": 0.5, "settling_bound_s": 1.0,
            "theorem1_violated_fraction": 0.4}


def ok(rms2, chat):
    return {"status": "ok", "cause": None, "metrics": metrics(rms2, chat)}


FAILED = {"status": "failed", "cause": "stopped at t = 1.000 s: lost the ball", "metrics": None}


@pytest.fixture
def sweep(tmp_path):
    return load_sweep(write_spec(tmp_path, SPEC))


def rows_of(sweep, results):
    return [make_row(p, r, sweep.gain_columns) for p, r in zip(sweep.points, results)]


def test_statistics_beats_and_lead(sweep):
    # Points 0, 1 are plant (draw) 0 under seeds 0, 1; points 2, 3 are plant 1.
    results = [{"proposed": ok(1.0, 1.0), "nftsmc1": ok(3.0, 10.0), "nftsmc2": ok(4.0, 6.0)},
               {"proposed": ok(1.0, 1.0), "nftsmc1": ok(3.0, 10.0), "nftsmc2": FAILED},
               {"proposed": ok(1.0, 1.0), "nftsmc1": ok(3.0, 10.0), "nftsmc2": ok(4.0, 6.0)},
               {"proposed": ok(1.0, 1.0), "nftsmc1": ok(1.5, 10.0), "nftsmc2": ok(4.0, 6.0)}]
    s = summarize(sweep, rows_of(sweep, results))
    assert s["status"] == {"ok": 3, "failed": 1, "error": 0}
    n1 = s["controllers"]["nftsmc1"]["metrics"]["rms_stage2_m"]
    assert n1["n"] == 4 and n1["median"] == 3.0 and n1["mean"] == 2.625
    assert n1["p5"] == pytest.approx(1.5 + 0.15 * 1.5) and n1["p95"] == 3.0
    half = 1.96 * 0.75 / math.sqrt(4)          # sample sd of (3, 3, 3, 1.5) is 0.75
    assert n1["ci95"] == pytest.approx([2.625 - half, 2.625 + half])
    assert s["controllers"]["nftsmc2"]["completed"] == 3 and s["controllers"]["nftsmc2"]["failed"] == 1
    assert s["controllers"]["nftsmc2"]["metrics"]["rms_stage2_m"]["n"] == 3
    # A baseline that failed where the proposed controller did not is beaten.
    assert s["beats"]["nftsmc2"]["chattering_v_per_s"] == {"fraction": 1.0, "runs": 4}
    assert s["beats"]["nftsmc1"]["rms_stage2_m"] == {"fraction": 1.0, "runs": 4}
    lead = s["lead"]
    assert (lead["rms_stage2_factor"], lead["chattering_factor"]) == (2.0, 5.0)
    # Against nftsmc1 the lead fails in run 3 only (1.5x in stage-2 RMS): plant 1 does not count.
    assert lead["nftsmc1"] == {"fraction": 0.75, "runs": 4, "plant_fraction": 0.5, "plants": 2}
    assert lead["nftsmc2"] == {"fraction": 1.0, "runs": 4, "plant_fraction": 1.0, "plants": 2}
    assert lead["all_baselines"] == {"fraction": 0.75, "runs": 4, "plant_fraction": 0.5, "plants": 2}
    assert "75.0% of 4 runs, 50.0% of 2 plants" in format_summary(s)


def test_a_failed_proposed_run_loses_and_double_failures_are_left_out(sweep):
    results = [{"proposed": FAILED, "nftsmc1": ok(3.0, 10.0), "nftsmc2": FAILED},
               {"proposed": ok(1.0, 1.0), "nftsmc1": ok(3.0, 10.0), "nftsmc2": ok(4.0, 6.0)},
               {"proposed": ok(1.0, 1.0), "nftsmc1": ok(3.0, 10.0), "nftsmc2": ok(4.0, 6.0)},
               {"proposed": ok(1.0, 1.0), "nftsmc1": ok(3.0, 10.0), "nftsmc2": ok(4.0, 6.0)}]
    s = summarize(sweep, rows_of(sweep, results))
    assert s["beats"]["nftsmc1"]["rms_stage2_m"] == {"fraction": 0.75, "runs": 4}
    assert s["beats"]["nftsmc2"]["rms_stage2_m"] == {"fraction": 1.0, "runs": 3}
    assert s["lead"]["nftsmc1"]["plant_fraction"] == 0.5


def test_without_stage_2_the_comparisons_are_null_not_zero(sweep):
    results = [{law: ok(None, c) for law, c in (("proposed", 1.0), ("nftsmc1", 9.0), ("nftsmc2", 9.0))}] * 4
    s = summarize(sweep, rows_of(sweep, results))
    assert s["beats"]["nftsmc1"]["rms_stage2_m"] == {"fraction": None, "runs": 0}
    assert s["beats"]["nftsmc1"]["chattering_v_per_s"] == {"fraction": 1.0, "runs": 4}
    assert s["lead"]["all_baselines"]["fraction"] is None
    assert s["controllers"]["proposed"]["metrics"]["rms_stage2_m"]["median"] is None


def test_an_engine_error_is_its_own_status(sweep):
    rows = rows_of(sweep, ["engine: worker died"] + [{law: ok(1.0, 1.0) for law in sweep.controllers}] * 3)
    assert rows[0]["status"] == "error" and rows[0]["proposed.cause"] == "engine: worker died"
    assert summarize(sweep, rows)["status"] == {"ok": 3, "failed": 0, "error": 1}


def test_a_journal_torn_by_a_kill_keeps_its_whole_lines(tmp_path):
    from maglev.sweeps.engine import Journal
    path = tmp_path / "journal.jsonl"
    j = Journal(path, "abc", 3, resume=False)
    j.add({"index": 0, "status": "ok"}, {"session": "s1"})
    j.add({"index": 2, "status": "error"}, {"session": "s1"})
    j.close()
    whole = path.read_bytes()
    path.write_bytes(whole + b'{"row": {"index": 1, "sta')      # the write a kill -9 cut short
    again = Journal(path, "abc", 3, resume=True)
    assert sorted(again.rows) == [0, 2] and path.read_bytes() == whole
    from maglev.sweeps.engine import done_indices
    assert done_indices(again) == {0}                 # an engine error is run again
    again.add({"index": 1, "status": "ok"}, {"session": "s2"})
    again.close()
    assert len(path.read_text().splitlines()) == 4
