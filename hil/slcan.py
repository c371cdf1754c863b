"""The adapter's side of the Lawicel slcan ASCII protocol, for the emulator: on machines without vcan
it serves a pty that python-can's `slcan` interface opens as if it were a USB-CAN adapter.

One SlcanAdapter per link. Bytes from the host go to feed(), which returns the frames the host sent
and the reply a real adapter would give (CR for OK, BEL for an error; V and N answer with a line).
Frames toward the host go through encode(), which returns the line to write, or None while the
channel is closed: a closed adapter passes no frames in either direction.

Channel state: closed at start; O opens it, L opens it listen-only (frames reach the host, the host
may not send), C closes it. O or L while open and C while closed are answered BEL, as Lawicel's
adapters do, and counted in stats["slcan_state_errors"].

Commands accepted (CR unless said):
    O  L  C              open, open listen-only, close
    S0..S8               bit rate 10 k..1 M (closed only)
    s<4 hex>             bit-timing registers (closed only)
    M<8 hex>  m<8 hex>   acceptance code and mask (closed only)
    Z0                   timestamps off, which they are (closed only)
    V  N                 version and serial number: V1013, NHIL0
    F                    status flags (open only): F00
    (an empty line)      python-can's set_bitrate sends one as its "no data bit rate" command
    t T r R              a frame (open, not listen-only); no reply, python-can expects none
Everything else is answered BEL: unknown letters, S9 and the like, malformed frames (bad hex, an
id out of range, DLC > 8, data not of the DLC's length), CAN FD (Y, d, D, b, B: this is classic CAN).

Timestamps (Z1) are refused with BEL and counted as a bad line: python-can discards them (it stamps
frames with its own clock), and the emulator's fault injection damages a random character of a
line, which in a timestamp no host checks, so a "corrupted" frame would pass as intact.

Peer errors: peer_errors() is the number of lines a conforming host never sends, malformed lines
(stats["slcan_bad_lines"], overlong ones included) plus frames sent on a closed or listen-only
channel (stats["slcan_frames_while_closed"]); 0 for a clean peer and it never decreases, so the
emulator can raise FLAG_PEER_ERRORS once it is > 0 and report it in its exit event. State errors are
left out: python-can given a bit rate sends C to a channel it has not opened yet and then O twice,
and a new controller on the pty sends O to an adapter its predecessor left open; both are harmless,
python-can ignores the BEL.
"""
from __future__ import annotations

import binascii
import re

_HEX = frozenset(b"0123456789ABCDEFabcdef")
OK = b"\r"
ERROR = b"\a"
MAX_LINE = 64   # the longest well-formed line, T + 8 id + DLC + 16 data digits, is 26 characters

CLOSED, OPEN, LISTEN = "closed", "open", "listen-only"
_ANY = frozenset((CLOSED, OPEN, LISTEN))
_OPENED = frozenset((OPEN, LISTEN))
_SHUT = frozenset((CLOSED,))

_NO_ARG = re.compile(b"")
_HEX4 = re.compile(b"[0-9A-Fa-f]{4}")
_HEX8 = re.compile(b"[0-9A-Fa-f]{8}")
# letter: (its argument, the states it is accepted in, the state it leaves (None: as it was), answer)
_COMMANDS = {
    ord("O"): (_NO_ARG, _SHUT, OPEN, OK),
    ord("L"): (_NO_ARG, _SHUT, LISTEN, OK),
    ord("C"): (_NO_ARG, _OPENED, CLOSED, OK),
    ord("S"): (re.compile(b"[0-8]"), _SHUT, None, OK),
    ord("s"): (_HEX4, _SHUT, None, OK),
    ord("M"): (_HEX8, _SHUT, None, OK),
    ord("m"): (_HEX8, _SHUT, None, OK),
    ord("Z"): (re.compile(b"0"), _SHUT, None, OK),
    ord("V"): (_NO_ARG, _ANY, None, b"V1013\r"),
    ord("N"): (_NO_ARG, _ANY, None, b"NHIL0\r"),
    ord("F"): (_NO_ARG, _OPENED, None, b"F00\r"),
}


def slcan_line(arb_id: int, data) -> bytes:
    """A classic standard-id data frame as the adapter sends it: t<id:3><dlc><data hex>\\r."""
    return b"t%03X%d%s\r" % (arb_id, len(data), binascii.hexlify(data).upper())


class SlcanAdapter:
    """Bytes from the host -> frames and replies; frames -> lines toward the host while open.

    feed() returns (frames, reply): frames = [(arb_id, data, is_extended, is_remote)], reply = the
    bytes a real adapter answers to the lines in the input.
    """

    def __init__(self):
        self._buf = bytearray()
        self._skipping = False   # inside an overlong line: drop up to its CR, its tail is no line
        self.state = CLOSED
        self.stats = {"slcan_commands": 0, "slcan_bad_lines": 0, "slcan_frames_while_closed": 0,
                      "slcan_state_errors": 0, "slcan_tx_while_closed": 0}

    @property
    def is_open(self) -> bool:
        return self.state != CLOSED

    def peer_errors(self) -> int:
        """Lines a conforming host never sends (see the module docstring); 0 for a clean peer."""
        st = self.stats
        return st["slcan_bad_lines"] + st["slcan_frames_while_closed"]

    def encode(self, arb_id: int, data) -> bytes | None:
        """The line carrying a frame to the host, or None while closed (counted: the frame is lost,
        as on a real adapter, which takes nothing off the bus before O)."""
        if self.state == CLOSED:
            self.stats["slcan_tx_while_closed"] += 1
            return None
        return slcan_line(arb_id, data)

    def feed(self, data):
        buf = self._buf
        frames = []
        if data and not buf and not self._skipping and data.find(b"\r") == len(data) - 1:
            # One whole line with nothing pending, what a read gives as a rule: no buffering.
            return frames, self._line(bytes(data[:-1]), frames)
        buf += data
        reply = bytearray()
        start = 0
        while True:
            end = buf.find(b"\r", start)
            if end < 0:
                break
            line = bytes(buf[start:end])
            start = end + 1
            if self._skipping:
                self._skipping = False
            else:
                r = self._line(line, frames)
                if r:
                    reply += r
        if start:
            del buf[:start]
        if len(buf) > MAX_LINE:
            if not self._skipping:
                self.stats["slcan_bad_lines"] += 1
                self._skipping = True
            buf.clear()
        return frames, bytes(reply)

    def _line(self, line: bytes, frames: list) -> bytes:
        st = self.stats
        if not line:
            return OK
        kind = line[0]
        if kind in b"tTrR":
            frame = parse_frame(line)
            if frame is None:
                st["slcan_bad_lines"] += 1
                return ERROR
            if self.state != OPEN:
                st["slcan_frames_while_closed"] += 1
                return ERROR
            frames.append(frame)
            return b""
        cmd = _COMMANDS.get(kind)
        if cmd is None or not cmd[0].fullmatch(line, 1):
            st["slcan_bad_lines"] += 1
            return ERROR
        _, states, new_state, answer = cmd
        if self.state not in states:
            st["slcan_state_errors"] += 1
            return ERROR
        if new_state is not None:
            self.state = new_state
        st["slcan_commands"] += 1
        return answer


def parse_frame(line: bytes):
    """t<id:3><dlc><data>, T<id:8><dlc><data>, r<id:3><dlc>, R<id:8><dlc> -> the frame, or None."""
    kind = line[0]
    ext = kind in b"TR"
    n_id = 8 if ext else 3
    body = line[1:]
    if len(body) < n_id + 1 or not _HEX.issuperset(body):
        return None
    dlc = body[n_id] - 48
    remote = kind in b"rR"
    if not 0 <= dlc <= 8 or len(body) != n_id + 1 + (0 if remote else 2 * dlc):
        return None
    arb_id = int(body[:n_id], 16)
    if arb_id > (0x1FFFFFFF if ext else 0x7FF):
        return None
    return arb_id, binascii.unhexlify(body[n_id + 1:]), ext, remote
