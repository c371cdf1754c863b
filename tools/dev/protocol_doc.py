"""The generated parts of docs/protocol.md: test vectors, the CAN message table and the bus load.

    python -m maglev.dev.protocol_doc            exit 1 and name the sections that differ from the code
    python -m maglev.dev.protocol_doc --write    rewrite them in docs/protocol.md

Each section sits between ``<!-- generated: NAME -->`` and ``<!-- end: NAME -->``. The vectors are
made by the codecs of maglev.hil.wire and maglev.hil.can_codec, and this module refuses to write one that does
not decode back to its message; tests/link/test_protocol_doc.py reads the document and checks every
vector again, against encode and decode, so the document cannot drift from the code.

Vector lines (one per message, `` -> `` between the parts; frames in hex, lowercase):

    serial:  <message> -> <frame body: header, payload, CRC-32, before COBS> -> <frame on the wire>
    can:     <message> -> <frames, candump style ID#DATA, space-separated> -> <slcan lines>
    cobs:    <data> -> <COBS encoding, without the 0x00 delimiter>

A message is written as its NamedTuple of maglev.hil.wire (Command, Control, Sample, TruthMsg, Status).
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from maglev.hil import can_codec
from maglev.hil import wire
from maglev.hil.slcan import slcan_line
from maglev.hil.wire import Command, Control, Sample, Status, TruthMsg

# A developer tool of the source tree (the wheel leaves maglev.dev out): the repository is found from
# this file's place in it (tools/dev/), never from the working directory.
REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "protocol.md"
_SECTION = re.compile(r"(<!-- generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- end: (?P=name) -->)", re.S)

# Floats chosen so that every one is exact in its text form (repr round-trips) and varied in sign.
_TRUTH = (0.001, 0.015037109375, -0.0021, -0.33, 2.2, 0.0)


def serial_messages() -> list:
    """One of every serial frame type, every Control op among them."""
    return [
        Command(0, 0, 2048, 0),
        Command(1, 1, 4095, 1),
        Control(2, wire.OP_RESET, -1),
        Control(3, wire.OP_RESET, 1234567),
        Control(4, wire.OP_CASE, 2),
        Control(5, wire.OP_START, 0),
        Control(6, wire.OP_STOP, 0),
        Control(7, wire.OP_AI_CONFIG, wire.ai_config_arg(0, 1)),
        Control(8, wire.OP_TRUTH, 0),
        Control(9, wire.OP_STATUS, 0),
        Control(10, wire.OP_CONVERT, 0xDEADBEEF),
        Control(11, wire.OP_RELEASE, 0),
        Control(0xFFFF, wire.OP_AI_CONFIG, wire.ai_config_arg(3, 4, False)),
        Sample(0, 0, ((0, 1, 2730),)),
        Sample(1, 40000, ((0, 1, 1234), (3, 0, 0), (15, 4, 4095))),
        TruthMsg(2, 40000, *_TRUTH),
        Status(3, 100, wire.FLAG_RUNNING | wire.FLAG_REALTIME, 2.5, 101, 0, 0, 0),
        Status(4, 2**32 - 1, wire.FLAG_WATCHDOG | wire.FLAG_BUSY | wire.FLAG_PEER_ERRORS, 0.0, 7, 3, 2, 1),
    ]


def can_messages() -> list:
    """What the CAN link carries, in an order a decoder can take as one stream per direction (a Truth
    right after the Sample of its period). CAN numbers frames, 8 bits; a Status there has no period
    and no rx_ok (they decode as -1), and its coil volts travel in mV."""
    return [
        Command(0, 0, 2048, 0),
        Command(1, 1, 4095, 1),
        Control(2, wire.OP_RESET, -1),
        Control(3, wire.OP_CASE, 2),
        Control(4, wire.OP_START, 0),
        Control(5, wire.OP_AI_CONFIG, wire.ai_config_arg(0, 1)),
        Control(6, wire.OP_TRUTH, 1),
        Control(7, wire.OP_CONVERT, 0xDEADBEEF),
        Control(8, wire.OP_RELEASE, 0),
        Sample(0, 40000, ((0, 1, 1234),)),
        TruthMsg(0, 40000, *_TRUTH),
        Sample(2, 40001, ((0, 1, 1235), (3, 0, 7))),
        Status(3, -1, wire.FLAG_RUNNING | wire.FLAG_REALTIME, 2.5, -1, 0, 0, 0),
        Status(4, -1, wire.FLAG_WATCHDOG | wire.FLAG_BUSY | wire.FLAG_PEER_ERRORS, 0.0, -1, 3, 2, 1),
    ]


COBS_VECTORS = [b"", b"\x00", b"\x00\x00", b"\x11\x22\x00\x33", b"\x11\x00\x00\x00", bytes(range(1, 255)),
                bytes(range(1, 255)) + b"\x00", b"\x00" + bytes(range(1, 255)), bytes(range(1, 256))]


def _fmt(msg) -> str:
    fields = ", ".join(f"{k}={v!r}" for k, v in zip(msg._fields, msg))
    return f"{type(msg).__name__}({fields})"


def _serial_line(msg) -> str:
    frame = wire.encode(msg)
    body = wire.cobs_decode(frame[:-1])
    back = wire.FrameDecoder(wire.TO_EMULATOR | wire.TO_CONTROLLER).decode_frame(frame[:-1])
    if back != msg:
        raise ValueError(f"vector {_fmt(msg)} decodes as {back}")
    return f"{_fmt(msg)} -> {body.hex()} -> {frame.hex()}"


def _can_frames(msg, enc) -> list:
    if msg.__class__ in (Command, Control, Sample, Status):
        # a Sample numbers each of its frames: the message's seq is its last one's
        enc.seq = (msg.seq - (len(msg.codes) - 1 if msg.__class__ is Sample else 0)) & 0xFF
    return enc.encode(msg)


def _can_lines(msgs) -> list:
    enc = can_codec.CanEncoder()
    decs = {True: can_codec.CanDecoder(can_codec.TO_EMULATOR_IDS), False: can_codec.CanDecoder()}
    out = []
    for msg in msgs:
        frames = _can_frames(msg, enc)
        dec = decs[frames[0][0] in can_codec.TO_EMULATOR_IDS]
        got = [m for m in (dec.feed(i, d) for i, d in frames) if m is not None]
        if got != [msg]:
            raise ValueError(f"CAN vector {_fmt(msg)} decodes as {got}")
        cans = " ".join(f"{i:03X}#{d.hex().upper()}" for i, d in frames)
        lines = "".join(slcan_line(i, d).decode("ascii").replace("\r", "\\r") for i, d in frames)
        out.append(f"{_fmt(msg)} -> {cans} -> {lines}")
    return out


def _cobs_lines() -> list:
    out = []
    for data in COBS_VECTORS:
        enc = wire.cobs_encode_py(data)
        if wire.cobs_decode_py(enc) != data or wire.cobs_encode(data) != enc:
            raise ValueError(f"COBS vector {data.hex()}: the codecs disagree")
        out.append(f"{data.hex() or '(empty)'} -> {enc.hex()}")
    return out


def _block(kind: str, lines) -> str:
    return f"```{kind}\n" + "\n".join(lines) + "\n```\n"


def can_table() -> str:
    """The DBC's messages and signals as a table."""
    db = can_codec.database()
    rows = ["| ID | message | DLC | sender | sent | signals (start bit \\| width, u/s/f; multiplexed by Op: mN) |",
            "|---|---|---|---|---|---|"]
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        sent = m.send_type + (f", {m.cycle_time} ms" if m.cycle_time else "")
        sigs = []
        for s in m.signals:
            kind = "f" if s.is_float else ("s" if s.is_signed else "u")
            mux = "M " if s.is_multiplexer else (f"m{s.multiplexer_ids[0]} " if s.multiplexer_ids else "")
            scale = f" x{s.scale:g} {s.unit}" if s.scale != 1 else (f" {s.unit}" if s.unit else "")
            sigs.append(f"{mux}{s.name} {s.start}\\|{s.length}{kind}{scale}")
        rows.append(f"| 0x{m.frame_id:03X} | {m.name} | {m.length} | {', '.join(m.senders)} | {sent} | "
                    + "; ".join(sigs) + " |")
    return "\n".join(rows) + "\n"


def bus_load_table(rate_hz: float = 1000.0, bitrate: float = 1e6) -> str:
    rows = [f"| mode | truth | frames per period | bits per period, nominal / worst case | Mbit/s at "
            f"{rate_hz:g} Hz, nominal / worst | worst case / {bitrate / 1e6:g} Mbit/s |",
            "|---|---|---|---|---|---|"]
    for mode in ("lockstep", "realtime"):
        for truth in (False, True):
            r = can_codec.bus_load(mode, truth, rate_hz, bitrate)
            rows.append(f"| {mode} | {'on' if truth else 'off'} | {r['frames']:.2f} | {r['bits_nominal']:.0f} / "
                        f"{r['bits_worst']:.0f} | {r['mbit_s_nominal']:.2f} / {r['mbit_s_worst']:.2f} | "
                        f"{r['load_worst']:.0%} |")
    return "\n".join(rows) + "\n"


def serial_load_table(rate_hz: float = 1000.0, baud: int = wire.DEFAULT_BAUD) -> str:
    """Bytes per control period on the serial link (8N1: 10 bits a byte) against the default baud."""
    cmd = len(wire.encode_command(0, 0, 2048, 0))
    conv = len(wire.encode(Control(0, wire.OP_CONVERT, 0xFFFFFFFF)))
    sample = len(wire.encode_sample(0, 1, ((0, 1, 2048),)))
    truth = len(wire.encode_truth(0, 1, _TRUTH))
    rows = [f"| mode | truth | bytes per period (controller -> emulator + back) | kbit/s at {rate_hz:g} Hz, 8N1 | "
            f"share of {baud:,} baud, busier direction |", "|---|---|---|---|---|"]
    for mode, up in (("lockstep", cmd), ("realtime", cmd + conv)):
        for on in (False, True):
            down = sample + (truth if on else 0)
            rows.append(f"| {mode} | {'on' if on else 'off'} | {up} + {down} | {(up + down) * 10 * rate_hz / 1e3:.0f} | "
                        f"{max(up, down) * 10 * rate_hz / baud:.0%} |")
    return "\n".join(rows) + "\n"


def sections() -> dict:
    """name -> generated text of every generated section of docs/protocol.md."""
    return {
        "serial-vectors": _block("serial", [_serial_line(m) for m in serial_messages()]),
        "can-vectors": _block("can", _can_lines(can_messages())),
        "cobs-vectors": _block("cobs", _cobs_lines()),
        "can-table": can_table(),
        "bus-load": bus_load_table(),
        "serial-load": serial_load_table(),
    }


def stale_sections(text: str) -> list:
    """Names of the generated sections whose text in `text` is not what the code generates now (or
    that are missing)."""
    want = sections()
    have = {m["name"]: m["body"] for m in _SECTION.finditer(text)}
    return [name for name, body in want.items() if have.get(name) != body]


def rewrite(text: str) -> str:
    want = sections()
    return _SECTION.sub(lambda m: m.group(1) + want.get(m["name"], m["body"]) + m.group(4), text)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m maglev.dev.protocol_doc", description=__doc__.split("\n\n")[0])
    p.add_argument("--write", action="store_true", help="rewrite the generated sections of docs/protocol.md")
    args = p.parse_args(argv)
    if not DOC.is_file():
        print(f"{DOC}: no such file; python -m maglev.dev.protocol_doc runs from a source checkout "
              "(an editable install)", file=sys.stderr)
        return 2
    text = DOC.read_text()
    if args.write:
        new = rewrite(text)
        if new != text:
            DOC.write_text(new)
        stale = stale_sections(new)
        if stale:
            print(f"{DOC}: no place for the sections {', '.join(stale)} (add their markers)", file=sys.stderr)
            return 1
        return 0
    stale = stale_sections(text)
    if stale:
        print(f"{DOC}: out of date: {', '.join(stale)}; run python -m maglev.dev.protocol_doc --write", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
