"""The HIL messages on CAN: hil/maglev.dbc, their one definition, and the codec both sides use.

CAN frames carry 8 bytes, so a message may take several frames: a Sample is one HIL_Sample frame per
AI channel (Last = 1 on the final one) and a Truth is the six HIL_Truth_* frames (one float64 each)
that follow the Sample of their period, in DBC order. A Control is one HIL_Control frame whose Op
multiplexes its argument signals: the argument signals sit at their DBC positions above Op, so bits
16..63 of the frame are the serial link's Control.arg and both links carry the same integer. The
bus has its own CRC; what reaches us is checked for identifier, length, direction, field ranges and
sequence (8-bit Seq per sender).

Speed: cantools' encode and decode take 2-3 us a frame (a truth's six, 7.5 us to encode and 16 to
decode), which the realtime round trip pays on both sides. The codec here packs and unpacks each
frame as one little-endian integer, with the start bit, width and sign of every signal read from
the DBC when it is loaded (so the DBC stays the only place they are written); tests hold every frame
bit-exact against cantools' own encode and decode of the same file.

The bus load of a period is maglev.hil.can_load's; the python-can bus, maglev.hil.can_bus's.
"""
from __future__ import annotations

import struct

from maglev.hil import wire
from maglev.hil.wire import Command, Control, Sample, Status, TruthMsg

from .can_load import bus_load, frame_bits   # noqa: F401  (tools/dev/protocol_doc imports them from here)
from .dbc import DBC_PATH, database
from .truth import CAN_SIGNALS

ID_STATUS = 0x080
ID_COMMAND = 0x100
ID_CONTROL = 0x101
ID_SAMPLE = 0x200
ID_TRUTH = (0x201, 0x202, 0x203, 0x204, 0x205, 0x206)   # one per truth field, in maglev.hil.truth's order
TRUTH_SIGNALS = CAN_SIGNALS

TO_EMULATOR_IDS = frozenset((ID_COMMAND, ID_CONTROL))
TO_CONTROLLER_IDS = frozenset((ID_STATUS, ID_SAMPLE) + ID_TRUTH)

# HIL_Status's 1-bit signals and the Status.flags bit each one carries.
FLAG_SIGNALS = (("Watchdog", wire.FLAG_WATCHDOG), ("SensorFrozen", wire.FLAG_FROZEN),
                ("Running", wire.FLAG_RUNNING), ("Realtime", wire.FLAG_REALTIME),
                ("PeerErrors", wire.FLAG_PEER_ERRORS), ("Busy", wire.FLAG_BUSY))
_COMMAND_SIGNALS = ("Seq", "AoChannel", "AoRange", "AoCode")
_SAMPLE_SIGNALS = ("Seq", "Period", "AiChannel", "AiRange", "Last", "AiCode")
_STATUS_SIGNALS = ("Seq", *(name for name, _ in FLAG_SIGNALS), "CoilV", "RxBad", "SeqGaps", "WatchdogTrips")

_F64 = struct.Struct("<d")

class _Fields:
    """Integer signals of one DBC message, in a fixed order, packed into and unpacked from its frame
    read as one little-endian integer. Values are raw (scale 1, offset 0: CoilV is scaled by the caller)."""

    __slots__ = ("length", "_f", "_mask", "_unsigned")

    def __init__(self, message, names):
        fields = []
        mask = 0
        for name in names:
            s = message.get_signal_by_name(name)
            if s.byte_order != "little_endian" or s.is_float:
                raise ValueError(f"{DBC_PATH.name}: {message.name}.{name} is not a little-endian integer signal")
            m = (1 << s.length) - 1
            fields.append((s.start, m, 1 << (s.length - 1) if s.is_signed else 0))
            mask |= m << s.start
        self.length = message.length
        self._f = tuple(fields)
        self._mask = mask
        # (start, mask) when no field has a sign, as in every data-path message: one comprehension then.
        self._unsigned = None if any(sign for _, _, sign in fields) else tuple((s, m) for s, m, _ in fields)

    def pack(self, values) -> bytes:
        raw = 0
        for (start, m, _), v in zip(self._f, values):
            raw |= (v & m) << start
        return raw.to_bytes(self.length, "little")

    def unpack(self, data) -> list:
        raw = int.from_bytes(data, "little")
        unsigned = self._unsigned
        if unsigned is not None:
            return [raw >> start & m for start, m in unsigned]
        out = []
        for start, m, sign in self._f:
            v = raw >> start & m
            if v & sign:
                v -= m + 1
            out.append(v)
        return out


class _ControlFields:
    """HIL_Control: Seq and the multiplexer Op, then the argument signals of that Op (none for some)."""

    def __init__(self, message):
        self.length = message.length
        self.head = _Fields(message, ("Seq", "Op"))
        op = message.get_signal_by_name("Op")
        self.arg_start = op.start + op.length
        self.args = {}      # op -> (mask of its argument bits, relative to arg_start; their _Fields)
        for node in message.signal_tree:
            if isinstance(node, dict) and "Op" in node:
                for op_id, names in node["Op"].items():
                    f = _Fields(message, names)
                    self.args[op_id] = (f._mask >> self.arg_start, f)
        missing = set(wire.CONTROL_OPS) - set(self.args)
        if missing:
            raise ValueError(f"{DBC_PATH.name}: HIL_Control has no multiplexed entry for Op {sorted(missing)}")

    def pack(self, seq: int, op: int, arg: int) -> bytes:
        entry = self.args.get(op)
        if entry is None:
            raise ValueError(f"cannot encode Control op {op}: {DBC_PATH.name} defines no such Op")
        mask = entry[0]
        raw = (seq & 0xFF) | (op & 0xFF) << 8 | (arg & mask) << self.arg_start
        return raw.to_bytes(self.length, "little")

    def unpack(self, data):
        """(seq, op, arg), or None for an Op the DBC does not define."""
        seq, op = self.head.unpack(data)
        entry = self.args.get(op)
        if entry is None:
            return None
        f = entry[1]
        arg = 0
        for (start, _, _), v in zip(f._f, f.unpack(data)):
            arg += v << (start - self.arg_start)
        return seq, op, arg


def _float_frame(message, name) -> None:
    (s,) = message.signals
    if not (s.name == name and s.is_float and s.length == 64 and s.start == 0 and s.byte_order == "little_endian"
            and message.length == 8):
        raise ValueError(f"{DBC_PATH.name}: {message.name} must be one little-endian float64 {name}")


class _Codec:
    """The DBC's layouts, built once: what CanEncoder and CanDecoder share."""

    def __init__(self):
        db = database()
        get = db.get_message_by_frame_id
        self.command = _Fields(get(ID_COMMAND), _COMMAND_SIGNALS)
        self.control = _ControlFields(get(ID_CONTROL))
        self.sample = _Fields(get(ID_SAMPLE), _SAMPLE_SIGNALS)
        status = get(ID_STATUS)
        self.status = _Fields(status, _STATUS_SIGNALS)
        self.coil_scale = status.get_signal_by_name("CoilV").scale
        for i, name in zip(ID_TRUTH, TRUTH_SIGNALS):
            _float_frame(get(i), name)
        self.lengths = {m.frame_id: m.length for m in db.messages}


_codec = None


def codec() -> _Codec:
    global _codec
    if _codec is None:
        _codec = _Codec()
    return _codec


class CanEncoder:
    """Messages -> [(arbitration_id, data)], stamping the sender's 8-bit Seq per frame that has one."""

    def __init__(self):
        c = codec()
        self._cmd = c.command.pack
        self._ctl = c.control.pack
        self._sample = c.sample.pack
        self._status = c.status.pack
        self._coil_scale = c.coil_scale
        self.seq = 0

    def _next(self) -> int:
        s = self.seq
        self.seq = (s + 1) & 0xFF
        return s

    # Values are not range-checked here: they come from wire.check-ed messages or the board's own
    # limits. A field too wide for its signal is cut to the signal's bits, as a CAN controller would.
    def command(self, channel: int, code: int, range_index: int) -> list:
        return [(ID_COMMAND, self._cmd((self._next(), channel, range_index, code)))]

    def control(self, op: int, arg: int) -> list:
        """An Op without argument signals (start, stop, status, release) sends no argument."""
        return [(ID_CONTROL, self._ctl(self._next(), op, arg))]

    def sample(self, period: int, codes) -> list:
        pack = self._sample
        last = len(codes) - 1
        return [(ID_SAMPLE, pack((self._next(), period, ch, rng, i == last, code)))
                for i, (ch, rng, code) in enumerate(codes)]

    def truth(self, values) -> list:
        """values: a Truth (or its fields' values in order), float64 each, bit-exact."""
        pack = _F64.pack
        return [(i, pack(v)) for i, v in zip(ID_TRUTH, values)]

    def status(self, flags: int, coil_v: float, rx_bad: int, seq_gaps: int, watchdog_trips: int) -> list:
        coil = min(max(round(coil_v / self._coil_scale), 0), 0xFFFF)
        bits = [bool(flags & bit) for _, bit in FLAG_SIGNALS]
        return [(ID_STATUS, self._status((self._next(), *bits, coil, min(rx_bad, 0xFFFF), min(seq_gaps, 0xFF),
                                          min(watchdog_trips, 0xFF))))]

    def encode(self, msg) -> list:
        """Any wire message (its seq is ignored: CAN numbers frames, not messages)."""
        cls = msg.__class__
        if cls is Command:
            return self.command(msg.channel, msg.code, msg.range_index)
        if cls is Control:
            return self.control(msg.op, msg.arg)
        if cls is Sample:
            return self.sample(msg.period, msg.codes)
        if cls is TruthMsg:
            return self.truth(msg[2:])
        if cls is Status:
            return self.status(msg.flags, msg.coil_v, msg.rx_bad, msg.seq_gaps, msg.watchdog_trips)
        raise ValueError(f"cannot encode {cls.__name__}: not a wire message")


class CanDecoder:
    """CAN frames -> messages, with the counters of wire.new_stats.

    A frame that is not for this side, has the wrong length, is remote/extended/error, or carries a
    value outside the board's limits is counted and dropped. A Sample is returned once its Last
    frame arrives; a Truth once all its frames (one per field) arrived in order right after a Sample.
    """

    def __init__(self, accept_ids=TO_CONTROLLER_IDS):
        c = codec()
        self.accept = frozenset(accept_ids)
        self.stats = wire.new_stats()
        self._len = {i: c.lengths[i] for i in self.accept}
        self._cmd = c.command.unpack
        self._ctl = c.control.unpack
        self._sample_unpack = c.sample.unpack
        self._status = c.status.unpack
        self._coil_scale = c.coil_scale
        self._last_seq = None
        self._codes = []          # channels of the Sample being assembled
        self._period = None       # its period
        self._sample_seq = 0
        self._truth_period = None  # period the truth frames now arriving belong to
        self._truth = []
        self._truth_broken = False

    def reset_sequence(self) -> None:
        self._last_seq = None

    def _seq(self, seq: int) -> None:
        last = self._last_seq
        if last is not None and seq != (last + 1) & 0xFF:
            self.stats["seq_gaps"] += 1
        self._last_seq = seq

    def feed(self, arb_id: int, data, is_extended: bool = False, is_remote: bool = False,
             is_error: bool = False):
        """One received frame -> a message or None."""
        st = self.stats
        if is_error or is_remote or is_extended:
            st["framing_errors"] += 1
            return None
        n = self._len.get(arb_id)
        if n is None:
            st["unknown_type"] += 1
            return None
        if len(data) != n:
            st["short_frames"] += 1
            return None
        if arb_id == ID_SAMPLE:
            return self._sample(data)
        if arb_id in ID_TRUTH:
            return self._truth_frame(arb_id, data)
        if arb_id == ID_COMMAND:
            seq, ch, rng, code = self._cmd(data)
            msg = Command(seq, ch, code, rng)
        elif arb_id == ID_CONTROL:
            v = self._ctl(data)
            if v is None:
                st["bad_payload"] += 1
                return None
            msg = Control(*v)
        else:  # ID_STATUS
            seq, *v = self._status(data)
            flags = 0
            for (_, bit), on in zip(FLAG_SIGNALS, v):
                if on:
                    flags |= bit
            coil, rx_bad, gaps, trips = v[len(FLAG_SIGNALS):]
            msg = Status(seq, -1, flags, coil * self._coil_scale, -1, rx_bad, gaps, trips)
        if wire.check(msg) is not None:
            st["bad_payload"] += 1
            return None
        self._seq(msg.seq)
        st["frames_ok"] += 1
        return msg

    def _sample(self, data):
        st = self.stats
        seq, period, ch, rng, last, code = self._sample_unpack(data)
        if not (rng < wire.AI_RANGES and ch < wire.AI_CHANNELS):
            st["bad_payload"] += 1
            return None
        self._seq(seq)
        st["frames_ok"] += 1
        self._truth_period = None
        codes = self._codes
        if codes and (self._period != period or any(c[0] == ch for c in codes)):
            codes = self._codes = []   # a new period (or a repeat): what was pending is lost
        self._period = period
        codes.append((ch, rng, code))
        if not last:
            return None
        msg = Sample(seq, period, tuple(codes))
        self._codes = []
        self._period = None
        self._truth_period = period
        self._truth_broken = False
        self._sample_seq = seq
        self._truth = []
        return msg

    def _truth_frame(self, arb_id: int, data):
        st = self.stats
        i = arb_id - ID_TRUTH[0]
        if self._truth_period is None or i != len(self._truth):
            # Not right after a sample, or a truth frame of this period was lost: that period has no
            # truth. One gap per break; the rest of the period's truth frames are discarded.
            if self._truth_period is not None or not self._truth_broken:
                st["seq_gaps"] += 1
            self._truth_broken = True
            self._truth_period = None
            st["frames_discarded"] += 1
            return None
        st["frames_ok"] += 1
        self._truth.append(_F64.unpack(data)[0])
        if i < len(ID_TRUTH) - 1:
            return None
        msg = TruthMsg(self._sample_seq, self._truth_period, *self._truth)
        self._truth_period = None
        return msg
