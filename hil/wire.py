"""The HIL wire protocol: the messages both links carry, and the framed serial codec.

Messages (same set on serial and CAN; ints travel exactly, floats as IEEE float64):

    Command  controller -> emulator  one AO write: channel, 12-bit code, range index
    Control  controller -> emulator  reset [seed], select case, start, stop, AI channel set, truth on/off,
                                     convert now (realtime), release the session
    Sample   emulator -> controller  lockstep: period index k (t = k*dt); realtime: the tag of the
                                     conversion it answers; then the 12-bit AI codes of the channels
                                     the controller asked for, each with its range index
    Truth    emulator -> controller  the truth record of the same period (maglev.hil.truth: t, h, h_dot,
                                     delta_true, u_applied, d), for the experiment's logger only: beside
                                     the data path
    Status   emulator -> controller  flags (watchdog tripped, sensor frozen, ...), coil volts, counters

Serial framing: each frame is COBS([version, type, seq(u16), payload, crc32]) followed by one 0x00,
every field little-endian; the CRC-32 (zlib's, computed in C) covers version, type, seq and payload.
COBS leaves no 0x00 inside a frame, so after garbage, a dropped byte or a cut cable the decoder is back
in step at the next 0x00; the CRC rejects what COBS cannot. The sequence number counts every frame a
sender sends, so the receiver sees lost frames as gaps. Byte layouts, CRC parameters, the state
machine and test vectors for a firmware author: docs/protocol.md.

Bad frames are counted by reason and never returned: the emulator applies nothing from them and the
driver never takes a sample from them.
"""
from __future__ import annotations

import struct
import zlib
from typing import NamedTuple

from . import card
from .truth import FIELDS as TRUTH_FIELDS
from .truth import Truth

VERSION = 1
DEFAULT_BAUD = 1_000_000   # bit/s of a real serial line, both ends (a pty has none)

# Frame types.
CMD = 1
SAMPLE = 2
TRUTH = 3
STATUS = 4
CONTROL = 5

# Control operations (Control.op) and their argument.
OP_RESET = 1        # arg: seed, or -1 to keep the rig's seed
OP_CASE = 2         # arg: disturbance case 0, 1 or 2 (resets the rig)
OP_START = 3        # arg unused: commands are applied from now on (the default after connecting)
OP_STOP = 4         # arg unused: coil to 0 V, commands ignored until START
OP_AI_CONFIG = 5    # arg: channel | range_index << 8 | enable << 16; the emulator answers with a Sample
OP_TRUTH = 6        # arg: 1 = send Truth after each Sample (the default), 0 = do not
OP_STATUS = 7       # arg unused: the emulator answers with a Status
OP_CONVERT = 8      # arg: tag 0..2**32-1; realtime: convert now, answered by a Sample (+ Truth) stamped with the tag
OP_RELEASE = 9      # arg unused: the controller ends its session (coil 0 V, watchdog disarmed)
CONTROL_OPS = (OP_RESET, OP_CASE, OP_START, OP_STOP, OP_AI_CONFIG, OP_TRUTH, OP_STATUS, OP_CONVERT, OP_RELEASE)

# Status.flags bits.
FLAG_WATCHDOG = 1   # no valid command for the watchdog time: coil forced to 0 V
FLAG_FROZEN = 2     # fault injection froze the sensor
FLAG_RUNNING = 4    # commands are being applied (START, not STOP)
FLAG_REALTIME = 8   # the plant runs on the wall clock (else lockstep)
FLAG_PEER_ERRORS = 16  # the emulator has received bad frames
FLAG_BUSY = 32      # this Status answers a reset, case or truth request refused: another session is live

# PCI-1711 limits the decoders enforce (a code or channel outside them is a bad frame): counts of
# channels and ranges, and the codes' maxdata (12 bits, AI and AO alike).
AI_CHANNELS = card.AI_CHANNELS
AI_RANGES = len(card.AI_RANGES)
AO_CHANNELS = card.AO_CHANNELS
AO_RANGES = len(card.AO_RANGES)
MAXDATA = card.AO_MAXDATA   # == card.AI_MAXDATA (tests/link/test_wire.py)


class Command(NamedTuple):
    seq: int
    channel: int
    code: int
    range_index: int


class Control(NamedTuple):
    seq: int
    op: int
    arg: int


class Sample(NamedTuple):
    seq: int
    period: int
    codes: tuple   # ((channel, range_index, code), ...)


class TruthMsg(NamedTuple("TruthMsg", [("seq", int), ("period", int), *[(f, float) for f in TRUTH_FIELDS]])):
    """A Truth on the link: the period (or conversion tag) it belongs to, then maglev.hil.truth's fields."""

    __slots__ = ()

    @property
    def truth(self) -> Truth:
        return Truth._make(self[2:])


class Status(NamedTuple):
    seq: int
    period: int
    flags: int
    coil_v: float
    rx_ok: int
    rx_bad: int
    seq_gaps: int
    watchdog_trips: int


# The frame types each side accepts: a frame of the other direction is as bad as an unknown type.
TO_EMULATOR = frozenset((CMD, CONTROL))
TO_CONTROLLER = frozenset((SAMPLE, TRUTH, STATUS))


def check(msg) -> str | None:
    """Why a decoded message is not acceptable (field out of the board's limits), or None."""
    cls = msg.__class__
    if cls is Command:
        if not 0 <= msg.channel < AO_CHANNELS:
            return f"AO channel {msg.channel} not in 0..{AO_CHANNELS - 1}"
        if not 0 <= msg.range_index < AO_RANGES:
            return f"AO range index {msg.range_index} not in 0..{AO_RANGES - 1}"
        if not 0 <= msg.code <= MAXDATA:
            return f"AO code {msg.code} not in 0..{MAXDATA}"
        return None
    if cls is Sample:
        if not msg.codes:
            return "sample without channels"
        for ch, rng, code in msg.codes:
            if not 0 <= ch < AI_CHANNELS or not 0 <= rng < AI_RANGES or not 0 <= code <= MAXDATA:
                return f"AI channel/range/code ({ch}, {rng}, {code}) out of range"
        if len(msg.codes) > 1:   # the usual sample has one channel: no repeat to look for
            seen = set()
            for ch, _, _ in msg.codes:
                if ch in seen:
                    return f"AI channel {ch} twice in one sample"
                seen.add(ch)
        return None
    if cls is Control:
        if msg.op not in CONTROL_OPS:
            return f"unknown control op {msg.op}"
        if msg.op == OP_AI_CONFIG:
            ch, rng, en = msg.arg & 0xFF, (msg.arg >> 8) & 0xFF, msg.arg >> 16
            if not (0 <= ch < AI_CHANNELS and 0 <= rng < AI_RANGES and en in (0, 1)):
                return f"bad AI config argument {msg.arg:#x}"
        elif msg.op == OP_CASE and msg.arg not in (0, 1, 2):
            return f"bad case {msg.arg}"
        elif msg.op == OP_RESET and msg.arg < -1:
            return f"bad seed {msg.arg}"
        elif msg.op == OP_CONVERT and not 0 <= msg.arg <= 0xFFFFFFFF:
            return f"bad conversion tag {msg.arg}"
        elif msg.op == OP_TRUTH and msg.arg not in (0, 1):
            return f"bad truth switch {msg.arg}"
        return None
    if cls is TruthMsg:
        if msg.period < 0:
            return "negative period"
        return None
    if cls is Status:
        return None
    return f"not a message: {cls.__name__}"


def new_stats() -> dict:
    """Receive counters, shared by the serial and the CAN decoders (keys are stable: logs use them).

    frames_discarded: good frames that could not be used (CAN truth frames of a period that lost one).
    """
    return {"frames_ok": 0, "crc_errors": 0, "bad_version": 0, "unknown_type": 0, "short_frames": 0,
            "bad_payload": 0, "framing_errors": 0, "seq_gaps": 0, "frames_discarded": 0}


BAD_KEYS = ("crc_errors", "bad_version", "unknown_type", "short_frames", "bad_payload", "framing_errors")


def bad_frames(stats: dict) -> int:
    # Spelled out: the emulator asks on every loop turn, and a generator costs a microsecond there.
    return (stats["crc_errors"] + stats["bad_version"] + stats["unknown_type"] + stats["short_frames"]
            + stats["bad_payload"] + stats["framing_errors"])


# ------------------------------------------------------------------------------------------ COBS

_CODE = [bytes((i,)) for i in range(256)]


def cobs_encode_py(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing, canonical: the result holds no 0x00 (blocks of <= 254 bytes)."""
    if len(data) < 254:  # every frame we send: no block can reach 254 bytes
        code = _CODE
        return b"".join([code[len(b) + 1] + b for b in data.split(b"\x00")])
    out = bytearray()
    blocks = data.split(b"\x00")
    last = len(blocks) - 1
    for i, block in enumerate(blocks):
        while len(block) >= 254:
            out.append(255)
            out += block[:254]
            block = block[254:]
            # canonical COBS: a 255 block that ends the data implies no zero, so nothing follows it
            if not block and i == last:
                return bytes(out)
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def cobs_decode_py(enc) -> bytes:
    """Inverse of cobs_encode; ValueError on a block that runs past the end or a 0x00 inside."""
    # Anywhere inside, not only where a code byte is due: a block's data bytes are copied as they are,
    # so a 0x00 among them would come out as data (the cobs package refuses it too).
    if 0 in enc:
        raise ValueError("0x00 inside a COBS frame")
    out = bytearray()
    i = 0
    n = len(enc)
    while i < n:
        code = enc[i]
        j = i + code
        if j > n:
            raise ValueError("COBS block runs past the end of the frame")
        out += enc[i + 1:j]
        if code < 255 and j < n:
            out.append(0)
        i = j
    return bytes(out)


# The cobs package's C extension codes a frame 12-30x faster than the functions above (0.05-0.1 us
# against 0.6-2.8 us for our 12- to 60-byte frames: `maglev bench`, link_rtt_us.cobs_us); it is used
# when installed (the [test] extra brings it), else they are. Both are canonical and give the same
# bytes, which tests/link/test_wire.py holds with the package as the oracle.
try:
    from cobs import cobs as _cobs
except ImportError:
    _cobs = None
if _cobs is not None and getattr(_cobs, "_using_extension", False):
    COBS_IMPL = "cobs C extension"
    cobs_encode = _cobs.encode

    def cobs_decode(enc) -> bytes:
        """Inverse of cobs_encode; ValueError on a block that runs past the end or a 0x00 inside."""
        try:
            return _cobs.decode(enc)
        except _cobs.DecodeError as exc:
            raise ValueError(str(exc)) from None
else:
    COBS_IMPL = "pure Python"
    cobs_encode = cobs_encode_py
    cobs_decode = cobs_decode_py


# ------------------------------------------------------------------------------------ serial codec

_HDR = struct.Struct("<BBH")
_CRC = struct.Struct("<I")
_CMD = struct.Struct("<BHB")          # channel, code, range_index
_CONTROL = struct.Struct("<Bq")       # op, arg
_SAMPLE_HEAD = struct.Struct("<IB")   # period, number of channels
_SAMPLE_CH = struct.Struct("<BBH")    # channel, range_index, code
_SAMPLE_1 = struct.Struct("<IBBBH")   # a one-channel sample in one go
_TRUTH = struct.Struct("<I" + "d" * len(TRUTH_FIELDS))   # period, then the truth's fields
_STATUS = struct.Struct("<IHdIIII")   # period, flags, coil_v, rx_ok, rx_bad, seq_gaps, watchdog_trips
HEADER_SIZE = _HDR.size
MIN_FRAME = _HDR.size + _CRC.size
MAX_FRAME = 512   # longer than any valid frame: a run without 0x00 this long is garbage


def _frame(ftype: int, seq: int, payload: bytes) -> bytes:
    body = _HDR.pack(VERSION, ftype, seq & 0xFFFF) + payload
    return cobs_encode(body + _CRC.pack(zlib.crc32(body))) + b"\x00"


def encode_payload(msg) -> tuple[int, bytes]:
    cls = msg.__class__
    if cls is Command:
        return CMD, _CMD.pack(msg.channel, msg.code, msg.range_index)
    if cls is Sample:
        return SAMPLE, _SAMPLE_HEAD.pack(msg.period, len(msg.codes)) + b"".join(
            [_SAMPLE_CH.pack(ch, rng, code) for ch, rng, code in msg.codes])
    if cls is TruthMsg:
        return TRUTH, _TRUTH.pack(*msg[1:])
    if cls is Status:
        return STATUS, _STATUS.pack(msg.period, msg.flags, msg.coil_v, *(min(x, 0xFFFFFFFF) for x in msg[4:]))
    if cls is Control:
        return CONTROL, _CONTROL.pack(msg.op, msg.arg)
    raise ValueError(f"cannot encode {cls.__name__}: not a wire message")


def encode(msg) -> bytes:
    """One message as one complete serial frame (COBS, 0x00-terminated)."""
    ftype, payload = encode_payload(msg)
    return _frame(ftype, msg.seq, payload)


def encode_command(seq: int, channel: int, code: int, range_index: int) -> bytes:
    """The hot path of the driver: a Command frame without building the NamedTuple."""
    return _frame(CMD, seq, _CMD.pack(channel, code, range_index))


def encode_sample(seq: int, period: int, codes) -> bytes:
    """The emulator's hot path: a Sample frame from (channel, range_index, code) tuples."""
    if len(codes) == 1:
        ch, rng, code = codes[0]
        return _frame(SAMPLE, seq, _SAMPLE_1.pack(period, 1, ch, rng, code))
    return _frame(SAMPLE, seq, _SAMPLE_HEAD.pack(period, len(codes)) + b"".join(
        [_SAMPLE_CH.pack(ch, rng, code) for ch, rng, code in codes]))


def encode_truth(seq: int, period: int, tr) -> bytes:
    """A Truth frame from a Truth (or its fields' values, in maglev.hil.truth.FIELDS order)."""
    return _frame(TRUTH, seq, _TRUTH.pack(period, *tr))


def _decode_payload(ftype: int, seq: int, p: bytes):
    """The message in a CRC-checked frame body, or None if the payload length is wrong."""
    n = len(p)
    if ftype == CMD:
        if n != _CMD.size:
            return None
        ch, code, rng = _CMD.unpack(p)
        return Command(seq, ch, code, rng)
    if ftype == SAMPLE:
        if n < _SAMPLE_HEAD.size:
            return None
        period, count = _SAMPLE_HEAD.unpack_from(p)
        if n != _SAMPLE_HEAD.size + count * _SAMPLE_CH.size:
            return None
        return Sample(seq, period, tuple(_SAMPLE_CH.iter_unpack(p[_SAMPLE_HEAD.size:])))
    if ftype == TRUTH:
        if n != _TRUTH.size:
            return None
        return TruthMsg(seq, *_TRUTH.unpack(p))
    if ftype == STATUS:
        if n != _STATUS.size:
            return None
        return Status(seq, *_STATUS.unpack(p))
    if ftype == CONTROL:
        if n != _CONTROL.size:
            return None
        return Control(seq, *_CONTROL.unpack(p))
    return None


def split_frames(buf: bytearray) -> list:
    """Take the complete frames out of buf: each without its 0x00, empty ones (two delimiters in a
    row) skipped; what follows the last 0x00 stays in buf for the next bytes."""
    frames = []
    start = 0
    while True:
        end = buf.find(0, start)
        if end < 0:
            break
        if end > start:
            frames.append(bytes(buf[start:end]))
        start = end + 1
    if start:
        del buf[:start]
    return frames


class FrameDecoder:
    """Byte stream -> messages. Feed it whatever arrived; it keeps partial frames between calls.

    accept: the frame types this side takes (TO_EMULATOR or TO_CONTROLLER). Every rejected frame
    adds one to exactly one counter of `stats` (see new_stats); seq_gaps counts discontinuities of
    the sender's sequence among good frames.
    """

    def __init__(self, accept=TO_CONTROLLER):
        self.accept = frozenset(accept)
        self.stats = new_stats()
        self._buf = bytearray()
        self._last_seq = None

    def reset_sequence(self) -> None:
        self._last_seq = None

    def feed(self, data) -> list:
        buf = self._buf
        if not buf and data.find(0) == len(data) - 1 > 0:
            # What a read gives almost always, one whole frame with nothing pending: no buffering.
            msg = self.decode_frame(bytes(data[:-1]))
            return [] if msg is None else [msg]
        buf += data
        out = []
        for enc in split_frames(buf):
            msg = self.decode_frame(enc)
            if msg is not None:
                out.append(msg)
        if len(buf) > MAX_FRAME:
            # Garbage without a delimiter: drop it and wait for the next 0x00 to resynchronise.
            self.stats["framing_errors"] += 1
            buf.clear()
        return out

    def decode_frame(self, enc: bytes):
        """One frame without its 0x00 delimiter -> message, or None (counted)."""
        st = self.stats
        if len(enc) > MAX_FRAME:
            st["framing_errors"] += 1
            return None
        try:
            body = cobs_decode(enc)
        except ValueError:
            st["framing_errors"] += 1
            return None
        if len(body) < MIN_FRAME:
            st["short_frames"] += 1
            return None
        (crc,) = _CRC.unpack_from(body, len(body) - 4)
        if zlib.crc32(memoryview(body)[:-4]) != crc:
            st["crc_errors"] += 1
            return None
        version, ftype, seq = _HDR.unpack_from(body)
        if version != VERSION:
            st["bad_version"] += 1
            return None
        if ftype not in self.accept:
            st["unknown_type"] += 1
            return None
        msg = _decode_payload(ftype, seq, body[HEADER_SIZE:-4])
        if msg is None or check(msg) is not None:
            st["bad_payload"] += 1
            return None
        last = self._last_seq
        if last is not None and seq != (last + 1) & 0xFFFF:
            st["seq_gaps"] += 1
        self._last_seq = seq
        st["frames_ok"] += 1
        return msg


def ai_config_arg(channel: int, range_index: int, enable: bool = True) -> int:
    return channel | range_index << 8 | int(bool(enable)) << 16
