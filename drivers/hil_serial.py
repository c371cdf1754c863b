"""``hil-serial:<pyserial port or URL>``: the emulated rig in another process, over framed serial.

    hil-serial:/dev/pts/5?timeout=0.1&truth=1&reset=1
    hil-serial:/dev/ttyUSB0?baud=115200      a USB-serial adapter at 115200 bit/s

The byte-level protocol (frames, COBS, CRC-32, the state machine) is docs/protocol.md.

The emulator (``maglev hil serve --link serial``) prints the URL to open. Options: those of every
HIL link (timeout, silence, open_timeout, truth, reset, seed, case: maglev.drivers.link, with the
link's lockstep and realtime behaviour, faults, one-client rule and counters), the common ones of
maglev.drivers.base, and

    baud=N          bits per second of a real serial port, a positive integer (default 1000000, the
                    emulator's default; a pty ignores it). Both ends of a real line must agree, so give
                    ``maglev hil serve --port ... --baud N`` the same N. The earlier name ``baudrate``
                    is not an alias: like every unknown option it is refused, and the message lists
                    ``baud``.
"""
from __future__ import annotations

import errno

from maglev.hil import wire

from .board import PCI1711
from .errors import DaqBusyError, DaqLinkError, DaqTimeoutError, DaqValueError
from .link import LINK_OPTIONS, LinkDAQ, positive_int
from .ttylock import lock_exclusive, read_tty, release_exclusive


class HilSerialDAQ(LinkDAQ):
    """The framed serial link (maglev.hil.wire) over any pyserial port: a pty from the emulator, a USB-serial
    adapter, socket://host:port, ..."""

    scheme = "hil-serial"
    url_options = {**LINK_OPTIONS, "baud": positive_int}

    def __init__(self, target: str, *, timeout: float | None = None, open_timeout: float = 2.0,
                 silence: float | None = None, truth: bool = True, reset: bool = True, seed: int | None = None,
                 case: int | None = None, baud: int = wire.DEFAULT_BAUD, **common):
        import serial

        if not target:
            raise DaqValueError("hil-serial: needs a port, e.g. hil-serial:/dev/pts/5 (the emulator prints it)")
        self.link_name = f"hil-serial:{target}"
        if not (isinstance(baud, int) and not isinstance(baud, bool) and baud > 0):
            raise DaqValueError(f"{self.link_name}: baud must be a positive integer, got {baud!r}")
        try:
            self._ser = serial.serial_for_url(target, baudrate=baud, timeout=0, write_timeout=1.0)
        except (serial.SerialException, ValueError) as exc:
            if getattr(exc, "errno", None) == errno.EBUSY:
                raise DaqBusyError(f"{self.link_name}: the rig is in use: another controller has this port "
                                   "open") from exc
            raise DaqLinkError(f"{self.link_name}: cannot open the port: {exc}") from exc
        self._serial = serial
        try:
            self._fd = self._ser.fileno()
        except Exception:  # URL handlers without a descriptor are read through pyserial
            self._fd = None
        try:
            if self._fd is not None:
                lock_exclusive(self._fd, self.link_name)
            self._ser.reset_input_buffer()
            self._dec = wire.FrameDecoder(wire.TO_CONTROLLER)
            super().__init__(PCI1711, **common)
            self._setup(timeout=timeout, open_timeout=open_timeout, silence=silence, truth=truth, reset=reset,
                        seed=seed, case=case, decoder_stats=self._dec.stats)
            self._dec.stats = self.stats
            self._seq = 0
            self._start()
        except BaseException:
            self._ser.close()
            raise

    def _write(self, data: bytes) -> None:
        fd = self._fd
        try:
            if fd is None:
                self._ser.write(data)
            else:
                self._write_tty(fd, data)
        except TimeoutError as exc:
            self.stats["timeouts"] += 1
            raise DaqTimeoutError(f"{self.link_name}: the emulator does not take frames ({exc})") from None
        except (OSError, self._serial.SerialException) as exc:
            self.stats["link_errors"] += 1
            raise DaqLinkError(f"{self.link_name}: writing to the emulator failed: {exc} "
                               "(emulator gone?)") from exc
        self.stats["frames_tx"] += 1

    def _send_command(self, channel: int, code: int, range_index: int) -> None:
        s = self._seq
        self._seq = (s + 1) & 0xFFFF
        self._write(wire.encode_command(s, channel, code, range_index))

    def _send_control(self, op: int, arg: int) -> None:
        s = self._seq
        self._seq = (s + 1) & 0xFFFF
        self._write(wire.encode(wire.Control(s, op, arg)))

    def _poll(self, timeout: float) -> None:
        fd = self._fd
        try:
            if fd is None:
                self._ser.timeout = max(timeout, 0.0)
                data = self._ser.read(max(1, self._ser.in_waiting))
            else:
                data = read_tty(fd, timeout)
                if not data:
                    return
        except (OSError, self._serial.SerialException) as exc:
            self.stats["link_errors"] += 1
            raise DaqLinkError(f"{self.link_name}: the emulator closed the link ({exc})") from exc
        on = self._on_message
        for msg in self._dec.feed(data):
            on(msg)

    def _close_link(self) -> None:
        if self._fd is not None:
            release_exclusive(self._fd)
        self._ser.close()
