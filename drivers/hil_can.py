"""``hil-can:<python-can interface>:<channel>``: the emulated rig in another process, over CAN.

    hil-can:slcan:/dev/pts/6         the pty the emulator serves as an slcan adapter (no vcan needed)
    hil-can:socketcan:vcan0          where a (virtual) SocketCAN interface exists

Messages are hil/maglev.dbc, encoded and decoded with cantools (hil.can_codec). Options: those of
hil-serial (timeout, silence, open_timeout, truth, reset, seed, case; see drivers.hil_serial: the
same lockstep and realtime behaviour, faults and one-client rule) plus

    bitrate=N      passed to the python-can bus (default: the interface's own)
    fast_read=0|1  slcan only: read whatever the tty holds in one call instead of python-can's one
                   byte per call (default 1; same protocol, same bus class, ~10x less CPU per frame)
"""
from __future__ import annotations

import os
import select
import time

from hil import can_codec

from .board import PCI1711
from .errors import DaqBusyError, DaqLinkError, DaqValueError
from .hil_serial import LINK_OPTIONS, LinkDAQ, _flag, lock_exclusive, mark_tty_exclusive, release_exclusive


def _slcan_bulk_class():
    """python-can's slcanBus with a _read that takes every waiting byte at once.

    slcanBus._read returns the next CR- or BEL-terminated line (or None at the timeout) but fetches it
    with one pyserial read(1) per byte, ~6 us each: 130 us for one 8-byte frame. This override keeps
    that contract and buffer and only changes how the bytes are fetched (one os.read of all that is
    waiting); _write likewise sends a line
    with one os.write (pyserial's write + flush cost ~8 us on a pty).
    """
    from can.interfaces.slcan import slcanBus

    if not (hasattr(slcanBus, "_read") and hasattr(slcanBus, "LINE_TERMINATOR")):
        return slcanBus  # a python-can whose internals differ: use it as it is

    class SlcanBulkRead(slcanBus):
        def _write(self, string):
            # One os.write instead of pyserial's write + select + tcdrain (a pty has no line to drain).
            data = string.encode() + self.LINE_TERMINATOR
            try:
                fd = self.serialPortOrig.fileno()
            except Exception:
                return super()._write(string)
            view = memoryview(data)
            while view:
                try:
                    view = view[os.write(fd, view):]
                except BlockingIOError:
                    select.select([], [fd], [], 0.1)

        def _read(self, timeout):
            # pyserial's in_waiting + read cost an ioctl and a select per call, which dominate a
            # frame's CPU time on a VM: the tty is non-blocking, so read it directly.
            buf = self._buffer
            ser = self.serialPortOrig
            try:
                fd = ser.fileno()
            except Exception:
                fd = None
            deadline = None
            ready = False
            while True:
                i = buf.find(b"\r")
                j = buf.find(b"\a")
                if i < 0 or 0 <= j < i:
                    i = j
                if i >= 0:
                    line = buf[:i + 1].decode("ascii", "replace")
                    del buf[:i + 1]
                    return line
                if fd is None:
                    chunk = ser.read(1)
                else:
                    # pyserial sets VMIN = VTIME = 0, so an empty tty reads b"" rather than EAGAIN;
                    # b"" after select said readable is a hang-up (pyserial reports it the same way).
                    try:
                        chunk = os.read(fd, 65536)
                    except BlockingIOError:
                        chunk = b""
                    if not chunk and ready:
                        raise ConnectionError(f"{ser.port}: readable but no data (the emulator closed the link)")
                    ready = False
                if chunk:
                    buf += chunk
                    continue
                if deadline is None:
                    deadline = time.monotonic() + (timeout if timeout is not None else 1e9)
                left = deadline - time.monotonic()
                if left <= 0.0:
                    return None
                if fd is not None:
                    ready = bool(select.select([fd], [], [], left)[0])

    return SlcanBulkRead


class HilCanDAQ(LinkDAQ):
    """The CAN link over any python-can bus."""

    scheme = "hil-can"
    url_options = {**LINK_OPTIONS, "bitrate": int, "fast_read": _flag}

    def __init__(self, target: str, *, timeout: float | None = None, open_timeout: float = 2.0,
                 silence: float | None = None, truth: bool = True, reset: bool = True, seed: int | None = None,
                 case: int | None = None, bitrate: int | None = None, fast_read: bool = True, **common):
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
                cls = _slcan_bulk_class() if fast_read else can.interfaces.slcan.slcanBus
                # No 2 s pause after opening: the pty is no Arduino that resets on open.
                self._bus = cls(channel=channel, sleep_after_open=0, **kw)
            else:
                self._bus = can.Bus(interface=interface, channel=channel, **kw)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            self._release_lock()
            raise DaqLinkError(f"{self.link_name}: cannot open the bus: {exc}") from exc
        try:
            self._dec = can_codec.CanDecoder(can_codec.TO_CONTROLLER_IDS)
            self._enc = can_codec.CanEncoder()
            super().__init__(PCI1711, **common)
            if interface == "slcan":
                mark_tty_exclusive(self._bus.serialPortOrig.fileno())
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

    def _poll(self, timeout: float) -> None:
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
