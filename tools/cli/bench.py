"""``maglev bench``: its arguments and its command (the figures are maglev.bench.core's)."""
from __future__ import annotations

import json
import math

from ..errors import UsageError
from ..options import duration_s


def add_arguments(p):
    p.add_argument("--out", metavar="FILE", help="write the JSON to this file as well")
    p.add_argument("--repeats", type=int, default=15, help="timed loops per figure (default 15)")
    p.add_argument("--no-link", action="store_true", help="skip the HIL link round trips")
    p.add_argument("--realtime-seconds", type=duration_s, default=10.0,
                   help="simulated seconds per run for experiment_realtime_factor, the median of five runs (default 10)")


def main(args):
    from ..bench.core import run_all
    from ..outputs.files import atomic_write_text, prepare_out_file

    if args.repeats < 3:
        raise UsageError("--repeats must be at least 3 (the figures are medians)")
    if args.out:
        prepare_out_file(args.out)   # refused now, not after minutes of benchmarks
    res = run_all(args.repeats, not args.no_link, args.realtime_seconds)
    text = json.dumps(res, indent=2)
    print(text)
    if args.out:
        atomic_write_text(args.out, text + "\n")
    r = res["step_ratio_vs_simple_pid"]["proposed"]
    rc = res["step_ratio_vs_simple_pid_clock"]["proposed"]
    print(f"proposed step {res['controller_step_us']['proposed']:.2f} us = {r:.2f}x simple-pid's "
          f"PID(x, dt) ({res['simple_pid_step_us']:.2f} us), {rc:.2f}x PID(x) "
          f"({res['simple_pid_clock_step_us']:.2f} us); experiment {res['experiment_realtime_factor']:.0f}x real time",
          flush=True)
    return 0 if math.isfinite(r) else 1
