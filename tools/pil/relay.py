"""The relay between the emulator's pty and the target's tty: the wire protocol passes unchanged both
ways; the emulator's Truth of each period (the target has no use for it) and the target's LOG row of
each period and final REPORT (the emulator has none) are taken out and recorded. Each LOG row joined
with the Truth of its period is the experiment's log row (maglev.firmware.period.LOG_COLUMNS).
"""
from __future__ import annotations

import os
import select
import struct
import time
import zlib

import numpy as np

from maglev.firmware import control
from maglev.firmware import framing
from maglev.firmware.period import LOG_COLUMNS
from maglev.firmware.target import LOG_PAYLOAD, NO_HEAP, REPORT_HEAD
from maglev.hil import wire

IDLE_S = 10.0          # the target silent this long (no byte) ends the run
# Which half of a log row comes from where: the Truth gives the true columns (the TruthMsg field of
# each), the target's LOG the others, in LOG_COLUMNS order after its period number k.
FROM_TRUTH = {"h_true": "h", "Delta_true": "delta_true"}
FROM_TARGET = tuple(c for c in LOG_COLUMNS if c not in FROM_TRUTH)
_LOG = struct.Struct(f"<I{len(FROM_TARGET)}d")
_TRUTH_AT = [LOG_COLUMNS.index(c) for c in FROM_TRUTH]
_TARGET_AT = [LOG_COLUMNS.index(c) for c in FROM_TARGET]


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
        self.truth = np.full((n, len(FROM_TRUTH)), np.nan)
        self.rows = np.full((n, len(FROM_TARGET)), np.nan)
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
                self.truth[msg.period] = [getattr(msg, f) for f in FROM_TRUTH.values()]
                self.have_truth[msg.period] = True
            self.stats["truth"] += 1
            return
        self._tx[self.tgt] += enc + b"\x00"
        self.stats["to_target"] += 1

    def _from_target(self, enc: bytes) -> None:
        body = _body(enc)
        ftype = body[1] if body is not None else None
        if ftype == framing.LOG and len(body) == 4 + LOG_PAYLOAD:
            k, *row = _LOG.unpack_from(body, 4)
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

    def log(self, periods: int):
        """The experiment's log of periods 0..periods-1 (LOG_COLUMNS): each LOG row joined with the
        Truth of its period. RuntimeError if one of either has not arrived."""
        missing = int(np.count_nonzero(~self.have_row[:periods]) + np.count_nonzero(~self.have_truth[:periods]))
        if missing:
            raise RuntimeError(f"{missing} log rows or truths of periods 0..{periods - 1} did not arrive")
        log = np.empty((periods, len(LOG_COLUMNS)))
        log[:, _TARGET_AT] = self.rows[:periods]
        log[:, _TRUTH_AT] = self.truth[:periods]
        return log


def run_frame(law: str, periods: int, case: int, seed: int, check: int) -> bytes:
    """A 0x00 (ends whatever the target's decoder holds), then RUN."""
    payload = struct.pack("<BIBII", control.LAWS.index(law), periods, case, seed, check)
    return b"\x00" + wire._frame(framing.RUN, 0, payload)


