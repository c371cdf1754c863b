"""``maglev experiment``: the paper's two-stage maglev experiment (Section IV.B) on any lockstep DAQ.

The command is maglev.run_experiment (maglev.api) with the values of its options, plus what a command
adds: the refusals before anything starts, the output folder cleared of an earlier run's files, the
progress lines and the metrics table on stdout. Outputs in --out: metrics.json (docs/outputs.md),
one CSV log per controller, the figures of Figs 12-16 in each --format, experiment.mat with
--format mat.
"""
from __future__ import annotations

import time
from pathlib import Path

from maglev.api import run_experiment
from maglev.config import load_gains, load_rig
from maglev.experiment.core import ALL, PAPER_DURATION, check_size, controllers_of, stage2_note
from maglev.experiment.estimators import parse_estimator_option
from maglev.experiment.metrics import METRICS, PROPOSED_METRICS
from maglev.options import daq_url, dt_s, duration_s, seed
from maglev.outputs.files import REMOVE, chosen_formats, format_option, prepare_out_dir


def add_arguments(p):
    p.add_argument("--case", type=int, choices=(1, 2), default=1, help="1: eqs (42)/(43); 2: eqs (44)/(45)")
    p.add_argument("--controller", default="all", choices=ALL + ("all",))
    p.add_argument("--daq", type=daq_url, default="sim://maglev", help="a lockstep DAQ URL (default sim://maglev)")
    p.add_argument("--duration", type=duration_s, default=PAPER_DURATION, help="seconds per controller (default 40)")
    p.add_argument("--dt", type=dt_s, default=1e-3, help="control period, s (default 0.001)")
    p.add_argument("--seed", type=seed, default=0, help="sensor-noise seed (default 0)")
    p.add_argument("--rig", help="rig TOML file or bundled rig name (tools/config/rigs/)")
    p.add_argument("--gains", help="TOML file with [proposed] / [nftsmc1] / [nftsmc2] tables overriding Table 2")
    p.add_argument("--observer-form", choices=("proof", "literal"), default="proof",
                   help="observer sliding variable: proof form (default) or eq (12) as printed")
    p.add_argument("--estimator", metavar="SPEC",
                   help="velocity estimator: SPEC for all (svf:HZ, fo:MS ms, levant:L) or proposed=SPEC,nftsmc1=SPEC,...; "
                        "default each controller's own, chosen by `maglev estimators scan`")
    p.add_argument("--format", type=format_option(), metavar="FMT[,FMT]",
                   help="png, svg, pdf (figures) and mat (experiment.mat), comma-separated (default png)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--out", required=True, help="output folder")


def format_table(metrics):
    laws = list(metrics["controllers"])
    rows = [(m.label, m.get) for m in METRICS + PROPOSED_METRICS]

    def fmt(x):
        return "-" if x is None else (f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.3e}")

    width = max(len(r[0]) for r in rows)
    lines = [f"case {metrics['case']}, {metrics['duration_s']:g} s at dt = {metrics['dt_s']:g} s on {metrics['daq']}",
             " " * width + "".join(f"{law:>13}" for law in laws)]
    for name, get in rows:
        lines.append(f"{name:<{width}}" + "".join(f"{fmt(get(metrics['controllers'][law])):>13}" for law in laws))
    return "\n".join(lines)


def main(args):
    controllers = controllers_of(args.controller)
    rig = load_rig(args.rig)
    gains = load_gains(args.gains)
    estimators = parse_estimator_option(args.estimator, controllers) if args.estimator else None
    figure_formats, mat = chosen_formats(args.format, args.no_figures)
    check_size(args.duration, args.dt, controllers, mat)
    prepare_out_dir(args.out, replace=REMOVE, who="maglev experiment")
    print(f"maglev experiment: case {args.case}, {', '.join(controllers)} on {args.daq}", flush=True)
    t0 = time.perf_counter()

    def progress(law, wall_s):
        print(f"  {law}: {args.duration:g} s simulated in {wall_s:.2f} s", flush=True)

    metrics = run_experiment(case=args.case, controllers=controllers, duration_s=args.duration, seed=args.seed,
                             rig=rig, gains=gains, estimators=estimators, out=args.out, dt_s=args.dt, daq=args.daq,
                             observer_form=args.observer_form, formats=figure_formats, mat=mat,
                             progress=progress).metrics
    print(format_table(metrics))
    note = stage2_note(metrics)
    if note:
        print(note)
    what = ", ".join(["logs"] + (["experiment.mat"] if mat else []) + (["figures"] if figure_formats else []))
    print(f"wrote {Path(args.out) / 'metrics.json'}, {what} in {time.perf_counter() - t0:.1f} s")
    return 0
