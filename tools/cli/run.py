"""``maglev run``: its arguments and its command. The loop, its outputs and its progress line are
maglev.realtime.session (see there for what a run writes and how it ends).

The loop options (``add_loop_arguments``, ``check_loop_args``, ``estimator_arg``) are shared with
``maglev jitter``.
"""
from __future__ import annotations

import math
import sys

from maglev.firmware import control
from maglev.firmware.executive import CATCHUP, SKIP, SLEEP, SPIN
from maglev.firmware.period import NCOL
from maglev.scope.viewer import Viewer
from .scope import add_run_arguments, run_target
from ..config.gains import load_gains
from ..config.rigfile import load_rig
from ..errors import UsageError, refused_before_run
from ..experiment.estimators import parse_estimator_option
from ..options import daq_url, seed
from ..outputs.files import REFUSE, chosen_formats, deferred_interrupt, format_option, prepare_out_dir
from ..realtime.session import Progress, Session, write_run_outputs


def add_loop_arguments(p, wait_default, daq_group=None):
    """Options shared by ``maglev run`` and ``maglev jitter``; ``daq_group``: a required mutually
    exclusive group to put --daq in (jitter: --daq, --baseline or --sweep), else --daq is required."""
    (daq_group or p).add_argument("--daq", required=daq_group is None, type=daq_url, metavar="URL",
                                  help="DAQ URL, e.g. sim://maglev, hil-serial:/dev/pts/5, comedi:/dev/comedi0")
    p.add_argument("--rate", type=float, default=1000.0, help="loop rate, Hz (default 1000)")
    p.add_argument("--wait", choices=(SLEEP, SPIN), default=wait_default,
                   help=f"sleep: sleep to each deadline (little CPU, wake-up latency); spin: sleep to "
                        f"deadline - margin, then busy-wait (about margin/period of a core). Default {wait_default}")
    p.add_argument("--spin-margin-us", type=float, default=200.0, metavar="US",
                   help="spin: how long before the deadline the sleep ends (default 200)")
    p.add_argument("--prefetch-us", type=float, default=500.0, metavar="US",
                   help="against a realtime emulator: start each period's sensor conversion this long before "
                        "its deadline, so the link's round trip overlaps the wait (default 500; 0: at the deadline)")
    p.add_argument("--overrun", choices=(SKIP, CATCHUP), default=SKIP,
                   help="skip (default): drop slots already a period late, keep the grid; catchup: run them back to back")
    p.add_argument("--rig", help="rig TOML file or bundled rig name (tools/rigs/)")
    p.add_argument("--estimator", metavar="SPEC",
                   help="velocity estimator (svf:HZ, fo:MS ms, levant:L); default the controller's own, chosen "
                        "by `maglev estimators scan`")
    p.add_argument("--seed", type=seed, default=0, help="sensor-noise seed of an emulated rig (sim://; default 0)")
    p.add_argument("--priority", type=int, default=80, help="SCHED_FIFO priority to ask for (default 80)")
    p.add_argument("--cpu", type=int, default=-1, help="CPU to pin the loop to (default -1: the last allowed one)")
    p.add_argument("--no-rt", action="store_true", help="skip the real-time set-up (SCHED_FIFO, mlockall, ...)")
    p.add_argument("--out", required=True, help="output folder")


def add_arguments(p):
    add_loop_arguments(p, SLEEP)
    p.add_argument("--controller", default=control.PROPOSED, choices=control.LAWS, help="default proposed")
    p.add_argument("--case", type=int, choices=(1, 2), default=1, help="reference (43) or (45); sim:// also its disturbance")
    p.add_argument("--duration", type=run_seconds, help="seconds to run, any length: the log streams (default: until Ctrl-C)")
    p.add_argument("--gains", help="TOML file with [proposed] / [nftsmc1] / [nftsmc2] tables overriding Table 2")
    p.add_argument("--format", type=format_option(), metavar="FMT[,FMT]",
                   help="png, svg, pdf (figures) and mat (run.mat), comma-separated (default png)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--force", action="store_true", help="replace the outputs an earlier run left in --out")
    add_run_arguments(p)


def run_seconds(text):
    """--duration of a run: any positive finite number of seconds (memory does not depend on it)."""
    import argparse

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return v


def estimator_arg(text, law):
    """--estimator of one controller's loop: its spec, or None for the controller's own."""
    return None if text is None else parse_estimator_option(text, (law,))[law]


def check_loop_args(args):
    if not (math.isfinite(args.rate) and 0.0 < args.rate <= 100e3):
        raise UsageError(f"--rate {args.rate}: must be a rate in Hz, 0 < rate <= 100000")
    lead = args.prefetch_us * 1e-6
    if not (math.isfinite(lead) and 0.0 <= lead < 1.0 / args.rate):
        raise UsageError(f"--prefetch-us {args.prefetch_us}: must be >= 0 and below the period ({1e6 / args.rate:g} us)")
    margin = args.spin_margin_us * 1e-6
    if not (math.isfinite(margin) and 0.0 <= margin < 1.0 / args.rate):
        raise UsageError(f"--spin-margin-us {args.spin_margin_us}: must be >= 0 and below the period "
                         f"({1e6 / args.rate:g} us)")
    if getattr(args, "duration", None) is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration {args.duration}: must be a positive number of seconds")


def main(args):
    check_loop_args(args)
    figure_formats, mat = chosen_formats(args.format, args.no_figures)
    if mat and args.duration:
        from maglev.outputs.matfile import check_fits
        check_fits(int(round(args.duration * args.rate)), NCOL, f"--duration {args.duration:g} s at {args.rate:g} Hz")
    gains = load_gains(args.gains)
    rig = load_rig(args.rig)
    estimator = estimator_arg(args.estimator, args.controller)
    tap = run_target(args)
    out = prepare_out_dir(args.out, force=args.force, replace=REFUSE, who="maglev run")
    # The window first, before the rig is opened: it is up when the first period runs, and a missing
    # display is refused before anything starts.
    viewer = Viewer(tap.port) if args.scope else None
    try:
        with refused_before_run():
            s = Session(args.daq, law=args.controller, case=args.case, rate=args.rate, wait=args.wait,
                        overrun=args.overrun, margin=args.spin_margin_us * 1e-6, rig=rig, seed=args.seed,
                        duration=args.duration, gains=gains[args.controller], log_path=out / f"{args.controller}.csv",
                        progress=Progress(), estimator=estimator, prefetch=args.prefetch_us * 1e-6, tap=tap)
        until = f"for {args.duration:g} s" if args.duration else "until Ctrl-C"
        print(f"maglev run: {args.controller} on {args.daq} at {args.rate:g} Hz ({args.wait}, {args.overrun}) "
              f"{until}" + (f"; live stream to {tap.url}" if tap is not None else ""), file=sys.stderr, flush=True)
        s.run(rt=not args.no_rt, priority=args.priority, cpu=args.cpu)
    finally:
        if viewer is not None:
            viewer.stop()
    try:
        with deferred_interrupt(who="maglev run"):
            metrics = write_run_outputs(out, s, args.case, figures=bool(figure_formats), gains=gains,
                                        fmt=figure_formats, mat=mat)
    except OSError as exc:
        if s.error is None:
            raise
        # The run's own fault (a full disk stopped the log) comes first; that the summaries could not
        # be written either follows from it.
        raise RunFailed(f"{s.error}; coil set to 0 V; {exc}") from None
    from maglev.experiment.core import stage2_note
    note = metrics and stage2_note(metrics)
    if note:
        print(f"maglev run: {note}", file=sys.stderr)
    st = s.exe.stats
    rows = s.log_stats["rows_written"]
    lost = s.log_stats["rows_lost"]
    if s.error is not None:
        raise RunFailed(f"{s.error}; coil set to 0 V, {rows} periods written to {out}")
    if lost:
        raise RunFailed(f"the log writer fell behind and {lost} rows were lost (the rest, {rows} periods, "
                        f"are in {out})")
    if s.interrupted:
        print(f"maglev run: interrupted at t = {rows * s.dt:.3f} s; coil set to 0 V, {rows} periods "
              f"({st.misses} deadline misses) written to {out}", file=sys.stderr)
        return 130
    print(f"maglev run: {rows} periods, {st.misses} deadline misses; wrote {out}", file=sys.stderr)
    return 0


class RunFailed(RuntimeError):
    """The run ended on a fault; its outputs are written. One line, exit status 1."""
