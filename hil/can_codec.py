"""The HIL messages on CAN: hil/maglev.dbc encoded and decoded with cantools.

CAN frames carry 8 bytes, so a message may take several frames: a Sample is one HIL_Sample frame per
AI channel (Last = 1 on the final one) and a Truth is the six HIL_Truth_* frames (one float64 each)
that follow the Sample of their period, in DBC order. The bus has its own CRC; what reaches us is
checked for identifier, length, direction, field ranges and sequence (8-bit Seq per sender).
"""
from __future__ import annotations

from pathlib import Path

import cantools

from hil import wire
from hil.wire import Command, Control, Sample, Status, TruthMsg

DBC_PATH = Path(__file__).with_name("maglev.dbc")

ID_STATUS = 0x080
ID_COMMAND = 0x100
ID_CONTROL = 0x101
ID_SAMPLE = 0x200
ID_TRUTH = (0x201, 0x202, 0x203, 0x204, 0x205, 0x206)   # t, h, h_dot, delta_true, u_applied, d
TRUTH_SIGNALS = ("T", "H", "HDot", "DeltaTrue", "UApplied", "D")

TO_EMULATOR_IDS = frozenset((ID_COMMAND, ID_CONTROL))
TO_CONTROLLER_IDS = frozenset((ID_STATUS, ID_SAMPLE) + ID_TRUTH)

_db = None


def database():
    """The DBC, loaded once (cantools' parse takes milliseconds)."""
    global _db
    if _db is None:
        _db = cantools.database.load_file(str(DBC_PATH))
    return _db


class CanEncoder:
    """Messages -> [(arbitration_id, data)], stamping the sender's 8-bit Seq per frame that has one."""

    def __init__(self):
        db = database()
        self._cmd = db.get_message_by_frame_id(ID_COMMAND)
        self._ctl = db.get_message_by_frame_id(ID_CONTROL)
        self._sample = db.get_message_by_frame_id(ID_SAMPLE)
        self._status = db.get_message_by_frame_id(ID_STATUS)
        self._truth = tuple(db.get_message_by_frame_id(i) for i in ID_TRUTH)
        self.seq = 0

    def _next(self) -> int:
        s = self.seq
        self.seq = (s + 1) & 0xFF
        return s

    # The integer messages have scale 1 and offset 0, so they are encoded raw, and not range-checked
    # by cantools (strict=False): the values come from the wire.check-ed messages or the board's
    # own limits, and strict checking costs more than the rest of an emulator period.
    def command(self, channel: int, code: int, range_index: int) -> list:
        return [(ID_COMMAND, self._cmd.encode(
            {"Seq": self._next(), "Channel": channel, "Range": range_index, "Code": code},
            scaling=False, strict=False))]

    def control(self, op: int, arg: int) -> list:
        return [(ID_CONTROL, self._ctl.encode({"Seq": self._next(), "Op": op, "Arg": arg}, scaling=False,
                                              strict=False))]

    def sample(self, period: int, codes) -> list:
        enc = self._sample.encode
        last = len(codes) - 1
        return [(ID_SAMPLE, enc({"Seq": self._next(), "Period": period & 0xFFFFFFFF, "Channel": ch,
                                 "Range": rng, "Last": int(i == last), "Code": code}, scaling=False,
                                strict=False))
                for i, (ch, rng, code) in enumerate(codes)]

    def truth(self, values) -> list:
        """values: (t, h, h_dot, delta_true, u_applied, d), float64 each, bit-exact."""
        return [(m.frame_id, m.encode({name: v}, scaling=False, strict=False))
                for m, name, v in zip(self._truth, TRUTH_SIGNALS, values)]

    def status(self, flags: int, coil_v: float, rx_bad: int, seq_gaps: int, watchdog_trips: int) -> list:
        coil = min(max(round(coil_v, 3), 0.0), 65.535)
        return [(ID_STATUS, self._status.encode(
            {"Seq": self._next(), "Flags": flags & 0xFF, "CoilV": coil, "RxBad": min(rx_bad, 0xFFFF),
             "SeqGaps": min(seq_gaps, 0xFF), "WatchdogTrips": min(watchdog_trips, 0xFF)}))]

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
    frame arrives; a Truth once all six of its frames arrived in order right after a Sample.
    """

    def __init__(self, accept_ids=TO_CONTROLLER_IDS):
        db = database()
        self.accept = frozenset(accept_ids)
        self.stats = wire.new_stats()
        self._msgs = {i: db.get_message_by_frame_id(i) for i in self.accept}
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
        m = self._msgs.get(arb_id)
        if m is None:
            st["unknown_type"] += 1
            return None
        if len(data) != m.length:
            st["short_frames"] += 1
            return None
        try:
            v = m.decode(bytes(data), decode_choices=False, scaling=False)
        except Exception:  # cantools raises its own DecodeError and ValueError on malformed data
            st["bad_payload"] += 1
            return None
        if arb_id == ID_SAMPLE:
            return self._sample(v)
        if arb_id in ID_TRUTH:
            return self._truth_frame(arb_id, v)
        if arb_id == ID_COMMAND:
            msg = Command(v["Seq"], v["Channel"], v["Code"], v["Range"])
        elif arb_id == ID_CONTROL:
            msg = Control(v["Seq"], v["Op"], v["Arg"])
        else:  # ID_STATUS
            msg = Status(v["Seq"], -1, v["Flags"], v["CoilV"] * 0.001, -1, v["RxBad"], v["SeqGaps"],
                         v["WatchdogTrips"])
        if wire.check(msg) is not None:
            st["bad_payload"] += 1
            return None
        self._seq(msg.seq)
        st["frames_ok"] += 1
        return msg

    def _sample(self, v):
        st = self.stats
        ch, rng, code = v["Channel"], v["Range"], v["Code"]
        if not (rng < wire.AI_RANGES and ch < wire.AI_CHANNELS):
            st["bad_payload"] += 1
            return None
        self._seq(v["Seq"])
        st["frames_ok"] += 1
        period = v["Period"]
        self._truth_period = None
        if self._period != period or any(c[0] == ch for c in self._codes):
            self._codes = []   # a new period (or a repeat): what was pending is lost
            self._period = period
        self._codes.append((ch, rng, code))
        if not v["Last"]:
            return None
        msg = Sample(v["Seq"], period, tuple(self._codes))
        self._codes = []
        self._period = None
        self._truth_period = period
        self._truth_broken = False
        self._sample_seq = msg.seq
        self._truth = []
        return msg

    def _truth_frame(self, arb_id: int, v):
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
        self._truth.append(v[TRUTH_SIGNALS[i]])
        if i < 5:
            return None
        t = self._truth
        msg = TruthMsg(self._sample_seq, self._truth_period, t[0], t[1], t[2], t[3], t[4], t[5])
        self._truth_period = None
        return msg

