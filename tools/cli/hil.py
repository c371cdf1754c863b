"""``maglev hil serve``: the emulated rig in its own process, over a serial or CAN link.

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

bench_link(duration_s) measures the command -> sample round trip of both links against spawned
lockstep emulators, and a raw pty echo round trip in the same run, with what each round trip costs
in CPU, wake-ups and bytes, and the COBS codecs per frame (``maglev bench`` calls it).
"""
from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time

from maglev.scope import stream as scope
from maglev.cli import UsageError, dt_s, positive_int, seed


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
    from maglev.realtime import soak

    p = sub.add_parser("soak", help="soak the realtime path: many runs against realtime emulators, as counts",
                       description=soak.__doc__.split("\n\n")[0])
    soak.add_arguments(p)


def _make_rig_factory(args):
    from maglev.hil.maglev import MaglevRig

    plant = sensor = None
    ai_channel = ao_channel = 0
    if args.rig:
        from maglev.config.rigfile import load_rig

        rig = load_rig(args.rig)
        plant, sensor = rig.plant, rig.sensor
        ai_channel, ao_channel = rig.daq.ai_channel, rig.daq.ao_channel
    if sensor is not None and sensor.ai_bits != 12:
        raise UsageError(f"--rig {args.rig}: [sensor] ai_bits = {sensor.ai_bits}, but the HIL links carry "
                         "12-bit codes (PCI-1711)")

    # Realtime integrates on a finer step: a conversion then sees the plant at most plant_dt old.
    # The RK4 step stays what the rig file asks of a period (dt / substeps) or finer.
    dt = args.plant_dt if args.mode == "realtime" else args.dt
    if args.mode == "realtime":
        import dataclasses
        from maglev.hil.maglev import PlantParams

        base = plant if plant is not None else PlantParams()
        plant = dataclasses.replace(base, substeps=max(1, round(base.substeps * dt / args.dt)))

    def make_rig(case: int):
        return MaglevRig(plant=plant, sensor=sensor, case=case, seed=args.seed, dt=dt,
                         ai_channel=ai_channel, ao_channel=ao_channel)

    return make_rig


def main(args) -> int:
    if args.hil_command == "soak":
        from maglev.realtime import soak
        return soak.main(args)
    from maglev.firmware.executive import realtime_setup
    from maglev.hil import emulator
    from maglev.hil.faults import Faults, parse_fault_spec
    from maglev.hil.links import open_link
    from maglev.hil.wire import DEFAULT_BAUD
    from maglev.hil.tap import UdpTap

    if not (1e-6 <= args.plant_dt <= args.dt):
        raise UsageError(f"--plant-dt {args.plant_dt}: must be in [1e-6, --dt] s")
    if args.baud is not None and (args.link != "serial" or args.port is None):
        raise UsageError("--baud: only for --link serial with --port (a pty and a CAN bus have no baud rate)")
    if not args.linger >= 0.0:
        raise UsageError(f"--linger {args.linger}: must be >= 0")
    try:
        spec = parse_fault_spec(args.fault)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    make_rig = _make_rig_factory(args)
    try:
        make_rig(args.case)
    except ValueError as exc:
        raise UsageError(f"rig: {exc}") from exc
    faults = Faults(spec, seed=args.seed)
    wake = emulator.install_signal_wakeup()
    try:
        link = open_link(args.link, args.port, faults, baud=args.baud or DEFAULT_BAUD)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    emu = None
    tap = UdpTap(args.tap.address) if args.tap is not None else None
    try:
        if args.mode == "realtime" and not args.no_rt:
            # Not pinned: a controller spinning on its own pinned CPU must not starve its emulator.
            realtime_setup(priority=70, cpu=None)
        emu = emulator.Emulator(make_rig, link, case=args.case, mode=args.mode,
                                watchdog_s=args.watchdog_periods * args.dt, faults=faults,
                                linger_s=args.linger, log=sys.stderr, tap=tap,
                                tap_every_s=1.0 / args.tap.rate_hz if tap is not None else 0.0)
        print(json.dumps({"daq": link.url}), flush=True)
        emu.run(wake_fd=wake)
    finally:
        link.close()
        if tap is not None:
            tap.close()
    return 1 if emu is not None and emu.counts["events_lost"] else 0


# ------------------------------------------------------------------------------------------ bench

_ECHO = r"""
import os, select, sys, tty
m, s = os.openpty()
tty.setraw(s)
print(os.ttyname(s), flush=True)
first = True
while True:
    select.select([m], [], [])
    try:
        data = os.read(m, 65536)
    except OSError:
        break
    if first:
        os.close(s)
        first = False
    os.write(m, data)
"""


def _percentiles(samples_ns) -> dict:
    xs = sorted(samples_ns)
    n = len(xs)

    def q(p):
        return xs[min(n - 1, int(round(p * (n - 1))))] / 1000.0

    return {"p50": round(q(0.50), 2), "p99": round(q(0.99), 2), "max": round(xs[-1] / 1000.0, 2), "n": n}


def _spawn_emulator(link: str):
    proc = subprocess.Popen([sys.executable, "-m", "maglev", "hil", "serve", "--link", link],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()
    try:
        return proc, json.loads(line)["daq"]
    except (ValueError, KeyError) as exc:
        proc.kill()
        raise RuntimeError(f"maglev hil serve --link {link} printed {line!r} instead of its URL") from exc


def _stop(proc) -> None:
    proc.terminate()
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()


class _RawPty:
    """A minimal Python echo process on a pty: the floor a link round trip is compared with."""

    FRAME = bytes(range(1, 14)) + b"\x00"  # the size of a Command frame

    def __init__(self):
        import serial

        self.proc = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
        self.ser = serial.Serial(self.proc.stdout.readline().strip(), timeout=0)
        self.fd = self.ser.fileno()
    def round_trip(self) -> None:
        fd, n = self.fd, len(self.FRAME)
        os.write(fd, self.FRAME)
        got = 0
        while got < n:
            if not select.select([fd], [], [], 1.0)[0]:
                raise TimeoutError("raw pty echo: no answer within 1 s")
            got += len(os.read(fd, 65536))

    def close(self) -> None:
        self.ser.close()
        _stop(self.proc)


def _time_dead_peer(procs, daqs) -> dict:
    """Kill each emulator and time the driver's next coil write until it raises: what the control
    loop sees of a dead peer (the tests count it in periods; this says how long it took here)."""
    from maglev import drivers

    out = {}
    for proc, (link, daq) in zip(procs, daqs.items()):
        proc.kill()
        proc.wait()
        t0 = time.perf_counter_ns()
        try:
            daq.write_ao(daq.coil_channel, 1.0)
        except drivers.DaqError as exc:
            out[link] = {"raised_after_us": round((time.perf_counter_ns() - t0) / 1000.0, 1),
                         "error": type(exc).__name__}
        else:
            out[link] = {"raised_after_us": None, "error": "none: the write after the kill succeeded"}
    return out


def _peer_usage(pid: int):
    """(user s, system s, voluntary context switches) of another process, from /proc (Linux); None elsewhere."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        with open(f"/proc/{pid}/status") as f:
            vcsw = next(int(line.split()[1]) for line in f if line.startswith("voluntary_ctxt_switches"))
    except (OSError, StopIteration, IndexError, ValueError):
        return None
    tick = os.sysconf("SC_CLK_TCK")
    return int(fields[11]) / tick, int(fields[12]) / tick, vcsw


def _own_usage():
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime, r.ru_stime, r.ru_nvcsw


def _bytes_per_round_trip(truth: bool) -> dict:
    """What one lockstep round trip puts on each wire, both directions, from the codecs themselves."""
    from maglev.hil import can_codec
    from maglev.hil import wire
    from maglev.hil.slcan import slcan_line

    sample = ((0, 1, 2048),)
    tr = (1.0, 0.015, 0.0, 0.0, 2.0, 0.0)
    serial = len(wire.encode_command(0, 0, 2048, 0)) + len(wire.encode_sample(0, 1, sample))
    enc = can_codec.CanEncoder()
    frames = enc.command(0, 2048, 0) + enc.sample(1, sample)
    if truth:
        serial += len(wire.encode_truth(0, 1, tr))
        frames += enc.truth(tr)
    return {"raw_pty": 2 * len(_RawPty.FRAME), "serial": serial,
            "can": sum(len(slcan_line(i, d)) for i, d in frames), "can_frames": len(frames)}


def bench_cobs(number: int = 20000) -> dict:
    """One frame's COBS encode and decode, us: maglev.hil.wire's pure-Python codec and the cobs package (when
    installed) on our Command, Sample and Truth frames; which one maglev.hil.wire uses."""
    import timeit
    import zlib

    from maglev.hil import wire

    try:
        from cobs import cobs
    except ImportError:
        cobs = None
    bodies = {"command": wire.encode_command(0, 0, 2048, 0), "sample": wire.encode_sample(0, 1, ((0, 1, 2048),)),
              "truth": wire.encode_truth(0, 1, (1.0, 0.015, 0.0, 0.0, 2.0, 0.0))}
    out = {"in_use": wire.COBS_IMPL}
    for name, frame in bodies.items():
        enc = frame[:-1]
        body = wire.cobs_decode_py(enc)
        assert zlib.crc32(body[:-4]) == int.from_bytes(body[-4:], "little")
        row = {"bytes": len(body)}
        codecs = [("ours", wire.cobs_encode_py, wire.cobs_decode_py)]
        if cobs is not None:
            codecs.append(("cobs_package", cobs.encode, cobs.decode))
        for key, e, d in codecs:
            row[key + "_encode"] = round(min(timeit.repeat(lambda: e(body), number=number, repeat=5)) / number * 1e6, 3)
            row[key + "_decode"] = round(min(timeit.repeat(lambda: d(enc), number=number, repeat=5)) / number * 1e6, 3)
        out[name] = row
    return out


def bench_link(duration_s: float = 3.0, truth: bool = False, block: int = 50, warmup: int = 200) -> dict:
    """Round trips in microseconds (p50, p99, max, n): a coil command -> the next sample, lockstep,
    through the hil-serial and hil-can drivers against spawned emulators, and a raw pty echo of a
    command-sized frame by a minimal Python process. The three are measured in the same run,
    interleaved in blocks of `block` round trips, so that they share the machine's load.

    Beside each: what a round trip costs, the why of the ratios: CPU per round trip of this process
    (the driver) and of the peer (emulator or echo), user and system, in us; their voluntary context
    switches per round trip (wake-ups); the bytes both ways (peer figures need Linux's /proc).

    truth=False (default) measures the control path alone; with truth=True the emulator also sends
    the truth after each sample (what `maglev experiment` uses), which the next round trip absorbs."""
    from maglev import drivers

    procs, daqs = [], {}
    raw = None
    try:
        for link in ("serial", "can"):
            proc, url = _spawn_emulator(link)
            procs.append(proc)
            daqs[link] = drivers.open_daq(url + f"?timeout=1.0&truth={int(truth)}")
        raw = _RawPty()
        steps = {"raw_pty": raw.round_trip}
        peers = {"raw_pty": raw.proc.pid}
        for (link, daq), proc in zip(daqs.items(), procs):
            coil, write = daq.coil_channel, daq.write_ao
            steps[link] = (lambda w, c: lambda: w(c, 1.0))(write, coil)
            peers[link] = proc.pid
        for step in steps.values():
            for _ in range(warmup):
                step()
        rtt = {k: [] for k in steps}
        usage = {k: [0.0] * 6 for k in steps}   # driver user, sys, wake-ups; peer user, sys, wake-ups
        clock = time.perf_counter_ns
        end = time.monotonic() + max(duration_s, 0.1)
        while time.monotonic() < end or min(len(v) for v in rtt.values()) < 100:
            for key, step in steps.items():
                out = rtt[key]
                own0, peer0 = _own_usage(), _peer_usage(peers[key])
                for _ in range(block):
                    t0 = clock()
                    step()
                    out.append(clock() - t0)
                own1, peer1 = _own_usage(), _peer_usage(peers[key])
                acc = usage[key]
                for i in range(3):
                    acc[i] += own1[i] - own0[i]
                    acc[3 + i] = None if peer0 is None or acc[3 + i] is None else acc[3 + i] + peer1[i] - peer0[i]
        dead = _time_dead_peer(procs, daqs)
    finally:
        for daq in daqs.values():
            daq.close()
        if raw is not None:
            raw.close()
        for proc in procs:
            _stop(proc)
    res = {}
    sizes = _bytes_per_round_trip(truth)
    for k, v in rtt.items():
        n, acc = len(v), usage[k]
        res[k] = _percentiles(v)
        res[k]["cpu_us_per_rt"] = {"driver_user": round(acc[0] / n * 1e6, 1), "driver_sys": round(acc[1] / n * 1e6, 1),
                                   "peer_user": None if acc[3] is None else round(acc[3] / n * 1e6, 1),
                                   "peer_sys": None if acc[4] is None else round(acc[4] / n * 1e6, 1)}
        res[k]["wakeups_per_rt"] = {"driver": round(acc[2] / n, 2), "peer": None if acc[5] is None else round(acc[5] / n, 2)}
        res[k]["bytes_per_rt"] = sizes[k]
    res["can"]["frames_per_rt"] = sizes["can_frames"]
    res["emulator_killed"] = dead
    res["serial_p99_over_raw_pty_p99"] = round(res["serial"]["p99"] / res["raw_pty"]["p99"], 3)
    res["can_p99_over_raw_pty_p99"] = round(res["can"]["p99"] / res["raw_pty"]["p99"], 3)
    res["can_p99_over_serial_p99"] = round(res["can"]["p99"] / res["serial"]["p99"], 3)
    res["truth"] = truth
    res["cobs_us"] = bench_cobs()
    return res
