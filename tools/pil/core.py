"""``maglev pil``: processor-in-the-loop. The firmware, on MicroPython, closes the loop against the
emulated rig over a serial link; the PC relays and records.

    maglev pil --case 1 --controller proposed --duration 5 --out out/pil              # the stand-in
    maglev pil --port /dev/ttyACM0 --target rp2 --controller proposed --out out/pil   # a board
    maglev pil --bench                                                                # on-target cost

    maglev hil serve --link serial --mode lockstep   <-pty->   relay (this process)   <-tty->   target
                                                               Truth kept             LOG, REPORT kept

The target (firmware_py/target.py, from the bundle of ``maglev firmware bundle``) runs on the
WebAssembly stand-in (tools/standin/standin.mjs under Node, its link bridged to a pty this process
makes) or on a board at ``--port`` (uploaded with mpremote, the link on its USB serial port). The
relay passes the wire protocol through unchanged both ways and takes out what is its own: the
emulator's Truth of each period (the target has no use for it) and the target's LOG row of each
period and final REPORT (the emulator has none). Each LOG row joined with the Truth of its period is
the experiment's log row (maglev.firmware.period.LOG_COLUMNS); metrics.json, the CSV and the figures are
written by maglev.experiment.core's own functions. In lockstep nothing depends on timing, so the run is bit
for bit ``MAGLEV_LIBM=portable maglev experiment`` (the portable libm is what MicroPython runs).

``--bench`` measures the target's cost under the stand-in: the bundle runs a recorded emulator stream
(the whole period: link bytes in, ControlPeriod, command and LOG out) and reports microseconds and
MicroPython's gc.mem_alloc() over 1000 periods; CPython counts the bytecodes of the same periods for
the Cortex-M4 estimate (docs/pil.md).
"""
from __future__ import annotations

import json
import os
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import tty
import zlib
from pathlib import Path

import numpy as np

from maglev.firmware import control
from maglev.firmware import framing
from maglev.firmware.period import LOG_COLUMNS
from maglev.firmware.target import DONE, LOG_PAYLOAD, REPORT_HEAD, NO_HEAP
from maglev.hil import wire
from maglev.errors import UsageError
from maglev.options import dt_s, duration_s, positive_int, seed

STANDIN = Path(__file__).resolve().parent / "standin"
RUNTIME_PACKAGE = "@micropython/micropython-webassembly-pyscript"
RUNTIME_VERSION = "1.27.0"
IDLE_S = 10.0          # the target silent this long (no byte) ends the run
# The emulator's watchdog, in wall seconds. In lockstep the plant does not move between commands, so
# the 0.1 s default protects nothing here; it would only trip on a slow target (a board's period takes
# milliseconds) or a stalled PC, and end a run that is still bit for bit the experiment.
WATCHDOG_S = 5.0
BOOT_S = 10.0          # a board's port back after its reset
BENCH_WARM = 1000      # periods before the measured ones: every first-use allocation is behind them
NODE_HINT = "Node.js >= 18 and npm (Debian: apt-get install nodejs npm; or give --port for a board)"
# Cortex-M4 estimate: MicroPython cycles per bytecode for this code, a range (docs/pil.md says why).
M4_HZ = 168e6
M4_CYCLES_PER_BYTECODE = (40, 100)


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


# ------------------------------------------------------------------------------ the stand-in's runtime

def runtime_dir() -> Path:
    """Where the stand-in's npm runtime lives: $MAGLEV_MICROPYTHON_RUNTIME, else a cache folder."""
    given = os.environ.get("MAGLEV_MICROPYTHON_RUNTIME")
    if given:
        return Path(given)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "maglev-ftdo" / f"micropython-webassembly-{RUNTIME_VERSION}"


def ensure_runtime() -> tuple[str, Path]:
    """node, and a runtime folder with the npm package installed from tools/standin/package-lock.json
    (npm ci, once)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        raise UsageError(f"the board stand-in needs {NODE_HINT}")
    rt = runtime_dir()
    if not (rt / "node_modules" / RUNTIME_PACKAGE / "micropython.mjs").is_file():
        try:
            rt.mkdir(parents=True, exist_ok=True)
            for name in ("package.json", "package-lock.json"):
                shutil.copyfile(STANDIN / name, rt / name)
        except OSError as exc:
            raise UsageError(f"cannot prepare the stand-in's runtime folder {rt}: {exc.strerror or exc} "
                             "(set MAGLEV_MICROPYTHON_RUNTIME to a writable folder)") from None
        print(f"maglev pil: installing the MicroPython WebAssembly runtime {RUNTIME_VERSION} from npm into {rt} "
              "(once)", file=sys.stderr, flush=True)
        r = subprocess.run([npm, "ci", "--no-audit", "--no-fund", "--loglevel=error"], cwd=rt, capture_output=True,
                           text=True, timeout=600)
        if r.returncode != 0:
            raise RuntimeError(f"npm ci in {rt} failed: {r.stderr.strip()[-500:]}")
    return node, rt


def standin_command(node, rt, bundle, tty_path=None, code=()) -> list[str]:
    """The stand-in running the bundle's main.py on a tty, or each of ``code`` as a top-level call."""
    cmd = [node, str(STANDIN / "standin.mjs"), "--runtime", str(rt), "--bundle", str(bundle)]
    if tty_path is not None:
        cmd += ["--tty", tty_path]
    for c in code:
        cmd += ["--exec", c]
    return cmd


def bench_code(law, case, seed, warm, n, path="/replay.bin") -> tuple[str, ...]:
    """The stand-in's top-level calls of maglev.firmware.target.Bench (why several: its docstring)."""
    from maglev.pil.bundle import CONFIG

    return (f"import {CONFIG}\nfrom firmware_py import target\n"
            f"b = target.Bench({CONFIG}, {law!r}, {path!r}, {case}, {seed}, {warm})",
            "b.mark()", f"b.measure({n})", "b.mark()", "print(b.line())")


def parse_bench(stdout: str) -> dict:
    """The BENCH line of the stand-in's output as numbers."""
    line = next((x for x in stdout.splitlines() if x.startswith("BENCH ")), None)
    if line is None:
        raise RuntimeError(f"the stand-in printed no BENCH line: {stdout[-300:]!r}")
    _, law, n, live0, live1, alloc, us = line.split(" ")
    return {"law": law, "periods": int(n), "heap_live_before_b": int(live0), "heap_live_after_b": int(live1),
            "allocated_b": int(alloc), "us": int(us)}


# ------------------------------------------------------------------------------------------ the relay

def _body(enc: bytes):
    """The CRC-checked body of one frame (no 0x00), or None."""
    try:
        body = wire.cobs_decode(enc)
    except ValueError:
        return None
    if len(body) < wire.MIN_FRAME or zlib.crc32(body[:-4]) != struct.unpack_from("<I", body, len(body) - 4)[0]:
        return None
    return body[:-4]


class Relay:
    """Between the emulator's pty and the target's tty: frames pass unchanged, Truth (from the
    emulator) and LOG, REPORT (from the target) are taken out and recorded for periods 0..n-1."""

    def __init__(self, emu_fd: int, tgt_fd: int, n: int, clock=time.monotonic):
        self.emu, self.tgt = emu_fd, tgt_fd
        self.n = n
        self.clock = clock
        self.dec = wire.FrameDecoder(wire.TO_CONTROLLER)
        self.truth = np.full((n, 2), np.nan)          # h, delta_true
        self.rows = np.full((n, 8), np.nan)           # the LOG columns
        self.have_truth = np.zeros(n, bool)
        self.have_row = np.zeros(n, bool)
        self.report = None
        self.stats = {"to_emulator": 0, "to_target": 0, "truth": 0, "log": 0, "bad_from_target": 0}
        self._rx = {emu_fd: bytearray(), tgt_fd: bytearray()}
        self._tx = {emu_fd: bytearray(), tgt_fd: bytearray()}

    def send_target(self, data: bytes) -> None:
        self._tx[self.tgt] += data

    def _from_emulator(self, enc: bytes) -> None:
        msg = self.dec.decode_frame(enc)
        if isinstance(msg, wire.TruthMsg):
            if msg.period < self.n:
                self.truth[msg.period] = (msg.h, msg.delta_true)
                self.have_truth[msg.period] = True
            self.stats["truth"] += 1
            return
        self._tx[self.tgt] += enc + b"\x00"
        self.stats["to_target"] += 1

    def _from_target(self, enc: bytes) -> None:
        body = _body(enc)
        ftype = body[1] if body is not None else None
        if ftype == framing.LOG and len(body) == 4 + LOG_PAYLOAD:
            k, *row = struct.unpack_from("<I8d", body, 4)
            if k < self.n:
                self.rows[k] = row
                self.have_row[k] = True
            self.stats["log"] += 1
        elif ftype == framing.REPORT and len(body) >= 4 + REPORT_HEAD:
            status, periods, rx_errors, heap0, heap1 = struct.unpack_from("<BIIii", body, 4)
            self.report = {"status": status, "periods": periods, "rx_errors": rx_errors,
                           "heap_live_start": None if heap0 == NO_HEAP else heap0,
                           "heap_live_end": None if heap1 == NO_HEAP else heap1,
                           "message": body[4 + REPORT_HEAD:].decode("utf-8", "replace")}
        else:
            if body is None:
                self.stats["bad_from_target"] += 1
            self._tx[self.emu] += enc + b"\x00"
            self.stats["to_emulator"] += 1

    def run(self, alive=lambda: None, idle_s: float = IDLE_S) -> dict:
        """Relay until the target's REPORT (and what it sent before it has reached the emulator).
        alive() returns why the target cannot answer any more (its process ended), or None."""
        last = self.clock()
        handlers = {self.emu: self._from_emulator, self.tgt: self._from_target}
        while self.report is None or self._tx[self.emu]:
            wr = [fd for fd, buf in self._tx.items() if buf]
            r, w, _ = select.select([self.emu, self.tgt], wr, [], 0.2)
            for fd in w:
                try:
                    n = os.write(fd, self._tx[fd])
                except BlockingIOError:
                    continue
                del self._tx[fd][:n]
            for fd in r:
                try:
                    data = os.read(fd, 65536)
                except BlockingIOError:
                    continue
                except OSError:
                    data = b""
                if not data:
                    who = "the emulator" if fd == self.emu else "the target"
                    raise RuntimeError(f"{who} closed the link before the run ended")
                if fd == self.tgt:
                    last = self.clock()
                buf = self._rx[fd]
                buf += data
                for enc in wire.split_frames(buf):
                    handlers[fd](enc)
            if self.report is None:
                why = alive()
                if why is not None:
                    raise RuntimeError(why)
                if self.clock() - last > idle_s:
                    raise RuntimeError(f"the target sent nothing for {idle_s:g} s (not running the bundle? "
                                       "a board: is main.py on it, and the port right?)")
        return self.report


def run_frame(law: str, periods: int, case: int, seed: int, check: int) -> bytes:
    """A 0x00 (ends whatever the target's decoder holds), then RUN."""
    payload = struct.pack("<BIBII", control.LAWS.index(law), periods, case, seed, check)
    return b"\x00" + wire._frame(framing.RUN, 0, payload)


# --------------------------------------------------------------------------------------- the processes

def spawn_emulator(case, seed, dt, rig_arg, log_file):
    cmd = [sys.executable, "-m", "maglev", "hil", "serve", "--link", "serial", "--mode", "lockstep",
           "--case", str(case), "--seed", str(seed), "--dt", repr(dt), "--linger", "0",
           "--watchdog-periods", str(max(1, round(WATCHDOG_S / dt)))]
    if rig_arg:
        cmd += ["--rig", str(rig_arg)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log_file, text=True)
    line = proc.stdout.readline()
    try:
        url = json.loads(line)["daq"]
    except (ValueError, KeyError):
        _stop(proc)
        raise RuntimeError(f"maglev hil serve printed {line.strip()!r} instead of its URL") from None
    return proc, url.partition(":")[2]


def _stop(proc, timeout=5.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()


def _open_tty(path: str, baudrate: int):
    import serial

    return serial.Serial(path, baudrate=baudrate, timeout=0, write_timeout=1.0)


def _mpremote(port: str, *args: str, cwd=None) -> None:
    try:
        r = subprocess.run([sys.executable, "-m", "mpremote", "connect", port, *args], cwd=cwd, capture_output=True,
                           text=True, timeout=120)
    except OSError as exc:
        raise UsageError(f"cannot run mpremote: {exc}") from None
    if r.returncode != 0:
        err = (r.stderr.strip() or r.stdout.strip()).splitlines()
        if any("No module named mpremote" in line for line in err):
            from maglev.pil.bundle import INSTALL_HINT
            raise UsageError(f"--port needs mpremote; {INSTALL_HINT}")
        raise RuntimeError(f"mpremote connect {port} {' '.join(args)}: {(err or ['failed'])[-1]}")


def upload(port: str, bundle: Path) -> None:
    """The bundle onto the board, as a user would (mpremote fs cp), then a hard reset: main.py runs."""
    from maglev.pil.bundle import CONFIG

    _mpremote(port, "fs", "cp", "-r", "lib", f"{CONFIG}.py", "main.py", ":", cwd=bundle)
    _mpremote(port, "reset")


# ---------------------------------------------------------------------------------------------- a run

def pil_run(law, *, case, duration, dt, seed, rig, rig_arg, gains, work: Path, port=None, target=None,
            upload_bundle=True, baudrate=1_000_000, quiet=False):
    """One PIL run; returns (log rows (N, 10), the target's report, relay counters, where it ran)."""
    from maglev.pil.bundle import build_bundle

    n = int(round(duration / dt))
    if n < 1:
        raise UsageError(f"--duration {duration:g} s is shorter than one period (--dt {dt:g} s)")
    if port is None:
        node, rt = ensure_runtime()
    bundle = work / "bundle"
    # With --no-upload the bundle only gives the config check, which is the same for every target.
    info = build_bundle("unix" if port is None else (target or "rp2"), bundle, rig, gains, dt)
    check = int(info["check"], 16)
    procs = []
    files = []
    emu_log = open(work / "emulator.log", "w+")
    files.append(emu_log)
    tgt_ser = master = slave = None
    try:
        emu, emu_path = spawn_emulator(case, seed, dt, rig_arg, emu_log)
        procs.append(emu)
        emu_ser = _open_tty(emu_path, 1_000_000)
        files.append(emu_ser)
        if port is None:
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            err = open(work / "standin.log", "w+")
            files.append(err)
            standin = subprocess.Popen(standin_command(node, rt, bundle, os.ttyname(slave)), stdin=subprocess.DEVNULL,
                                       stdout=err, stderr=err)
            procs.append(standin)
            tgt_fd, where = master, f"stand-in (MicroPython {RUNTIME_VERSION}, WebAssembly)"

            def alive():
                if standin.poll() is None:
                    return None
                err.seek(0)
                tail = err.read().strip().splitlines()
                return f"the stand-in exited ({standin.returncode}): {(tail or ['no message'])[-1]}"
        else:
            if upload_bundle:
                upload(port, bundle)
            tgt_ser = _open_board(port, baudrate, wait=BOOT_S if upload_bundle else 0.0)
            files.append(tgt_ser)
            tgt_fd, where = tgt_ser.fileno(), f"board at {port} ({info['target']})"

            def alive():
                return None
        relay = Relay(emu_ser.fileno(), tgt_fd, n)
        relay.send_target(run_frame(law, n, case, seed, check))
        if not quiet:
            print(f"  {law}: on the {where}", flush=True)
        report = relay.run(alive)
    finally:
        if master is not None:
            os.close(master)       # the stand-in reads end of file and exits
        for p in reversed(procs):
            _stop(p)
        if slave is not None:
            os.close(slave)
        for f in files:
            f.close()
    if report["status"] != DONE and report["periods"] == 0:
        raise RuntimeError(f"the target refused the run: {report['message']}")
    done = min(report["periods"], n)
    missing = int(np.count_nonzero(~relay.have_row[:done]) + np.count_nonzero(~relay.have_truth[:done]))
    if missing:
        raise RuntimeError(f"{missing} log rows or truths of periods 0..{done - 1} did not arrive")
    log = np.empty((done, len(LOG_COLUMNS)))
    rows, truth = relay.rows[:done], relay.truth[:done]
    # LOG carries t, h_meas, h_ref, u, u_d, Delta_hat, Delta_star, s; Truth h_true and Delta_true.
    log[:, [0, 2, 3, 4, 5, 6, 8, 9]] = rows
    log[:, 1] = truth[:, 0]
    log[:, 7] = truth[:, 1]
    return log, report, relay.stats, where, info


def _open_board(port: str, baudrate: int, wait: float):
    import serial

    deadline = time.monotonic() + wait
    while True:
        try:
            return _open_tty(port, baudrate)
        except (serial.SerialException, OSError) as exc:
            if time.monotonic() >= deadline:
                raise RuntimeError(f"cannot open the board's port {port}: {exc}") from None
            time.sleep(0.2)


def main(args) -> int:
    from maglev.experiment.core import metrics_document, provenance, write_outputs
    from maglev.config.gains import load_gains
    from maglev.experiment.metrics import compute_metrics
    from maglev.outputs.files import REMOVE, deferred_interrupt, prepare_out_dir
    from maglev.config.rigfile import load_rig
    from maglev.firmware.params import TABLE2
    from maglev.firmware.differentiator import make_estimator, spec_of
    from maglev.experiment.estimators import DEFAULT_ESTIMATORS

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
    rig = load_rig(args.rig)
    gains = load_gains(args.gains)
    gains = dict(TABLE2) if gains is None else gains
    n = int(round(args.duration / args.dt))
    if n < 1:
        raise UsageError(f"--duration {args.duration:g} s is shorter than one period (--dt {args.dt:g} s)")
    prepare_out_dir(args.out, replace=REMOVE, who="maglev pil")
    law = args.controller
    print(f"maglev pil: case {args.case}, {law}, {args.duration:g} s", flush=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="maglev-pil-") as tmp:
        log, report, stats, where, info = pil_run(
            law, case=args.case, duration=args.duration, dt=args.dt, seed=args.seed, rig=rig, rig_arg=args.rig,
            gains=gains, work=Path(tmp), port=args.port, target=args.target, upload_bundle=not args.no_upload,
            baudrate=args.baudrate)
    wall = time.perf_counter() - t0
    estimator = spec_of(make_estimator(DEFAULT_ESTIMATORS[law], args.dt))
    ctrl_metrics = {}
    if len(log):
        ctrl_metrics[law] = compute_metrics(law, log, args.case, args.dt, rig.safety.u_max_v, gains[law])
        ctrl_metrics[law]["estimator"] = estimator
    pil = {"target": where, "bundle": {k: info[k] for k in ("target", "march", "mpy_cross", "mpy_abi", "check")},
           "report": report, "relay": stats, "wall_s": round(wall, 3)}
    metrics = metrics_document(args.case, args.dt, args.duration, "pil:" + (args.port or "standin"), ctrl_metrics,
                               seed=args.seed, observer_form="proof",
                               provenance=provenance(rig, {law: gains[law]}, args.seed, {law: estimator}), pil=pil)
    failed = report["status"] != DONE
    if failed:
        at = report["periods"] * args.dt
        metrics["aborted"] = {"controller": law, "at_s": at, "reason": report["message"], "error": "target"}
        metrics["events"].append({"t_s": at, "event": "abort", "controller": law, "detail": report["message"]})
    with deferred_interrupt(who="maglev pil"):
        write_outputs(args.out, {law: log}, metrics, args.case, figures=not args.no_figures and not failed,
                      fmt=args.format)
    if failed:
        print(f"maglev pil: {law} stopped on the target: {report['message']}; outputs in {args.out}",
              file=sys.stderr)
        return 1
    heap = report["heap_live_start"], report["heap_live_end"]
    heap_text = (f"; target heap live {heap[0]} -> {heap[1]} B over periods 1000-1999" if None not in heap else "")
    print(f"wrote {Path(args.out) / 'metrics.json'} ({len(log)} periods on the {where} in {wall:.1f} s{heap_text})")
    return 0


# --------------------------------------------------------------------------------------------- --bench

def replay_stream(log, rig, n_extra=2) -> bytes:
    """The bytes a lockstep emulator sends a target (truth off) for the sensor readings of ``log``
    (an experiment log): the handshake's answers, then one Sample per period and n_extra more."""
    from maglev.drivers.board import PCI1711

    ai = PCI1711.ai
    r = ai.range_index(rig.daq.ai_range_v)
    rng = ai.ranges[r]
    cal = rig.calibration
    volts = cal.offset_v + cal.gain_v_per_m * log[:, 2]
    codes = np.rint((volts - rng.lo) * ai.maxdata / (rng.hi - rng.lo)).astype(int)
    back = (rng.lo + codes * (rng.hi - rng.lo) / ai.maxdata - cal.offset_v) / cal.gain_v_per_m
    if not np.array_equal(back, log[:, 2]):
        raise RuntimeError("the log's h_meas is not a 12-bit code's: cannot replay it")
    ch = rig.daq.ai_channel
    codes = list(codes) + [int(codes[-1])] * n_extra
    seq = 0
    out = bytearray()
    for k, code in [(0, codes[0])] + list(enumerate(codes)):
        out += wire.encode_sample(seq, k, [(ch, r, int(code))])
        seq += 1
        if seq == 2:
            out += wire.encode(wire.Status(seq, 0, wire.FLAG_RUNNING, 0.0, 0, 0, 0, 0))
            seq += 1
    return bytes(out)


def count_bytecodes(law, cfg, replay: Path, case, seed, warm, n) -> float:
    """CPython instructions per period of the target's loop over the replay (sys.settrace opcode
    events), periods warm .. warm + n - 1: the difference of two runs, so the handshake cancels."""
    from maglev.firmware import target

    def count(periods):
        total = [0]

        def tracer(frame, event, arg):
            frame.f_trace_opcodes = True
            if event == "opcode":
                total[0] += 1
            return tracer

        link = target.LinkRig(target.Replay(str(replay)), cfg.AI, cfg.AO, cfg.SAFE)
        sys.settrace(tracer)
        try:
            status, done, text, _ = target.run(link, cfg, law, periods, case, seed)
        finally:
            sys.settrace(None)
        if status != DONE:
            raise RuntimeError(f"{law} on the replay under CPython: {text}")
        return total[0]

    return (count(warm + n) - count(warm)) / n


def bench_main(args) -> int:
    from maglev.experiment.core import run_controller
    from maglev.pil.bundle import CONFIG, build_bundle
    from maglev.config.gains import load_gains
    from maglev.outputs.files import atomic_write_text, prepare_out_file
    from maglev.config.rigfile import load_rig
    from maglev.firmware.params import TABLE2

    if args.out is not None:
        prepare_out_file(args.out)
    rig = load_rig(args.rig)
    gains = load_gains(args.gains)
    gains = dict(TABLE2) if gains is None else gains
    laws = control.LAWS if args.controller == "all" else (args.controller,)
    node, rt = ensure_runtime()
    warm, n = BENCH_WARM, args.periods
    res = {"interpreter": f"MicroPython {RUNTIME_VERSION} (WebAssembly, Node {_node_version(node)})",
           "periods": n, "after_warmup_periods": warm, "dt_s": args.dt, "controllers": {}}
    with tempfile.TemporaryDirectory(prefix="maglev-pil-bench-") as tmp:
        bundle = Path(tmp) / "bundle"
        build_bundle("unix", bundle, rig, gains, args.dt)
        sys.path.insert(0, str(bundle))
        try:
            cfg = __import__(CONFIG)
        finally:
            sys.path.remove(str(bundle))
            sys.modules.pop(CONFIG, None)
        for law in laws:
            log = run_controller(law, case=args.case, duration=(warm + n + 1) * args.dt, dt=args.dt, seed=args.seed,
                                 rig=rig, gains=gains[law])
            replay = replay_stream(log, rig)
            (bundle / "replay.bin").write_bytes(replay)
            r = subprocess.run(standin_command(node, rt, bundle, code=bench_code(law, args.case, args.seed, warm, n)),
                               capture_output=True, text=True, timeout=600)
            if r.returncode != 0:
                raise RuntimeError(f"the stand-in's bench of {law} failed: {(r.stderr.strip() or r.stdout)[-500:]}")
            got = parse_bench(r.stdout)
            us_per = got["us"] / n
            bc = count_bytecodes(law, cfg, bundle / "replay.bin", args.case, args.seed, warm, min(n, 300))
            lo, hi = (bc * c / M4_HZ * 1e6 for c in M4_CYCLES_PER_BYTECODE)
            res["controllers"][law] = {
                "us_per_period": round(us_per, 2), "budget_fraction_1khz": round(us_per / 1000.0, 4),
                "heap_live_before_b": got["heap_live_before_b"], "heap_live_after_b": got["heap_live_after_b"],
                "heap_growth_per_period_b": (got["heap_live_after_b"] - got["heap_live_before_b"]) / n,
                "allocated_per_period_b": got["allocated_b"] / n,
                "cpython_bytecodes_per_period": round(bc, 1),
                "cortex_m4_168mhz_us_estimate": [round(lo), round(hi)],
            }
    res["cortex_m4_method"] = (f"CPython 3.{sys.version_info[1]} instructions per period x {M4_CYCLES_PER_BYTECODE[0]}-"
                               f"{M4_CYCLES_PER_BYTECODE[1]} cycles per MicroPython bytecode / 168 MHz: an estimate, "
                               "not a measurement (docs/pil.md)")
    text = json.dumps(res, indent=2)
    print(text)
    if args.out is not None:
        atomic_write_text(args.out, text + "\n")
    return 0


def _node_version(node) -> str:
    r = subprocess.run([node, "--version"], capture_output=True, text=True, timeout=30)
    return r.stdout.strip()
