"""The HIL emulator process: the emulated rig (hil.maglev.MaglevRig) served over a serial or CAN link.

Lockstep: each valid actuator command on the coil channel goes to rig.write_ao_code (the rig's own
DAC model, then one period of the plant, which saturates to 0..u_max whatever arrives) and is answered
with the next Sample (+ Truth, + Status when it changed). Only integers cross the link on the data
path, so a run over a link is bit-identical to the same run on sim://.

Realtime: the plant advances one period per absolute wall-clock deadline (t0 + k*dt, never a sleep
of dt), holding the last command, and streams a Sample every `stream_every` periods.

Watchdog: once armed by a first command, no valid command for `watchdog_periods` periods (wall
clock) puts the coil to 0 V and raises FLAG_WATCHDOG until the next valid command.

Faults (seeded): drop/corrupt a fraction of the frames the emulator sends, delay them, freeze the
sensor from a plant time on. Events are logged as JSON lines on the log stream (stderr).
"""
from __future__ import annotations

import errno
import json
import math
import os
import select
import signal
import time
import tty

import numpy as np

from hil import wire
from hil.can_codec import CanDecoder, CanEncoder, TO_EMULATOR_IDS
from hil.slcan import SlcanAdapter, slcan_line
from hil.wire import Command, Control

STATUS_EVERY = 100      # periods between unsolicited Status messages
DEFAULT_AI_RANGE = 1    # +-5 V: the sensor's -2.6..+2.6 V


class PeerGone(ConnectionError):
    """The other end of the link went away (pty hangup, EOF)."""


def parse_fault_spec(spec: str | None) -> dict:
    """`drop=0.1,delay_ms=2,corrupt=0.01,freeze=5.0` -> dict; ValueError naming the bad item.

    drop, corrupt: probability per frame the emulator sends (0..1); delay_ms: every frame is sent
    this much later; freeze: from this plant time (s) on, the sensor codes stop changing.
    """
    faults = {"drop": 0.0, "delay_ms": 0.0, "corrupt": 0.0, "freeze": None}
    if not spec:
        return faults
    for item in spec.split(","):
        key, sep, value = item.strip().partition("=")
        if key not in faults or not sep:
            raise ValueError(f"--fault {item!r}: expected key=value with key one of {', '.join(faults)}")
        try:
            x = float(value)
        except ValueError as exc:
            raise ValueError(f"--fault {key}: {value!r} is not a number") from exc
        prob = key in ("drop", "corrupt")
        if not math.isfinite(x) or x < 0.0 or (prob and x > 1.0):
            raise ValueError(f"--fault {key}={value}: must be {'in 0..1' if prob else 'finite and >= 0'}")
        faults[key] = x
    return faults


class Faults:
    """Seeded fault injection on the frames the emulator sends (own stream: the rig's is untouched)."""

    def __init__(self, spec: dict | None = None, seed: int = 0):
        spec = spec or parse_fault_spec(None)
        self.drop = spec["drop"]
        self.corrupt = spec["corrupt"]
        self.delay_s = spec["delay_ms"] * 1e-3
        self.freeze = spec["freeze"]
        self.active = self.drop > 0.0 or self.corrupt > 0.0
        self._rng = np.random.Generator(np.random.PCG64([seed, 0xFA0175]))
        self.counts = {"dropped": 0, "corrupted": 0}

    def apply(self, unit, corrupt_fn):
        """A unit to send -> None (dropped), corrupt_fn(unit, rng) or the unit itself."""
        rng = self._rng
        if self.drop and rng.random() < self.drop:
            self.counts["dropped"] += 1
            return None
        if self.corrupt and rng.random() < self.corrupt:
            self.counts["corrupted"] += 1
            return corrupt_fn(unit, rng)
        return unit


def _corrupt_bytes(frame: bytes, rng) -> bytes:
    """Flip bits of one byte of a serial frame (never its delimiter, so the damage stays local)."""
    b = bytearray(frame)
    i = int(rng.integers(0, len(b) - 1))
    b[i] ^= int(rng.integers(1, 256))
    return bytes(b)


def _corrupt_line(line: bytes, rng) -> bytes:
    """Damage an slcan line the way a CAN controller's CRC would catch it: a non-hex character."""
    b = bytearray(line)
    b[int(rng.integers(1, len(b) - 1))] = ord("G")
    return bytes(b)


# ------------------------------------------------------------------------------------------ ports

class PtyPort:
    """The emulator's end (master) of a pty pair; the peer opens `name` like a serial port.

    The emulator holds the slave open until the peer has spoken, so that the peer's later close is
    seen as a hangup (EIO on the master) rather than as "nobody has opened it yet".
    """

    def __init__(self):
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)   # no echo, no CR/LF translation: slcan lines end in CR
        self.name = os.ttyname(self._slave)
        os.set_blocking(self.master, False)

    def fileno(self) -> int:
        return self.master

    def read(self) -> bytes:
        try:
            data = os.read(self.master, 65536)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:
                raise PeerGone(f"{self.name}: the peer closed the pty") from exc
            raise
        if not data:
            raise PeerGone(f"{self.name}: end of file")
        if self._slave is not None:
            os.close(self._slave)
            self._slave = None
        return data

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.master, view)
            except BlockingIOError:
                select.select([], [self.master], [], 0.1)
                continue
            except OSError as exc:
                if exc.errno == errno.EIO:
                    raise PeerGone(f"{self.name}: the peer closed the pty") from exc
                raise
            view = view[n:]

    def peer_present(self) -> bool:
        """After a hangup: has someone opened the slave again?"""
        p = select.poll()
        p.register(self.master, select.POLLIN | select.POLLHUP)
        return not any(ev & select.POLLHUP for _, ev in p.poll(0))

    def close(self) -> None:
        if self._slave is not None:
            os.close(self._slave)
            self._slave = None
        if self.master is not None:
            os.close(self.master)
            self.master = None


class PyserialPort:
    """Any pyserial port or URL (/dev/ttyUSB0, socket://host:port, rfc2217://...)."""

    def __init__(self, url: str):
        import serial

        try:
            self.ser = serial.serial_for_url(url, baudrate=1_000_000, timeout=0, write_timeout=1.0)
        except (serial.SerialException, ValueError) as exc:
            raise OSError(f"cannot open serial port {url!r}: {exc}") from exc
        self.name = url
        self._serial = serial

    def fileno(self):
        try:
            return self.ser.fileno()
        except Exception:  # loop:// and some URL handlers have no descriptor: the loop polls
            return None

    def read(self) -> bytes:
        try:
            n = self.ser.in_waiting
            return self.ser.read(n or 1)
        except self._serial.SerialException as exc:
            raise PeerGone(f"{self.name}: {exc}") from exc

    def write(self, data: bytes) -> None:
        try:
            self.ser.write(data)
        except self._serial.SerialException as exc:
            raise PeerGone(f"{self.name}: {exc}") from exc

    def peer_present(self) -> bool:
        return False

    def close(self) -> None:
        self.ser.close()


# ------------------------------------------------------------------------------------------ links

class _Link:
    """Emulator side of a link: receive() -> [Command | Control], sample/truth/status queue frames,
    flush(now) writes them (after the fault delay, if any)."""

    def __init__(self, faults: Faults):
        self.faults = faults
        self._out = []
        self._pending = []   # (due, units) when frames are delayed

    def flush(self, now: float) -> None:
        if self._out:
            units, self._out = self._out, []
            if self.faults.delay_s > 0.0:
                self._pending.append((now + self.faults.delay_s, units))
            else:
                self._write(units)
        while self._pending and self._pending[0][0] <= now:
            self._write(self._pending.pop(0)[1])

    def next_due(self):
        return self._pending[0][0] if self._pending else None

    def _queue(self, unit, corrupt_fn) -> None:
        if self.faults.active:
            unit = self.faults.apply(unit, corrupt_fn)
            if unit is None:
                return
        self._out.append(unit)


class SerialLink(_Link):
    def __init__(self, port, faults: Faults):
        super().__init__(faults)
        self.port = port
        self.decoder = wire.FrameDecoder(wire.TO_EMULATOR)
        self.stats = self.decoder.stats
        self.url = f"hil-serial:{port.name}"
        self._seq = 0

    def fileno(self):
        return self.port.fileno()

    def receive(self) -> list:
        return self.decoder.feed(self.port.read())

    def _next(self) -> int:
        s = self._seq
        self._seq = (s + 1) & 0xFFFF
        return s

    def sample(self, period, codes) -> None:
        self._queue(wire.encode_sample(self._next(), period, codes), _corrupt_bytes)

    def truth(self, period, tr) -> None:
        self._queue(wire.encode_truth(self._next(), period, tr), _corrupt_bytes)

    def status(self, period, flags, coil_v, rx_ok, rx_bad, seq_gaps, trips) -> None:
        self._queue(wire.encode(wire.Status(self._next(), period, flags, coil_v, rx_ok, rx_bad, seq_gaps,
                                            trips)), _corrupt_bytes)

    def _write(self, units) -> None:
        self.port.write(b"".join(units))

    def reconnected(self) -> None:
        self.decoder.reset_sequence()

    def close(self) -> None:
        self.port.close()


class _CanLink(_Link):
    def __init__(self, faults: Faults):
        super().__init__(faults)
        self.decoder = CanDecoder(TO_EMULATOR_IDS)
        self.stats = self.decoder.stats
        self.enc = CanEncoder()

    def sample(self, period, codes) -> None:
        for f in self.enc.sample(period, codes):
            self._frame(f)

    def truth(self, period, tr) -> None:
        for f in self.enc.truth(tr):
            self._frame(f)

    def status(self, period, flags, coil_v, rx_ok, rx_bad, seq_gaps, trips) -> None:
        for f in self.enc.status(flags, coil_v, rx_bad, seq_gaps, trips):
            self._frame(f)

    def reconnected(self) -> None:
        self.decoder.reset_sequence()


class SlcanPtyLink(_CanLink):
    """CAN over a pty: the emulator is the slcan adapter; the controller opens python-can `slcan`."""

    def __init__(self, port: PtyPort, faults: Faults):
        super().__init__(faults)
        self.port = port
        self.adapter = SlcanAdapter()
        self.url = f"hil-can:slcan:{port.name}"

    def fileno(self):
        return self.port.fileno()

    def receive(self) -> list:
        frames, reply = self.adapter.feed(self.port.read())
        if reply:
            self.port.write(reply)
        out = []
        dec = self.decoder.feed
        for arb_id, data, ext, remote in frames:
            m = dec(arb_id, data, ext, remote)
            if m is not None:
                out.append(m)
        return out

    def _frame(self, f) -> None:
        self._queue(slcan_line(*f), _corrupt_line)

    def _write(self, units) -> None:
        self.port.write(b"".join(units))

    def close(self) -> None:
        self.port.close()


_ERROR_FRAME = ("error frame",)


class CanBusLink(_CanLink):
    """Any python-can bus (socketcan:vcan0, ...): the controller opens the same interface:channel."""

    def __init__(self, interface: str, channel: str, faults: Faults):
        super().__init__(faults)
        import can

        self._can = can
        try:
            # No acceptance filter: on a dedicated link a foreign frame is counted, not hidden.
            self.bus = can.Bus(interface=interface, channel=channel)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise OSError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc
        self.url = f"hil-can:{interface}:{channel}"
        self.port = self   # a bus has no peer to lose: peer_present() below answers for the "port"
        self.name = f"{interface}:{channel}"

    def fileno(self):
        try:
            return self.bus.fileno()
        except NotImplementedError:
            return None

    def receive(self) -> list:
        out = []
        dec = self.decoder.feed
        while True:
            msg = self.bus.recv(0)
            if msg is None:
                return out
            m = dec(msg.arbitration_id, msg.data, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame)
            if m is not None:
                out.append(m)

    def _frame(self, f) -> None:
        # A corrupted frame is what a receiving CAN controller would report: an error frame.
        self._queue(f, lambda f_, rng: _ERROR_FRAME)

    def _write(self, units) -> None:
        can = self._can
        for u in units:
            try:
                if u is _ERROR_FRAME:
                    self.bus.send(can.Message(is_error_frame=True, is_extended_id=False))
                else:
                    self.bus.send(can.Message(arbitration_id=u[0], data=u[1], is_extended_id=False))
            except can.CanError as exc:
                raise OSError(f"CAN send on {self.name} failed: {exc}") from exc

    def peer_present(self) -> bool:
        return False

    def close(self) -> None:
        self.bus.shutdown()


def open_link(kind: str, port: str | None, faults: Faults):
    """kind 'serial' or 'can'; port None = a fresh pty pair (CAN: slcan over it)."""
    if kind == "serial":
        return SerialLink(PtyPort() if port is None else PyserialPort(port), faults)
    if kind == "can":
        if port is None:
            return SlcanPtyLink(PtyPort(), faults)
        interface, sep, channel = port.partition(":")
        if not sep or not interface or not channel:
            raise ValueError(f"--port {port!r}: for --link can give <python-can interface>:<channel>, "
                             "e.g. socketcan:vcan0")
        return CanBusLink(interface, channel, faults)
    raise ValueError(f"--link {kind!r}: must be serial or can")


# --------------------------------------------------------------------------------------- emulator

class Emulator:
    """The rig behind a link. make_rig(case) -> MaglevRig (a CASE control message rebuilds it)."""

    def __init__(self, make_rig, link, *, case: int = 1, mode: str = "lockstep", watchdog_periods: int = 100,
                 faults: Faults | None = None, stream_every: int = 1, linger_s: float = 2.0, log=None,
                 clock=time.monotonic):
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode {mode!r}: must be lockstep or realtime")
        if watchdog_periods < 1:
            raise ValueError(f"watchdog periods must be >= 1, got {watchdog_periods}")
        if stream_every < 1:
            raise ValueError(f"stream_every must be >= 1, got {stream_every}")
        self.make_rig = make_rig
        self.rig = make_rig(case)
        self.link = link
        self.realtime = mode == "realtime"
        self.watchdog_periods = watchdog_periods
        self.faults = faults or Faults()
        self.stream_every = stream_every
        self.linger_s = linger_s
        self.log_stream = log
        self.clock = clock
        self.ai_set = [(self.rig.ai_channel, DEFAULT_AI_RANGE)]
        self.truth_on = True
        self.running = True
        self.k = 0                    # period index of the held sample (t = k*dt)
        self.coil_v = 0.0             # what the coil gets now, V
        self.coil_code = (0, 0)       # held (code, range) on the coil channel (realtime)
        self.armed = False            # the watchdog, after the first valid command
        self.tripped = False
        self.watchdog_trips = 0
        self.last_cmd = 0.0           # wall time (lockstep) / period (realtime) of the last command
        self.frozen = None            # {(ch, rng): code} once the freeze fault fired
        self.last_codes = {}
        self.overruns = 0
        self.ignored = 0
        self.rejected = 0
        self._last_flags = 0

    # -------------------------------------------------------------------------------- helpers
    def log(self, event: str, **fields) -> None:
        if self.log_stream is not None:
            rec = {"event": event, "wall": time.time(), "period": self.k, "t": self.rig.t, **fields}
            self.log_stream.write(json.dumps(rec) + "\n")
            self.log_stream.flush()

    def flags(self) -> int:
        f = 0
        if self.tripped:
            f |= wire.FLAG_WATCHDOG
        if self.frozen is not None:
            f |= wire.FLAG_FROZEN
        if self.running:
            f |= wire.FLAG_RUNNING
        if self.realtime:
            f |= wire.FLAG_REALTIME
        if wire.bad_frames(self.link.stats):
            f |= wire.FLAG_PEER_ERRORS
        return f

    def send_status(self) -> None:
        st = self.link.stats
        flags = self.flags()
        self._last_flags = flags
        self.link.status(self.k, flags, self.coil_v, st["frames_ok"], wire.bad_frames(st), st["seq_gaps"],
                         self.watchdog_trips)

    def publish(self) -> None:
        """Sample (+ Truth) of the held period; Status every STATUS_EVERY periods or on a change."""
        rig = self.rig
        fz = self.faults.freeze
        if fz is None:
            codes = tuple([(ch, rng, rig.read_ai_code(ch, rng)) for ch, rng in self.ai_set])
        else:
            if self.frozen is None and rig.t >= fz:
                self.frozen = dict(self.last_codes)
                self.log("sensor_frozen", codes=sorted(self.frozen.items()))
            frozen = self.frozen or {}
            codes = tuple([(ch, rng, frozen[(ch, rng)] if (ch, rng) in frozen else rig.read_ai_code(ch, rng))
                           for ch, rng in self.ai_set])
            for ch, rng, code in codes:
                self.last_codes[(ch, rng)] = code
        link = self.link
        link.sample(self.k, codes)
        if self.truth_on:  # after every Sample: on CAN the truth frames are matched by position
            link.truth(self.k, rig.truth)
        if self.k % STATUS_EVERY == 0 or (self._last_flags & wire.FLAG_FROZEN) != (
                wire.FLAG_FROZEN if self.frozen is not None else 0):
            self.send_status()

    def _restart(self) -> None:
        self.k = 0
        self.ai_set = [(self.rig.ai_channel, DEFAULT_AI_RANGE)]
        self.frozen = None
        self.last_codes = {}
        self.armed = False
        self.tripped = False
        self.coil_v = 0.0
        self.coil_code = (0, 0)

    # ------------------------------------------------------------------------------- messages
    def handle(self, msg, now: float) -> None:
        if msg.__class__ is Command:
            self._command(msg, now)
        else:
            self._control(msg)

    def _command(self, msg: Command, now: float) -> None:
        if not self.running:
            self.ignored += 1
            return
        rig = self.rig
        coil = msg.channel == rig.ao_channel
        self.armed = True
        if self.tripped:
            self.tripped = False
            self.log("watchdog_cleared")
            self.send_status()
        self.last_cmd = self.k if self.realtime else now
        if self.realtime:
            if coil:
                self.coil_code = (msg.code, msg.range_index)
            else:
                rig.write_ao_code(msg.channel, msg.code, msg.range_index)
            return
        rig.write_ao_code(msg.channel, msg.code, msg.range_index)  # the coil channel steps the plant
        if coil:
            self.k += 1
            self.coil_v = rig.plant.u_applied
            self.publish()

    def _control(self, msg: Control) -> None:
        op, arg = msg.op, msg.arg
        if op == wire.OP_RESET:
            self.rig.reset(None if arg < 0 else arg)
            self._restart()
            self.log("reset", seed=self.rig.seed)
            self.publish()
        elif op == wire.OP_CASE:
            seed = self.rig.seed
            self.rig = self.make_rig(arg)
            self.rig.reset(seed)
            self._restart()
            self.log("case", case=arg)
            self.publish()
        elif op == wire.OP_START:
            self.running = True
            self.send_status()
        elif op == wire.OP_STOP:
            self.running = False
            self._coil_off("stop")
            self.send_status()
        elif op == wire.OP_AI_CONFIG:
            ch, rng, en = arg & 0xFF, (arg >> 8) & 0xFF, arg >> 16
            others = [c for c in self.ai_set if c[0] != ch]
            if en:
                self.ai_set = sorted(others + [(ch, rng)])
            elif others:
                self.ai_set = others
            else:
                self.rejected += 1   # a sample needs at least one channel
            self.publish()
        elif op == wire.OP_TRUTH:
            self.truth_on = bool(arg)
            self.send_status()
        elif op == wire.OP_STATUS:
            self.send_status()

    def _coil_off(self, why: str, **detail) -> None:
        self.coil_v = 0.0
        self.coil_code = (0, self.coil_code[1])
        self.log("coil_off", reason=why, coil_v=0.0, **detail)

    def check_watchdog(self, now: float) -> None:
        if not self.armed or self.tripped:
            return
        if self.realtime:
            late = self.k - self.last_cmd >= self.watchdog_periods
        else:
            late = now - self.last_cmd > self.watchdog_periods * self.rig.dt
        if late:
            self.tripped = True
            self.watchdog_trips += 1
            silent = (self.k - self.last_cmd) * self.rig.dt if self.realtime else now - self.last_cmd
            self._coil_off("watchdog", silent_s=silent)
            self.send_status()

    def tick(self, publish: bool = True) -> None:
        """Realtime: one period of the plant with the held command (0 V when tripped or stopped)."""
        rig = self.rig
        code, rng = self.coil_code if (self.running and not self.tripped) else (0, self.coil_code[1])
        rig.write_ao_code(rig.ao_channel, code, rng)
        self.k += 1
        self.coil_v = rig.plant.u_applied
        if publish and self.k % self.stream_every == 0:
            self.publish()

    # ----------------------------------------------------------------------------------- loop
    def run(self, wake_fd=None) -> str:
        """Serve until a signal (a byte on wake_fd), or the peer left for longer than linger_s.

        Returns why it stopped. The coil is at 0 V when this returns.
        """
        link = self.link
        fd = link.fileno()
        rfds = [fd] if fd is not None else []
        if wake_fd is not None:
            rfds.append(wake_fd)
        dt = self.rig.dt
        clock = self.clock
        next_tick = clock() + dt
        self.send_status()
        link.flush(clock())
        reason = None
        while reason is None:
            now = clock()
            if self.realtime:
                if now >= next_tick:
                    behind = int((now - next_tick) / dt)
                    if behind:
                        self.overruns += behind
                    for i in range(behind, -1, -1):   # late: the plant catches up, one sample is sent
                        self.tick(publish=i == 0)
                        self.check_watchdog(now)
                    next_tick += (behind + 1) * dt
                    link.flush(now)
                    continue
                timeout = next_tick - now
            else:
                timeout = 0.5
                if self.armed and not self.tripped:
                    timeout = max(0.0, self.last_cmd + self.watchdog_periods * dt - now) + 1e-4
            due = link.next_due()
            if due is not None:
                timeout = min(timeout, max(0.0, due - now))
            if fd is None:   # a port without a descriptor: poll it every 0.2 ms
                wait = min(timeout, 2e-4)
                ready = [None] + (select.select([wake_fd], [], [], wait)[0] if wake_fd is not None else [])
                if wake_fd is None:
                    time.sleep(wait)
            else:
                ready, _, _ = select.select(rfds, [], [], timeout)
            if wake_fd is not None and wake_fd in ready:
                reason = "signal"
                break
            now = clock()
            if ready:
                try:
                    msgs = link.receive()
                except PeerGone as exc:
                    reason = self._peer_gone(exc, wake_fd)
                    continue
                for m in msgs:
                    self.handle(m, now)
            self.check_watchdog(now)
            try:
                link.flush(now)
            except PeerGone as exc:
                reason = self._peer_gone(exc, wake_fd)
        if reason != "peer_gone":
            self._coil_off(reason)
        try:
            self.send_status()
            link.flush(clock() + 3600.0)
        except (PeerGone, OSError):
            pass
        self.log("exit", reason=reason, rx=dict(link.stats), faults=self.faults.counts, overruns=self.overruns,
                 ignored=self.ignored, watchdog_trips=self.watchdog_trips)
        return reason

    def _peer_gone(self, exc, wake_fd=None) -> str | None:
        """Coil off; wait up to linger_s for the peer to reopen the port (a new controller run)."""
        # silent_s on the emulator's own clock, so "coil off within the watchdog time" can be read
        # without trusting the scheduling of whoever killed the peer.
        silent = (self.k - self.last_cmd) * self.rig.dt if self.realtime else self.clock() - self.last_cmd
        self._coil_off("peer_gone", silent_s=silent if self.armed else None)
        self.log("peer_gone", detail=str(exc))
        self.armed = False
        self.tripped = False
        deadline = time.monotonic() + self.linger_s
        port = self.link.port
        while time.monotonic() < deadline:
            if port.peer_present():
                self.link.reconnected()
                self.log("peer_back")
                return None
            if wake_fd is not None and select.select([wake_fd], [], [], 0.005)[0]:
                return "signal"
            if wake_fd is None:
                time.sleep(0.005)
        return "peer_gone"


def install_signal_wakeup():
    """SIGINT/SIGTERM -> a byte on the returned fd (select wakes at once; no exception mid-step)."""
    r, w = os.pipe()
    os.set_blocking(w, False)
    os.set_blocking(r, False)
    signal.set_wakeup_fd(w)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: None)
    return r
