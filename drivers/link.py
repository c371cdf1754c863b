"""What both HIL links (hil-serial:, hil-can:) share: their options, the held sample, lockstep and
realtime reading, truth, faults, counters (LinkDAQ).

Options (besides the common ones of maglev.drivers.base):

    timeout=S       lockstep: deadline for the sample that answers a coil command (default 0.1: no
                    deadline is physical there, and a loaded machine may pause a process for
                    milliseconds). Realtime: how long one read waits for its conversion (default
                    0.0005, half a 1 kHz period, so a late answer never costs the period): past it the
                    read returns the newest sample it has, counted in ``late_samples`` (and in
                    ``held_uses`` when that sample had already been returned).
    silence=S       realtime: the silence budget. A read raises DaqTimeoutError, naming the budget and
                    the silence it measured, once the link has left a conversion unanswered for longer
                    than S. Default 0.05 s, from the rig's physics: the loop holds its last command
                    through a silence, and the levitated ball is unstable with a time constant of
                    sqrt(h/2g) = 28 ms at 15 mm; over 50 ms a typical state error (20 um, 1 mm/s) and
                    the change of the disturbance grow to about 0.3 mm, which the loop recovers, while
                    at 100 ms they are millimetres (and the emulator's watchdog cuts the coil there).
    open_timeout=S  deadline for the emulator's first answer when opening (default 2)
    truth=0|1       ask for the truth message after each sample (default 1; truth() then returns None)
    reset=0|1       reset the emulated rig when opening (default 1): every open starts at t = 0
    seed=N, case=N  reset with this seed / select this disturbance case when opening

Lockstep (the emulator's default mode): write_ao on the coil channel sends the command and waits for
the next period's sample; read_ai returns the held sample (an AI channel or range not yet in the
sample is requested from the emulator once, then sent with every sample). Realtime: read_ai is a
software-triggered conversion, as on the PCI-1711: it sends CONVERT with a fresh tag and waits (up to
``timeout``) for the sample stamped with it, or takes the answer to the conversion prefetch() started
ahead of the period; write_ao sends the command and returns. The link carries
no digital lines: DO is kept here and DI reads it back (a loopback, as on sim://).

One client per link: the port is locked (flock) and marked exclusive (TIOCEXCL) when opened, and the
emulator refuses a reset while another controller's session is live; both give DaqBusyError, "the rig
is in use". close() drives 0 V and releases the session.

Faults the emulator reports in its Status reach the controller: a watchdog trip or a frozen sensor
makes the next read raise DaqFaultError; bad frames it received are an event. Each is recorded in
``daq.events`` (``{"at": clock(), "event": name, "detail": text}``).

Counters in daq.stats: timeouts, late_samples, held_uses, crc_errors, seq_gaps, stale_samples,
frames_ok, short_frames, bad_version, unknown_type, bad_payload, framing_errors, frames_tx,
link_errors, watchdog_flags.
"""
from __future__ import annotations

import abc
import time

from maglev.hil import checks, wire
from maglev.hil.disturbance import check_case
from maglev.hil.wire import Sample, Status, TruthMsg

from .base import DAQ
from .errors import DaqBusyError, DaqFaultError, DaqLinkError, DaqTimeoutError, DaqValueError
from .ttylock import write_tty


def flag(text: str) -> bool:
    """A URL switch: 1/true/yes/on or 0/false/no/off."""
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise ValueError("expected 0 or 1")


def positive_int(text: str) -> int:
    """A URL option that counts something (bit/s, a port): an integer >= 1."""
    try:
        x = int(text)
    except ValueError:
        x = 0
    if x < 1:
        raise ValueError("must be a positive integer")
    return x


def positive_seconds(text: str) -> float:
    x = float(text)
    if not x > 0.0 or x == float("inf"):
        raise ValueError("must be a positive number of seconds")
    return x


LINK_OPTIONS = {"timeout": positive_seconds, "open_timeout": positive_seconds, "silence": positive_seconds,
                "truth": flag, "reset": flag, "seed": int, "case": int}

LOCKSTEP_TIMEOUT = 0.1     # s, default deadline against a lockstep emulator
REALTIME_WAIT = 0.0005     # s, default wait of one realtime conversion
SILENCE_BUDGET = 0.05      # s, default realtime silence budget (see the module docstring)
_LINK_STATS = ("timeouts", "late_samples", "held_uses", "stale_samples", "frames_tx", "link_errors",
               "watchdog_flags")


class LinkDAQ(DAQ):
    """What both HIL links share: the held sample, lockstep/realtime reading, truth, faults, counters.

    A link backend opens its link, calls ``super().__init__(board, **common)``, then
    ``_setup(...)`` with the link options and its decoder's counters, then ``_start()`` (the opening
    handshake). It implements the link hooks:

        _send_command(channel, code, range_index)   one AO command to the emulator
        _send_control(op, arg)                      one wire.Control to the emulator
        _poll(timeout)                              take what arrives (waiting up to timeout) and
                                                    hand each message to _on_message; DaqLinkError
                                                    if the link is gone
        _close_link()                               release the link (after the safe state)

    and may use _write_tty(fd, data) to write a raw tty within the link's timeout.
    """

    url_options = LINK_OPTIONS
    link_name = ""

    @abc.abstractmethod
    def _send_command(self, channel: int, code: int, range_index: int) -> None:
        """Send one AO command."""

    @abc.abstractmethod
    def _send_control(self, op: int, arg: int) -> None:
        """Send one control message."""

    @abc.abstractmethod
    def _poll(self, timeout: float) -> None:
        """Process what arrives within timeout; DaqLinkError if the link is gone."""

    @abc.abstractmethod
    def _close_link(self) -> None:
        """Release the link."""

    def _write_tty(self, fd: int, data: bytes) -> None:
        """All of data into the link's non-blocking tty within `timeout`: TimeoutError (output blocked)
        or the OSError of the write; the backend says what either means for its link."""
        write_tty(fd, data, self.timeout)

    def _setup(self, *, timeout, open_timeout, silence, truth, reset, seed, case, decoder_stats):
        for name, v in (("timeout", timeout), ("open_timeout", open_timeout), ("silence", silence)):
            if v is None and name != "open_timeout":
                continue
            if not (isinstance(v, (int, float)) and 0.0 < v < float("inf")):
                raise DaqValueError(f"{self.url}: {name} must be a positive number of seconds, got {v!r}")
        if seed is not None:
            checks.seed(self.url, seed, error=DaqValueError)
        if case is not None:
            try:
                check_case(case)
            except ValueError as exc:
                raise DaqValueError(f"{self.url}: {exc}") from None
        self._timeout_given = timeout
        self.timeout = float(timeout) if timeout is not None else LOCKSTEP_TIMEOUT
        self.open_timeout = float(open_timeout)
        self.silence = float(silence) if silence is not None else SILENCE_BUDGET
        self._want_truth = bool(truth)
        self._reset = bool(reset)
        self._seed = seed
        self._case = case
        # One dict for everything: the decoder counts straight into daq.stats.
        self.stats.update(decoder_stats)
        for k in _LINK_STATS:
            self.stats[k] = 0
        self._held = {}            # channel -> (range index, code) of the held sample
        self._period = -1          # its period (lockstep) or conversion tag (realtime)
        self._returned = -1        # realtime: the period last returned by a read
        self._tag = 0              # realtime: the last conversion tag sent
        self._prefetched = False   # realtime: that conversion was started by prefetch(), not yet read
        self._asked_at = None      # realtime: when the oldest conversion still unanswered was sent
        self._truth_msg = None
        self._opening = False      # during the handshake (see _start)
        self.status = None         # the emulator's last Status
        self.realtime = False
        self.events = []
        self._fault = None
        self._do = 0

    # ------------------------------------------------------------------------- messages in
    def _on_message(self, msg) -> None:
        cls = msg.__class__
        if cls is Sample:
            p = msg.period
            self._asked_at = None      # the link answers: whatever silence there was has ended
            if self._opening:
                # Whatever the emulator still sent to a previous session may come first; the reset's
                # period-0 sample then counts, older or not.
                if p == 0:
                    self._reset_seen = True
                    self._status_after = False
                if p != self._period:
                    self._period = p
                    self._held = {}
            if p > self._period:
                self._period = p
                self._held = {ch: (rng, code) for ch, rng, code in msg.codes}
            elif p == self._period:  # the answer to an AI channel request: same period, more channels
                for ch, rng, code in msg.codes:
                    self._held[ch] = (rng, code)
            else:
                self.stats["stale_samples"] += 1
        elif cls is TruthMsg:
            self._truth_msg = msg
        elif cls is Status:
            self._on_status(msg)

    def _on_status(self, msg) -> None:
        old = self.status.flags if self.status is not None else 0
        self.status = msg
        self._status_after = True
        self.realtime = bool(msg.flags & wire.FLAG_REALTIME)
        if self._opening:
            if msg.flags & wire.FLAG_BUSY:
                raise DaqBusyError(f"{self.link_name}: the rig is in use: the emulator refused to reset it "
                                   "under another controller's live session")
            return   # what a previous session left in the port says nothing of this one
        rising = msg.flags & ~old
        if rising & wire.FLAG_WATCHDOG:
            self.stats["watchdog_flags"] += 1
            self._event("watchdog", "the emulator's watchdog cut the coil to 0 V (no valid coil command "
                                    "within its watchdog time)", fault=True)
        if rising & wire.FLAG_FROZEN:
            self._event("sensor_frozen", "the emulator reports its sensor frozen", fault=True)
        if rising & wire.FLAG_PEER_ERRORS:
            self._event("peer_errors", f"the emulator received {msg.rx_bad} bad frame(s) from this controller")
        if msg.flags & wire.FLAG_BUSY:
            self._event("busy", "another opener tried to reset the rig during this session")

    def _event(self, name: str, detail: str, fault: bool = False) -> None:
        self.events.append({"at": time.monotonic(), "event": name, "detail": detail})
        if fault and self._fault is None:
            self._fault = f"{self.link_name}: {detail}"

    def _wait(self, done, what, timeout: float | None = None) -> None:
        """Poll the link until done() or the deadline; DaqTimeoutError names the link and the wait.

        what: the text, or on the hot paths a callable giving it (formatted only on a timeout)."""
        if done():
            return
        t = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + t
        while True:
            self._poll(deadline - time.monotonic())
            if done():
                return
            if time.monotonic() >= deadline:
                self.stats["timeouts"] += 1
                if callable(what):
                    what = what()
                raise DaqTimeoutError(f"{self.link_name}: no {what} within {t * 1e3:.3g} ms "
                                      f"(emulator stopped, stalled or unreachable?)")

    # ------------------------------------------------------------------------- the DAQ hooks
    def _start(self) -> None:
        """Handshake: configure the sensor channel, truth, reset; wait for the emulator's answer,
        asking again every 0.2 s (a frame of it may be lost on a faulty link) until open_timeout."""
        # Reset first: its period-0 sample is then the first one we hold, and the channel request
        # that follows answers in the same period.
        ch = self.sensor_channel
        r = self._ai_cfg[ch][0]
        resetting = self._reset or self._case is not None or self._seed is not None
        self._opening = True
        deadline = time.monotonic() + self.open_timeout
        while True:
            self._reset_seen = not resetting
            self._status_after = False
            if self._case is not None:
                self._send_control(wire.OP_CASE, self._case)
            if self._reset or self._seed is not None:
                self._send_control(wire.OP_RESET, -1 if self._seed is None else self._seed)
            self._send_control(wire.OP_AI_CONFIG, wire.ai_config_arg(ch, r))
            self._send_control(wire.OP_TRUTH, int(self._want_truth))
            self._send_control(wire.OP_STATUS, 0)
            left = deadline - time.monotonic()
            try:
                self._wait(lambda: self._reset_seen and self._status_after and self._held.get(ch, (None,))[0] == r,
                           "answer to the opening handshake", min(0.2, max(left, 1e-3)))
                break
            except DaqTimeoutError:
                if time.monotonic() >= deadline:
                    raise DaqTimeoutError(f"{self.link_name}: no answer to the opening handshake within "
                                          f"{self.open_timeout * 1e3:.3g} ms (is `maglev hil serve` running "
                                          "on this port?)") from None
        self._opening = False
        self._tag = self._period if self._period > 0 else 0
        if self._timeout_given is None:
            self.timeout = REALTIME_WAIT if self.realtime else LOCKSTEP_TIMEOUT
        if self.realtime and self.timeout > self.silence:
            raise DaqValueError(f"{self.url}: timeout={self.timeout:g} s (one read's wait) exceeds the silence "
                                f"budget silence={self.silence:g} s: give silence >= timeout")

    def _read_ai_code(self, channel: int, range_index: int, aref: int) -> int:
        held = self._held.get(channel)
        if held is None or held[0] != range_index:
            self._send_control(wire.OP_AI_CONFIG, wire.ai_config_arg(channel, range_index))
            self._wait(lambda: self._held.get(channel, (None,))[0] == range_index,
                       f"sample of AI {channel} (range index {range_index})",
                       max(self.timeout, self.silence) if self.realtime else None)
            held = self._held[channel]
        if self.realtime:
            self._convert()
            held = self._held.get(channel, held)
        if self._fault is not None:
            raise DaqFaultError(self._fault)
        return held[1]

    def prefetch(self, channel: int) -> None:
        """Realtime: start the next read's conversion now, so that its answer is there when the read
        comes (the executive calls this a fixed lead before each period). Elsewhere: nothing."""
        if not self.realtime or self._prefetched or self._fault is not None:
            return
        self._tag = (self._tag + 1) & 0xFFFFFFFF
        self._send_control(wire.OP_CONVERT, self._tag)
        if self._asked_at is None:
            self._asked_at = time.monotonic()
        self._prefetched = True

    def _fresh(self) -> bool:
        if self._period != self._tag:
            return False
        m = self._truth_msg
        return not self._want_truth or (m is not None and m.period == self._tag)

    def _convert(self) -> None:
        """One software-triggered conversion: ask, wait up to `timeout`, else count it late and go on
        with the newest sample held; past the silence budget, fail naming it."""
        clock = time.monotonic
        if self._prefetched:
            self._prefetched = False   # asked already: wait for that one's answer
        else:
            self._tag = (self._tag + 1) & 0xFFFFFFFF
            self._send_control(wire.OP_CONVERT, self._tag)
            if self._asked_at is None:
                self._asked_at = clock()
        deadline = clock() + self.timeout
        while True:
            self._poll(deadline - clock())
            if self._fresh():
                break
            now = clock()
            if now >= deadline:
                self._poll(0.0)   # this process may have been descheduled past the deadline: look again
                if self._fresh():
                    break
                st = self.stats
                st["late_samples"] += 1
                if self._period == self._returned:
                    st["held_uses"] += 1
                # Silence is the link's: from the oldest request it left unanswered, not from the last
                # sample (a controller that was itself descheduled has heard nothing either).
                silent = now - self._asked_at if self._asked_at is not None else 0.0
                if silent > self.silence:
                    st["timeouts"] += 1
                    raise DaqTimeoutError(f"{self.link_name}: no sample for {silent * 1e3:.0f} ms, past the "
                                          f"silence budget of {self.silence * 1e3:.0f} ms (URL option silence=S; "
                                          "emulator stopped, stalled or unreachable?)")
                break
        self._returned = self._period

    def _write_ao_code(self, channel: int, range_index: int, code: int) -> None:
        self._send_command(channel, code, range_index)
        if channel == self.coil_channel and not self.realtime:
            p = self._period
            self._wait(lambda: self._period > p, lambda: f"sample of period {p + 1} after the coil command")

    def _read_di(self) -> int:
        return self._do  # no digital lines on the link: DI reads back DO, as on sim://

    def _write_do(self, mask: int) -> None:
        self._do = mask

    def _truth(self):
        if not self._want_truth:
            return None
        m = self._truth_msg
        if m is None or m.period != self._period:
            if self.realtime and m is not None:
                return m.truth   # a late conversion's
            self._wait(lambda: self._truth_msg is not None and self._truth_msg.period == self._period,
                       lambda: f"truth of period {self._period}")
            m = self._truth_msg
        return m.truth

    def _safe_state(self) -> None:
        """0 V on every AO channel, coil first, then release the session, without waiting for the
        answer: the link may be why we are closing, and the emulator's watchdog covers a lost frame.

        If the link had already failed (the emulator closed it: that error reached the caller), a
        failed 0 V write is counted (io_errors) but not raised again: there is no coil behind a closed
        link, and the emulator drove its own to 0 V when its peer went away. Raising here would only
        hide the first error and stop the caller from keeping its log."""
        ao = self.board.ao
        failed_before = self.stats["link_errors"] > 0
        first_error = None
        for ch in [self.coil_channel] + [c for c in range(ao.n_channels) if c != self.coil_channel]:
            r = self._ao_cfg[ch]
            try:
                self._send_command(ch, ao.from_phys(0.0, r), r)
                self.stats["safe_state_writes"] += 1
            except DaqLinkError as exc:
                self.stats["io_errors"] += 1
                first_error = first_error or exc
        if first_error is not None:
            if failed_before:
                return
            raise first_error
        # Take the emulator's answer to the coil's 0 V, so that nothing of this session is left in the
        # port for the next one; a silent link is not an error here.
        p = self._period
        try:
            if not self.realtime:
                self._wait(lambda: self._period > p, "answer to 0 V")
            self._send_control(wire.OP_RELEASE, 0)
        except (DaqTimeoutError, DaqLinkError):
            pass

    def _close(self) -> None:
        self._close_link()
