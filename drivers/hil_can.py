"""``hil-can:<python-can interface>:<channel>``: the emulated rig in another process, over CAN.

    hil-can:slcan:/dev/pts/6         the pty the emulator serves as an slcan adapter (no vcan needed)
    hil-can:socketcan:vcan0          where a (virtual) SocketCAN interface exists
    hil-can:udp_multicast:239.74.163.2?port=43113
                                     UDP multicast between processes, no kernel module: any machine
                                     (python-can's interface, with msgpack from the core install)
    hil-can:<interface>:<channel>    any other python-can interface (pcan, kvaser, gs_usb, ...)

Messages are hil/maglev.dbc (maglev.hil.can_codec; frames, bus load and the slcan lines: docs/protocol.md).
Options: those of every HIL link (timeout, silence, open_timeout, truth, reset, seed, case; see
maglev.drivers.link: the same lockstep and realtime behaviour, faults and one-client rule) plus

    bitrate=N      passed to the python-can bus (default: the interface's own)
    port=N         udp_multicast only: the UDP port (default 43113, python-can's); the emulator's
                   ``--port udp_multicast:GROUP?port=N`` must give the same. A rig is its group and
                   port: on Linux the bus hears its own group only, so two rigs may share a port.
    direct=0|1     slcan only: python-can opens and closes the adapter (its O, C and bit-rate
                   commands), and the frames' lines are then written and parsed here on the same tty
                   (default 1). python-can's slcan bus builds a Message and a line per frame in
                   Python, about 40 us each way; a realtime conversion with truth is 8 frames, so
                   that alone would take a third of a 1 kHz period. 0 sends and receives through
                   python-can's bus (the same lines on the wire).

truth= defaults to 1, except against a realtime emulator on a physical bus (is_physical below), where
it is 0: truth at 1 kHz takes six more 8-byte frames a period, 1.0-1.2 Mbit/s in all, more than a
1 Mbit/s bus carries (docs/protocol.md, bus load). A realtime run then scores the measured position,
as on a real card. Lockstep keeps truth on every bus: nothing there runs on the wall clock, the bus
only sets the pace (about 1 ms a period at 1 Mbit/s), and the experiment needs it. truth=1 forces it.
"""
from __future__ import annotations

import os
import re

from maglev.hil import can_codec
from maglev.hil import wire
from maglev.hil.can_bus import open_bus
from maglev.hil.slcan import parse_frame, slcan_line

from .board import PCI1711
from .errors import DaqBusyError, DaqLinkError, DaqValueError
from .link import LINK_OPTIONS, LinkDAQ, flag, positive_int
from .ttylock import lock_exclusive, mark_tty_exclusive, read_tty, release_exclusive

_MAX_LINE = 64
# Interfaces that carry frames between processes, with no bit rate to run out of.
_VIRTUAL = frozenset(("virtual", "udp_multicast"))
_PTY = re.compile(r"/dev/(pts/\d+|ttys\d+)$")   # Linux, macOS


def is_physical(interface: str, channel: str, sys_class_net: str = "/sys/class/net") -> bool:
    """Whether the bus is a CAN wire with a bit rate: not python-can's virtual or udp_multicast, not
    slcan on a pty (the emulator's), not a SocketCAN netdev without a device behind it (vcan, vxcan)."""
    if interface in _VIRTUAL:
        return False
    if interface == "slcan":
        return not _PTY.match(os.path.realpath(channel.partition("@")[0]))
    if interface == "socketcan":
        return os.path.exists(os.path.join(sys_class_net, channel, "device"))
    return True


class HilCanDAQ(LinkDAQ):
    """The CAN link over any python-can bus."""

    scheme = "hil-can"
    url_options = {**LINK_OPTIONS, "bitrate": int, "direct": flag, "port": positive_int}

    def __init__(self, target: str, *, timeout: float | None = None, open_timeout: float = 2.0,
                 silence: float | None = None, truth: bool | None = None, reset: bool = True,
                 seed: int | None = None, case: int | None = None, bitrate: int | None = None,
                 direct: bool = True, port: int | None = None, **common):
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
        if port is not None:
            if interface != "udp_multicast":
                raise DaqValueError(f"{self.link_name}: port= is an option of udp_multicast only")
            if not (isinstance(port, int) and 0 < port < 65536):
                raise DaqValueError(f"{self.link_name}: port must be a UDP port, 1..65535, got {port!r}")
            kw["port"] = port
            self.link_name += f"?port={port}"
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
                self._bus = open_bus(interface, channel, **kw)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            self._release_lock()
            raise DaqLinkError(f"{self.link_name}: cannot open the bus: {exc}") from exc
        try:
            self._dec = can_codec.CanDecoder(can_codec.TO_CONTROLLER_IDS)
            self._enc = can_codec.CanEncoder()
            super().__init__(PCI1711, **common)
            # The lock's descriptor is the same tty, raw since pyserial set it up: the direct lines use it.
            self._fd = self._lock_fd if (interface == "slcan" and direct) else None
            self._rxbuf = b""
            if self._lock_fd is not None:
                mark_tty_exclusive(self._lock_fd)
            self._setup(timeout=timeout, open_timeout=open_timeout, silence=silence,
                        truth=True if truth is None else truth, reset=reset, seed=seed, case=case,
                        decoder_stats=self._dec.stats)
            self._dec.stats = self.stats
            self._start()
            if truth is None and self.realtime and is_physical(interface, channel):
                self._send_control(wire.OP_TRUTH, 0)   # see the module docstring: it does not fit
                self._want_truth = False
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
            if len(frames) == 1:
                self._write_lines(slcan_line(*frames[0]))
            else:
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
        try:
            self._write_tty(self._fd, data)
        except OSError as exc:   # a blocked output (TimeoutError) too: the adapter takes no more bytes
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
        # Lines end in CR; a BEL is the adapter refusing a command (python-can's, while opening).
        *lines, rest = (self._rxbuf + data).replace(b"\a", b"\r").split(b"\r")
        dec = self._dec.feed
        on = self._on_message
        for line in lines:
            if not line:
                continue   # an adapter's acknowledgement (CR) or refusal (BEL) of a command
            frame = parse_frame(line) if line[0] in b"tTrR" else None
            if frame is None:
                self.stats["framing_errors"] += 1
                continue
            m = dec(frame[0], frame[1], frame[2], frame[3])
            if m is not None:
                on(m)
        if len(rest) > _MAX_LINE:
            self.stats["framing_errors"] += 1
            rest = b""
        self._rxbuf = rest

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
