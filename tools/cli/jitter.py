"""``maglev jitter``: its arguments and its command. The measurement and the sweep are
maglev.realtime.jitter (see there for what each writes).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from maglev.firmware import control
from maglev.firmware.executive import SPIN
from ..config.rigfile import load_rig
from ..errors import UsageError
from ..experiment.estimators import parse_estimator_option
from ..experiment.metrics import SETTLE_S, onset, windows
from ..options import dt_s, duration_s, seed
from ..outputs.files import REFUSE, REMOVE, atomic_write_text, chosen_formats, format_option, prepare_out_dir
from ..outputs.progress import bar
from ..realtime.jitter import DEFAULT_SPREADS, measure, parse_spreads, sweep
from .run import add_loop_arguments, check_loop_args, estimator_arg


def add_arguments(p):
    # What to measure: a DAQ's loop, the empty loop or a lockstep sweep; --daq joins the other two so
    # that the usage line shows the three as one required choice.
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--sweep", action="store_true", help="sweep injected jitter in lockstep instead of measuring")
    what.add_argument("--baseline", action="store_true",
                      help="measure the executive with an empty body (no DAQ, no controller): this machine's own jitter")
    add_loop_arguments(p, SPIN, daq_group=what)
    p.add_argument("--duration", type=duration_s, default=None,
                   help="seconds: of the timing measurement (default 10) or of each sweep run (default 40)")
    p.add_argument("--spreads", default=DEFAULT_SPREADS, help=f"sweep: spreads in us (default {DEFAULT_SPREADS})")
    p.add_argument("--case", type=int, choices=(1, 2), default=1, help="sweep: experiment case (default 1)")
    p.add_argument("--dist", choices=("uniform", "gaussian"), default="uniform",
                   help="sweep: U[0, spread] or |N(0, spread)| (default uniform)")
    p.add_argument("--jitter", choices=("both", "sample", "delay"), default="both",
                   help="sweep: perturb the sampling instant, the actuation delay or both (default both)")
    p.add_argument("--jitter-seed", type=seed, default=0, help="sweep: seed of the injected delays (default 0)")
    p.add_argument("--dt", type=dt_s, default=1e-3, help="sweep: control period, s (default 0.001)")
    p.add_argument("--format", type=format_option(mat=False), metavar="FMT[,FMT]",
                   help="figure formats: png, svg, pdf, comma-separated (default png)")
    p.add_argument("--no-figures", action="store_true", help="write the JSON only")
    p.add_argument("--force", action="store_true",
                   help="replace an earlier measurement's outputs in --out (a sweep, being reproducible, "
                        "always replaces them)")


def check_args(args):
    """Everything jitter can refuse before it starts (exit status 2); prepares --out. Returns the
    figure formats."""
    figures, _ = chosen_formats(args.format, args.no_figures)
    if args.sweep:
        parse_spreads(args.spreads)
        duration = 40.0 if args.duration is None else args.duration
        if windows(args.case, duration)["stage2"] is None:
            raise UsageError(f"--duration {duration:g}: a sweep scores stage 2, which starts "
                             f"{SETTLE_S:g} s after the disturbance onset at {onset(args.case):g} s; give a longer "
                             "--duration (default 40)")
    # A sweep is a lockstep simulation, the same every time: its old outputs go. A measurement is not.
    prepare_out_dir(args.out, force=args.force, replace=REMOVE if args.sweep else REFUSE, who="maglev jitter")
    return figures


def _wrote(out, names):
    paths = [str(out / n) for n in names]
    return "wrote " + (", ".join(paths[:-1]) + " and " if len(paths) > 1 else "") + paths[-1]


def main(args):
    figure_formats = check_args(args)
    out = Path(args.out)
    if args.sweep:
        spreads = parse_spreads(args.spreads)
        duration = 40.0 if args.duration is None else args.duration
        if max(spreads) * 1e-6 >= args.dt and args.jitter != "delay":
            print(f"maglev jitter: sampling-instant delays beyond the period ({args.dt * 1e6:g} us) are clipped "
                  "to 0.999 dt; actuation delays may span periods (up to 100)", file=sys.stderr)
        rig = load_rig(args.rig)
        print(f"maglev jitter --sweep: case {args.case}, spreads {', '.join(f'{s:g}' for s in spreads)} us "
              f"({args.dist}, {args.jitter})", flush=True)
        with bar(len(spreads), "sweep", "spread") as spread_bar:
            def progress(spread, m):
                parts = ", ".join(f"{law} {c['rms_error_m']['stage2'] * 1e6:.2f} um"
                                  for law, c in m["controllers"].items())
                # through the bar, which clears itself from the terminal for the line
                spread_bar.write(f"  spread {spread:g} us: stage-2 RMS {parts}", file=sys.stdout)
                spread_bar.update()
            result = sweep(spreads, case=args.case, dist=args.dist, which=args.jitter, duration=duration, dt=args.dt,
                           seed=args.seed, jitter_seed=args.jitter_seed, rig=rig, progress=progress,
                           estimators=parse_estimator_option(args.estimator, control.LAWS) if args.estimator else None)
        atomic_write_text(out / "sweep.json", json.dumps(result, indent=2) + "\n")
        written = ["sweep.json"]
        if figure_formats:
            from maglev.outputs.figures import plot_sweep
            written += [Path(f).name for f in plot_sweep(out, result, figure_formats)]
        for law, r in result["controllers"].items():
            d = r["stage2_rms_doubling_spread_us"]
            print(f"{law}: stage-2 RMS doubles at a spread of {d:.0f} us" if d is not None else
                  f"{law}: stage-2 RMS does not double within the swept range (0..{spreads[-1]:g} us)")
        print(_wrote(out, written))
        return 0

    if args.baseline:
        args.daq = "none (baseline: empty loop body)"
    check_loop_args(args)
    duration = 10.0 if args.duration is None else args.duration
    rig = load_rig(args.rig)
    print(f"maglev jitter: {args.daq} at {args.rate:g} Hz for {duration:g} s ({args.wait})", file=sys.stderr,
          flush=True)
    result, s = measure(None if args.baseline else args.daq, rate=args.rate, duration=duration, wait=args.wait, overrun=args.overrun,
                        margin=args.spin_margin_us * 1e-6, rig=rig, seed=args.seed, rt=not args.no_rt,
                        priority=args.priority, cpu=args.cpu, estimator=estimator_arg(args.estimator, control.PROPOSED),
                        prefetch=args.prefetch_us * 1e-6)
    atomic_write_text(out / "jitter.json", json.dumps(result, indent=2) + "\n")
    written = ["jitter.json"]
    if figure_formats:
        from maglev.outputs.figures import plot_jitter
        written += [Path(f).name for f in plot_jitter(out, result, figure_formats)]
    pe = result["period_error_us"]
    cu = result["compute_us"]
    print(f"period error p50 {pe['p50']:.2f} p99 {pe['p99']:.2f} p99.9 {pe['p999']:.2f} max {pe['max']:.1f} us; "
          f"compute p99 {cu['p99']:.2f} us; misses {result['deadline_misses']}; CPU {result['cpu_fraction']:.0%}"
          + (f"; other processes kept {result['machine_load']['others_busy_cpus']:.2f} of "
             f"{result['machine_load']['cpus']} CPUs busy" if result["machine_load"] else ""))
    if s.error is not None:
        raise RuntimeError(f"the loop stopped after {result['samples']} periods: {s.error}") from s.error
    if s.interrupted:
        print("maglev jitter: interrupted; coil set to 0 V, partial results written", file=sys.stderr)
        return 130
    print(_wrote(out, written))
    return 0
