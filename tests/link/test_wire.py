"""The framed serial codec (maglev.hil.wire): round trips, each kind of bad frame counted once, fuzz."""
from __future__ import annotations

import math
import random
import struct
import zlib

import pytest
from cobs import cobs as cobs_pkg
from hypothesis import example, given, settings
from hypothesis import strategies as st

from maglev.hil import wire
from maglev.hil.wire import Command, Control, Sample, Status, TruthMsg

u16 = st.integers(0, 0xFFFF)
floats = st.floats(allow_nan=False)

commands = st.builds(Command, u16, st.integers(0, 1), st.integers(0, 4095), st.integers(0, 1))
samples = st.builds(Sample, u16, st.integers(0, 2**32 - 1),
                    st.lists(st.tuples(st.integers(0, 15), st.integers(0, 4), st.integers(0, 4095)),
                             min_size=1, max_size=16, unique_by=lambda c: c[0]).map(tuple))
truths = st.builds(TruthMsg, u16, st.integers(0, 2**32 - 1), floats, floats, floats, floats, floats, floats)
statuses = st.builds(Status, u16, st.integers(0, 2**32 - 1), st.integers(0, 0xFFFF), floats,
                     *[st.integers(0, 2**32 - 1)] * 4)
controls = st.one_of(
    st.builds(Control, u16, st.sampled_from([wire.OP_START, wire.OP_STOP, wire.OP_STATUS]), st.integers(-2**63, 2**63 - 1)),
    st.builds(Control, u16, st.just(wire.OP_RESET), st.integers(-1, 2**63 - 1)),
    st.builds(Control, u16, st.just(wire.OP_CASE), st.integers(0, 2)),
    st.builds(Control, u16, st.just(wire.OP_TRUTH), st.integers(0, 1)),
    st.builds(lambda s, c, r, e: Control(s, wire.OP_AI_CONFIG, wire.ai_config_arg(c, r, e)),
              u16, st.integers(0, 15), st.integers(0, 4), st.booleans()))
to_controller = st.one_of(samples, truths, statuses)
to_emulator = st.one_of(commands, controls)


# Both COBS codecs: ours (pure Python) and the one wire uses (the cobs package's C extension when
# installed, as under [test]); the cobs package is also the oracle both are held to.
CODECS = [pytest.param((wire.cobs_encode_py, wire.cobs_decode_py), id="python"),
          pytest.param((wire.cobs_encode, wire.cobs_decode), id="in-use")]

# Inputs made of zero-free runs, biased to the lengths where COBS changes its block (253/254/255).
runs = st.lists(st.one_of(st.integers(0, 600), st.sampled_from([253, 254, 255, 508, 509, 510])), max_size=4).map(
    lambda ns: b"\x00".join(bytes(1 + (i * 7 + n) % 255 for i in range(n)) for n in ns))
cobs_inputs = st.one_of(st.binary(max_size=1200), runs)


def test_the_package_codec_is_in_use_when_its_c_extension_is_installed():
    assert cobs_pkg._using_extension and wire.COBS_IMPL == "cobs C extension"


@given(cobs_inputs)
def test_cobs_encoders_equal_the_cobs_package_and_decode_each_other(data):
    ours = wire.cobs_encode_py(data)
    assert ours == cobs_pkg.encode(data) == wire.cobs_encode(data)
    assert 0 not in ours
    assert cobs_pkg.decode(ours) == data
    assert wire.cobs_decode_py(cobs_pkg.encode(data)) == data == wire.cobs_decode(ours)


def _decoded_or_error(fn, enc):
    try:
        return fn(enc)
    except ValueError:
        return "error"


# A 0x00 inside a block's data: the pure-Python decoder once copied it out (33 zero bytes).
ZERO_IN_A_BLOCK = b"\x11" + b"\x00" * 16 + b"\x11" + b"\x00" * 16


@given(st.binary(max_size=600))
@example(ZERO_IN_A_BLOCK)
def test_cobs_decoders_accept_and_refuse_what_the_cobs_package_does(enc):
    try:
        want = cobs_pkg.decode(enc)
    except cobs_pkg.DecodeError:
        want = "error"
    assert _decoded_or_error(wire.cobs_decode_py, enc) == want == _decoded_or_error(wire.cobs_decode, enc)


@pytest.mark.parametrize("enc", [ZERO_IN_A_BLOCK, b"\x02\x00", b"\x03\x11\x00", b"\x01\x02\x00\x01"])
def test_a_zero_anywhere_in_a_frame_is_refused(enc):
    with pytest.raises(ValueError, match="0x00 inside"):
        wire.cobs_decode_py(enc)
    with pytest.raises(ValueError):
        wire.cobs_decode(enc)
    dec = wire.FrameDecoder(wire.TO_EMULATOR)
    assert dec.decode_frame(enc) is None and dec.stats["framing_errors"] == 1


def test_the_truth_layout_is_period_then_six_float64_in_field_order():
    tr = (1.5, 0.015, -0.25, 0.125, 3.0, -2.0)
    body = wire.cobs_decode(wire.encode_truth(7, 42, tr)[:-1])
    assert body[:-4] == struct.pack("<BBHI6d", wire.VERSION, wire.TRUTH, 7, 42, *tr)
    msg = wire.FrameDecoder().feed(wire.encode_truth(7, 42, tr))[0]
    assert msg == TruthMsg(7, 42, *tr) and tuple(msg.truth) == tr
    assert msg.truth._fields == ("t", "h", "h_dot", "delta_true", "u_applied", "d") == TruthMsg._fields[2:]


def test_one_code_width_for_ai_and_ao():
    from maglev.hil import card
    assert wire.MAXDATA == card.AI_MAXDATA == card.AO_MAXDATA


@pytest.mark.parametrize("codec", CODECS)
@pytest.mark.parametrize("data", [b"", b"\x00", b"\x00\x00", b"\x11" * 253, b"\x11" * 254, b"\x11" * 255,
                                  b"\x11" * 254 + b"\x00", bytes(range(256)) * 3])
def test_cobs_edges(codec, data):
    encode, decode = codec
    assert decode(encode(data)) == data


@pytest.mark.parametrize("codec", CODECS)
def test_cobs_known_vectors(codec):
    encode, _ = codec
    # From the COBS paper / Wikipedia examples.
    assert encode(b"\x00") == b"\x01\x01"
    assert encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"
    # A 254-byte zero-free run that ends the data takes no trailing 0x01 (canonical form);
    # one followed by a zero does.
    run = bytes(range(1, 255))
    assert encode(run) == b"\xff" + run
    assert encode(run + b"\x00") == b"\xff" + run + b"\x01\x01"
    assert encode(b"\x00" + run) == b"\x01\xff" + run


@given(st.lists(to_controller, max_size=20))
def test_controller_bound_messages_round_trip_bit_exact(msgs):
    dec = wire.FrameDecoder(wire.TO_CONTROLLER)
    stream = b"".join(wire.encode(m) for m in msgs)
    out = dec.feed(stream)
    assert len(out) == len(msgs)
    for a, b in zip(out, msgs):
        assert a.__class__ is b.__class__
        assert _bits(a) == _bits(b)   # floats bit for bit (-0.0 included)
    assert wire.bad_frames(dec.stats) == 0


def _bits(x):
    if isinstance(x, float):
        return struct.pack("<d", x)
    if isinstance(x, tuple):
        return tuple(_bits(y) for y in x)
    return x


@given(st.lists(to_emulator, max_size=20), st.integers(1, 7))
def test_emulator_bound_messages_round_trip_in_any_chunking(msgs, chunk):
    dec = wire.FrameDecoder(wire.TO_EMULATOR)
    stream = b"".join(wire.encode(m) for m in msgs)
    out = []
    for i in range(0, len(stream), chunk):
        out += dec.feed(stream[i:i + chunk])
    assert out == msgs
    assert wire.bad_frames(dec.stats) == 0


def test_encode_command_equals_generic_encode():
    assert wire.encode_command(7, 0, 4095, 1) == wire.encode(Command(7, 0, 4095, 1))


def _raw_frame(version, ftype, seq, payload, crc_ok=True):
    body = struct.pack("<BBH", version, ftype, seq) + payload
    crc = zlib.crc32(body) ^ (0 if crc_ok else 1)
    return wire.cobs_encode(body + struct.pack("<I", crc)) + b"\x00"


@pytest.mark.parametrize("frame, counter", [
    (_raw_frame(1, wire.CMD, 0, struct.pack("<BHB", 0, 100, 0), crc_ok=False), "crc_errors"),
    (_raw_frame(2, wire.CMD, 0, struct.pack("<BHB", 0, 100, 0)), "bad_version"),
    (_raw_frame(1, 99, 0, b""), "unknown_type"),
    (_raw_frame(1, wire.SAMPLE, 0, struct.pack("<IB", 0, 1) + struct.pack("<BBH", 0, 1, 7)), "unknown_type"),
    (wire.cobs_encode(b"\x01\x02\x03") + b"\x00", "short_frames"),
    (_raw_frame(1, wire.CMD, 0, struct.pack("<BHB", 0, 100, 0) + b"x"), "bad_payload"),
    (_raw_frame(1, wire.CMD, 0, struct.pack("<BHB", 0, 4096, 0)), "bad_payload"),   # code > 12 bits
    (_raw_frame(1, wire.CMD, 0, struct.pack("<BHB", 2, 100, 0)), "bad_payload"),    # no AO 2
    (_raw_frame(1, wire.CMD, 0, struct.pack("<BHB", 0, 100, 2)), "bad_payload"),    # no AO range 2
    (_raw_frame(1, wire.CONTROL, 0, struct.pack("<Bq", 42, 0)), "bad_payload"),     # unknown op
    (_raw_frame(1, wire.CONTROL, 0, struct.pack("<Bq", wire.OP_CASE, 3)), "bad_payload"),
    (_raw_frame(1, wire.CONTROL, 0, struct.pack("<Bq", wire.OP_AI_CONFIG, wire.ai_config_arg(16, 0))), "bad_payload"),
    (b"\x05\x01\x02\x00", "framing_errors"),   # a COBS block running past the end
])
@pytest.mark.parametrize("codec", CODECS)
def test_each_bad_frame_is_counted_once_and_dropped(frame, counter, codec, monkeypatch):
    monkeypatch.setattr(wire, "cobs_encode", codec[0])
    monkeypatch.setattr(wire, "cobs_decode", codec[1])
    dec = wire.FrameDecoder(wire.TO_EMULATOR)
    good = wire.encode(Command(1, 0, 123, 0))
    out = dec.feed(frame + good)
    assert out == [Command(1, 0, 123, 0)]           # the next frame is intact: resynchronised
    assert dec.stats[counter] == 1
    assert wire.bad_frames(dec.stats) == 1


def test_sample_payload_checks():
    dec = wire.FrameDecoder(wire.TO_CONTROLLER)
    twice = struct.pack("<IB", 5, 2) + struct.pack("<BBH", 0, 1, 7) * 2
    bad_range = struct.pack("<IB", 5, 1) + struct.pack("<BBH", 0, 5, 7)
    empty = struct.pack("<IB", 5, 0)
    count_mismatch = struct.pack("<IB", 5, 2) + struct.pack("<BBH", 0, 1, 7)
    for p in (twice, bad_range, empty, count_mismatch):
        assert dec.feed(_raw_frame(1, wire.SAMPLE, 0, p)) == []
    assert dec.stats["bad_payload"] == 4


def test_sequence_gaps_and_garbage_without_delimiter():
    dec = wire.FrameDecoder(wire.TO_EMULATOR)
    frames = [wire.encode(Command(s, 0, s & 0xFFF, 0)) for s in (0, 1, 3, 4, 0xFFFF, 0)]
    out = dec.feed(b"".join(frames))
    assert len(out) == 6
    assert dec.stats["seq_gaps"] == 2           # 1 -> 3 and 4 -> 0xFFFF (0xFFFF -> 0 wraps fine)
    assert dec.feed(b"\x07" * (wire.MAX_FRAME + 10)) == []
    assert dec.stats["framing_errors"] == 1
    assert dec.feed(b"\x00" + wire.encode(Command(1, 0, 5, 0))) == [Command(1, 0, 5, 0)]


def _corrupt(frame: bytes, rnd: random.Random) -> bytes:
    """Damage 1..3 bytes of a frame's body (never its delimiter); the result differs from it."""
    b = bytearray(frame)
    for _ in range(rnd.randint(1, 3)):
        i = rnd.randrange(len(b) - 1)
        b[i] ^= rnd.randrange(1, 256)
    if bytes(b) == frame:
        b[0] ^= 0x40
    return bytes(b)


@settings(max_examples=2, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_fuzz_10000_frames_every_bad_one_counted_none_accepted(seed):
    """10,000 frames, ~30 % of them damaged, random garbage runs between some: the decoder never
    crashes, returns exactly the intact frames in order, and counts at least one error per damaged
    frame (a damaged frame that gained a 0x00 splits in two and counts twice)."""
    rnd = random.Random(seed)
    dec = wire.FrameDecoder(wire.TO_EMULATOR)
    sent, stream, n_bad = [], bytearray(), 0
    for seq in range(10_000):
        msg = Command(seq & 0xFFFF, rnd.randrange(2), rnd.randrange(4096), rnd.randrange(2))
        frame = wire.encode(msg)
        r = rnd.random()
        if r < 0.3:
            stream += _corrupt(frame, rnd)
            n_bad += 1
        else:
            stream += frame
            sent.append(msg)
        if r > 0.97:  # a garbage run, then a delimiter so it is one bad frame
            stream += bytes(rnd.randrange(1, 256) for _ in range(rnd.randrange(1, 40))) + b"\x00"
            n_bad += 1
    got = []
    pos = 0
    while pos < len(stream):
        step = rnd.randrange(1, 300)
        got += dec.feed(bytes(stream[pos:pos + step]))
        pos += step
    assert got == sent
    assert wire.bad_frames(dec.stats) >= n_bad
    assert dec.stats["frames_ok"] == len(sent)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_fuzz_random_bytes_never_crash_nor_pass(data):
    dec = wire.FrameDecoder(wire.TO_EMULATOR)
    assert dec.feed(data) == []        # a random run passing CRC-32 and the checks: odds ~ 2^-32
    assert dec.stats["frames_ok"] == 0


def test_float_fields_bit_exact_including_negative_zero_and_subnormals():
    dec = wire.FrameDecoder(wire.TO_CONTROLLER)
    vals = (-0.0, 5e-324, 1.7976931348623157e308, math.pi, -1e-300, 0.1)
    m = TruthMsg(3, 9, *vals)
    (out,) = dec.feed(wire.encode(m))
    assert struct.pack("<6d", *out[2:]) == struct.pack("<6d", *vals)


@given(samples, truths)
def test_fast_encoders_equal_the_generic_one(s, t):
    assert wire.encode_sample(s.seq, s.period, s.codes) == wire.encode(s)
    assert wire.encode_truth(t.seq, t.period, t[2:]) == wire.encode(t)


def test_frames_read_one_by_one_give_what_the_stream_gives():
    # A read of exactly one frame takes a shortcut past the buffer: same messages, same counters.
    good = [wire.encode_command(i, 0, 100 * i, 0) for i in range(4)]
    bad = bytearray(good[1])
    bad[3] ^= 0x40   # a CRC error
    reads = [good[0], bytes(bad), b"", b"\x00", good[2][:5], good[2][5:], b"\x07" * 600 + b"\x00", good[3]]
    whole = wire.FrameDecoder(wire.TO_EMULATOR)
    want = whole.feed(b"".join(reads))
    dec = wire.FrameDecoder(wire.TO_EMULATOR)
    got = []
    for r in reads:
        got += dec.feed(r)
    assert got == want == [Command(0, 0, 0, 0), Command(2, 0, 200, 0), Command(3, 0, 300, 0)]
    assert dec.stats == whole.stats
    assert dec.stats["crc_errors"] == 1 and dec.stats["framing_errors"] == 1 and dec.stats["seq_gaps"] == 1
