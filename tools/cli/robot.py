"""``maglev robot``: the paper's 3-DOF manipulator simulation (maglev.experiment.arm): its arguments,
their refusals, the output folder, the progress lines and the metrics table.

Outputs in --out: ``log_<law>.csv``, metrics.json, Figs 3-9 in each --format and, with --format mat,
robot.mat.
"""
from __future__ import annotations

import math
import time

from maglev.errors import UsageError
from maglev.experiment import arm
from maglev.experiment.arm import LABELS, LAWS
from maglev.options import dt_s, duration_s, seed
from maglev.outputs.files import REMOVE, chosen_formats, format_option, prepare_out_dir


def add_arguments(parser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output folder (created if missing; an earlier run's outputs in it are replaced)")
    parser.add_argument("--duration", type=duration_s, default=20.0, metavar="S", help="run length, s (default 20)")
    parser.add_argument("--dt", type=dt_s, default=1e-3, metavar="S",
                        help="control period = plant step, s (default 0.001)")
    parser.add_argument("--substeps", type=int, default=1, metavar="N",
                        help="RK4 steps of the plant per control period (default 1)")
    parser.add_argument("--controller", choices=LAWS + ("all",), default="all",
                        help="which law to run (default all)")
    parser.add_argument("--offset", type=float, default=0.05, metavar="RAD",
                        help="initial joint offset from the reference, rad (default 0.05)")
    parser.add_argument("--seed", type=seed, default=None,
                        help="draw the initial offsets uniformly in +-offset from this seed "
                             "(default: fixed offsets +offset, -offset, +offset)")
    parser.add_argument("--format", type=format_option(), metavar="FMT[,FMT]",
                        help="png, svg, pdf (figures) and mat (robot.mat), comma-separated (default png)")
    parser.add_argument("--no-figures", action="store_true", help="write metrics and logs only")


def _check_args(args):
    if not (math.isfinite(args.dt) and 0.0 < args.dt <= 0.01):
        raise UsageError(f"--dt must be in (0, 0.01] s, got {args.dt!r}")
    n = round(args.duration / args.dt)
    if n < 2 or abs(n * args.dt - args.duration) > 1e-9 * max(1.0, args.duration):
        raise UsageError(f"--duration ({args.duration!r} s) must be a whole number (>= 2) of --dt ({args.dt!r} s)")
    if args.substeps < 1:
        raise UsageError(f"--substeps must be >= 1, got {args.substeps!r}")
    if not (math.isfinite(args.offset) and abs(args.offset) <= 0.5):
        raise UsageError(f"--offset must be within +-0.5 rad, got {args.offset!r}")


def _fmt(v, scale=1.0, digits=3):
    return "-" if v is None else f"{v * scale:.{digits}f}"


def table(result: dict) -> str:
    laws = list(result["controllers"])
    rows = []
    for a in ("x", "y", "z"):
        rows.append((f"RMS error {a} [um]", [_fmt(result["controllers"][k]["rms_error_m"][a], 1e6, 4) for k in laws]))
    for a in ("x", "y", "z"):
        rows.append((f"max error {a} [um]", [_fmt(result["controllers"][k]["max_error_m"][a], 1e6, 3) for k in laws]))
    rows.append(("convergence (<1 mm) [s]", [_fmt(result["controllers"][k]["convergence_time_s"]) for k in laws]))
    rows.append(("chattering [N m/s]", [_fmt(result["controllers"][k]["chattering_nm_per_s"], 1, 1) for k in laws]))
    for j in (1, 2, 3):
        rows.append((f"observer RMS j{j} [rad/s^2]",
                     [_fmt((result["controllers"][k]["observer_rms"] or {}).get(f"joint{j}")) for k in laws]))
    w0 = max(len(r[0]) for r in rows)
    head = " " * w0 + "".join(f"{LABELS[k]:>16}" for k in laws)
    return "\n".join([head] + [f"{name:<{w0}}" + "".join(f"{v:>16}" for v in vals) for name, vals in rows])


def main(args) -> int:
    arm.pinocchio()
    _check_args(args)
    figure_formats, mat = chosen_formats(args.format, args.no_figures)
    laws = LAWS if args.controller == "all" else (args.controller,)
    n = int(round(args.duration / args.dt))
    arm.check_size(n, laws, mat, f"--duration {args.duration:g} s at --dt {args.dt:g} s")
    prepare_out_dir(args.out, replace=REMOVE, who="maglev robot")
    t_start = time.perf_counter()

    def progress(law, n_steps, wall_s):
        print(f"{law}: {n_steps} steps in {wall_s:.2f} s wall")

    result, logs = arm.run(laws, args.dt, args.duration, args.substeps, args.offset, args.seed, progress)
    arm.write_outputs(args.out, logs, result, figure_formats, mat)
    print(table(result))
    what = ", ".join(["logs", "metrics"] + (["robot.mat"] if mat else []) + (["figures"] if figure_formats else []))
    print(f"total {time.perf_counter() - t_start:.2f} s wall; wrote {what} to {args.out}")
    return 0
