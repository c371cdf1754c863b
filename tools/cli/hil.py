"""``maglev hil``: its arguments and commands. ``serve`` runs the emulated rig (maglev.realtime.hilserve),
``soak`` the real-time path's soak (maglev.realtime.soak).

    maglev hil serve --link serial                 # a pty pair; prints {"daq": "hil-serial:/dev/pts/N"}
    maglev hil serve --link can                    # a pty speaking slcan; {"daq": "hil-can:slcan:/dev/pts/N"}
    maglev hil serve --link can --port socketcan:vcan0
    maglev hil serve --link can --port 'udp_multicast:239.74.163.2?port=43113'   # no kernel module
    maglev hil serve --link serial --port /dev/ttyUSB0 --baud 115200
    maglev hil serve --link serial --mode realtime --fault drop=0.01,delay_ms=2,corrupt=0.01,freeze=5

The first stdout line is the JSON object naming the URL to open; events (resets, watchdog, coil 0 V,
peer gone, exit counters) follow on stderr as JSON lines. Exit status 0 after SIGINT/SIGTERM or when
the peer has gone; 1 if some of its event lines could not be written (a full disk: it kept serving
and counted them, ``events_lost`` in its exit event).
"""
from __future__ import annotations

import json
from pathlib import Path

from maglev.scope import stream as scope
from ..errors import UsageError
from ..options import dt_s, positive_int, seed
from ..realtime import soak


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="hil_command", metavar="ACTION")
    sub.required = True
    p = sub.add_parser("serve", help="serve the emulated rig over a serial or CAN link",
                       description="Serve the emulated maglev rig over a serial or CAN link. The first stdout "
                                   "line is {\"daq\": URL}; events go to stderr as JSON lines.")
    p.add_argument("--link", choices=("serial", "can"), required=True, help="serial (framed, COBS+CRC-32) or CAN")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: one period per coil command (default); realtime: the wall clock drives the plant")
    p.add_argument("--case", type=int, choices=(0, 1, 2), default=1, help="disturbance case (default 1)")
    p.add_argument("--rig", metavar="FILE",
                   help="rig TOML or bundled rig name: its [plant], [sensor] and [daq] channels")
    p.add_argument("--seed", type=seed, default=0, help="sensor noise seed (faults use their own stream of it)")
    p.add_argument("--dt", type=dt_s, default=1e-3, help="control period, s (default 0.001)")
    p.add_argument("--watchdog-periods", type=positive_int, default=100, metavar="N",
                   help="coil to 0 V after N control periods (of --dt) of wall time without a valid command on "
                        "the coil channel (default 100)")
    p.add_argument("--fault", metavar="SPEC", help="e.g. drop=0.1,delay_ms=2,corrupt=0.01,freeze=5.0")
    p.add_argument("--port", metavar="P",
                   help="serial: a pyserial port or URL instead of a new pty; can: <python-can interface>:<channel>, "
                        "e.g. socketcan:vcan0, or udp_multicast:<group>[?port=N] between processes without a "
                        "kernel module")
    p.add_argument("--plant-dt", type=float, default=1e-4, metavar="S",
                   help="realtime: the plant's integration step on the wall clock, s; a conversion sees the "
                        "plant at most this old (default 0.0001)")
    p.add_argument("--baud", type=positive_int, default=None, metavar="N",
                   help="serial --port: its bit rate, the same as the driver URL's baud=N (default 1000000; "
                        "a pty has none)")
    p.add_argument("--no-rt", action="store_true",
                   help="realtime: skip the best-effort SCHED_FIFO (priority 70) and mlockall of the emulator")
    p.add_argument("--linger", type=float, default=2.0, metavar="S",
                   help="after the peer closes the port, wait this long for a new one before exiting (default 2)")
    p.add_argument("--tap", nargs="?", const=scope.tap_url(f"udp://127.0.0.1:{scope.HIL_PORT}"),
                   type=scope.tap_url, metavar="URL",
                   help=f"publish the plant's truth (h, u applied, Delta true) as JSON datagrams to udp://HOST:PORT"
                        f"[?rate=HZ] (default udp://127.0.0.1:{scope.HIL_PORT}, {scope.RATE_HZ:g}/s of wall time): "
                        "for `maglev scope --hil` or PlotJuggler")
    _add_soak(sub)


def _add_soak(sub) -> None:
    p = sub.add_parser("soak", help="soak the realtime path: many runs against realtime emulators, as counts",
                       description=soak.__doc__.split("\n\n")[0])
    p.add_argument("--links", default="serial,can", help="comma-separated: serial, can (default both)")
    p.add_argument("--runs", type=int, default=10, help="runs per link (default 10)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    p.add_argument("--controller", default="proposed", choices=("proposed", "nftsmc1", "nftsmc2"))
    p.add_argument("--hogs", type=int, default=0, help="busy-loop processes running throughout (default 0)")
    p.add_argument("--no-sim", action="store_true", help="skip the interleaved sim:// runs")
    p.add_argument("--prefetch-us", type=float, default=500.0, help="maglev run's --prefetch-us (default 500)")
    p.add_argument("--no-reader", action="store_true", help="measure an emulator nobody reads instead")
    p.add_argument("--idle", type=float, default=10.0, help="--no-reader: seconds without a reader (default 10)")
    p.add_argument("--watchdog-periods", type=int, default=100, help="the emulator's watchdog (default 100 ms)")
    p.add_argument("--out", required=True, help="output folder")


def main(args) -> int:
    if args.hil_command == "soak":
        return _soak(args)
    from maglev.realtime.hilserve import serve

    return serve(args.link, mode=args.mode, case=args.case, rig=args.rig, seed=args.seed, dt=args.dt,
                 watchdog_periods=args.watchdog_periods, fault=args.fault, port=args.port, plant_dt=args.plant_dt,
                 baud=args.baud, rt=not args.no_rt, linger_s=args.linger, tap=args.tap)


def _soak(args) -> int:
    links = [x for x in args.links.split(",") if x]
    if not links or any(x not in ("serial", "can") for x in links):
        raise UsageError(f"--links {args.links!r}: comma-separated serial and/or can")
    if args.runs < 1 or not (0 < args.duration <= 3600) or args.hogs < 0 or not (0 < args.idle <= 600):
        raise UsageError("--runs >= 1, 0 < --duration <= 3600, --hogs >= 0 and 0 < --idle <= 600")
    out = Path(args.out)
    if args.no_reader:
        res = soak.no_reader(out, args.idle, args.watchdog_periods)
        (out / "soak.json").write_text(json.dumps(res, indent=2) + "\n")
        print(json.dumps(res, indent=2))
        return 0 if res["watchdog_silent_s"] is not None and res["emulator_rc"] == 0 else 1
    print(f"maglev hil soak: {args.runs} x {args.duration:g} s per link ({', '.join(links)}"
          f"{', sim' if not args.no_sim else ''}), {args.hogs} CPU hog(s)", flush=True)
    res = soak.soak(links, args.runs, args.duration, args.controller, out, args.hogs, not args.no_sim,
                    args.watchdog_periods, progress=lambda s: print(s, flush=True), prefetch_us=args.prefetch_us)
    (out / "soak.json").write_text(json.dumps(res, indent=2) + "\n")
    for link, s in res["summary"].items():
        r1 = [x for x in s["stage1_rms_over_lockstep"] if x is not None]
        r2 = [x for x in s["stage2_rms_over_lockstep"] if x is not None]
        print(f"{link}: {s['completed']}/{s['runs']} completed; deadline misses median {s['deadline_misses_median']}"
              f" (per run {s['deadline_misses']})"
              + (f", {s['misses_median_over_sim_median']:.2f}x sim://'s" if "misses_median_over_sim_median" in s else "")
              + (f"; RMS / lockstep: stage 1 {min(r1):.2f}-{max(r1):.2f}, stage 2 {min(r2):.2f}-{max(r2):.2f}"
                 if r1 and r2 else ""))
    return 0
