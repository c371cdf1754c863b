"""``hil-can:<python-can interface>:<channel>``: the emulated rig in another process, over CAN.

    hil-can:slcan:/dev/pts/6         the pty the emulator serves as an slcan adapter (no vcan needed)
    hil-can:socketcan:vcan0          where a (virtual) SocketCAN interface exists

Messages are hil/maglev.dbc, encoded and decoded with cantools (hil.can_codec). Options: those of
hil-serial (timeout, silence, open_timeout, truth, reset, seed, case; see drivers.hil_serial: the
same lockstep and realtime behaviour, faults and one-client rule) plus

    bitrate=N      passed to the python-can bus (default: the interface's own)
    direct=0|1     slcan only: python-can opens and closes the adapter (its O, C and bit-rate
                   commands), and the frames' lines are then written and parsed here on the same tty
                   (default 1). python-can's slcan bus builds a Message and a line per frame in
                   Python, about 40 us each way; a realtime conversion with truth is 8 frames, so
                   that alone would take a third of a 1 kHz period. 0 sends and receives through
                   python-can's bus (the same lines on the wire).
"""
from __future__ import annotations

import os
import select

from hil import can_codec
from hil.slcan import parse_frame, slcan_line

from .board import PCI1711
from .errors import DaqBusyError, DaqLinkError, DaqValueError
from .hil_serial import (LINK_OPTIONS, LinkDAQ, _flag, lock_exclusive, mark_tty_exclusive, read_tty,
                         release_exclusive)

_MAX_LINE = 64


class HilCanDAQ(LinkDAQ):
    """The CAN link over any python-can bus."""

    scheme = "hil-can"
    url_options = {**LINK_OPTIONS, "bitrate": int, "direct": _flag}

    def __init__(self, target: str, *, timeout: float | None = None, open_timeout: float = 2.0,
                 silence: float | None = None, truth: bool = True, reset: bool = True, seed: int | None = None,
                 case: int | None = None, bitrate: int | None = None, direct: bool = True, **common):
        import can

        interface, sep, channel = target.partition(":")
        if not sep or not interface or not channel:
            raise DaqValueError(f"hil-can:{target}: expected hil-can:<python-can interface>:<channel>, "
                                "e.g. hil-can:slcan:/dev/pts/6 or hil-can:socketcan:vcan0")
        self.link_name = f"hil-can:{interface}:{channel}"
        self._can = can
        # No acceptance filter: the link is meant to be dedicated, so a foreign frame is counted
        # (unknown_type) rather than silently dropped by the interface.
        kw = {}
        if bitrate is not None:
            kw["bitrate"] = bitrate
        # slcan: take the one-client lock before python-can opens the tty, since opening writes adapter
        # commands (O, C) that would close the adapter under the controller already using it.
        self._lock_fd = None
        if interface == "slcan":
            try:
                self._lock_fd = os.open(channel, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            except OSError as exc:
                raise DaqLinkError(f"{self.link_name}: cannot open the bus: {exc}") from exc
            try:
                lock_exclusive(self._lock_fd, self.link_name, tty_exclusive=False)
            except DaqBusyError:
                os.close(self._lock_fd)
                raise
        try:
            if interface == "slcan":
                from can.interfaces.slcan import slcanBus

                # No 2 s pause after opening: the pty is no Arduino that resets on open.
                self._bus = slcanBus(channel=channel, sleep_after_open=0, **kw)
            else:
                self._bus = can.Bus(interface=interface, channel=channel, **kw)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            self._release_lock()
            raise DaqLinkError(f"{self.link_name}: cannot open the bus: {exc}") from exc
        try:
            self._dec = can_codec.CanDecoder(can_codec.TO_CONTROLLER_IDS)
            self._enc = can_codec.CanEncoder()
            super().__init__(PCI1711, **common)
            # The lock's descriptor is the same tty, raw since pyserial set it up: the direct lines use it.
            self._fd = self._lock_fd if (interface == "slcan" and direct) else None
            self._rxbuf = bytearray()
            if self._lock_fd is not None:
                mark_tty_exclusive(self._lock_fd)
            self._setup(timeout=timeout, open_timeout=open_timeout, silence=silence, truth=truth, reset=reset,
                        seed=seed, case=case, decoder_stats=self._dec.stats)
            self._dec.stats = self.stats
            self._start()
        except BaseException:
            self._bus.shutdown()
            self._release_lock()
            raise

    def _release_lock(self) -> None:
        if self._lock_fd is not None:
            release_exclusive(self._lock_fd)
            os.close(self._lock_fd)
            self._lock_fd = None

    def _send_frames(self, frames) -> None:
        if self._fd is not None:
            self._write_lines(b"".join([slcan_line(arb_id, data) for arb_id, data in frames]))
            self.stats["frames_tx"] += len(frames)
            return
        can = self._can
        try:
            for arb_id, data in frames:
                self._bus.send(can.Message(arbitration_id=arb_id, data=data, is_extended_id=False))
        except (can.CanError, OSError, ValueError) as exc:
            self.stats["link_errors"] += 1
            raise DaqLinkError(f"{self.link_name}: sending to the emulator failed: {exc} (emulator gone?)") from exc
        self.stats["frames_tx"] += len(frames)

    def _send_command(self, channel: int, code: int, range_index: int) -> None:
        self._send_frames(self._enc.command(channel, code, range_index))

    def _send_control(self, op: int, arg: int) -> None:
        self._send_frames(self._enc.control(op, arg))

    def _write_lines(self, data: bytes) -> None:
        fd = self._fd
        view = memoryview(data)
        try:
            while view:
                try:
                    view = view[os.write(fd, view):]
                except BlockingIOError:
                    if not select.select([], [fd], [], self.timeout)[1]:
                        raise OSError("the adapter takes no more bytes") from None
        except OSError as exc:
            self.stats["link_errors"] += 1
            raise DaqLinkError(f"{self.link_name}: sending to the emulator failed: {exc} (emulator gone?)") from exc

    def _poll_lines(self, timeout: float) -> None:
        """Read what the tty holds (waiting up to timeout for the first byte) and decode its lines."""
        try:
            data = read_tty(self._fd, timeout)
        except OSError as exc:
            self.stats["link_errors"] += 1
            raise DaqLinkError(f"{self.link_name}: the emulator closed the link ({exc})") from exc
        if not data:
            return
        buf = self._rxbuf
        buf += data
        dec = self._dec.feed
        on = self._on_message
        start = 0
        n = len(buf)
        while start < n:
            cr = buf.find(b"\r", start)
            bel = buf.find(b"\a", start)
            end = cr if bel < 0 or 0 <= cr < bel else bel
            if end < 0:
                break
            line = bytes(buf[start:end])
            start = end + 1
            if not line:
                continue   # an adapter's acknowledgement (CR) or refusal (BEL) of a command
            frame = parse_frame(line) if line[0] in b"tTrR" else None
            if frame is None:
                self.stats["framing_errors"] += 1
                continue
            m = dec(frame[0], frame[1], frame[2], frame[3])
            if m is not None:
                on(m)
        del buf[:start]
        if len(buf) > _MAX_LINE:
            self.stats["framing_errors"] += 1
            buf.clear()

    def _poll(self, timeout: float) -> None:
        if self._fd is not None:
            return self._poll_lines(timeout)
        can = self._can
        bus = self._bus
        dec = self._dec.feed
        on = self._on_message
        t = max(timeout, 0.0)
        while True:
            try:
                msg = bus.recv(t)
            except ValueError:  # python-can's slcan parser on a damaged line (bad hex)
                self.stats["framing_errors"] += 1
                continue
            except (can.CanError, OSError) as exc:
                self.stats["link_errors"] += 1
                raise DaqLinkError(f"{self.link_name}: the emulator closed the link ({exc})") from exc
            if msg is None:
                return
            m = dec(msg.arbitration_id, msg.data, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame)
            if m is not None:
                on(m)
            t = 0.0  # then take whatever else is already there, without waiting

    def _close_link(self) -> None:
        try:
            self._bus.shutdown()
        except (self._can.CanError, OSError):
            pass
        self._release_lock()
