"""The HIL links' round trip, measured: ``bench_link(duration_s)`` times the command -> sample round
trip of both links against spawned lockstep emulators, and a raw pty echo round trip in the same run,
with what each round trip costs in CPU, wake-ups and bytes, and the COBS codecs per frame
(``maglev bench`` calls it).
"""
from __future__ import annotations

import os
import select
import subprocess
import sys
import time

from maglev.realtime.emulator_process import EmulatorProcess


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
        self.proc.kill()          # an echo loop: nothing of it to flush or log
        self.proc.wait()
        self.proc.stdout.close()


def _time_dead_peer(emus, daqs) -> dict:
    """Kill each emulator and time the driver's next coil write until it raises: what the control
    loop sees of a dead peer (the tests count it in periods; this says how long it took here)."""
    from maglev import drivers

    out = {}
    for emu, (link, daq) in zip(emus, daqs.items()):
        emu.proc.kill()
        emu.proc.wait()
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

    emus, daqs = [], {}
    raw = None
    try:
        for link in ("serial", "can"):
            emus.append(EmulatorProcess(["--link", link], stderr=subprocess.DEVNULL))
            daqs[link] = drivers.open_daq(emus[-1].url + f"?timeout=1.0&truth={int(truth)}")
        raw = _RawPty()
        steps = {"raw_pty": raw.round_trip}
        peers = {"raw_pty": raw.proc.pid}
        for (link, daq), emu in zip(daqs.items(), emus):
            coil, write = daq.coil_channel, daq.write_ao
            steps[link] = (lambda w, c: lambda: w(c, 1.0))(write, coil)
            peers[link] = emu.proc.pid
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
        dead = _time_dead_peer(emus, daqs)
    finally:
        for daq in daqs.values():
            daq.close()
        if raw is not None:
            raw.close()
        for emu in emus:
            emu.stop()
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
