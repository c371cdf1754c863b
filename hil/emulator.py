"""The HIL emulator process: the emulated rig (maglev.hil.rig.MaglevRig) served over a serial or CAN link.

Lockstep: each valid actuator command on the coil channel goes to rig.write_ao_code (the rig's own
DAC model, then one period of the plant, which saturates to 0..u_max whatever arrives) and is answered
with the next Sample (+ Truth, + Status when it changed). Only integers cross the link on the data
path, so a run over a link is bit-identical to the same run on sim://.

Realtime: the plant's clock is the wall clock (maglev.hil.clock.Pacer), on a fine fixed step (the rig's dt,
0.1 ms by default from ``maglev hil serve``). A CONVERT request is answered at once with the sensor
as it is at that instant, as the PCI-1711's software-triggered conversion is; a coil command holds
from the instant it arrives. The controller's own loop therefore sets the timing, and no two 1 kHz
clocks have to be kept in step. Sample.period (and Truth.period) carry the tag of the CONVERT they
answer; Truth.t is the plant's time.

Watchdog (both modes, wall clock): once armed by a first valid coil command, no valid coil command
for `watchdog_s` puts the coil to 0 V and raises FLAG_WATCHDOG until the next valid coil command.

Sessions: one controller at a time. While a session is live (armed, not tripped), RESET, CASE and
TRUTH are refused and answered with a Status carrying FLAG_BUSY, so a second opener cannot reset the
rig under a running controller. A session ends with RELEASE (a clean close), the peer's hangup or a
watchdog trip.

The loop never blocks: it waits in one select on the link, the signal pipe and (when the peer is
slow) the link's writability, with a timeout at the next thing due (watchdog, delayed frames,
status, the idle catch-up of the realtime plant). Events are JSON lines on the log stream; a failed
event write is counted, never fatal.

Truth tap (optional, ``tap=maglev.hil.tap.UdpTap``): the plant's truth as a JSON datagram at most every
``tap_every_s`` of wall time, sent at the end of a loop turn, after the turn's answers have gone out;
the socket never blocks and its failures are counted (``tap`` in the exit event).
"""
from __future__ import annotations

import gc
import json
import os
import select
import signal
import time

from maglev.hil import wire
from maglev.hil.clock import Pacer, Watchdog
from maglev.hil.faults import Faults
from maglev.hil.links import PeerGone
from maglev.hil.card import ao_volts
from maglev.hil.wire import Command

STATUS_EVERY = 100      # lockstep: periods between unsolicited Status messages
STATUS_EVERY_S = 0.1    # realtime: seconds between them
IDLE_S = 0.01           # realtime: the plant is caught up at least this often, read or not
DEFAULT_AI_RANGE = 1    # +-5 V: the sensor's -2.6..+2.6 V
GC_EVERY_S = 1.0        # young-generation collections, between messages


class Emulator:
    """The rig behind a link. make_rig(case) -> MaglevRig (a CASE control message rebuilds it)."""

    def __init__(self, make_rig, link, *, case: int = 1, mode: str = "lockstep", watchdog_s: float = 0.1,
                 faults: Faults | None = None, linger_s: float = 2.0, log=None, clock=time.monotonic,
                 tap=None, tap_every_s: float = 0.005):
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode {mode!r}: must be lockstep or realtime")
        self.make_rig = make_rig
        self.rig = make_rig(case)
        self.link = link
        self.realtime = mode == "realtime"
        self.watchdog = Watchdog(watchdog_s)
        self.pacer = Pacer(self.rig.dt)
        self.faults = faults or Faults()
        self.linger_s = linger_s
        self.log_stream = log
        self.clock = clock
        self.ai_set = [(self.rig.ai_channel, DEFAULT_AI_RANGE)]
        self.truth_on = True
        self.running = True
        self.k = 0                    # plant step of the held sample (t = k*dt)
        self.tag = 0                  # realtime: tag of the last CONVERT answered
        self.coil_v = 0.0             # what the coil gets now, V
        self.coil_code = (0, 0)       # held (code, range) on the coil channel (realtime)
        self.tripped = False
        self.watchdog_trips = 0
        self.frozen = None            # {(ch, rng): code} once the freeze fault fired
        self.last_codes = {}
        self.counts = {"ignored": 0, "rejected": 0, "busy_refused": 0, "events_lost": 0, "conversions": 0}
        self._busy = False            # FLAG_BUSY for the next Status only
        self._status_due = 0.0
        self.tap = tap
        self.tap_every_s = tap_every_s
        self._tap_due = 0.0
        self.pacer.reset(clock())
        self._last_flags = self.flags()   # a Status goes out when they change

    # -------------------------------------------------------------------------------- helpers
    def log(self, event: str, **fields) -> None:
        if self.log_stream is None:
            return
        rec = {"event": event, "wall": time.time(), "period": self.k, "t": self.rig.t, **fields}
        try:
            self.log_stream.write(json.dumps(rec) + "\n")
            self.log_stream.flush()
        except (OSError, ValueError):   # a full disk or a closed stderr must not stop the rig
            self.counts["events_lost"] += 1

    @property
    def session_live(self) -> bool:
        return self.watchdog.armed and not self.tripped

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
        if self.link.peer_errors():
            f |= wire.FLAG_PEER_ERRORS
        if self._busy:
            f |= wire.FLAG_BUSY
        return f

    def send_status(self) -> None:
        st = self.link.stats
        flags = self.flags()
        self._busy = False
        self._last_flags = flags & ~wire.FLAG_BUSY
        self.link.status(self.k & 0xFFFFFFFF, flags, self.coil_v, st["frames_ok"], self.link.peer_errors(),
                         st["seq_gaps"], self.watchdog_trips)

    def _codes(self):
        rig = self.rig
        fz = self.faults.freeze
        if fz is None:
            return tuple([(ch, rng, rig.read_ai_code(ch, rng)) for ch, rng in self.ai_set])
        if self.frozen is None and rig.t >= fz:
            self.frozen = dict(self.last_codes)
            self.log("sensor_frozen", codes=sorted(self.frozen.items()))
        frozen = self.frozen or {}
        codes = tuple([(ch, rng, frozen[(ch, rng)] if (ch, rng) in frozen else rig.read_ai_code(ch, rng))
                       for ch, rng in self.ai_set])
        for ch, rng, code in codes:
            self.last_codes[(ch, rng)] = code
        return codes

    def publish(self) -> None:
        """Sample (+ Truth) of the held plant state, stamped with the period (lockstep) or the tag of
        the conversion it answers (realtime)."""
        stamp = self.tag if self.realtime else self.k
        link = self.link
        link.sample(stamp, self._codes())
        if self.truth_on:  # after every Sample: on CAN the truth frames are matched by position
            link.truth(stamp, self.rig.truth)
        if not self.realtime and self.k % STATUS_EVERY == 0:
            self.send_status()

    def _restart(self, now: float) -> None:
        self.k = 0
        self.tag = 0
        self.ai_set = [(self.rig.ai_channel, DEFAULT_AI_RANGE)]
        self.frozen = None
        self.last_codes = {}
        self.watchdog.disarm()
        self.tripped = False
        self.coil_v = 0.0
        self.coil_code = (0, 0)
        self.pacer.reset(now)

    # ------------------------------------------------------------------------ realtime plant
    def _tick(self) -> None:
        """One plant step with the held command (0 V when tripped or stopped)."""
        rig = self.rig
        code, rng = self.coil_code if (self.running and not self.tripped) else (0, self.coil_code[1])
        rig.write_ao_code(rig.ao_channel, code, rng)
        self.k += 1
        self.coil_v = rig.plant.u_applied

    def advance(self, now: float) -> None:
        """Realtime: integrate the plant through every step due by wall time `now`, tripping the
        watchdog at its own instant on the way."""
        due = self.pacer.due(now)
        wd = self.watchdog.deadline()
        if wd is not None and not self.tripped and wd < now:
            trip_k = self.pacer.due(wd)
            while self.k < trip_k:
                self._tick()
            self._trip(now)
        while self.k < due:
            self._tick()

    # ------------------------------------------------------------------------------- messages
    def handle(self, msg, now: float) -> None:
        if self.realtime:
            self.advance(now)
        if msg.__class__ is Command:
            self._command(msg, now)
        else:
            self._control(msg, now)

    def _command(self, msg: Command, now: float) -> None:
        if not self.running:
            self.counts["ignored"] += 1
            return
        rig = self.rig
        if msg.channel != rig.ao_channel:
            rig.write_ao_code(msg.channel, msg.code, msg.range_index)   # records the volts only
            return
        self.watchdog.feed(now)
        if self.tripped:
            self.tripped = False
            self.log("watchdog_cleared")
        if self.realtime:
            self.coil_code = (msg.code, msg.range_index)
            self.coil_v = rig.plant.saturate(ao_volts(msg.code, msg.range_index))
            return
        rig.write_ao_code(msg.channel, msg.code, msg.range_index)  # the coil channel steps the plant
        self.k += 1
        self.coil_v = rig.plant.u_applied
        self.publish()

    def _refuse_busy(self, op: int) -> bool:
        if not self.session_live:
            return False
        self.counts["busy_refused"] += 1
        self._busy = True
        self.log("busy", op=op, detail="a controller's session is live: reset/case/truth refused")
        self.send_status()
        return True

    def _control(self, msg, now: float) -> None:
        op, arg = msg.op, msg.arg
        if op in (wire.OP_RESET, wire.OP_CASE, wire.OP_TRUTH) and self._refuse_busy(op):
            return
        if op == wire.OP_CONVERT:
            self.tag = arg
            self.counts["conversions"] += 1
            self.publish()
        elif op == wire.OP_RESET:
            self.rig.reset(None if arg < 0 else arg)
            self._restart(now)
            self.log("reset", seed=self.rig.seed)
            self.publish()
        elif op == wire.OP_CASE:
            seed = self.rig.seed
            self.rig = self.make_rig(arg)
            self.rig.reset(seed)
            self._restart(now)
            self.log("case", case=arg)
            self.publish()
        elif op == wire.OP_RELEASE:
            self._coil_off("release")
            self.watchdog.disarm()
            self.tripped = False
            self.send_status()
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
                self.counts["rejected"] += 1   # a sample needs at least one channel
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

    def _trip(self, now: float) -> None:
        self.tripped = True
        self.watchdog_trips += 1
        # silent_s is wall time on this process's clock: what the rig really went without.
        self._coil_off("watchdog", silent_s=self.watchdog.silent(now), watchdog_s=self.watchdog.timeout_s)
        self.send_status()

    def check_watchdog(self, now: float) -> None:
        if self.tripped or not self.watchdog.expired(now):
            return
        if self.realtime:
            self.advance(now)      # trips at the watchdog's own instant
        else:
            self._trip(now)

    def next_wakeup(self, now: float) -> float:
        """Wall time of the next thing due without input."""
        t = now + (IDLE_S if self.realtime else 0.5)
        if self.realtime and self.watchdog.armed:
            t = min(t, self._status_due)
        wd = self.watchdog.deadline()
        if wd is not None and not self.tripped:
            t = min(t, wd + 1e-5)
        due = self.link.next_due()
        if due is not None:
            t = min(t, due)
        return t

    # ----------------------------------------------------------------------------------- loop
    def turn(self, now: float, readable: bool) -> None:
        """One loop turn: take input, keep the plant and the watchdog current, send what is due."""
        if readable:
            for m in self.link.receive():
                self.handle(m, now)
        if self.realtime:
            self.advance(now)
            if self.watchdog.armed and now >= self._status_due:
                self._status_due = now + STATUS_EVERY_S
                self.send_status()
        self.check_watchdog(now)
        if self._last_flags != self.flags() & ~wire.FLAG_BUSY:
            self.send_status()
        self.link.flush(now)
        if self.tap is not None and now >= self._tap_due:
            self._tap_due = now + self.tap_every_s
            self.tap.send(self.rig.truth.tap())

    def run(self, wake_fd=None) -> str:
        """Serve until a signal (a byte on wake_fd), or the peer left for longer than linger_s.

        Returns why it stopped. The coil is at 0 V when this returns.
        """
        link = self.link
        fd = link.fileno()
        rfds = [fd] if fd is not None else []
        if wake_fd is not None:
            rfds.append(wake_fd)
        clock = self.clock
        self.send_status()
        link.flush(clock())
        # A full collection with numpy and cantools loaded takes milliseconds, which the controller
        # would see as silence: freeze what set-up made, and collect only the young generations, on
        # a schedule, between messages.
        gc.collect()
        gc.freeze()
        was_enabled = gc.isenabled()
        gc.disable()
        next_gc = clock() + GC_EVERY_S
        reason = None
        while reason is None:
            now = clock()
            if now >= next_gc:
                gc.collect(1)
                next_gc = now + GC_EVERY_S
            timeout = max(0.0, self.next_wakeup(now) - now)
            if fd is None:   # a port without a descriptor: poll it every 0.2 ms
                timeout = min(timeout, 2e-4)
                ready = select.select([wake_fd], [], [], timeout)[0] if wake_fd is not None else []
                if wake_fd is None:
                    time.sleep(timeout)
                readable = True
            else:
                if link.backlog():
                    timeout = min(timeout, 0.001)   # CAN buses cannot be selected for writing
                    ready = select.select(rfds, [fd], [], timeout)[0]
                else:
                    ready = select.select(rfds, (), (), timeout)[0]
                readable = fd in ready
            if wake_fd is not None and wake_fd in ready:
                reason = "signal"
                break
            try:
                self.turn(clock(), readable)
            except PeerGone as exc:
                reason = self._peer_gone(exc, wake_fd)
        if was_enabled:
            gc.enable()
        if reason != "peer_gone":
            self._coil_off(reason)
        try:
            self.send_status()
            link.flush(clock() + 3600.0)
        except (PeerGone, OSError):
            pass
        tap = {"tap": dict(self.tap.counts)} if self.tap is not None else {}
        self.log("exit", reason=reason, rx=dict(link.stats), tx=dict(link.tx_stats), faults=self.faults.counts,
                 watchdog_trips=self.watchdog_trips, peer_errors=link.peer_errors(), **tap, **self.counts)
        return reason

    def _peer_gone(self, exc, wake_fd=None) -> str | None:
        """Coil off; wait up to linger_s for the peer to reopen the port (a new controller run)."""
        now = self.clock()
        if self.realtime:
            self.advance(now)
        self._coil_off("peer_gone", silent_s=self.watchdog.silent(now))
        self.log("peer_gone", detail=str(exc))
        self.watchdog.disarm()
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
