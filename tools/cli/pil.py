"""``maglev pil``: processor-in-the-loop, its arguments and its command (maglev.pil has the design).

    maglev pil --case 1 --controller proposed --duration 5 --out out/pil              # the stand-in
    maglev pil --port /dev/ttyACM0 --target rp2 --controller proposed --out out/pil   # a board
    maglev pil --bench                                                                # on-target cost
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import UsageError
from ..firmware import control
from ..options import dt_s, duration_s, positive_int, seed


def add_arguments(p):
    p.add_argument("--case", type=int, choices=(1, 2), default=1, help="1: eqs (42)/(43); 2: eqs (44)/(45)")
    p.add_argument("--controller", default="proposed", choices=control.LAWS + ("all",),
                   help="the law the target runs (default proposed; all: one run each, --bench only)")
    p.add_argument("--duration", type=duration_s, default=5.0, help="seconds (default 5)")
    p.add_argument("--dt", type=dt_s, default=1e-3, help="control period, s (default 0.001)")
    p.add_argument("--seed", type=seed, default=0, help="sensor-noise seed (default 0)")
    p.add_argument("--rig", help="rig TOML file or bundled rig name (tools/rigs/)")
    p.add_argument("--gains", help="TOML file with [proposed] / [nftsmc1] / [nftsmc2] tables overriding Table 2")
    p.add_argument("--port", metavar="PORT", help="a board's serial port (default: the WebAssembly stand-in)")
    p.add_argument("--target", choices=("rp2", "stm32", "esp32"), help="with --port: the board's port, for its bundle")
    p.add_argument("--no-upload", action="store_true",
                   help="with --port: the board already runs this run's bundle (maglev firmware bundle + mpremote)")
    p.add_argument("--baudrate", type=positive_int, default=1_000_000, help="with --port: its baud rate")
    p.add_argument("--bench", action="store_true",
                   help="measure the target's us and heap per period under the stand-in; print JSON")
    p.add_argument("--periods", type=positive_int, default=1000, help="--bench: periods measured (default 1000)")
    p.add_argument("--format", choices=("png", "svg", "pdf"), default="png", help="figure format (default png)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--out", help="output folder (a run); a JSON file (--bench, optional)")


def _rig_and_gains(args):
    from ..config.gains import load_gains
    from ..config.rigfile import load_rig
    from ..firmware.params import TABLE2

    rig = load_rig(args.rig)
    gains = load_gains(args.gains)
    return rig, dict(TABLE2) if gains is None else gains


def main(args) -> int:
    if args.port is None and (args.target or args.no_upload):
        raise UsageError("--target and --no-upload go with --port (a board)")
    if args.port is not None and args.target is None and not args.no_upload:
        raise UsageError("--port needs --target rp2|stm32|esp32 (the board's MicroPython port, for its bundle)")
    if args.bench:
        if args.port is not None:
            raise UsageError("--bench runs on the stand-in; it takes no --port")
        return bench_main(args)
    if args.controller == "all":
        raise UsageError("--controller all is for --bench; a run takes one of " + ", ".join(control.LAWS))
    if args.out is None:
        raise UsageError("--out: an output folder is needed")
    from ..firmware.target import DONE
    from ..outputs.files import REMOVE, prepare_out_dir
    from ..pil.run import periods_of, pil_experiment

    rig, gains = _rig_and_gains(args)
    periods_of(args.duration, args.dt)      # refused before the output folder is touched
    prepare_out_dir(args.out, replace=REMOVE, who="maglev pil")
    law = args.controller
    print(f"maglev pil: case {args.case}, {law}, {args.duration:g} s", flush=True)
    metrics, periods, wall = pil_experiment(
        law, case=args.case, duration=args.duration, dt=args.dt, seed=args.seed, rig=rig, rig_arg=args.rig,
        gains=gains, out=args.out, port=args.port, target=args.target, upload_bundle=not args.no_upload,
        baudrate=args.baudrate, figures=not args.no_figures, fmt=args.format)
    report = metrics["pil"]["report"]
    if report["status"] != DONE:
        print(f"maglev pil: {law} stopped on the target: {report['message']}; outputs in {args.out}",
              file=sys.stderr)
        return 1
    heap = report["heap_live_start"], report["heap_live_end"]
    heap_text = (f"; target heap live {heap[0]} -> {heap[1]} B over periods 1000-1999" if None not in heap else "")
    print(f"wrote {Path(args.out) / 'metrics.json'} ({periods} periods on the {metrics['pil']['target']} in "
          f"{wall:.1f} s{heap_text})")
    return 0


def bench_main(args) -> int:
    from ..outputs.files import atomic_write_text, prepare_out_file
    from ..pil.bench import bench

    if args.out is not None:
        prepare_out_file(args.out)
    rig, gains = _rig_and_gains(args)
    laws = control.LAWS if args.controller == "all" else (args.controller,)
    res = bench(laws, case=args.case, seed=args.seed, dt=args.dt, periods=args.periods, rig=rig, gains=gains)
    text = json.dumps(res, indent=2)
    print(text)
    if args.out is not None:
        atomic_write_text(args.out, text + "\n")
    return 0
