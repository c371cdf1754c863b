"""The emulator's side of its links: the ports bytes travel through, and the framing on top of them.

Ports (a pty pair, any pyserial port or URL) read and write without ever blocking. Links (framed
serial, slcan CAN over a pty, any python-can bus) turn messages into units (a frame, an slcan line, a
CAN frame) and keep those the peer has not taken in a bounded queue: when the peer stops reading, the
oldest units are dropped and counted, so the emulator's loop, its watchdog and its signal handling
never wait on a reader.
"""
from __future__ import annotations

import errno
import os
import select
import tty
from collections import deque

from maglev.hil import wire
from maglev.hil.can_bus import open_bus
from maglev.hil.can_codec import CanDecoder, CanEncoder, TO_EMULATOR_IDS
from maglev.hil.faults import Faults, corrupt_bytes, corrupt_line
from maglev.hil.slcan import SlcanAdapter

# About 50 ms of the busiest traffic (slcan with truth at 1 kHz); past it a silent peer costs frames,
# not memory or time.
MAX_BACKLOG_BYTES = 64 * 1024
MAX_BACKLOG_UNITS = 2048


class PeerGone(ConnectionError):
    """The other end of the link went away (pty hangup, EOF)."""


# ------------------------------------------------------------------------------------------ ports

class PtyPort:
    """The emulator's end (master) of a pty pair; the peer opens `name` like a serial port.

    The emulator holds the slave open until the peer has spoken, so that the peer's later close is
    seen as a hangup (EIO on the master) rather than as "nobody has opened it yet". One client per
    link is the drivers' side: they lock the slave (flock, which holds for root too) and mark it
    exclusive (TIOCEXCL) once open.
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

    def write_some(self, data) -> int:
        """Write what the pty takes now; 0 when its buffer is full (the peer is not reading)."""
        try:
            return os.write(self.master, data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            if exc.errno == errno.EIO:
                raise PeerGone(f"{self.name}: the peer closed the pty") from exc
            raise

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
    """Any pyserial port or URL (/dev/ttyUSB0, socket://host:port, rfc2217://...), non-blocking."""

    def __init__(self, url: str, baud: int = wire.DEFAULT_BAUD):
        import serial

        try:
            self.ser = serial.serial_for_url(url, baudrate=baud, timeout=0, write_timeout=0)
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

    def write_some(self, data) -> int:
        try:
            n = self.ser.write(data)
        except self._serial.SerialTimeoutException:
            return 0
        except self._serial.SerialException as exc:
            raise PeerGone(f"{self.name}: {exc}") from exc
        return len(data) if n is None else n

    def peer_present(self) -> bool:
        return False

    def close(self) -> None:
        self.ser.close()


# ------------------------------------------------------------------------------------------ links

class _Link:
    """Emulator side of a link: receive() -> [Command | Control]; sample/truth/status queue units;
    flush(now) hands them to the port after the fault delay, without blocking."""

    def __init__(self, faults: Faults):
        self.faults = faults
        self._out = []          # units queued in this loop turn
        self._pending = deque()  # (due, units) while the delay fault holds them
        self._tx = deque()      # units waiting for the peer to read
        self._tx_bytes = 0
        self._head_sent = 0     # bytes of _tx[0] already written: a unit is never cut
        self.tx_stats = {"units_dropped": 0, "backlog_max_bytes": 0}

    def flush(self, now: float) -> None:
        if self._out:
            units, self._out = self._out, []
            if self.faults.delay_s > 0.0:
                self._pending.append((now + self.faults.delay_s, units))
            else:
                self._enqueue(units)
        while self._pending and self._pending[0][0] <= now:
            self._enqueue(self._pending.popleft()[1])
        if self._tx:
            self._drain()

    def next_due(self):
        return self._pending[0][0] if self._pending else None

    def backlog(self) -> bool:
        """Units wait for the peer: the loop then also wakes when the port can take more."""
        return bool(self._tx)

    def _enqueue(self, units) -> None:
        tx = self._tx
        for u in units:
            tx.append(u)
            self._tx_bytes += self._size(u)
        st = self.tx_stats
        if self._tx_bytes > st["backlog_max_bytes"]:
            st["backlog_max_bytes"] = self._tx_bytes
        while len(tx) > 1 and (self._tx_bytes > MAX_BACKLOG_BYTES or len(tx) > MAX_BACKLOG_UNITS):
            # The oldest whole unit goes; one being written stays, or the frame would be cut.
            i = 1 if self._head_sent else 0
            u = tx[i]
            del tx[i]
            self._tx_bytes -= self._size(u)
            st["units_dropped"] += 1

    @staticmethod
    def _size(unit) -> int:
        return len(unit)

    def _drain(self) -> None:
        """Bytes links: write what the port takes now, in one call."""
        tx = self._tx
        if len(tx) == 1 and not self._head_sent:
            n = self.port.write_some(tx[0])   # the usual case, one whole unit: no join, no copy
        else:
            buf = b"".join(tx)
            n = self.port.write_some(memoryview(buf)[self._head_sent:])
        n += self._head_sent
        while tx and n >= len(tx[0]):
            u = tx.popleft()
            n -= len(u)
            self._tx_bytes -= len(u)
        self._head_sent = n

    def _queue(self, unit, corrupt_fn) -> None:
        if self.faults.active:
            unit = self.faults.apply(unit, corrupt_fn)
            if unit is None:
                return
        self._out.append(unit)

    def reconnected(self) -> None:
        """A new peer: nothing of the old session is sent to it."""
        self.decoder.reset_sequence()
        self._out = []
        self._pending.clear()
        self._tx.clear()
        self._tx_bytes = 0
        self._head_sent = 0

    def peer_errors(self) -> int:
        """Bad input from the peer, of any layer (frames, slcan lines)."""
        return wire.bad_frames(self.stats)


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
        self._queue(wire.encode_sample(self._next(), period, codes), corrupt_bytes)

    def truth(self, period, tr) -> None:
        self._queue(wire.encode_truth(self._next(), period, tr), corrupt_bytes)

    def status(self, period, flags, coil_v, rx_ok, rx_bad, seq_gaps, trips) -> None:
        self._queue(wire.encode(wire.Status(self._next(), period, flags, coil_v, rx_ok, rx_bad, seq_gaps,
                                            trips)), corrupt_bytes)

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
            self._tx.append(reply)   # the adapter's answers bypass the fault injection: they are not CAN frames
            self._tx_bytes += len(reply)
        out = []
        dec = self.decoder.feed
        for arb_id, data, ext, remote in frames:
            m = dec(arb_id, data, ext, remote)
            if m is not None:
                out.append(m)
        return out

    def _frame(self, f) -> None:
        line = self.adapter.encode(*f)
        if line is not None:   # a closed adapter forwards nothing to the host
            self._queue(line, corrupt_line)

    def peer_errors(self) -> int:
        return super().peer_errors() + self.adapter.peer_errors()

    def close(self) -> None:
        self.port.close()


_ERROR_FRAME = ("error frame",)


class CanBusLink(_CanLink):
    """Any python-can bus (socketcan:vcan0, udp_multicast:239.74.163.2, ...): the controller opens the
    same interface:channel (and udp_multicast's port)."""

    def __init__(self, interface: str, channel: str, faults: Faults, port: int | None = None):
        super().__init__(faults)
        import can

        self._can = can
        kw = {} if port is None else {"port": port}
        try:
            # No acceptance filter: on a dedicated link a foreign frame is counted, not hidden.
            self.bus = open_bus(interface, channel, **kw)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise OSError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc
        self.url = f"hil-can:{interface}:{channel}" + ("" if port is None else f"?port={port}")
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

    @staticmethod
    def _size(unit) -> int:
        return 16   # a CAN frame on the wire, roughly

    def _drain(self) -> None:
        """Send until the bus refuses (its transmit queue is full); the rest waits in the backlog."""
        can = self._can
        tx = self._tx
        while tx:
            u = tx[0]
            if u is _ERROR_FRAME:
                msg = can.Message(is_error_frame=True, is_extended_id=False)
            else:
                msg = can.Message(arbitration_id=u[0], data=u[1], is_extended_id=False)
            try:
                self.bus.send(msg, timeout=0.0)
            except can.CanError:
                return
            tx.popleft()
            self._tx_bytes -= 16

    def peer_present(self) -> bool:
        return False

    def close(self) -> None:
        self.bus.shutdown()


def open_link(kind: str, port: str | None, faults: Faults, baud: int = wire.DEFAULT_BAUD):
    """kind 'serial' or 'can'; port None = a fresh pty pair (CAN: slcan over it)."""
    if kind == "serial":
        return SerialLink(PtyPort() if port is None else PyserialPort(port, baud), faults)
    if kind == "can":
        if port is None:
            return SlcanPtyLink(PtyPort(), faults)
        target, _, query = port.partition("?")
        interface, sep, channel = target.partition(":")
        if not sep or not interface or not channel:
            raise ValueError(f"--port {port!r}: for --link can give <python-can interface>:<channel>, "
                             "e.g. socketcan:vcan0 or udp_multicast:239.74.163.2?port=43113")
        return CanBusLink(interface, channel, faults, _udp_port(port, interface, query))
    raise ValueError(f"--link {kind!r}: must be serial or can")


def _udp_port(arg: str, interface: str, query: str) -> int | None:
    """The port= of `--port udp_multicast:GROUP?port=N`, the driver URL's option of the same name."""
    if not query:
        return None
    name, eq, value = query.partition("=")
    if name != "port" or not eq:
        raise ValueError(f"--port {arg!r}: the only option is port=N (of udp_multicast)")
    if interface != "udp_multicast":
        raise ValueError(f"--port {arg!r}: port= is an option of udp_multicast only")
    if not (value.isdigit() and 0 < int(value) < 65536):
        raise ValueError(f"--port {arg!r}: port must be a UDP port, 1..65535")
    return int(value)
