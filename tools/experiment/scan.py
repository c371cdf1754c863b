"""The selection procedure of ``maglev estimators scan``: choose each controller's velocity
estimator by one procedure applied to every controller alike, and the best common one.

Procedure (docs/estimators.md says the same, with the results):

1. Candidates: the critically damped state-variable filter at 20, 30, 40, 60, 80, 120, 160 and 200 Hz
   (``svf:HZ``) and the first-order filtered difference with tau = 1, 2, 3, 5 and 10 ms (``fo:TAUms``),
   maglev.firmware.differentiator's grammar.
2. Runs: for every controller and candidate, the full experiment (maglev.experiment.core.run_controller,
   lockstep sim://maglev, default rig, Table 2 gains, dt = 1 ms, 40 s) for case 1 and case 2 and
   sensor-noise seeds 0, 1 and 2: six runs, scored by maglev.experiment.metrics.compute_metrics.
3. Score: the mean over those six runs of the stage-2 RMS tracking error (window [22, 40] s). A run
   that aborts (safety trip: the ball is lost) scores infinity.
4. Per-controller choice: the candidate of lowest score; ties go to the earlier candidate in the
   list. Chattering (total variation of u per second after 2 s), stage-1 RMS and the convergence time
   are reported beside it, not used in the choice.
5. Common choice: each controller's scores divided by its own best score (1.0 = its own choice);
   the common estimator minimises the mean over the three controllers of these normalised scores.

Its result with the default sets is maglev.experiment.estimators' ``DEFAULT_ESTIMATORS`` and
``COMMON_ESTIMATOR``; reproduce them with

    maglev estimators scan --out out/estimators.json

(options --cases, --seeds, --candidates, --controllers, --duration change the procedure's sets).
"""
from __future__ import annotations

import math

from maglev.firmware import control
from maglev.firmware.differentiator import make_estimator
from maglev.experiment.core import RunAborted, run_controller
from maglev.experiment.metrics import compute_metrics, flat

CANDIDATES = ("svf:20", "svf:30", "svf:40", "svf:60", "svf:80", "svf:120", "svf:160", "svf:200",
              "fo:1ms", "fo:2ms", "fo:3ms", "fo:5ms", "fo:10ms")
CASES = (1, 2)
SEEDS = (0, 1, 2)
DURATION = 40.0
DT = 1e-3

#: The metrics the procedure records per run (names of maglev.experiment.metrics.METRICS).
SCORED = ("rms_stage1_m", "rms_stage2_m", "chattering_v_per_s", "convergence_time_s")


def run_one(law: str, spec: str, case: int, seed: int, duration: float = DURATION, dt: float = DT) -> dict:
    """One full run of ``law`` with the estimator ``spec``; the metrics the procedure uses."""
    try:
        log = run_controller(law, case=case, duration=duration, dt=dt, seed=seed,
                             differentiator=make_estimator(spec, dt))
    except RunAborted as exc:
        return {"aborted": str(exc), **dict.fromkeys(SCORED)}
    return {"aborted": None, **flat(compute_metrics(law, log, case, dt), SCORED)}


def _mean(values):
    """Mean, or None when a value is missing (an aborted run, a run that never converged)."""
    return None if any(v is None for v in values) else sum(values) / len(values)


def _summary(runs: list) -> dict:
    s = {k: _mean([r[k] for r in runs]) for k in SCORED}
    s["score"] = math.inf if s["rms_stage2_m"] is None else s["rms_stage2_m"]
    return s


def select(summary: dict, candidates) -> tuple[dict, str, dict]:
    """(per-controller choice, common choice, common criterion per candidate) from the summaries
    ``summary[law][spec]['score']`` (steps 4 and 5 of the procedure)."""
    per = {law: min(candidates, key=lambda c: (summary[law][c]["score"], candidates.index(c))) for law in summary}
    best = {law: summary[law][per[law]]["score"] for law in summary}
    crit = {}
    for c in candidates:
        # A controller that lost the ball under every candidate (best = inf) makes every candidate inf.
        ratios = [summary[law][c]["score"] / best[law] if 0 < best[law] < math.inf else math.inf for law in summary]
        crit[c] = sum(ratios) / len(ratios)
    common = min(candidates, key=lambda c: (crit[c], candidates.index(c)))
    return per, common, crit


def comparison_tables(runs: list, choice: dict, laws, cases) -> dict:
    """Per case: each controller with the estimator ``choice[law]``, means over the seeds, and the
    baseline/proposed ratios of stage-2 RMS and chattering."""
    out = {}
    for case in cases:
        rows = {}
        for law in laws:
            sel = [r for r in runs if r["law"] == law and r["estimator"] == choice[law] and r["case"] == case]
            rows[law] = {"estimator": choice[law], **{k: v for k, v in _summary(sel).items() if k != "score"}}
        p = rows.get(control.PROPOSED)
        for law, row in rows.items():
            for key, name in (("rms_stage2_m", "rms_stage2_ratio_vs_proposed"),
                              ("chattering_v_per_s", "chattering_ratio_vs_proposed")):
                ok = p is not None and law != control.PROPOSED and row[key] is not None and p[key]
                row[name] = row[key] / p[key] if ok else None
        out[str(case)] = rows
    return out


def scan(laws=control.LAWS, cases=CASES, seeds=SEEDS, candidates=CANDIDATES, duration=DURATION, dt=DT,
         progress=None) -> dict:
    """Run the procedure; returns the JSON document (no wall times in it: same inputs, same bytes)."""
    candidates = tuple(candidates)
    runs = []
    for law in laws:
        for spec in candidates:
            for case in cases:
                for seed in seeds:
                    r = run_one(law, spec, case, seed, duration, dt)
                    runs.append({"law": law, "estimator": spec, "case": case, "seed": seed, **r})
            if progress is not None:
                progress(law, spec)
    summary = {law: {c: _summary([r for r in runs if r["law"] == law and r["estimator"] == c]) for c in candidates}
               for law in laws}
    per, common, crit = select(summary, candidates)
    return {
        "procedure": {"candidates": list(candidates), "cases": list(cases), "seeds": list(seeds),
                      "controllers": list(laws), "duration_s": duration, "dt_s": dt, "daq": "sim://maglev",
                      "score": "mean stage-2 RMS error over cases x seeds (aborted run: infinity)",
                      "common_criterion": "mean over controllers of score / that controller's best score"},
        "summary": {law: {c: {k: (None if v == math.inf else v) for k, v in s.items()} for c, s in d.items()}
                    for law, d in summary.items()},
        "per_controller": per,
        "common": common,
        "common_criterion": {c: (None if v == math.inf else v) for c, v in crit.items()},
        "tables": {"per_controller": comparison_tables(runs, per, laws, cases),
                   "common": comparison_tables(runs, {law: common for law in laws}, laws, cases)},
        "runs": runs,
    }
