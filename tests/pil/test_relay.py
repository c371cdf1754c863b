"""The PC's relay between the emulator and the target: the wire protocol passes unchanged, Truth,
LOG and REPORT are taken out and recorded; a silent target ends the run (time injected)."""
import socket
import struct

import pytest

from maglev.firmware import framing, target
from maglev.firmware.period import LOG_COLUMNS, NCOL
from maglev.hil import wire
from maglev.pil.relay import Relay


def frame(ftype, seq, payload):
    return wire._frame(ftype, seq, payload)


@pytest.fixture
def ends():
    emu_pc, emu = socket.socketpair()
    tgt_pc, tgt = socket.socketpair()
    for s in (emu_pc, tgt_pc):
        s.setblocking(False)
    yield emu_pc, emu, tgt_pc, tgt
    for s in (emu_pc, emu, tgt_pc, tgt):
        s.close()


def test_the_relay_passes_the_protocol_and_keeps_its_own_frames(ends):
    emu_pc, emu, tgt_pc, tgt = ends
    relay = Relay(emu_pc.fileno(), tgt_pc.fileno(), n=2)
    sample = wire.encode_sample(0, 1, [(0, 1, 2000)])
    truth = wire.encode_truth(1, 1, (0.001, 0.02, 0.0, 1.5, 2.0, 0.0))
    emu.sendall(sample + truth)
    cmd = wire.encode_command(0, 0, 1234, 0)
    log = frame(framing.LOG, 1, struct.pack("<I8d", 1, *range(8)))
    report = frame(framing.REPORT, 2, struct.pack("<BIIii", 0, 2, 0, -1, -1))
    tgt.sendall(cmd + log + report)
    got = relay.run()
    assert got["status"] == 0 and got["periods"] == 2 and got["heap_live_start"] is None
    assert emu.recv(4096) == cmd                 # LOG and REPORT stopped at the relay
    assert tgt.recv(4096) == sample              # Truth stopped at the relay
    assert list(relay.rows[1]) == list(map(float, range(8))) and relay.have_row.tolist() == [False, True]
    assert list(relay.truth[1]) == [0.02, 1.5] and relay.have_truth.tolist() == [False, True]


class _Sent:
    """The target's link as LinkRig writes to it (write(buffer, length)), into a socket."""

    def __init__(self, sock):
        self.sock = sock

    def write(self, buf, n):
        self.sock.sendall(bytes(buf[:n]))

    readinto = None


def test_the_log_is_the_row_of_the_period_the_target_sent_joined_with_its_truth(ends):
    emu_pc, emu, tgt_pc, tgt = ends
    row = [0.5 + j for j in range(NCOL)]            # ControlPeriod's row of period 0, every column told apart
    truth = dict(zip(LOG_COLUMNS, row))
    emu.sendall(wire.encode_truth(0, 0, (row[0], truth["h_true"], -1.0, truth["Delta_true"], -2.0, -3.0)))
    link = target.LinkRig(_Sent(tgt), (0, 0, 0.0, 1.0, 4095), (0, 0, 0.0, 1.0, 1.0, 4095), ())
    link.log_row(0, row)                            # as the target sends it: the row less the truth columns
    tgt.sendall(frame(framing.REPORT, 2, struct.pack("<BIIii", 0, 1, 0, -1, -1)))
    relay = Relay(emu_pc.fileno(), tgt_pc.fileno(), n=2)
    relay.run()
    assert relay.log(1).tolist() == [row]
    with pytest.raises(RuntimeError, match=r"2 log rows or truths of periods 0\.\.1 did not arrive"):
        relay.log(2)


def test_a_silent_target_ends_the_run(ends):
    emu_pc, _, tgt_pc, _ = ends
    t = [0.0]

    def clock():
        t[0] += 4.0
        return t[0]

    relay = Relay(emu_pc.fileno(), tgt_pc.fileno(), n=1, clock=clock)
    with pytest.raises(RuntimeError, match="the target sent nothing for 10 s"):
        relay.run(idle_s=10.0)


def test_a_target_process_that_ended_ends_the_run(ends):
    emu_pc, _, tgt_pc, _ = ends
    relay = Relay(emu_pc.fileno(), tgt_pc.fileno(), n=1)
    with pytest.raises(RuntimeError, match="exited"):
        relay.run(alive=lambda: "the stand-in exited (1): boom")
