"""The adapter's side of the Lawicel slcan ASCII protocol, for the emulator: on machines without vcan
it serves a pty that python-can's `slcan` interface opens as if it were a USB-CAN adapter.
"""
from __future__ import annotations

_HEX = frozenset(b"0123456789ABCDEFabcdef")
# Adapter commands python-can's slcanBus (and slcan tools) send, with the length of their argument:
# open, close, listen-only, version, serial number, status flags (none); bitrate, data bitrate,
# timestamps (one digit); BTR (4 hex); acceptance code/mask (8 hex).
_SLCAN_COMMANDS = {ord("O"): 0, ord("C"): 0, ord("L"): 0, ord("V"): 0, ord("N"): 0, ord("F"): 0,
                   ord("S"): 1, ord("Y"): 1, ord("Z"): 1, ord("s"): 4, ord("M"): 8, ord("m"): 8}
MAX_LINE = 64


def slcan_line(arb_id: int, data) -> bytes:
    """A classic standard-id data frame as the adapter sends it: t<id:3><dlc><data hex>\\r."""
    return b"t%03X%d%s\r" % (arb_id, len(data), data.hex().upper().encode())


class SlcanAdapter:
    """Bytes from the host -> frames and adapter commands; counts malformed lines in `stats`.

    feed() returns (frames, reply): frames = [(arb_id, data, is_extended, is_remote)], reply = the
    bytes a real adapter answers to the commands in the input (CR for OK, BEL for an error).
    """

    def __init__(self):
        self._buf = bytearray()
        self.stats = {"slcan_bad_lines": 0, "slcan_commands": 0}

    def feed(self, data):
        buf = self._buf
        buf += data
        frames = []
        reply = bytearray()
        start = 0
        while True:
            end = buf.find(b"\r", start)
            if end < 0:
                break
            line = bytes(buf[start:end])
            start = end + 1
            if line:
                r = self._line(line, frames)
                if r:
                    reply += r
        if start:
            del buf[:start]
        if len(buf) > MAX_LINE:
            self.stats["slcan_bad_lines"] += 1
            buf.clear()
        return frames, bytes(reply)

    def _line(self, line: bytes, frames: list):
        kind = line[0]
        if kind in b"tTrR":
            ext = kind in b"TR"
            n_id = 8 if ext else 3
            body = line[1:]
            if len(body) < n_id + 1 or not _HEX.issuperset(body):
                self.stats["slcan_bad_lines"] += 1
                return b"\a"
            dlc = body[n_id] - 48
            remote = kind in b"rR"
            if not 0 <= dlc <= 8 or len(body) != n_id + 1 + (0 if remote else 2 * dlc):
                self.stats["slcan_bad_lines"] += 1
                return b"\a"
            arb_id = int(body[:n_id], 16)
            if (not ext and arb_id > 0x7FF) or arb_id > 0x1FFFFFFF:
                self.stats["slcan_bad_lines"] += 1
                return b"\a"
            frames.append((arb_id, bytes.fromhex(body[n_id + 1:].decode()), ext, remote))
            return None  # python-can does not expect an acknowledgement per frame
        n_arg = _SLCAN_COMMANDS.get(kind)
        if n_arg is not None and len(line) == 1 + n_arg and _HEX.issuperset(line[1:]):
            self.stats["slcan_commands"] += 1
            if kind == ord("V"):
                return b"V1013\r"
            if kind == ord("N"):
                return b"NHIL0\r"
            if kind == ord("F"):
                return b"F00\r"
            return b"\r"
        self.stats["slcan_bad_lines"] += 1
        return b"\a"
