"""The emulator's slcan adapter (maglev.hil.slcan): python-can's own open sequence over a pty, the channel
state, BEL for every invalid line, the peer-error count, and 1 MiB of random bytes."""
from __future__ import annotations

import os
import select
import tty

import can
import numpy as np
import pytest
from can.interfaces.slcan import slcanBus

from maglev.hil.slcan import SlcanAdapter, slcan_line


def opened():
    ad = SlcanAdapter()
    assert ad.feed(b"O\r") == ([], b"\r")
    return ad


def test_slcan_line_is_a_standard_data_frame():
    assert slcan_line(0x200, b"\x01\xab") == b"t2002" + b"01AB\r"


def test_adapter_parses_frames_and_answers_commands():
    ad = SlcanAdapter()
    frames, reply = ad.feed(b"S6\rO\rt1004" + b"0102" + b"0304\rT000001002AABB\rr1000\rV\rN\rF\r")
    assert frames == [(0x100, b"\x01\x02\x03\x04", False, False), (0x100, b"\xaa\xbb", True, False),
                      (0x100, b"", False, True)]
    assert reply == b"\r\rV1013\rNHIL0\rF00\r"
    assert ad.peer_errors() == 0


def _read_all(fd) -> bytes:
    out = b""
    while select.select([fd], [], [], 1.0)[0]:
        out += os.read(fd, 4096)
        if out.endswith(b"\r"):
            return out
    return out


@pytest.mark.parametrize("bitrate, sent, reply", [
    (None, b"O\r", b"\r"),
    # set_bitrate closes first (BEL: the channel was never open), sends S6, an empty "no data
    # bit rate" line and O; then __init__ opens once more (BEL: already open).
    (500_000, b"C\rS6\r\rO\rO\r", b"\a\r\r\r\a"),
])
def test_python_can_opens_sends_receives_and_closes(bitrate, sent, reply):
    master, slave = os.openpty()
    tty.setraw(slave)   # no echo, no CR/LF translation, as the emulator's PtyPort
    ad = SlcanAdapter()
    kw = {} if bitrate is None else {"bitrate": bitrate}
    bus = slcanBus(channel=os.ttyname(slave), sleep_after_open=0, **kw)
    try:
        got = _read_all(master)
        assert got == sent
        assert ad.feed(got) == ([], reply)
        assert ad.is_open and ad.peer_errors() == 0

        bus.send(can.Message(arbitration_id=0x100, data=b"\x01\x02", is_extended_id=False))
        assert ad.feed(_read_all(master)) == ([(0x100, b"\x01\x02", False, False)], b"")

        os.write(master, ad.encode(0x200, b"\xaa\xbb\xcc"))
        msg = bus.recv(1.0)
        assert (msg.arbitration_id, bytes(msg.data), msg.is_extended_id) == (0x200, b"\xaa\xbb\xcc", False)
    finally:
        bus.shutdown()
        os.close(slave)
    assert ad.feed(_read_all(master)) == ([], b"\r")   # shutdown's C
    os.close(master)
    assert not ad.is_open and ad.peer_errors() == 0


def test_no_frames_pass_before_open_or_after_close():
    ad = SlcanAdapter()
    assert ad.feed(b"t1000\r") == ([], b"\a")
    assert ad.encode(0x200, b"\x01") is None
    assert ad.feed(b"O\rt1000\r") == ([(0x100, b"", False, False)], b"\r")
    assert ad.encode(0x200, b"\x01") == b"t2001" + b"01\r"
    assert ad.feed(b"C\rt1000\rr1000\r") == ([], b"\r\a\a")
    assert ad.encode(0x200, b"\x01") is None
    assert ad.stats["slcan_frames_while_closed"] == 3 and ad.stats["slcan_tx_while_closed"] == 2
    assert ad.peer_errors() == 3


def test_listen_only_passes_frames_to_the_host_but_none_from_it():
    ad = SlcanAdapter()
    assert ad.feed(b"L\rt1000\r") == ([], b"\r\a")
    assert ad.is_open and ad.encode(0x200, b"") == b"t2000\r"
    assert ad.stats["slcan_frames_while_closed"] == 1


@pytest.mark.parametrize("first, line", [
    (b"O\r", b"O"), (b"O\r", b"L"), (b"", b"C"),                    # already open / already closed
    (b"O\r", b"S6"), (b"O\r", b"s0014"), (b"O\r", b"M00000000"), (b"O\r", b"Z0"),   # configure: closed only
    (b"", b"F"),                                                      # status: open only
])
def test_commands_in_the_wrong_state_are_bel_and_change_nothing(first, line):
    ad = SlcanAdapter()
    ad.feed(first)
    was = ad.state
    assert ad.feed(line + b"\r") == ([], b"\a")
    assert ad.state == was
    assert ad.stats["slcan_state_errors"] == 1 and ad.peer_errors() == 0


@pytest.mark.parametrize("line", [
    b"S9", b"SA", b"S", b"S66", b"s001", b"s00G4", b"M0000000", b"m000000000", b"Z1", b"Z", b"Z2",
    b"V1", b"O1", b"C0", b"Q", b"X", b"W2", b"Y2", b"d1001" + b"00", b"D000001001" + b"00", b"b1000",
    b"\x00", b"\xff", b" O",
])
def test_invalid_commands_are_bel_and_counted(line):
    ad = SlcanAdapter()
    assert ad.feed(line + b"\r") == ([], b"\a")
    assert ad.stats["slcan_bad_lines"] == 1 and ad.peer_errors() == 1
    assert not ad.is_open


@pytest.mark.parametrize("line", [b"t10G4", b"t1009" + b"00" * 9, b"t100A", b"t1002" + b"001", b"t10",
                                  b"T1234", b"t8002" + b"0000", b"T200000000", b"r100", b"r1001" + b"00",
                                  b"t100" + b"2 0 01", b"t1_02" + b"0000"])
def test_malformed_frames_are_bel_and_the_next_line_still_parses(line):
    ad = opened()
    frames, reply = ad.feed(line + b"\rt1000\r")
    assert frames == [(0x100, b"", False, False)]
    assert ad.stats["slcan_bad_lines"] == 1 and reply == b"\a"


def test_overlong_line_is_dropped_to_its_end_then_parsing_resumes():
    ad = opened()
    # The tail after the overflow is well-formed on its own, but it is the end of a garbage line.
    assert ad.feed(b"x" * 100) == ([], b"")
    assert ad.feed(b"x" * 100 + b"t1000\r") == ([], b"")
    assert ad.stats["slcan_bad_lines"] == 1
    assert ad.feed(b"t1000\r")[0] == [(0x100, b"", False, False)]


def test_one_mebibyte_of_random_bytes():
    """Random bytes with well-formed frames planted after an O at random places: every frame that
    comes out is a planted one, in order, and the garbage is counted, never raised."""
    rng = np.random.default_rng(7)
    garbage = rng.bytes(1 << 20)
    cuts = np.sort(rng.integers(0, len(garbage), 200))
    planted, stream, last = [], bytearray(), 0
    for cut in cuts:
        f = (int(rng.integers(0, 0x800)), rng.bytes(int(rng.integers(0, 9))), False, False)
        planted.append(f)
        stream += garbage[last:cut] + b"\rO\r" + slcan_line(f[0], f[1])
        last = cut
    stream += garbage[last:]
    ad, got, pos = SlcanAdapter(), [], 0
    while pos < len(stream):
        step = int(rng.integers(1, 8192))
        frames, _ = ad.feed(bytes(stream[pos:pos + step]))
        got += frames
        pos += step
    assert got == planted
    assert ad.stats["slcan_bad_lines"] > 1000 and ad.peer_errors() >= ad.stats["slcan_bad_lines"]


def test_lines_read_one_by_one_or_empty_reads_give_what_the_stream_gives():
    # A read of exactly one line takes a shortcut past the buffer; an empty read must answer nothing.
    lines = [b"S6\r", b"O\r", b"t100401020304\r", b"", b"\r", b"t1001", b"ZZ\r", b"V\r", b"t1008" + b"0" * 40 + b"\r",
             b"r1000\r", b"C\r", b"t1000\r"]
    whole = SlcanAdapter()
    want = whole.feed(b"".join(lines))
    ad = SlcanAdapter()
    frames, reply = [], b""
    for chunk in lines:
        f, r = ad.feed(chunk)
        frames += f
        reply += r
    assert (frames, reply) == want
    assert ad.stats == whole.stats
    assert ad.feed(b"") == ([], b"")
