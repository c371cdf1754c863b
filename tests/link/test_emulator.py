"""The emulator core (hil.emulator.Emulator) behind an in-memory port: lockstep replies identical to
the rig, the watchdog on an injected clock, control messages, fault injection, and fuzzed input
that never reaches the plant."""
from __future__ import annotations

import random

import pytest

from hil import emulator, wire
from hil.can_codec import CanEncoder
from hil.emulator import Emulator, Faults, SerialLink, SlcanPtyLink
from hil.slcan import slcan_line
from hil.maglev import MaglevRig
from hil.wire import Command, Control, Sample, Status, TruthMsg


class MemPort:
    name = "mem"

    def __init__(self):
        self.rx = bytearray()
        self.tx = bytearray()

    def read(self):
        data = bytes(self.rx)
        self.rx.clear()
        return data

    def write(self, data):
        self.tx += data

    def fileno(self):
        return None

    def peer_present(self):
        return False

    def close(self):
        pass


def make(mode="lockstep", faults=None, link_cls=SerialLink, **kw):
    port = MemPort()
    faults = faults or Faults()
    link = link_cls(port, faults)
    emu = Emulator(lambda case: MaglevRig(case=case, seed=0), link, mode=mode, faults=faults, **kw)
    return emu, port


def exchange(emu, port, *msgs, now=0.0):
    """Send frames to the emulator, run one loop turn, decode what it answered."""
    for m in msgs:
        port.rx += m if isinstance(m, bytes) else wire.encode(m)
    for m in emu.link.receive():
        emu.handle(m, now)
    emu.check_watchdog(now)
    emu.link.flush(now)
    dec = wire.FrameDecoder(wire.TO_CONTROLLER)
    out = dec.feed(bytes(port.tx))
    port.tx.clear()
    assert wire.bad_frames(dec.stats) == 0
    return out


def test_lockstep_reply_is_the_rigs_own_sample_and_truth():
    emu, port = make()
    ref = MaglevRig(case=1, seed=0)
    for k, code in enumerate([0, 1800, 2500, 4095, 1200], start=1):
        out = exchange(emu, port, Command(k, 0, code, 0))
        ref.write_ao_code(0, code, 0)
        samples = [m for m in out if isinstance(m, Sample)]
        truths = [m for m in out if isinstance(m, TruthMsg)]
        assert samples == [Sample(samples[0].seq, k, ((0, 1, ref.read_ai_code(0, 1)),))]
        assert truths[0][1:] == (k, *ref.truth)
    assert emu.coil_v == ref.truth.u_applied == pytest.approx(1200 * 5 / 4095)


def test_actuator_limit_is_enforced_on_whatever_arrives():
    emu, port = make()
    out = exchange(emu, port, Command(0, 0, 4095, 1))    # 10 V on the 0..10 V range
    (tr,) = [m for m in out if isinstance(m, TruthMsg)]
    assert tr.u_applied == 4.5


def test_second_ao_channel_does_not_step_the_plant():
    emu, port = make()
    assert [m for m in exchange(emu, port, Command(0, 1, 2000, 0)) if isinstance(m, Sample)] == []
    assert emu.k == 0 and emu.rig.t == 0.0


def test_watchdog_trips_after_n_periods_and_clears_on_next_command():
    emu, port = make(watchdog_periods=10)
    exchange(emu, port, Command(0, 0, 2000, 0), now=0.0)
    assert not emu.tripped
    assert exchange(emu, port, now=0.0099) == []
    out = exchange(emu, port, now=0.0101)
    (st,) = [m for m in out if isinstance(m, Status)]
    assert st.flags & wire.FLAG_WATCHDOG and st.coil_v == 0.0 and st.watchdog_trips == 1
    out = exchange(emu, port, Command(1, 0, 2000, 0), now=0.02)
    assert not emu.tripped and emu.coil_v > 0.0


def test_watchdog_not_armed_before_the_first_command():
    emu, port = make(watchdog_periods=1)
    assert exchange(emu, port, now=100.0) == []
    assert not emu.tripped


def test_realtime_holds_the_command_and_the_watchdog_counts_periods():
    emu, port = make(mode="realtime", watchdog_periods=3)
    emu.tick()
    assert emu.coil_v == 0.0                      # nothing received yet: 0 V
    exchange(emu, port, Command(0, 0, 2000, 0))
    for _ in range(2):
        emu.tick()
        emu.check_watchdog(0.0)
        assert emu.coil_v == pytest.approx(2000 * 5 / 4095)
    emu.tick()
    emu.check_watchdog(0.0)
    assert emu.tripped
    emu.tick()
    assert emu.coil_v == 0.0 and emu.rig.truth.u_applied == 0.0


def test_control_messages():
    emu, port = make()
    exchange(emu, port, Command(0, 0, 3000, 0), Command(1, 0, 3000, 0))
    out = exchange(emu, port, Control(2, wire.OP_RESET, 7))
    assert emu.rig.seed == 7 and emu.k == 0
    assert [m.period for m in out if isinstance(m, Sample)] == [0]
    out = exchange(emu, port, Control(3, wire.OP_CASE, 2))
    assert emu.rig.case == 2 and emu.rig.seed == 7
    out = exchange(emu, port, Control(4, wire.OP_AI_CONFIG, wire.ai_config_arg(5, 0)))
    (s,) = [m for m in out if isinstance(m, Sample)]
    assert [c[:2] for c in s.codes] == [(0, 1), (5, 0)]
    assert [m.period for m in out if isinstance(m, TruthMsg)] == [s.period]
    out = exchange(emu, port, Control(5, wire.OP_TRUTH, 0), Command(6, 0, 100, 0))
    assert not [m for m in out if isinstance(m, TruthMsg)]
    exchange(emu, port, Control(7, wire.OP_STOP, 0))
    assert exchange(emu, port, Command(8, 0, 100, 0)) == [] and emu.ignored == 1 and emu.coil_v == 0.0
    out = exchange(emu, port, Control(9, wire.OP_START, 0), Command(10, 0, 100, 0))
    assert [m.period for m in out if isinstance(m, Sample)] == [2]
    (st,) = [m for m in exchange(emu, port, Control(11, wire.OP_STATUS, 0)) if isinstance(m, Status)]
    assert st.flags & wire.FLAG_RUNNING and st.rx_ok == 12


def _corrupt(frame, rnd):
    b = bytearray(frame)
    b[rnd.randrange(len(b) - 1)] ^= rnd.randrange(1, 256)
    return bytes(b)


def test_fuzz_10000_frames_none_applied_to_the_plant():
    """10,000 frames to the emulator, 30 % damaged: the plant sees exactly the intact commands (its
    state and samples equal a rig fed only those), and every damaged frame is counted."""
    rnd = random.Random(1)
    emu, port = make()
    ref = MaglevRig(case=1, seed=0)
    n_bad = 0
    for seq in range(10_000):
        code = rnd.randrange(1000, 3500)
        frame = wire.encode(Command(seq & 0xFFFF, 0, code, 0))
        if rnd.random() < 0.3:
            port.rx += _corrupt(frame, rnd)
            n_bad += 1
        else:
            port.rx += frame
            ref.write_ao_code(0, code, 0)
        if seq % 97 == 0:
            for m in emu.link.receive():
                emu.handle(m, 0.0)
            port.tx.clear()
    for m in emu.link.receive():
        emu.handle(m, 0.0)
    assert emu.rig.truth == ref.truth and emu.rig.read_ai_code(0, 1) == ref.read_ai_code(0, 1)
    assert wire.bad_frames(emu.link.stats) >= n_bad
    assert emu.k == emu.link.stats["frames_ok"] == 10_000 - n_bad


def test_fuzz_10000_can_lines_none_applied_to_the_plant():
    rnd = random.Random(2)
    emu, port = make(link_cls=SlcanPtyLink)
    port.rx += b"O\r"   # python-can opens the channel first; a closed adapter passes no frames
    ref = MaglevRig(case=1, seed=0)
    enc = CanEncoder()
    for _ in range(10_000):
        code = rnd.randrange(1000, 3500)
        line = slcan_line(*enc.command(0, code, 0)[0])
        if rnd.random() < 0.3:
            b = bytearray(line)
            b[rnd.randrange(1, len(b) - 1)] = ord("X")
            port.rx += bytes(b)
        else:
            port.rx += line
            ref.write_ao_code(0, code, 0)
    for m in emu.link.receive():
        emu.handle(m, 0.0)
    assert emu.rig.truth == ref.truth
    assert emu.link.adapter.stats["slcan_bad_lines"] + emu.k == 10_000 and emu.k > 6000


def test_faults_are_seeded_and_counted():
    def run(seed):
        emu, port = make(faults=Faults(emulator.parse_fault_spec("drop=0.2,corrupt=0.2"), seed=seed))
        dec = wire.FrameDecoder(wire.TO_CONTROLLER)
        got = []
        for k in range(500):
            port.rx += wire.encode(Command(k, 0, 2000, 0))
            for m in emu.link.receive():
                emu.handle(m, 0.0)
            emu.link.flush(0.0)
            got += [(type(m).__name__, m.period) for m in dec.feed(bytes(port.tx))]
            port.tx.clear()
        return got, dict(emu.faults.counts), dec.stats

    a, counts, stats = run(3)
    assert run(3)[0] == a and run(4)[0] != a
    assert 100 < counts["dropped"] < 250 and 60 < counts["corrupted"] < 200
    assert wire.bad_frames(stats) >= counts["corrupted"]
    assert stats["seq_gaps"] > 0


def test_delay_fault_holds_frames_until_due():
    emu, port = make(faults=Faults(emulator.parse_fault_spec("delay_ms=2"), seed=0))
    port.rx += wire.encode(Command(0, 0, 2000, 0))
    for m in emu.link.receive():
        emu.handle(m, 1.0)
    emu.link.flush(1.0)
    assert port.tx == b"" and emu.link.next_due() == pytest.approx(1.002)
    emu.link.flush(1.0021)
    assert port.tx != b""


def test_freeze_fault_holds_the_codes_and_flags_it():
    emu, port = make(faults=Faults(emulator.parse_fault_spec("freeze=0.005"), seed=0))
    codes, flags = [], []
    for k in range(12):
        for m in exchange(emu, port, Command(k, 0, 1200 + 300 * (k % 3), 0)):
            if isinstance(m, Sample):
                codes.append(m.codes[0][2])
            if isinstance(m, Status):
                flags.append(m.flags)
    assert len(set(codes[4:])) == 1 and len(set(codes[:5])) > 1
    assert flags[-1] & wire.FLAG_FROZEN


@pytest.mark.parametrize("spec", ["drop=2", "corrupt=-0.1", "delay_ms=inf", "freeze=nan", "bogus=1", "drop"])
def test_bad_fault_specs_are_refused(spec):
    with pytest.raises(ValueError, match="--fault"):
        emulator.parse_fault_spec(spec)
