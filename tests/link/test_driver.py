"""The hil-serial and hil-can DAQ backends against an emulator on a real pty (in a thread): same
numbers as sim://, deadlines, AI channel requests, realtime streaming, and fuzzed input."""
from __future__ import annotations

import os
import random
import time
import tty

import pytest

from maglev import drivers
from maglev.hil import emulator
from maglev.hil import links
from maglev.hil import wire
from maglev.hil.faults import Faults, parse_fault_spec
from maglev.hil.rig import MaglevRig
from maglev.hil.slcan import slcan_line

LINKS = ["serial", "can"]


def _commands(n):
    rnd = random.Random(5)
    return [rnd.uniform(0.5, 4.9) for _ in range(n)]


def _run(daq, volts, aux=None):
    out = []
    for v in volts:
        daq.write_ao(0, v)
        row = [daq.read_ai_code(0)]
        if aux is not None:
            row.append(daq.read_ai_code(aux))
        tr = daq.truth()
        out.append((tuple(row), tuple(tr) if tr is not None else None))
    return out


@pytest.mark.parametrize("kind", LINKS)
def test_lockstep_codes_and_truth_identical_to_sim(served, kind):
    emu = served(kind)
    volts = _commands(400)
    with drivers.open_daq("sim://maglev?case=1&seed=0") as sim:
        ref = _run(sim, volts, aux=3)
    with drivers.open_daq(emu.url + "?timeout=1") as daq:
        got = _run(daq, volts, aux=3)
        assert daq.stats["timeouts"] == daq.stats["seq_gaps"] == wire.bad_frames(daq.stats) == 0
    assert got == ref


@pytest.mark.parametrize("kind", LINKS)
def test_truth_off_changes_no_output_and_reopen_resets(served, kind):
    emu = served(kind, linger_s=2.0)
    volts = _commands(200)
    with drivers.open_daq(emu.url + "?timeout=1") as daq:
        with_truth = [r for r, _ in _run(daq, volts)]
    with drivers.open_daq(emu.url + "?timeout=1&truth=0") as daq:
        assert daq.truth() is None
        without = [r for r, _ in _run(daq, volts)]
    assert with_truth == without


def test_seed_and_case_options_reach_the_emulator(served):
    emu = served("serial", linger_s=2.0)
    volts = _commands(100)
    with drivers.open_daq("sim://maglev?case=2&seed=9") as sim:
        ref = _run(sim, volts)
    with drivers.open_daq(emu.url, timeout=1.0, case=2, seed=9) as daq:
        assert _run(daq, volts) == ref


@pytest.mark.parametrize("kind", LINKS)
def test_missing_sample_is_a_timeout_naming_the_link(served, kind):
    emu = served(kind)
    with drivers.open_daq(emu.url + "?timeout=0.02") as daq:
        daq.write_ao(0, 1.0)
        held = daq.read_ai_code(0)
        emu.emu.running = False          # the emulator now ignores commands
        t0 = time.monotonic()
        with pytest.raises(drivers.DaqTimeoutError, match=emu.url.split("?")[0]) as ei:
            daq.write_ao(0, 1.0)
        assert time.monotonic() - t0 < 0.5
        assert "20 ms" in str(ei.value)
        assert daq.stats["timeouts"] == 1 and daq.stats["io_errors"] == 1
        assert daq.read_ai_code(0) == held       # the held sample, not a new one made up
        emu.emu.running = True


def test_aux_channel_at_another_range_is_requested_once(served):
    emu = served("serial")
    with drivers.open_daq(emu.url + "?timeout=1") as daq:
        daq.set_ai_range(4, 0.625)
        tx = daq.stats["frames_tx"]
        c = daq.read_ai_code(4)
        assert daq.stats["frames_tx"] == tx + 1       # one AI_CONFIG request
        assert 1 < c < 4094                            # 0 V + noise, mid-scale at +-0.625 V
        daq.write_ao(0, 1.0)
        daq.read_ai_code(4)
        assert daq.stats["frames_tx"] == tx + 2       # then it is streamed: only the command went out
        assert emu.emu.ai_set == [(0, 1), (4, 4)]


def test_close_drives_the_coil_to_zero(served):
    emu = served("serial", linger_s=0.0)
    daq = drivers.open_daq(emu.url + "?timeout=1")
    daq.write_ao(0, 3.0)
    assert emu.emu.coil_v > 0.0
    daq.close()
    emu.thread.join(5)
    assert emu.emu.coil_v == 0.0 and emu.reason == "peer_gone"


def test_emulator_gone_is_a_link_error_naming_the_link(served):
    emu = served("serial")
    daq = drivers.open_daq(emu.url + "?timeout=1")
    daq.write_ao(0, 1.0)
    emu.stop()
    with pytest.raises(drivers.DaqLinkError, match=emu.url):
        daq.write_ao(0, 1.0)
    daq.close()                          # the 0 V write fails too: counted, the first error stands
    assert daq.closed and daq.stats["link_errors"] >= 2 and daq.stats["safe_state_writes"] == 0


@pytest.mark.parametrize("kind", LINKS)
def test_realtime_read_waits_for_a_new_sample_never_repeats(served, kind):
    emu = served(kind, mode="realtime", watchdog_s=100)
    with drivers.open_daq(emu.url + "?timeout=0.5&silence=1&truth=0") as daq:
        assert daq.realtime
        daq.write_ao(0, 2.0)
        periods = []
        for _ in range(30):
            daq.read_ai_code(0)
            periods.append(daq._period)
        assert all(b > a for a, b in zip(periods, periods[1:]))
        assert emu.emu.coil_code[0] == drivers.PCI1711.ao.from_phys(2.0, 0)


def test_watchdog_flag_reaches_the_driver(served):
    emu = served("serial", watchdog_s=0.005)
    with drivers.open_daq(emu.url + "?timeout=1") as daq:
        daq.write_ao(0, 2.0)
        deadline = time.monotonic() + 2.0
        while not (daq.status.flags & wire.FLAG_WATCHDOG) and time.monotonic() < deadline:
            daq._poll(0.01)
        assert daq.status.flags & wire.FLAG_WATCHDOG and daq.status.coil_v == 0.0
        assert daq.stats["watchdog_flags"] == 1 and emu.emu.coil_v == 0.0


# ------------------------------------------------------------------------------------------ fuzz

class GarbagePty(links.PtyPort):
    """A pty whose emulator side slips damaged or foreign frames in before what it sends."""

    def __init__(self, kind, seed):
        super().__init__()
        self.kind = kind
        self.rnd = random.Random(seed)
        self.injected = 0
        self.armed = False

    def write_some(self, data):
        data = bytes(data)
        n = len(data)
        if self.armed:
            extra = bytearray()
            for _ in range(self.rnd.randrange(0, 4)):
                extra += self._bad(data)
                self.injected += 1
            data = bytes(extra) + data
        view = memoryview(data)
        while view:   # all of it, garbage included: the driver under test keeps reading
            view = view[super().write_some(view):]
        return n

    def _bad(self, data):
        rnd = self.rnd
        r = rnd.random()
        if self.kind == "serial":
            first = data[:data.index(0) + 1]
            if r < 0.5:       # a damaged copy of the frame that follows (no 0x00 added: one bad frame)
                b = bytearray(first)
                i = rnd.randrange(len(b) - 1)
                b[i] = rnd.choice([x for x in range(1, 256) if x != b[i]])
                return bytes(b)
            if r < 0.8:       # a random run
                return bytes(rnd.randrange(1, 256) for _ in range(rnd.randrange(1, 60))) + b"\x00"
            # a valid frame of the wrong direction
            return wire.encode(wire.Command(0, 0, 1, 0))
        if r < 0.3:
            return slcan_line(0x7FF, b"\x01" * 8)                          # not in the DBC
        if r < 0.5:
            return slcan_line(0x100, b"\x01\x02\x03\x04")                  # the other direction
        if r < 0.7:
            return slcan_line(0x200, b"\x01" * 7)                          # wrong length
        if r < 0.85:
            return b"t2008" + b"0" * 6 + b"G" + b"0" * 9 + b"\r"            # not hex
        return slcan_line(0x201, b"\x00" * 8)                              # a truth frame out of place


@pytest.mark.parametrize("kind", LINKS)
def test_fuzz_backend_decoders_none_applied(served, kind):
    """Over 10,000 frames into the driver, about 1.5 bad ones (damaged or foreign) per period: the
    numbers are still those of sim://, and every bad frame is counted exactly once."""
    n = 3000 if kind == "serial" else 1200
    port = GarbagePty(kind, seed=11)
    emu = served(kind, port=port)
    volts = _commands(n)
    with drivers.open_daq("sim://maglev?case=1&seed=0") as sim:
        ref = _run(sim, volts)
    with drivers.open_daq(emu.url + "?timeout=2") as daq:
        port.armed = True
        got = _run(daq, volts)
        port.armed = False
        stats = dict(daq.stats)
    assert got == ref
    counted = wire.bad_frames(stats) + stats["frames_discarded"]
    assert port.injected > n
    assert counted == port.injected
    if kind == "serial":
        assert stats["seq_gaps"] == 0     # on CAN a truth frame out of place counts as a gap too
    assert stats["frames_ok"] + port.injected > 10_000


def test_stock_python_can_slcan_reader_works_too(served):
    emu = served("can")
    volts = _commands(100)
    with drivers.open_daq("sim://maglev?case=1&seed=0") as sim:
        ref = _run(sim, volts)
    with drivers.open_daq(emu.url + "?timeout=1&direct=0") as daq:
        assert type(daq._bus).__name__ == "slcanBus"
        assert _run(daq, volts) == ref


@pytest.mark.parametrize("url, match", [
    ("hil-serial:/dev/pts/0?bogus=1", "unknown option 'bogus'"),
    ("hil-serial:/dev/pts/0?timeout=-1", "timeout"),
    ("hil-serial:", "needs a port"),
    ("hil-serial:/nonexistent/tty", "cannot open the port"),
    ("hil-can:slcan", "hil-can:<python-can interface>:<channel>"),
    ("hil-can:nosuchinterface:x", "cannot open the bus"),
])
def test_bad_urls_are_clear_errors(url, match):
    with pytest.raises(drivers.DaqError, match=match):
        drivers.open_daq(url)


def test_emulator_on_a_given_pyserial_port():
    """--port: the emulator opens an existing port (here the slave of our own pty) with pyserial."""
    master, slave = os.openpty()
    tty.setraw(slave)
    name = os.ttyname(slave)
    link = links.open_link("serial", name, Faults())
    try:
        emu = emulator.Emulator(lambda case: MaglevRig(case=case, seed=0), link)
        assert link.url == f"hil-serial:{name}"
        os.write(master, wire.encode(wire.Command(0, 0, 2000, 0)))
        deadline = time.monotonic() + 2.0
        while link.fileno() is not None and time.monotonic() < deadline:
            msgs = link.receive()
            if msgs:
                break
        for m in msgs:
            emu.handle(m, 0.0)
        link.flush(0.0)
        got = wire.FrameDecoder().feed(os.read(master, 4096))
        assert [m.period for m in got if isinstance(m, wire.Sample)] == [1]
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_any_python_can_bus_here_the_virtual_one(served):
    """The emulator and the driver on python-can's in-process `virtual` bus: the path a socketcan
    bus takes (no pty, no slcan), with the same numbers as sim://."""
    emu = served("can:virtual:maglev-test")
    assert emu.url == "hil-can:virtual:maglev-test"
    volts = _commands(200)
    with drivers.open_daq("sim://maglev?case=1&seed=0") as sim:
        ref = _run(sim, volts)
    with drivers.open_daq(emu.url + "?timeout=1") as daq:
        assert _run(daq, volts) == ref


def test_corrupt_fault_on_a_can_bus_arrives_as_error_frames(served):
    emu = served("can:virtual:maglev-faults", mode="realtime",
                 faults=Faults(parse_fault_spec("corrupt=0.2"), seed=1))
    with drivers.open_daq(emu.url + "?timeout=0.002&silence=5&truth=0", open_timeout=5) as daq:
        for _ in range(100):
            daq.read_ai_code(0)
        errors = daq.stats["framing_errors"]
        assert 0 < errors <= emu.faults.counts["corrupted"]     # each one an error frame, none a sample
        assert wire.bad_frames(daq.stats) == errors
