"""The CAN side: hil/maglev.dbc through cantools, the frame decoder's checks, fuzz through the slcan adapter."""
from __future__ import annotations

import random
import struct

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil import can_codec, wire
from hil.can_codec import CanDecoder, CanEncoder
from hil.slcan import SlcanAdapter, slcan_line
from hil.wire import Command, Control, Sample


def test_dbc_defines_every_message_and_fits_classic_can():
    db = cantools.database.load_file(str(can_codec.DBC_PATH))
    ids = {m.frame_id for m in db.messages}
    assert ids == set(can_codec.TO_EMULATOR_IDS | can_codec.TO_CONTROLLER_IDS)
    for m in db.messages:
        assert m.length <= 8 and not m.is_extended_frame
        assert sum(s.length for s in m.signals) <= 8 * m.length
    for i, name in zip(can_codec.ID_TRUTH, can_codec.TRUTH_SIGNALS):
        (sig,) = db.get_message_by_frame_id(i).signals
        assert sig.name == name and sig.is_float and sig.length == 64


floats = st.floats(allow_nan=False)


@given(st.tuples(*[floats] * 6), st.integers(0, 2**32 - 1),
       st.lists(st.tuples(st.integers(0, 15), st.integers(0, 4), st.integers(0, 4095)), min_size=1, max_size=16,
                unique_by=lambda c: c[0]))
def test_sample_and_truth_round_trip_bit_exact(truth, period, codes):
    enc, dec = CanEncoder(), CanDecoder()
    out = [dec.feed(i, d) for i, d in enc.sample(period, tuple(codes)) + enc.truth(truth)]
    got = [m for m in out if m is not None]
    assert len(got) == 2
    sample, tr = got
    assert sample.period == period and sample.codes == tuple(codes)
    assert tr.period == period
    assert struct.pack("<6d", *tr[2:]) == struct.pack("<6d", *truth)
    assert wire.bad_frames(dec.stats) == 0 and dec.stats["seq_gaps"] == 0


@given(st.integers(0, 1), st.integers(0, 4095), st.integers(0, 1), st.sampled_from(wire.CONTROL_OPS),
       st.integers(0, 2))
def test_command_and_control_round_trip(ch, code, rng, op, arg):
    enc, dec = CanEncoder(), CanDecoder(can_codec.TO_EMULATOR_IDS)
    (f,) = enc.command(ch, code, rng)
    assert dec.feed(*f) == Command(0, ch, code, rng)
    arg = {wire.OP_RESET: arg - 1, wire.OP_TRUTH: arg & 1, wire.OP_AI_CONFIG: wire.ai_config_arg(arg, 1)}.get(op, arg)
    (f,) = enc.control(op, arg)
    m = dec.feed(*f)
    assert m == Control(1, op, arg)


def test_status_round_trip_and_saturation():
    enc, dec = CanEncoder(), CanDecoder()
    (f,) = enc.status(wire.FLAG_WATCHDOG | wire.FLAG_RUNNING, 4.5, 70000, 300, 2)
    st_ = dec.feed(*f)
    assert st_.flags == wire.FLAG_WATCHDOG | wire.FLAG_RUNNING
    assert st_.coil_v == pytest.approx(4.5)
    assert (st_.rx_bad, st_.seq_gaps, st_.watchdog_trips) == (0xFFFF, 0xFF, 2)


def _frames_bad():
    enc = CanEncoder()
    good_sample = enc.sample(3, ((0, 1, 10),))[0]
    return [
        ((0x123, b"\x00" * 8), {}, "unknown_type"),                        # not in the DBC
        ((can_codec.ID_COMMAND, b"\x00" * 4), {}, "unknown_type"),        # the other direction's frame
        ((can_codec.ID_SAMPLE, good_sample[1][:7]), {}, "short_frames"),  # wrong DLC
        (good_sample, {"is_extended": True}, "framing_errors"),
        (good_sample, {"is_remote": True}, "framing_errors"),
        (good_sample, {"is_error": True}, "framing_errors"),
        # range index 5..7 fits the 3-bit field but not the board
        ((can_codec.ID_SAMPLE, bytes(good_sample[1][:5]) + bytes([good_sample[1][5] | 0x70]) + good_sample[1][6:]),
         {}, "bad_payload"),
    ]


@pytest.mark.parametrize("frame, flags, counter", _frames_bad())
def test_each_bad_can_frame_counted_once(frame, flags, counter):
    dec = CanDecoder()
    assert dec.feed(*frame, **flags) is None
    assert dec.stats[counter] == 1 and wire.bad_frames(dec.stats) == 1


def test_bad_command_values_refused():
    dec = CanDecoder(can_codec.TO_EMULATOR_IDS)
    db = can_codec.database()
    cmd = db.get_message_by_frame_id(can_codec.ID_COMMAND)
    for ch, rng in ((2, 0), (0, 2), (15, 15)):
        data = cmd.encode({"Seq": 0, "Channel": ch, "Range": rng, "Code": 1}, strict=False)
        assert dec.feed(can_codec.ID_COMMAND, data) is None
    ctl = db.get_message_by_frame_id(can_codec.ID_CONTROL)
    assert dec.feed(can_codec.ID_CONTROL, ctl.encode({"Seq": 0, "Op": 99, "Arg": 0}, strict=False)) is None
    assert dec.stats["bad_payload"] == 4 and dec.stats["frames_ok"] == 0


def test_lost_truth_frame_drops_that_truth_only():
    enc, dec = CanEncoder(), CanDecoder()
    frames = enc.sample(1, ((0, 1, 5),)) + enc.truth((1.0,) * 6)
    del frames[3]                              # one truth frame lost
    frames += enc.sample(2, ((0, 1, 6),)) + enc.truth((2.0,) * 6)
    got = [m for m in (dec.feed(*f) for f in frames) if m is not None]
    assert [type(m).__name__ for m in got] == ["Sample", "Sample", "TruthMsg"]
    assert got[2].period == 2 and got[2].t == 2.0
    assert dec.stats["seq_gaps"] == 1


def test_multi_channel_sample_needs_its_last_frame():
    enc, dec = CanEncoder(), CanDecoder()
    f = enc.sample(7, ((0, 1, 5), (3, 0, 9)))
    assert dec.feed(*f[0]) is None
    assert dec.feed(*f[1]) == Sample(1, 7, ((0, 1, 5), (3, 0, 9)))


def _corrupt_line(line: bytes, rnd) -> bytes:
    b = bytearray(line)
    for _ in range(rnd.randint(1, 3)):
        b[rnd.randrange(len(b) - 1)] = rnd.choice(b"GXZ \x07\n-_+")
    return bytes(b)


@settings(max_examples=2, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_fuzz_10000_slcan_lines_into_the_emulator_decoders(seed):
    """The emulator's CAN input path (slcan adapter + CAN decoder): 10,000 lines, ~30 % damaged with a
    character no slcan line may hold, some frames with unknown ids or bad values. Exactly the intact
    commands come out; every damaged line and every refused frame is counted."""
    rnd = random.Random(seed)
    ad, dec, enc = SlcanAdapter(), CanDecoder(can_codec.TO_EMULATOR_IDS), CanEncoder()
    sent, stream, n_bad_lines, n_bad_frames = [], bytearray(b"O\r"), 0, 0
    for _ in range(10_000):
        ch, code, rng = rnd.randrange(2), rnd.randrange(4096), rnd.randrange(2)
        r = rnd.random()
        if r < 0.05:       # a well-formed frame that is not ours
            stream += slcan_line(rnd.choice([0x7FF, 0x080, 0x200, 0x555]), bytes(rnd.randrange(256) for _ in range(8)))
            n_bad_frames += 1
            continue
        (f,) = enc.command(ch, code, rng)
        line = slcan_line(*f)
        if r < 0.35:
            stream += _corrupt_line(line, rnd)
            n_bad_lines += 1
        else:
            stream += line
            sent.append((ch, code, rng))
    got, pos = [], 0
    while pos < len(stream):
        step = rnd.randrange(1, 120)
        frames, _ = ad.feed(bytes(stream[pos:pos + step]))
        pos += step
        for fr in frames:
            m = dec.feed(*fr)
            if m is not None:
                got.append((m.channel, m.code, m.range_index))
    assert got == sent
    assert ad.stats["slcan_bad_lines"] >= n_bad_lines
    assert wire.bad_frames(dec.stats) == n_bad_frames
