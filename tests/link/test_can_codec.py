"""The CAN side: hil/maglev.dbc (strict load, conventions, conversions), the codec against cantools, the
frame decoder's checks, fuzz through the slcan adapter, the bus load."""
from __future__ import annotations

import math
import random
import struct

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from maglev.hil import can_codec
from maglev.hil import can_load
from maglev.hil import emulator
from maglev.hil import wire
from maglev.hil.can_codec import CanDecoder, CanEncoder
from maglev.hil.slcan import SlcanAdapter, slcan_line
from maglev.hil.wire import Command, Control, Sample

DB = cantools.database.load_file(str(can_codec.DBC_PATH), strict=True)
OPS_WITH_ARG = {wire.OP_RESET, wire.OP_CASE, wire.OP_AI_CONFIG, wire.OP_TRUTH, wire.OP_CONVERT}


# ------------------------------------------------------------------------------------------- the DBC

def test_dbc_loads_strict_and_defines_every_message_on_classic_can():
    ids = {m.frame_id for m in DB.messages}
    assert ids == set(can_codec.TO_EMULATOR_IDS | can_codec.TO_CONTROLLER_IDS)
    for m in DB.messages:
        assert m.length <= 8 and not m.is_extended_frame and not m.is_fd
    for i, name in zip(can_codec.ID_TRUTH, can_codec.TRUTH_SIGNALS):
        (sig,) = DB.get_message_by_frame_id(i).signals
        assert sig.name == name and sig.is_float and sig.length == 64


def test_every_node_message_and_signal_has_a_comment():
    assert DB.nodes and all(n.comment for n in DB.nodes)
    for m in DB.messages:
        assert m.comment, m.name
        for s in m.signals:
            assert s.comment, f"{m.name}.{s.name}"


def test_value_tables_name_every_op_and_range():
    ops = {v: k[3:].lower() for k, v in vars(wire).items() if k.startswith("OP_")}
    op = DB.get_message_by_name("HIL_Control").get_signal_by_name("Op")
    assert {k: str(v) for k, v in op.choices.items()} == ops
    assert set(DB.get_message_by_name("HIL_Command").get_signal_by_name("AoRange").choices) == set(range(wire.AO_RANGES))
    for msg, name in (("HIL_Sample", "AiRange"), ("HIL_Control", "CfgRange")):
        assert set(DB.get_message_by_name(msg).get_signal_by_name(name).choices) == set(range(wire.AI_RANGES))
    for m in DB.messages:
        for s in m.signals:
            if s.length == 1:
                assert set(s.choices) == {0, 1}, f"{m.name}.{s.name}"


def test_status_flags_are_one_bit_signals_at_their_wire_bits():
    flags = {v for k, v in vars(wire).items() if k.startswith("FLAG_")}
    assert {bit for _, bit in can_codec.FLAG_SIGNALS} == flags
    status = DB.get_message_by_frame_id(can_codec.ID_STATUS)
    for name, bit in can_codec.FLAG_SIGNALS:
        s = status.get_signal_by_name(name)
        assert s.length == 1 and s.start == 8 + bit.bit_length() - 1


def test_control_is_multiplexed_by_op_with_arguments_named_by_meaning():
    ctl = DB.get_message_by_frame_id(can_codec.ID_CONTROL)
    assert ctl.is_multiplexed() and ctl.get_signal_by_name("Op").is_multiplexer
    (tree,) = [n for n in ctl.signal_tree if isinstance(n, dict)]
    assert set(tree["Op"]) == set(wire.CONTROL_OPS)
    assert {op for op, names in tree["Op"].items() if names} == OPS_WITH_ARG
    assert "Arg" not in {s.name for s in ctl.signals}


def test_every_message_has_a_send_type_and_the_cyclic_ones_a_cycle_time():
    for m in DB.messages:
        assert m.send_type in ("Cyclic", "Event", "CyclicAndEvent"), m.name
        assert (m.cycle_time or 0) > 0 if m.send_type != "Event" else not m.cycle_time, m.name
    status = DB.get_message_by_frame_id(can_codec.ID_STATUS)
    # The emulator's status cadence is the DBC's: every 100 periods of 1 ms, or every 0.1 s.
    assert status.cycle_time == emulator.STATUS_EVERY == emulator.STATUS_EVERY_S * 1000


def _definition(s):
    return (s.start, s.length, s.byte_order, s.is_signed, s.is_float, s.scale, s.offset, s.minimum, s.maximum,
            s.unit, {k: str(v) for k, v in (s.choices or {}).items()}, s.comment)


def test_a_signal_name_means_one_definition():
    seen = {}
    for m in DB.messages:
        for s in m.signals:
            seen.setdefault(s.name, set()).add(repr(_definition(s)))
    assert {name: defs for name, defs in seen.items() if len(defs) > 1} == {}


def _values(message, rnd, mux=None):
    """Raw values for every signal of one message (of one Op, when multiplexed), within its range."""
    out = {}
    for s in message.signals:
        if s.multiplexer_ids is not None and mux not in s.multiplexer_ids:
            continue
        if s.is_multiplexer:
            out[s.name] = mux
        elif s.is_float:
            out[s.name] = rnd.uniform(-1e3, 1e3)
        else:
            lo = s.minimum if s.minimum is not None else (-(1 << s.length - 1) if s.is_signed else 0)
            hi = s.maximum if s.maximum is not None else (1 << s.length - (1 if s.is_signed else 0)) - 1
            out[s.name] = rnd.randint(int(math.ceil((lo - s.offset) / s.scale)),
                                      int(math.floor((hi - s.offset) / s.scale)))
    return out


def _variants(message):
    if not message.is_multiplexed():
        return [None]
    (tree,) = [n for n in message.signal_tree if isinstance(n, dict)]
    (choices,) = tree.values()
    return sorted(choices)


@pytest.mark.parametrize("fmt", ["kcd", "sym"])
def test_conversion_round_trip_keeps_messages_signals_and_encodings(fmt, tmp_path):
    """cantools dumps the DBC as .kcd or .sym; the file reloads strictly and encodes every message
    (every Op of HIL_Control) to the same bytes, which both decode to the same values."""
    path = tmp_path / f"maglev.{fmt}"
    path.write_text(DB.as_kcd_string() if fmt == "kcd" else DB.as_sym_string())
    other = cantools.database.load_file(str(path), strict=True)
    assert sorted(m.frame_id for m in other.messages) == sorted(m.frame_id for m in DB.messages)
    rnd = random.Random(14)
    for m in DB.messages:
        o = other.get_message_by_frame_id(m.frame_id)
        assert (o.name, o.length, o.cycle_time, o.comment) == (m.name, m.length, m.cycle_time, m.comment)
        if fmt == "kcd":   # .sym has no nodes
            assert o.senders == m.senders
        # (.sym repeats HIL_Control's Seq once per Op: compared as sets)
        assert {s.name for s in o.signals} == {s.name for s in m.signals}
        for s in m.signals:
            d, e = list(_definition(s)), list(_definition(o.get_signal_by_name(s.name)))
            if s.is_float:   # neither format gives a float a sign
                d[3] = e[3] = None
            if fmt == "sym" and s.is_multiplexer:   # cantools' .sym keeps only the multiplexer's layout
                d, e = d[:7], e[:7]
            assert e == d, f"{m.name}.{s.name}"
        for mux in _variants(m):
            for _ in range(20):
                v = _values(m, rnd, mux)
                data = m.encode(v, scaling=False)
                assert o.encode(v, scaling=False) == data, (m.name, v)
                assert o.decode(data, scaling=False, decode_choices=False) == \
                    m.decode(data, scaling=False, decode_choices=False)


# ---------------------------------------------------------------------------- codec against cantools

def _cantools(frame_id, values):
    return DB.get_message_by_frame_id(frame_id).encode(values, scaling=False, strict=False)


def _decoded(frame_id, data):
    return DB.get_message_by_frame_id(frame_id).decode(bytes(data), scaling=False, decode_choices=False)


@given(st.integers(0, 255), st.integers(0, 1), st.integers(0, 4095), st.integers(0, 1))
def test_command_frames_are_cantools_frames(seq, ch, code, rng):
    enc = CanEncoder()
    enc.seq = seq
    ((i, data),) = enc.command(ch, code, rng)
    assert data == _cantools(i, {"Seq": seq, "AoChannel": ch, "AoRange": rng, "AoCode": code})


controls = st.one_of(
    st.tuples(st.sampled_from([wire.OP_START, wire.OP_STOP, wire.OP_STATUS, wire.OP_RELEASE]), st.just(0)),
    st.tuples(st.just(wire.OP_RESET), st.integers(-1, 2**47 - 1)),
    st.tuples(st.just(wire.OP_CASE), st.integers(0, 2)),
    st.tuples(st.just(wire.OP_TRUTH), st.integers(0, 1)),
    st.tuples(st.just(wire.OP_CONVERT), st.integers(0, 2**32 - 1)),
    st.builds(lambda c, r, e: (wire.OP_AI_CONFIG, wire.ai_config_arg(c, r, e)),
              st.integers(0, 15), st.integers(0, 4), st.booleans()))
ARGS = {wire.OP_RESET: lambda a: {"ResetSeed": a}, wire.OP_CASE: lambda a: {"Case": a},
        wire.OP_TRUTH: lambda a: {"TruthOn": a}, wire.OP_CONVERT: lambda a: {"ConvertTag": a},
        wire.OP_AI_CONFIG: lambda a: {"CfgChannel": a & 0xFF, "CfgRange": a >> 8 & 0xFF, "CfgEnable": a >> 16}}


@given(st.integers(0, 255), controls)
def test_control_frames_are_cantools_frames_and_carry_the_serial_arg(seq, op_arg):
    op, arg = op_arg
    enc, dec = CanEncoder(), CanDecoder(can_codec.TO_EMULATOR_IDS)
    enc.seq = seq
    ((i, data),) = enc.control(op, arg)
    assert data == _cantools(i, {"Seq": seq, "Op": op, **ARGS.get(op, lambda a: {})(arg)})
    assert dec.feed(i, data) == Control(seq, op, arg)


def test_an_op_the_dbc_lacks_is_not_encoded():
    with pytest.raises(ValueError, match="op 99"):
        CanEncoder().control(99, 0)


def test_an_op_without_argument_sends_none():
    dec = CanDecoder(can_codec.TO_EMULATOR_IDS)
    ((i, data),) = CanEncoder().control(wire.OP_START, 12345)
    assert data[2:] == bytes(6)
    assert dec.feed(i, data) == Control(0, wire.OP_START, 0)


codes_st = st.lists(st.tuples(st.integers(0, 15), st.integers(0, 4), st.integers(0, 4095)), min_size=1,
                    max_size=16, unique_by=lambda c: c[0])


@given(st.integers(0, 2**32 - 1), codes_st)
def test_sample_frames_are_cantools_frames(period, codes):
    enc = CanEncoder()
    frames = enc.sample(period, tuple(codes))
    for k, ((i, data), (ch, rng, code)) in enumerate(zip(frames, codes)):
        assert data == _cantools(i, {"Seq": k, "Period": period, "AiChannel": ch, "AiRange": rng,
                                     "Last": int(k == len(codes) - 1), "AiCode": code})


@given(st.tuples(*[st.floats(allow_nan=False)] * 6))
def test_truth_frames_are_cantools_frames(values):
    for (i, data), name, v in zip(CanEncoder().truth(values), can_codec.TRUTH_SIGNALS, values):
        assert data == _cantools(i, {name: v})
        assert struct.pack("<d", _decoded(i, data)[name]) == struct.pack("<d", v)


@given(st.integers(0, 63), st.floats(0.0, 70.0), st.integers(0, 10**6), st.integers(0, 999), st.integers(0, 999))
def test_status_frames_are_cantools_frames(flags, coil_v, rx_bad, gaps, trips):
    enc, dec = CanEncoder(), CanDecoder()
    ((i, data),) = enc.status(flags, coil_v, rx_bad, gaps, trips)
    v = _decoded(i, data)
    assert [v[name] for name, _ in can_codec.FLAG_SIGNALS] == [int(bool(flags & b)) for _, b in can_codec.FLAG_SIGNALS]
    assert (v["RxBad"], v["SeqGaps"], v["WatchdogTrips"]) == (min(rx_bad, 0xFFFF), min(gaps, 0xFF), min(trips, 0xFF))
    assert v["CoilV"] == min(round(coil_v * 1000), 0xFFFF)
    m = dec.feed(i, data)
    assert m.flags == flags and m.coil_v == pytest.approx(min(coil_v, 65.535), abs=5e-4)


@given(st.binary(min_size=8, max_size=8))
def test_any_sample_frame_decodes_as_cantools_decodes_it(data):
    dec = CanDecoder()
    m = dec.feed(can_codec.ID_SAMPLE, data)
    v = _decoded(can_codec.ID_SAMPLE, data)
    if v["AiRange"] >= wire.AI_RANGES:
        assert m is None and dec.stats["bad_payload"] == 1
    elif v["Last"]:
        assert m == Sample(v["Seq"], v["Period"], ((v["AiChannel"], v["AiRange"], v["AiCode"]),))


# ------------------------------------------------------------------------------------ round trips

floats = st.floats(allow_nan=False)


@given(st.tuples(*[floats] * 6), st.integers(0, 2**32 - 1), codes_st)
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


@given(st.integers(0, 1), st.integers(0, 4095), st.integers(0, 1), controls)
def test_command_and_control_round_trip(ch, code, rng, op_arg):
    enc, dec = CanEncoder(), CanDecoder(can_codec.TO_EMULATOR_IDS)
    (f,) = enc.command(ch, code, rng)
    assert dec.feed(*f) == Command(0, ch, code, rng)
    (f,) = enc.control(*op_arg)
    assert dec.feed(*f) == Control(1, *op_arg)


def test_status_round_trip_and_saturation():
    enc, dec = CanEncoder(), CanDecoder()
    (f,) = enc.status(wire.FLAG_WATCHDOG | wire.FLAG_RUNNING, 4.5, 70000, 300, 2)
    st_ = dec.feed(*f)
    assert st_.flags == wire.FLAG_WATCHDOG | wire.FLAG_RUNNING
    assert st_.coil_v == pytest.approx(4.5)
    assert (st_.rx_bad, st_.seq_gaps, st_.watchdog_trips) == (0xFFFF, 0xFF, 2)


# ------------------------------------------------------------------------------------ bad frames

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


def test_bad_command_and_control_values_refused():
    dec = CanDecoder(can_codec.TO_EMULATOR_IDS)
    for ch, rng in ((2, 0), (0, 2), (15, 15)):
        assert dec.feed(can_codec.ID_COMMAND, _cantools(can_codec.ID_COMMAND, {
            "Seq": 0, "AoChannel": ch, "AoRange": rng, "AoCode": 1})) is None
    bad_controls = [bytes([0, 99]) + bytes(6),                                       # an Op the DBC lacks
                    _cantools(can_codec.ID_CONTROL, {"Seq": 0, "Op": wire.OP_CASE, "Case": 3}),
                    _cantools(can_codec.ID_CONTROL, {"Seq": 0, "Op": wire.OP_TRUTH, "TruthOn": 2}),
                    _cantools(can_codec.ID_CONTROL, {"Seq": 0, "Op": wire.OP_AI_CONFIG, "CfgChannel": 16,
                                                     "CfgRange": 0, "CfgEnable": 1}),
                    _cantools(can_codec.ID_CONTROL, {"Seq": 0, "Op": wire.OP_AI_CONFIG, "CfgChannel": 0,
                                                     "CfgRange": 0, "CfgEnable": 2})]
    for data in bad_controls:
        assert dec.feed(can_codec.ID_CONTROL, data) is None
    assert dec.stats["bad_payload"] == 3 + len(bad_controls) and dec.stats["frames_ok"] == 0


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


# -------------------------------------------------------------------------------------- bus load

def test_frame_bits_are_the_classic_can_bounds():
    # 8 data bytes: 111 bits unstuffed and 135 at worst (Davis et al. 2007); 0 bytes: 47 and 55.
    assert (can_load.frame_bits(8, stuffing=False), can_load.frame_bits(8)) == (111, 135)
    assert (can_load.frame_bits(0, stuffing=False), can_load.frame_bits(0)) == (47, 55)


def test_bus_load_counts_the_dbc_frames_of_a_period():
    for mode in ("lockstep", "realtime"):
        off, on = can_load.bus_load(mode, False), can_load.bus_load(mode, True)
        assert on["frames"] - off["frames"] == 6
        assert on["bits_worst"] - off["bits_worst"] == pytest.approx(6 * can_load.frame_bits(8))
        assert off["bits_nominal"] < off["bits_worst"]
    assert can_load.bus_load("realtime", False)["frames"] - can_load.bus_load("lockstep", False)["frames"] == 1
    # What docs/protocol.md concludes from it: at 1 kHz truth cannot ride a 1 Mbit/s bus, the control
    # path alone fits with room.
    assert can_load.bus_load("realtime", True)["load_worst"] > 1.0
    assert can_load.bus_load("lockstep", True)["load_worst"] > 1.0
    assert can_load.bus_load("realtime", False)["load_worst"] < 0.5
