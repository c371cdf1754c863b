"""The emulator core (maglev.hil.emulator.Emulator) behind an in-memory port: lockstep replies identical to
the rig, the watchdog on an injected clock, control messages, fault injection, and fuzzed input
that never reaches the plant."""
from __future__ import annotations

import random

import pytest

from maglev.hil import links
from maglev.hil import wire
from maglev.hil.can_codec import CanEncoder
from maglev.hil.emulator import Emulator
from maglev.hil.faults import Faults, parse_fault_spec
from maglev.hil.links import SerialLink, SlcanPtyLink
from maglev.hil.slcan import slcan_line
from maglev.hil.rig import MaglevRig
from maglev.hil.wire import Command, Control, Sample, Status, TruthMsg


class MemPort:
    name = "mem"

    def __init__(self):
        self.rx = bytearray()
        self.tx = bytearray()

    def read(self):
        data = bytes(self.rx)
        self.rx.clear()
        return data

    def write_some(self, data):
        self.tx += data
        return len(data)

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
    emu.turn(now, readable=True)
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
    emu, port = make(watchdog_s=0.01)
    exchange(emu, port, Command(0, 0, 2000, 0), now=0.0)
    assert not emu.tripped
    assert exchange(emu, port, now=0.0099) == []
    out = exchange(emu, port, now=0.0101)
    (st,) = [m for m in out if isinstance(m, Status)]
    assert st.flags & wire.FLAG_WATCHDOG and st.coil_v == 0.0 and st.watchdog_trips == 1
    out = exchange(emu, port, Command(1, 0, 2000, 0), now=0.02)
    assert not emu.tripped and emu.coil_v > 0.0


def test_watchdog_not_armed_before_the_first_command():
    emu, port = make(watchdog_s=0.001)
    assert exchange(emu, port, now=100.0) == []
    assert not emu.tripped


class Clock:
    def __init__(self, now=100.0):
        self.now = now

    def __call__(self):
        return self.now


def make_realtime(**kw):
    """A realtime emulator on an injected wall clock, its plant on a 0.1 ms step."""
    clock = Clock()
    port = MemPort()
    link = SerialLink(port, Faults())
    emu = Emulator(lambda case: MaglevRig(case=case, seed=0, dt=1e-4), link, mode="realtime", clock=clock, **kw)
    exchange(emu, port, Control(0, wire.OP_RESET, 0), now=clock.now)
    return emu, port, clock


def test_realtime_plant_time_is_wall_time_however_late_the_emulator_looks():
    emu, port, clock = make_realtime()
    clock.now += 0.3737                       # nobody looked for 374 ms: no plant time is lost
    out = exchange(emu, port, Control(1, wire.OP_CONVERT, 1), now=clock.now)
    (tr,) = [m for m in out if isinstance(m, TruthMsg)]
    assert emu.k == 3737 and tr.t == pytest.approx(0.3737) and tr.period == 1


def test_realtime_conversion_answers_with_the_plant_at_that_instant_stamped_with_its_tag():
    emu, port, clock = make_realtime()
    exchange(emu, port, Command(1, 0, 1800, 0), now=clock.now)
    tags, ts = [], []
    for tag in (7, 8, 9):
        clock.now += 0.00123
        out = exchange(emu, port, Control(tag, wire.OP_CONVERT, tag), now=clock.now)
        (sm,) = [m for m in out if isinstance(m, Sample)]
        (tr,) = [m for m in out if isinstance(m, TruthMsg)]
        assert tr.period == sm.period
        tags.append(sm.period)
        ts.append(tr.t)
    assert tags == [7, 8, 9]
    assert ts == pytest.approx([0.0012, 0.0024, 0.0036])   # whole 0.1 ms plant steps up to the instant
    ref = MaglevRig(case=1, seed=0, dt=1e-4)
    for _ in range(36):
        ref.write_ao_code(0, 1800, 0)
    assert tr.h == ref.truth.h                  # the held command drove the plant between conversions


def test_realtime_watchdog_trips_at_its_own_instant_in_wall_time_and_only_the_coil_feeds_it():
    emu, port, clock = make_realtime(watchdog_s=0.05)
    exchange(emu, port, Command(1, 0, 2000, 0), now=clock.now)
    t_cmd = clock.now
    for k in range(10):                            # AO 1 alone keeps nothing alive
        clock.now += 0.01
        exchange(emu, port, Command(2 + k, 1, 3000, 0), now=clock.now)
    assert emu.tripped and emu.coil_v == 0.0
    trip = emu.watchdog_trips
    assert trip == 1
    # The plant ran on the held 2000 code up to t_cmd + 50 ms, then on 0 V: the same as a rig driven so.
    ref = MaglevRig(case=1, seed=0, dt=1e-4)
    for k in range(emu.k):
        ref.write_ao_code(0, 2000 if k < 500 else 0, 0)
    assert emu.rig.truth.h == ref.truth.h and emu.k == round((clock.now - t_cmd) / 1e-4)


def test_a_live_session_refuses_reset_until_released():
    emu, port, clock = make_realtime()
    exchange(emu, port, Command(1, 0, 2000, 0), now=clock.now)
    clock.now += 0.002
    out = exchange(emu, port, Control(2, wire.OP_RESET, 5), now=clock.now)
    (st,) = [m for m in out if isinstance(m, Status)]
    assert st.flags & wire.FLAG_BUSY and emu.rig.seed == 0 and emu.k == 20 and emu.counts["busy_refused"] == 1
    out = exchange(emu, port, Control(3, wire.OP_TRUTH, 0), now=clock.now)
    assert emu.truth_on and [m for m in out if isinstance(m, Status)][0].flags & wire.FLAG_BUSY
    exchange(emu, port, Control(4, wire.OP_RELEASE, 0), now=clock.now)
    assert emu.coil_v == 0.0 and not emu.watchdog.armed
    exchange(emu, port, Control(5, wire.OP_RESET, 5), now=clock.now)
    assert emu.rig.seed == 5 and emu.k == 0


def test_an_unread_link_drops_the_oldest_frames_and_never_blocks():
    class FullPort(MemPort):
        def write_some(self, data):
            return 0                              # the peer never reads

    emu, _, clock = make_realtime()
    port = FullPort()
    emu.link.port = port
    for tag in range(1, 5000):
        port.rx += wire.encode(Control(tag, wire.OP_CONVERT, tag))
        emu.turn(clock.now, readable=True)
    st = emu.link.tx_stats
    assert st["units_dropped"] > 0 and emu.link._tx_bytes <= links.MAX_BACKLOG_BYTES


def test_control_messages():
    emu, port = make()
    exchange(emu, port, Command(0, 0, 3000, 0), Command(1, 0, 3000, 0), Control(2, wire.OP_RELEASE, 0))
    out = exchange(emu, port, Control(3, wire.OP_RESET, 7))
    assert emu.rig.seed == 7 and emu.k == 0
    assert [m.period for m in out if isinstance(m, Sample)] == [0]
    out = exchange(emu, port, Control(4, wire.OP_CASE, 2))
    assert emu.rig.case == 2 and emu.rig.seed == 7
    out = exchange(emu, port, Control(5, wire.OP_AI_CONFIG, wire.ai_config_arg(5, 0)))
    (s,) = [m for m in out if isinstance(m, Sample)]
    assert [c[:2] for c in s.codes] == [(0, 1), (5, 0)]
    assert [m.period for m in out if isinstance(m, TruthMsg)] == [s.period]
    out = exchange(emu, port, Control(6, wire.OP_TRUTH, 0), Command(7, 0, 100, 0))
    assert not [m for m in out if isinstance(m, TruthMsg)]
    exchange(emu, port, Control(8, wire.OP_STOP, 0))
    assert exchange(emu, port, Command(9, 0, 100, 0)) == [] and emu.counts["ignored"] == 1 and emu.coil_v == 0.0
    out = exchange(emu, port, Control(10, wire.OP_START, 0), Command(11, 0, 100, 0))
    assert [m.period for m in out if isinstance(m, Sample)] == [2]
    (st,) = [m for m in exchange(emu, port, Control(12, wire.OP_STATUS, 0)) if isinstance(m, Status)]
    assert st.flags & wire.FLAG_RUNNING and st.rx_ok == 13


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
        emu, port = make(faults=Faults(parse_fault_spec("drop=0.2,corrupt=0.2"), seed=seed))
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
    emu, port = make(faults=Faults(parse_fault_spec("delay_ms=2"), seed=0))
    port.rx += wire.encode(Command(0, 0, 2000, 0))
    for m in emu.link.receive():
        emu.handle(m, 1.0)
    emu.link.flush(1.0)
    assert port.tx == b"" and emu.link.next_due() == pytest.approx(1.002)
    emu.link.flush(1.0021)
    assert port.tx != b""


def test_freeze_fault_holds_the_codes_and_flags_it():
    emu, port = make(faults=Faults(parse_fault_spec("freeze=0.005"), seed=0))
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
        parse_fault_spec(spec)


def test_an_event_log_that_cannot_be_written_never_stops_the_rig():
    class FullDisk:
        def write(self, text):
            raise OSError(28, "No space left on device")

        def flush(self):
            pass

    emu, port = make(log=FullDisk())
    exchange(emu, port, Control(0, wire.OP_RESET, 3))          # logs "reset": lost, counted
    for k in range(1, 20):
        out = exchange(emu, port, Command(k, 0, 2000, 0))
        assert [m for m in out if isinstance(m, Sample)]          # still serving
    assert emu.counts["events_lost"] >= 1 and emu.k == 19
