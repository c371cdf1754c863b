"""The PC's relay between the emulator and the target: the wire protocol passes unchanged, Truth,
LOG and REPORT are taken out and recorded; a silent target ends the run (time injected)."""
import socket
import struct

import pytest

from maglev.firmware import framing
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
