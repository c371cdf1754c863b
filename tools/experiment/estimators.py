"""``maglev estimators scan``: choose each controller's velocity estimator by one procedure applied to
every controller alike, and the best common one.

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

``DEFAULT_ESTIMATORS`` holds the result of the default scan and ``COMMON_ESTIMATOR`` its common choice;
reproduce them with

    maglev estimators scan --out out/estimators.json

(options --cases, --seeds, --candidates, --controllers, --duration change the procedure's sets).
"""
from __future__ import annotations

import itertools
import json
import math
import time
from pathlib import Path

from maglev.firmware import control
from maglev.firmware.differentiator import make_estimator
from maglev.errors import UsageError

CANDIDATES = ("svf:20", "svf:30", "svf:40", "svf:60", "svf:80", "svf:120", "svf:160", "svf:200",
              "fo:1ms", "fo:2ms", "fo:3ms", "fo:5ms", "fo:10ms")
CASES = (1, 2)
SEEDS = (0, 1, 2)
DURATION = 40.0
DT = 1e-3

# The per-controller result of the default scan (step 4), and the common one (step 5); reproduce both
# with `maglev estimators scan` (about 2 minutes; the scan and tables are in docs/results.md).
DEFAULT_ESTIMATORS = {
    control.PROPOSED: "svf:30",
    control.NFTSMC1: "fo:3ms",
    control.NFTSMC2: "fo:3ms",
}
COMMON_ESTIMATOR = "fo:5ms"


def canonical(spec: str) -> str:
    """The canonical text of a spec (``svf:40.0`` -> ``svf:40``); UsageError naming it if invalid."""
    try:
        return make_estimator(spec, DT).spec
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def parse_estimator_option(text: str, laws=control.LAWS) -> dict:
    """``SPEC`` (every controller) or ``law=SPEC,law=SPEC`` (the others keep DEFAULT_ESTIMATORS)."""
    text = text.strip()
    if "=" not in text:
        spec = canonical(text)
        return {law: spec for law in laws}
    out = {law: DEFAULT_ESTIMATORS[law] for law in laws}
    seen = set()
    for item in text.split(","):
        law, sep, spec = item.partition("=")
        law = law.strip()
        if not sep or law not in laws:
            raise UsageError(f"estimator option {text!r}: {item.strip()!r} is not CONTROLLER=SPEC with "
                             f"CONTROLLER one of {', '.join(laws)}; or give one SPEC for all")
        if law in seen:
            raise UsageError(f"estimator option {text!r}: {law} is given twice")
        seen.add(law)
        out[law] = canonical(spec)
    return out


def _list(text: str, convert, what: str) -> tuple:
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise UsageError(f"--{what}: empty list")
    try:
        values = tuple(convert(x) for x in items)
    except ValueError as exc:
        raise UsageError(f"--{what} {text!r}: {exc}") from None
    if len(set(values)) != len(values):
        raise UsageError(f"--{what} {text!r}: an item is repeated")
    return values


def _case(x: str) -> int:
    if x not in ("1", "2"):
        raise ValueError(f"case {x!r} is not 1 or 2")
    return int(x)


def _seed(x: str) -> int:
    if not x.isdigit():
        raise ValueError(f"seed {x!r} is not a non-negative integer")
    return int(x)


def _law(x: str) -> str:
    if x not in control.LAWS:
        raise ValueError(f"{x!r} is not one of {', '.join(control.LAWS)}")
    return x


#: The metrics the procedure records per run (names of maglev.experiment.metrics.METRICS).
SCORED = ("rms_stage1_m", "rms_stage2_m", "chattering_v_per_s", "convergence_time_s")


def run_one(law: str, spec: str, case: int, seed: int, duration: float = DURATION, dt: float = DT) -> dict:
    """One full run of ``law`` with the estimator ``spec``; the metrics the procedure uses."""
    from maglev.experiment.core import RunAborted, run_controller
    from maglev.experiment.metrics import compute_metrics, flat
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


def _f(x, fmt=".3g"):
    return "-" if x is None else format(x, fmt)


def format_scan(doc: dict) -> str:
    lines = []
    pr = doc["procedure"]
    lines.append(f"estimator scan: cases {pr['cases']}, seeds {pr['seeds']}, {pr['duration_s']:g} s runs; "
                 "means over cases x seeds; * = the controller's choice (lowest mean stage-2 RMS)")
    for law, d in doc["summary"].items():
        lines.append(f"\n{law:<9} {'estimator':<10}{'RMS1 [m]':>11}{'RMS2 [m]':>11}{'chat [V/s]':>12}{'Tc [s]':>9}"
                     f"{'RMS2/best':>11}")
        best = d[doc["per_controller"][law]]["score"]
        for c, s in d.items():
            mark = "*" if c == doc["per_controller"][law] else " "
            rel = None if s["score"] is None else s["score"] / best
            lines.append(f"{mark:<9} {c:<10}{_f(s['rms_stage1_m']):>11}{_f(s['rms_stage2_m']):>11}"
                         f"{_f(s['chattering_v_per_s']):>12}{_f(s['convergence_time_s']):>9}{_f(rel):>11}")
    lines.append("\ncommon criterion (mean over controllers of RMS2 / own best): "
                 + ", ".join(f"{c} {_f(v, '.3f')}" for c, v in doc["common_criterion"].items()))
    lines.append(f"per-controller choice: {', '.join(f'{k}={v}' for k, v in doc['per_controller'].items())}; "
                 f"common choice: {doc['common']}")
    for name, title in (("per_controller", "(a) each controller with its own estimator"),
                        ("common", f"(b) one common estimator ({doc['common']})")):
        for case, rows in doc["tables"][name].items():
            lines.append(f"\n{title}, case {case} (means over seeds {pr['seeds']})")
            lines.append(format_table(rows))
    return "\n".join(lines)


def format_table(rows: dict) -> str:
    """A Markdown table of one comparison_tables() case."""
    out = ["| controller | estimator | RMS stage 1 [m] | RMS stage 2 [m] | chattering [V/s] | Tc [s] | "
           "RMS2 / proposed | chattering / proposed |", "|---|---|---|---|---|---|---|---|"]
    for law, r in rows.items():
        out.append(f"| {law} | {r['estimator']} | {_f(r['rms_stage1_m'])} | {_f(r['rms_stage2_m'])} | "
                   f"{_f(r['chattering_v_per_s'])} | {_f(r['convergence_time_s'])} | "
                   f"{_f(r['rms_stage2_ratio_vs_proposed'], '.2f')} | {_f(r['chattering_ratio_vs_proposed'], '.2f')} |")
    return "\n".join(out)


def add_arguments(p):
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    s = sub.add_parser("scan", help="run the selection procedure and print the scan",
                       description="Run every candidate estimator with every controller (full runs, "
                                   "both cases, three seeds by default) and print the selection.")
    s.add_argument("--cases", default=",".join(map(str, CASES)), help="comma-separated cases (default 1,2)")
    s.add_argument("--seeds", default=",".join(map(str, SEEDS)), help="comma-separated seeds (default 0,1,2)")
    s.add_argument("--candidates", default=",".join(CANDIDATES),
                   help="comma-separated estimator specs (default: %(default)s)")
    s.add_argument("--controllers", default=",".join(control.LAWS), help="comma-separated controllers (default all)")
    s.add_argument("--duration", type=float, default=DURATION, help="seconds per run (default 40)")
    s.add_argument("--out", help="write the JSON document here")


def main(args):
    if getattr(args, "action", None) != "scan":
        raise UsageError("an action is needed: maglev estimators scan [--cases 1,2] [--seeds 0,1,2] "
                         "[--candidates SPEC,...] [--out FILE.json]")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration {args.duration}: must be a positive number of seconds")
    cases = _list(args.cases, _case, "cases")
    from maglev.experiment.metrics import SETTLE_S, onset, windows
    short = [c for c in cases if windows(c, args.duration)["stage2"] is None]
    if short:
        raise UsageError(f"--duration {args.duration:g}: the scan scores stage 2, which starts {SETTLE_S:g} s after "
                         f"the disturbance onset ({onset(short[0]):g} s in case {short[0]}); give a longer --duration")
    seeds = _list(args.seeds, _seed, "seeds")
    candidates = _list(args.candidates, canonical, "candidates")
    laws = _list(args.controllers, _law, "controllers")
    t0 = time.perf_counter()
    n = len(laws) * len(candidates)
    done = itertools.count(1)

    def progress(law, spec):
        print(f"  [{next(done)}/{n}] {law} {spec}: {time.perf_counter() - t0:.0f} s", flush=True)

    doc = scan(laws, cases, seeds, candidates, args.duration, DT, progress)
    print(format_scan(doc))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {args.out}")
    print(f"{len(doc['runs'])} runs in {time.perf_counter() - t0:.0f} s")
    return 0
