"""``maglev sweep``: Monte Carlo robustness and gain sweeps on Dask distributed.

    maglev sweep SPEC --out DIR [--workers N | --scheduler ADDRESS] [--resume] [--dashboard]
    maglev sweep SPEC --out DIR --export INDEX     # the rig and gains files of one point
    maglev sweep SPEC --out DIR --bench            # throughput 1 vs 2 workers, overhead vs direct

SPEC is a sweep file (maglev.sweeps.spec, docs/sweeps.md) or the name of one bundled with the package.
Each point runs maglev.experiment.core.run_experiment, the code of ``maglev experiment``, once per
controller (maglev.sweeps.point), so a row equals that experiment run with the same inputs bit for bit;
``--export`` writes the files that make ``maglev experiment`` run it. The engine, its journal and
--resume: maglev.sweeps.engine; the outputs: maglev.sweeps.stats; --bench: maglev.sweeps.bench.
"""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import UsageError
from ..options import positive_int
from ..outputs.files import REMOVE, chosen_formats, format_option, prepare_out_dir
from ..sweeps.engine import JOURNAL, check_resumable, execute, recorded, require_dask, usable_cores
from ..sweeps.point import ENGINE_ERROR
from ..sweeps.spec import export_point, load_sweep
from ..sweeps.stats import OUTPUT_KINDS, finish

WHO = "maglev sweep"


def add_arguments(p):
    p.add_argument("spec", metavar="SPEC", help="sweep TOML file, or a bundled sweep name (tools/sweeps/specs/)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--workers", type=positive_int,
                   help="local worker processes (default: the usable cores); not with --scheduler")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--dashboard", action="store_true", help="serve the local cluster's dashboard (:8787)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="keep the runs already recorded in --out; run the rest")
    mode.add_argument("--export", type=int, metavar="INDEX",
                      help="write point INDEX's rig and gains files in --out and print its maglev experiment command")
    mode.add_argument("--bench", action="store_true",
                      help="measure runs/s with 1 and 2 workers and the overhead against run_experiment")
    p.add_argument("--format", type=format_option(), metavar="FMT[,FMT]",
                   help="png, svg, pdf (figures) and mat (runs.mat), comma-separated (default png)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _check_engine_args(args):
    if args.scheduler is not None and args.workers is not None:
        raise UsageError("--workers sizes the local cluster; with --scheduler the cluster's own workers run "
                         "the sweep: give one of them")
    if args.scheduler is not None and args.dashboard:
        raise UsageError("--dashboard serves the local cluster's dashboard; a --scheduler serves its own")
    if args.scheduler is not None:
        addr = args.scheduler
        host, sep, port = addr.split("://", 1)[-1].rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536 or \
                ("://" in addr and not addr.startswith(("tcp://", "tls://", "inproc://"))):
            raise UsageError(f"--scheduler {addr!r}: expected tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)")


def _export(sweep, index, out):
    rig, gains, commands = export_point(sweep, index, out)
    print(f"{WHO}: point {index}: wrote {rig} and {gains}; its run:")
    for line in commands:
        print(line)
    return 0


def _bench(sweep, args):
    from ..sweeps.bench import bench

    if args.scheduler is not None:
        raise UsageError("--bench measures local clusters of 1 and --workers workers; it takes no --scheduler")
    workers = args.workers or 2
    if workers < 2:
        raise UsageError("--bench compares 1 worker with --workers N: N must be >= 2")
    res = bench(sweep, args.out, workers=workers, progress=not args.no_progress)
    return 0 if res["runs_csv_identical"] else 1


def main(args):
    sweep = load_sweep(args.spec)
    _check_engine_args(args)
    figure_formats, mat = chosen_formats(args.format, args.no_figures)
    if args.export is not None:
        return _export(sweep, args.export, args.out)
    require_dask()
    if args.bench:
        return _bench(sweep, args)
    if args.resume:
        check_resumable(Path(args.out) / JOURNAL, sweep.digest)
    kinds = OUTPUT_KINDS if args.resume else OUTPUT_KINDS + ("journal",)
    prepare_out_dir(args.out, kinds=kinds, replace=REMOVE, who=WHO)
    workers = args.workers or (None if args.scheduler else usable_cores())
    where = args.scheduler or f"a local cluster of {workers} worker{'s' * (workers != 1)}"
    print(f"{WHO}: {len(sweep.points)} runs of {', '.join(sweep.controllers)} from {sweep.path} on {where}",
          flush=True)
    try:
        rows, timing = execute(sweep, args.out, workers=workers, scheduler=args.scheduler, dashboard=args.dashboard,
                               resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        n = recorded(Path(args.out) / JOURNAL)
        print(f"{WHO}: {n} of {len(sweep.points)} runs recorded in {Path(args.out) / JOURNAL}; "
              "the same command with --resume runs the rest", file=sys.stderr, flush=True)
        raise
    if timing["resumed"]:
        print(f"{WHO}: {timing['resumed']} runs were already recorded; ran {timing['ran']}", flush=True)
    _, table = finish(sweep, args.out, rows, timing, fmt=figure_formats, mat=mat, who=WHO)
    print(table)
    lost = [r["index"] for r in rows.values() if r["status"] == ENGINE_ERROR]
    failed = sum(r["status"] == "failed" for r in rows.values())
    rate = f", {timing['runs_per_s']:.2f} runs/s" if timing["runs_per_s"] else ""
    extra = (", figures" if figure_formats else "") + (", runs.mat" if mat else "")
    print(f"wrote {Path(args.out) / 'runs.csv'}, summary.json{extra} "
          f"in {timing['wall_s']:.1f} s{rate}; {failed} of {len(rows)} runs failed (runs.csv: status, cause)")
    if lost:
        print(f"{WHO}: the engine lost {len(lost)} runs (first: point {lost[0]}); --resume runs them "
              "again", file=sys.stderr)
        return 1
    return 0
