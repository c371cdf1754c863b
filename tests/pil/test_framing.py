"""maglev.firmware.framing, the target's codec, against maglev.hil.wire, the PC's: the same bytes out for the
same frame, the same frame (or the same refusal) back from the same bytes, both ways, on random
frames; and the same under MicroPython as under CPython."""
import json
import zlib

from hypothesis import example, given, settings, strategies as st

from maglev.firmware import framing
from maglev.firmware import target
from maglev.hil import wire

frames = st.tuples(st.integers(0, 255), st.integers(0, 0xFFFF), st.binary(max_size=framing.MAX_FRAME - 40))


def fw_encode(ftype, seq, payload):
    enc = framing.Encoder(len(payload))
    enc.seq = seq
    enc.body[4:4 + len(payload)] = payload
    return bytes(enc.out[:enc.frame(ftype, len(payload))])


def fw_feed(data):
    """Every result the target's decoder gives for a byte stream: (type, seq, body) or -reason."""
    dec = framing.Decoder()
    out = []
    for b in data:
        r = dec.push(b)
        if r is not None:
            out.append((r, dec.seq, bytes(dec.body[:dec.blen])) if r >= 0 else r)
    return out


def wire_outcome(enc):
    """maglev.hil.wire's verdict on one frame (no 0x00): (type, seq, body) or the framing reason it counts."""
    dec = wire.FrameDecoder(accept=range(256))
    try:
        body = wire.cobs_decode(enc)
    except ValueError:
        return -framing.FRAMING
    if len(enc) > wire.MAX_FRAME:
        return -framing.FRAMING
    if len(body) < wire.MIN_FRAME:
        return -framing.SHORT
    if zlib.crc32(body[:-4]) != int.from_bytes(body[-4:], "little"):
        return -framing.CRC
    if body[0] != wire.VERSION:
        return -framing.BAD_VERSION
    dec.decode_frame(enc)   # wire's own counters agree on the framing verdict
    assert dec.stats["framing_errors"] == dec.stats["short_frames"] == dec.stats["crc_errors"] == 0
    return (body[1], int.from_bytes(body[2:4], "little"), body[:-4])


@settings(max_examples=300, deadline=None)
@given(frames)
def test_target_encodes_the_bytes_hil_wire_encodes(frame):
    ftype, seq, payload = frame
    assert fw_encode(ftype, seq, payload) == wire._frame(ftype, seq, payload)


@settings(max_examples=300, deadline=None)
@given(st.lists(frames, min_size=1, max_size=4))
def test_target_decodes_what_hil_wire_encodes(batch):
    stream = b"".join(wire._frame(*f) for f in batch)
    assert fw_feed(stream) == [(t, s, bytes((wire.VERSION, t, s & 0xFF, s >> 8)) + p) for t, s, p in batch]


@settings(max_examples=300, deadline=None)
@given(frames)
def test_hil_wire_decodes_what_the_target_encodes(frame):
    ftype, seq, payload = frame
    enc = fw_encode(ftype, seq, payload)
    assert enc[-1] == 0 and 0 not in enc[:-1]
    assert wire.cobs_decode(enc[:-1])[:-4] == bytes((wire.VERSION, ftype, seq & 0xFF, seq >> 8)) + payload
    cmd = wire.Command(seq, 1, 4000, 1)
    _, p = wire.encode_payload(cmd)
    assert wire.FrameDecoder(wire.TO_EMULATOR).decode_frame(fw_encode(wire.CMD, seq, p)[:-1]) == cmd


@settings(max_examples=500, deadline=None)
@given(st.one_of(st.binary(min_size=1, max_size=600).map(lambda b: b.replace(b"\x00", b"\x01")),
                 frames.map(lambda f: bytearray(wire._frame(*f)[:-1]))
                 .flatmap(lambda e: st.tuples(st.just(e), st.integers(0, len(e) - 1), st.integers(1, 255)))
                 .map(lambda t: bytes(t[0][:t[1]]) + bytes((t[2],)) + bytes(t[0][t[1] + 1:]))))
def test_both_refuse_the_same_damaged_frames_for_the_same_reason(enc):
    got = fw_feed(enc + b"\x00")
    assert got == [wire_outcome(enc)]


@given(st.binary(max_size=600))
@example(b"\x11" + b"\x00" * 16 + b"\x11" + b"\x00" * 16)   # a zero inside a block: the fuzzer's find
def test_the_targets_cobs_decoder_refuses_what_hil_wire_refuses(enc):
    back = bytearray(len(enc) + 1)
    n = framing.cobs_decode(enc, len(enc), back)
    try:
        want = wire.cobs_decode(enc)
    except ValueError:
        want = None
    assert (None if n < 0 else bytes(back[:n])) == want


def test_cobs_is_canonical_at_a_254_byte_run():
    for data in (b"\x01" * 254, b"\x01" * 254 + b"\x00", b"\x01" * 508, b"\x00" + b"\x02" * 254):
        out = bytearray(600)
        n = framing.cobs_encode(data, len(data), out)
        assert bytes(out[:n]) == wire.cobs_encode(data)
        back = bytearray(600)
        assert bytes(back[:framing.cobs_decode(out, n, back)]) == data


@given(st.binary(max_size=300))
def test_crc32_is_zlibs(data):
    out = bytearray(4)
    framing.crc_put(data, len(data), out, 0)
    assert int.from_bytes(out, "little") == zlib.crc32(data)


def test_the_targets_protocol_numbers_are_hil_wires():
    assert (framing.VERSION, framing.CMD, framing.SAMPLE, framing.TRUTH, framing.STATUS, framing.CONTROL) == (
        wire.VERSION, wire.CMD, wire.SAMPLE, wire.TRUTH, wire.STATUS, wire.CONTROL)
    assert framing.MAX_FRAME == wire.MAX_FRAME and framing.MIN_FRAME == wire.MIN_FRAME
    assert (target.OP_RESET, target.OP_CASE, target.OP_AI_CONFIG, target.OP_TRUTH, target.OP_STATUS,
            target.OP_RELEASE) == (wire.OP_RESET, wire.OP_CASE, wire.OP_AI_CONFIG, wire.OP_TRUTH, wire.OP_STATUS,
                                   wire.OP_RELEASE)
    assert (target.FLAG_WATCHDOG, target.FLAG_FROZEN, target.FLAG_REALTIME, target.FLAG_BUSY) == (
        wire.FLAG_WATCHDOG, wire.FLAG_FROZEN, wire.FLAG_REALTIME, wire.FLAG_BUSY)
    assert {framing.LOG, framing.REPORT, framing.RUN}.isdisjoint(wire.TO_EMULATOR | wire.TO_CONTROLLER)


MP_CODE = """
import json, binascii
from firmware_py import framing
out = []
for ftype, seq, payload in json.loads(VECTORS):
    p = binascii.unhexlify(payload)
    e = framing.Encoder(len(p))
    e.seq = seq
    e.body[4:4 + len(p)] = p
    n = e.frame(ftype, len(p))
    d = framing.Decoder()
    got = None
    for i in range(n):
        r = d.push(e.out[i])
        if r is not None:
            got = [r, d.seq, binascii.hexlify(d.body[:d.blen]).decode()]
    out.append([binascii.hexlify(e.out[:n]).decode(), got])
print(json.dumps(out))
"""


def test_the_codec_under_micropython_gives_hil_wires_bytes(runtime, tmp_path):
    import random
    import subprocess
    from pathlib import Path
    from maglev.pil.runtime import standin_command

    rnd = random.Random(5)
    vectors = [(rnd.randrange(256), rnd.randrange(65536), bytes(rnd.choice((0, 1, 7, 255)) if rnd.random() < 0.3
                else rnd.randrange(256) for _ in range(rnd.randrange(300))).hex()) for _ in range(60)]
    vectors.append((16, 1, (b"\x05" * 260).hex()))   # a 254-byte run inside the frame
    lib = tmp_path / "lib" / "firmware_py"
    lib.mkdir(parents=True)
    (lib / "__init__.py").write_text("")
    (lib / "framing.py").write_bytes((Path(framing.__file__)).read_bytes())
    node, rt = runtime
    code = "VECTORS = %r\n" % json.dumps(vectors) + MP_CODE
    r = subprocess.run(standin_command(node, rt, tmp_path, code=[code]), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    for (ftype, seq, payload), (enc, dec) in zip(vectors, got):
        p = bytes.fromhex(payload)
        frame = wire._frame(ftype, seq, p)
        assert bytes.fromhex(enc) == frame
        assert dec == [ftype, seq, (bytes((wire.VERSION, ftype, seq & 0xFF, seq >> 8)) + p).hex()]
