"""The serial framing of hil/wire.py, for a MicroPython target: COBS and CRC-32 in plain Python.

A frame is COBS(version, type, seq (u16, little-endian), payload, CRC-32 of all that) and one 0x00,
byte for byte what maglev.hil.wire encodes and accepts (tests/pil/test_framing.py holds the two to each other
on random frames, both ways). maglev.hil.wire leans on zlib and struct in C; here every buffer is a
preallocated bytearray and every intermediate a small int, so a period encodes and decodes without a
heap allocation on any port:

* the CRC-32 (zlib's: reflected polynomial 0xEDB88320, initial and final value 0xFFFFFFFF) runs
  table-driven on two 16-bit halves, since a 32-bit value is a heap integer on a 32-bit port;
* the encoder writes into its own buffer and the caller writes ``out`` up to the length it returns
  (MicroPython streams take ``write(buf, n)``), so no slice is made;
* the decoder takes one byte at a time (what a UART, USB-CDC stdin and the stand-in all give) and
  decodes a frame in place when its 0x00 arrives.
"""
from array import array

VERSION = 1
HEADER_SIZE = 4
CRC_SIZE = 4
MIN_FRAME = HEADER_SIZE + CRC_SIZE
MAX_FRAME = 512     # maglev.hil.wire.MAX_FRAME: a run without 0x00 this long is garbage

# The frame types of maglev.hil.wire, and those of the processor-in-the-loop telemetry, which stay between the
# target and the PC's relay and never reach the emulator (maglev.pil.relay).
CMD, SAMPLE, TRUTH, STATUS, CONTROL = 1, 2, 3, 4, 5
LOG = 16        # target -> PC: one period's controller row
REPORT = 17     # target -> PC: how a run ended, with the target's own cost figures
RUN = 18        # PC -> target: start a run

# Why the decoder refused a frame: the keys of maglev.hil.wire.new_stats that framing alone decides.
FRAMING, SHORT, CRC, BAD_VERSION = 1, 2, 3, 4
REASONS = ("ok", "framing_errors", "short_frames", "crc_errors", "bad_version")


def _tables():
    lo = array("H", [0] * 256)
    hi = array("H", [0] * 256)
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        lo[i] = c & 0xFFFF
        hi[i] = c >> 16
    return lo, hi


_TLO, _THI = _tables()


def crc_put(buf, n, out, at):
    """Store the CRC-32 of buf[0:n] little-endian at out[at:at + 4]."""
    tlo = _TLO
    thi = _THI
    lo = 0xFFFF
    hi = 0xFFFF
    for i in range(n):
        j = (lo ^ buf[i]) & 0xFF
        lo = ((lo >> 8) | ((hi & 0xFF) << 8)) ^ tlo[j]
        hi = (hi >> 8) ^ thi[j]
    lo ^= 0xFFFF
    hi ^= 0xFFFF
    out[at] = lo & 0xFF
    out[at + 1] = lo >> 8
    out[at + 2] = hi & 0xFF
    out[at + 3] = hi >> 8


def cobs_encode(src, n, dst):
    """COBS of src[0:n] into dst (at least n + n // 254 + 1 bytes); returns its length. Canonical, as
    maglev.hil.wire.cobs_encode: a 254-byte run that ends the data takes no trailing 0x01 block."""
    ci = 0          # where the open block's code byte goes
    o = 1
    code = 1
    last = n - 1
    for i in range(n):
        b = src[i]
        if b == 0:
            dst[ci] = code
            ci = o
            o += 1
            code = 1
        else:
            dst[o] = b
            o += 1
            code += 1
            if code == 255:
                dst[ci] = 255
                if i == last:
                    return o
                ci = o
                o += 1
                code = 1
    dst[ci] = code
    return o


def cobs_decode(src, n, dst):
    """Inverse of cobs_encode for src[0:n] into dst; the decoded length, or -1 where maglev.hil.wire's
    cobs_decode raises (a 0x00 inside, a block running past the end)."""
    i = 0
    o = 0
    while i < n:
        code = src[i]
        if code == 0:
            return -1
        j = i + code
        if j > n:
            return -1
        i += 1
        while i < j:
            b = src[i]
            if b == 0:   # unreachable through Decoder.push (a 0x00 ends the frame), not through a direct call
                return -1
            dst[o] = b
            o += 1
            i += 1
        if code < 255 and j < n:
            dst[o] = 0
            o += 1
    return o


class Encoder:
    """Frames into one preallocated buffer: put the payload at ``body[HEADER_SIZE:]``, call frame(),
    then write ``out`` up to the length it returns (valid until the next frame())."""

    def __init__(self, max_payload=MAX_FRAME - MIN_FRAME):
        n = HEADER_SIZE + max_payload + CRC_SIZE
        self.body = bytearray(n)
        self.out = bytearray(n + n // 254 + 2)
        self.seq = 0     # counts every frame sent, as maglev.hil.wire's senders do

    def frame(self, ftype, plen):
        """Header, CRC and COBS around the payload of plen bytes in body; the frame's length in out."""
        b = self.body
        s = self.seq
        self.seq = (s + 1) & 0xFFFF
        b[0] = VERSION
        b[1] = ftype
        b[2] = s & 0xFF
        b[3] = s >> 8
        n = HEADER_SIZE + plen
        crc_put(b, n, b, n)
        out = self.out
        m = cobs_encode(b, n + CRC_SIZE, out)
        out[m] = 0
        return m + 1


class Decoder:
    """Bytes -> frames. push(byte) returns None until a 0x00 ends a frame, then the frame's type (its
    body, header included, CRC excluded, is body[0:blen]) or, for a refused frame, -reason (counted
    in ``errors[reason]``). An empty frame (two 0x00 in a row) is no frame, as in maglev.hil.wire."""

    def __init__(self):
        self.rx = bytearray(MAX_FRAME)
        self.body = bytearray(MAX_FRAME)
        self.n = 0
        self.over = False     # more than MAX_FRAME bytes without a 0x00
        self.blen = 0
        self.seq = 0
        self.errors = array("i", [0] * len(REASONS))

    def push(self, byte):
        if byte:
            n = self.n
            if n < MAX_FRAME:
                self.rx[n] = byte
                self.n = n + 1
            else:
                self.over = True
            return None
        n = self.n
        self.n = 0
        if self.over:
            self.over = False
            r = -FRAMING
        elif n == 0:
            return None
        else:
            r = self.decode(self.rx, n)
        if r < 0:
            self.errors[-r] += 1
        return r

    def decode(self, enc, n):
        """One frame without its 0x00 -> its type, or -reason. The body is left in self.body."""
        b = self.body
        m = cobs_decode(enc, n, b)
        if m < 0:
            return -FRAMING
        if m < MIN_FRAME:
            return -SHORT
        k = m - CRC_SIZE
        c0 = b[k]
        c1 = b[k + 1]
        c2 = b[k + 2]
        c3 = b[k + 3]
        crc_put(b, k, b, k)
        if b[k] != c0 or b[k + 1] != c1 or b[k + 2] != c2 or b[k + 3] != c3:
            return -CRC
        if b[0] != VERSION:
            return -BAD_VERSION
        self.blen = k
        self.seq = b[2] | b[3] << 8
        return b[1]
