"""``maglev scope``: its arguments and its command, and the stream options ``maglev run`` takes.

    maglev run --daq hil-serial:/dev/pts/N --scope --out runs/1     # the run, with the scope window beside it
    maglev run --daq hil-serial:/dev/pts/N --tap --out runs/1       # the stream only (PlotJuggler, maglev scope)
    maglev scope                                                    # attach to a run's stream (port 9870)
    maglev hil serve --link serial --mode realtime --tap            # the emulator's truth stream (port 9871) ...
    maglev scope --hil                                              # ... and its scope
    maglev scope --offscreen --duration 30 --screenshot scope.png   # draw without a display
    maglev scope --bench                                            # frames/s of the drawing loop

The stream, the tap, the view and the viewer process are maglev.scope's (its docstring has the design).
"""
from __future__ import annotations

import argparse
import json
import math

from ..errors import UsageError
from ..scope.stream import HIL_PORT, RATE_HZ, RUN_PORT, Target, port_number, tap_url
from ..scope.view import FPS, WINDOW_S


def add_run_arguments(p):
    """The options ``maglev run`` takes for its live stream."""
    p.add_argument("--scope", action="store_true",
                   help="show the live scope beside the run (a matplotlib window: h and h_r, e, u, Delta_hat, "
                        "Delta*, period error); it closes when the run ends")
    p.add_argument("--scope-port", type=port_number, metavar="P",
                   help=f"--scope: the loopback UDP port between the run and its window (default {RUN_PORT})")
    p.add_argument("--tap", nargs="?", const=tap_url(f"udp://127.0.0.1:{RUN_PORT}"), type=tap_url, metavar="URL",
                   help=f"publish the live stream without a window, to udp://HOST:PORT[?rate=HZ] (default "
                        f"udp://127.0.0.1:{RUN_PORT}, {RATE_HZ:g} datagrams/s): for PlotJuggler's UDP server "
                        "or `maglev scope`")


def run_target(args):
    """The tap of ``maglev run`` from --scope, --scope-port and --tap (None: no stream)."""
    if args.scope and args.tap is not None:
        raise UsageError("--scope and --tap: give one (--scope publishes to 127.0.0.1:--scope-port and shows it; "
                         "--tap publishes without a window)")
    if args.scope_port is not None and not args.scope:
        raise UsageError(f"--scope-port {args.scope_port}: only with --scope (--tap takes the address in its URL)")
    if args.scope:
        return Target("127.0.0.1", args.scope_port or RUN_PORT)
    return args.tap


def add_arguments(p):
    p.add_argument("--port", type=port_number,
                   help=f"the UDP port on 127.0.0.1 to listen on (default {RUN_PORT}, or {HIL_PORT} with --hil)")
    p.add_argument("--hil", action="store_true",
                   help="show the emulator's truth stream (maglev hil serve --tap): h, u applied, Delta true")
    p.add_argument("--window", type=_positive("seconds", 3600), default=WINDOW_S, metavar="S",
                   help=f"rolling window, seconds of stream time (default {WINDOW_S:g})")
    p.add_argument("--fps", type=_positive("frames per second", 200), default=FPS,
                   help=f"frames per second (default {FPS:g})")
    p.add_argument("--offscreen", action="store_true", help="draw without a window (Agg): no display needed")
    p.add_argument("--duration", type=_positive("seconds", 1e6), metavar="S", help="stop after S s (default: until "
                   "the window is closed, Ctrl-C or SIGTERM)")
    p.add_argument("--screenshot", metavar="FILE.png", help="write the last frame as a PNG when it stops")
    p.add_argument("--bench", action="store_true",
                   help="measure the drawing loop's frames/s off-screen on a synthetic stream; JSON on stdout")
    p.add_argument("--frames", type=_positive("frames", 1e6, integer=True), default=300,
                   help="--bench: frames to draw (default 300)")


def _positive(what, hi, integer=False):
    def parse(text):
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and 0 < v <= hi):
            raise argparse.ArgumentTypeError(f"must be a positive number of {what}, at most {hi:g}, got {text!r}")
        return v
    return parse


def main(args) -> int:
    kind = "hil" if args.hil else "run"
    if args.bench:
        from ..scope.bench import bench

        print(json.dumps(bench(kind, frames=args.frames, fps=args.fps, window_s=args.window), indent=2))
        return 0
    if args.screenshot:
        from ..outputs.files import prepare_out_file
        prepare_out_file(args.screenshot, option="--screenshot")
    from ..scope.viewer import show

    return show(kind, args.port, args.window, args.fps, offscreen=args.offscreen, duration=args.duration,
                screenshot=args.screenshot)
