"""docs/protocol.md read as a firmware author reads it: its CRC parameters, payload layouts and test
vectors, each checked against maglev.hil.wire and maglev.hil.can_codec (encode and decode), so the document
cannot drift from the code."""
from __future__ import annotations

import ast
import os
import re
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
from cobs import cobs as cobs_pkg

from maglev.hil import can_codec
from maglev.hil import wire
from maglev.hil.slcan import slcan_line
from maglev.dev import protocol_doc

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"
TEXT = DOC.read_text()
MESSAGES = {c.__name__: c for c in (wire.Command, wire.Control, wire.Sample, wire.TruthMsg, wire.Status)}


def _block(kind: str) -> list:
    (body,) = re.findall(rf"```{kind}\n(.*?)```", TEXT, re.S)
    return [line for line in body.splitlines() if line]


def _message(text: str):
    """`Name(field=literal, ...)` -> the wire NamedTuple, without eval."""
    call = ast.parse(text, mode="eval").body
    assert isinstance(call, ast.Call) and not call.args
    return MESSAGES[call.func.id](**{k.arg: ast.literal_eval(k.value) for k in call.keywords})


def test_the_generated_sections_are_what_the_code_generates():
    assert protocol_doc.stale_sections(TEXT) == [], "run python -m maglev.dev.protocol_doc --write"


def test_the_generator_finds_the_document_from_its_own_place_not_the_working_directory(tmp_path):
    assert protocol_doc.DOC == DOC
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, "-m", "maglev.dev.protocol_doc"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=60)
    assert (r.returncode, r.stderr) == (0, "")


def test_write_restores_a_stale_section_and_check_names_it(tmp_path, monkeypatch, capsys):
    doc = tmp_path / "protocol.md"
    body = protocol_doc.sections()["bus-load"]
    assert TEXT.count(body) == 1
    doc.write_text(TEXT.replace(body, "| stale |\n"))
    monkeypatch.setattr(protocol_doc, "DOC", doc)
    assert protocol_doc.main([]) == 1
    assert "out of date: bus-load;" in capsys.readouterr().err
    assert protocol_doc.main(["--write"]) == 0
    assert doc.read_text() == TEXT
    monkeypatch.setattr(protocol_doc, "DOC", tmp_path / "missing.md")
    assert protocol_doc.main([]) == 2
    assert "runs from a source checkout" in capsys.readouterr().err


def _crc_from_parameters(p: dict, data: bytes) -> int:
    """A bitwise CRC built from the documented parameters alone."""
    width, poly = int(p["width"]), int(p["reflected poly"] if p["refin"] == "true" else p["poly"], 16)
    assert p["refin"] == p["refout"] == "true"   # the reflected (LSB-first) form, as documented
    crc = int(p["init"], 16)
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ (poly if crc & 1 else 0)
    return (crc ^ int(p["xorout"], 16)) & ((1 << width) - 1)


def _crc_parameters() -> dict:
    return dict(line.split(": ", 1) for line in _block("crc32"))


def test_documented_crc_parameters_are_zlibs_and_give_the_check_value():
    p = _crc_parameters()
    assert int(p["reflected poly"], 16) == int(f"{int(p['poly'], 16):032b}"[::-1], 2)   # the same polynomial
    assert _crc_from_parameters(p, b"123456789") == int(p["check"], 16) == zlib.crc32(b"123456789")
    for line in _block("serial"):
        body = bytes.fromhex(line.split(" -> ")[1])
        assert _crc_from_parameters(p, body[:-4]) == zlib.crc32(body[:-4]) == struct.unpack("<I", body[-4:])[0]


@pytest.mark.parametrize("line", _block("serial"))
def test_serial_vector_encodes_and_decodes(line):
    text, body_hex, frame_hex = line.split(" -> ")
    msg, body, frame = _message(text), bytes.fromhex(body_hex), bytes.fromhex(frame_hex)
    assert wire.encode(msg) == frame
    assert frame[-1] == 0 and 0 not in frame[:-1]
    assert wire.cobs_decode_py(frame[:-1]) == body == cobs_pkg.decode(frame[:-1])
    assert body[0] == wire.VERSION and struct.unpack_from("<H", body, 2)[0] == msg.seq
    accept = wire.TO_EMULATOR if isinstance(msg, (wire.Command, wire.Control)) else wire.TO_CONTROLLER
    dec = wire.FrameDecoder(accept)
    assert dec.feed(frame) == [msg] and wire.bad_frames(dec.stats) == 0


def test_serial_vectors_cover_every_frame_type_and_control_op():
    msgs = [_message(line.split(" -> ")[0]) for line in _block("serial")]
    assert {type(m).__name__ for m in msgs} == set(MESSAGES)
    assert {m.op for m in msgs if isinstance(m, wire.Control)} == set(wire.CONTROL_OPS)


@pytest.mark.parametrize("line", _block("cobs"))
def test_cobs_vector_is_the_canonical_encoding(line):
    data_hex, enc_hex = line.split(" -> ")
    data, enc = (b"" if data_hex == "(empty)" else bytes.fromhex(data_hex)), bytes.fromhex(enc_hex)
    assert wire.cobs_encode_py(data) == wire.cobs_encode(data) == cobs_pkg.encode(data) == enc
    assert wire.cobs_decode_py(enc) == data


def _can_vectors():
    out = []
    for line in _block("can"):
        text, frames, lines = line.split(" -> ")
        frames = [(int(f.split("#")[0], 16), bytes.fromhex(f.split("#")[1])) for f in frames.split()]
        out.append((_message(text), frames, lines.replace("\\r", "\r").encode("ascii")))
    return out


def test_can_vectors_encode_to_their_frames_and_lines():
    enc = can_codec.CanEncoder()
    for msg, frames, lines in _can_vectors():
        if not isinstance(msg, wire.TruthMsg):   # CAN numbers frames: start at the vector's first frame's Seq
            enc.seq = frames[0][1][0]
        assert enc.encode(msg) == frames, msg
        assert b"".join(slcan_line(i, d) for i, d in frames) == lines


def test_can_vectors_decode_as_one_stream_per_direction():
    to_emu = can_codec.CanDecoder(can_codec.TO_EMULATOR_IDS)
    to_ctl = can_codec.CanDecoder(can_codec.TO_CONTROLLER_IDS)
    for msg, frames, _ in _can_vectors():
        dec = to_emu if frames[0][0] in can_codec.TO_EMULATOR_IDS else to_ctl
        got = [m for m in (dec.feed(i, d) for i, d in frames) if m is not None]
        assert got == [msg]
    for dec in (to_emu, to_ctl):
        assert wire.bad_frames(dec.stats) == 0 and dec.stats["seq_gaps"] == 0


def test_can_vectors_decode_with_cantools_and_the_dbc():
    db = can_codec.database()
    for _, frames, _ in _can_vectors():
        for i, d in frames:
            assert db.get_message_by_frame_id(i).decode(d, decode_choices=False) is not None


_TYPES = {"u8": "B", "u16": "H", "u32": "I", "i64": "q", "f64": "d"}


def _layouts():
    """<!-- layout: NAME --> then a table: the NAME struct of maglev.hil.wire and the table's type column."""
    for name, table in re.findall(r"<!-- layout: (\w+) -->\n((?:\|.*\n)+)", TEXT):
        rows = [r.split("|")[1:-1] for r in table.strip().splitlines()[2:]]
        yield name, [r[2].strip() for r in rows], [int(r[1]) for r in rows]


def test_payload_tables_are_the_struct_layouts_of_wire():
    seen = set()
    for name, types, sizes in _layouts():
        s = getattr(wire, name)
        expanded = re.sub(r"(\d+)(\w)", lambda m: m[2] * int(m[1]), s.format)   # "<I6d" -> "<Idddddd"
        assert expanded == "<" + "".join(_TYPES[t] for t in types), name
        assert sum(sizes) == s.size, name
        seen.add(name)
    assert seen == {"_HDR", "_CRC", "_CMD", "_CONTROL", "_SAMPLE_HEAD", "_SAMPLE_CH", "_TRUTH", "_STATUS"}


def test_documented_limits_are_the_codes():
    assert f"**{wire.MAX_FRAME} bytes**" in TEXT
    assert f"**{wire.DEFAULT_BAUD:,} baud**" in TEXT
    longest = wire.encode(wire.Sample(0, 0, tuple((ch, 0, 0) for ch in range(wire.AI_CHANNELS))))
    assert f"a {len(wire.cobs_decode(longest[:-1]))}-byte body, {len(longest)} bytes on the wire" in TEXT
