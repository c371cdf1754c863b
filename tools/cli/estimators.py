"""``maglev estimators scan``: its arguments, its refusals and its printed tables; the procedure is
maglev.experiment.scan's."""
from __future__ import annotations

import itertools
import json
import math
import time
from pathlib import Path

from maglev.firmware import control
from maglev.errors import UsageError
from maglev.experiment.estimators import canonical
from maglev.experiment.metrics import SETTLE_S, onset, windows
from maglev.experiment.scan import CANDIDATES, CASES, DT, DURATION, SEEDS, scan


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
