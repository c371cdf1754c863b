"""CAN over python-can buses: udp_multicast (port= on both sides, one rig per group), the truth default
on physical buses, and the serial baud option's way to the port."""
from __future__ import annotations

import os
import random
import socket
import sys

import can
import pytest
from lockstep import drive, reference

from maglev import drivers
from maglev.drivers import hil_can
from maglev.hil import can_bus
from maglev.hil import links
from maglev.hil import wire
from maglev.hil.faults import Faults


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return s.getsockname()[1]


def _groups(n):
    """n distinct administratively scoped groups no other test run is likely to pick."""
    rnd = random.Random(os.getpid())
    base = rnd.randrange(1, 250)
    return [f"239.74.{base}.{i + 1}" for i in range(n)]


def test_udp_multicast_carries_port_on_both_sides_and_is_bit_exact(served):
    (group,) = _groups(1)
    port = _free_udp_port()
    emu = served(f"can:udp_multicast:{group}?port={port}")
    assert emu.url == f"hil-can:udp_multicast:{group}?port={port}"
    with drivers.open_daq(emu.url + "&timeout=1") as daq:
        assert daq.link_name == emu.url
        got = drive(daq, 300)
        assert daq.stats["unknown_type"] == daq.stats["seq_gaps"] == 0
    assert got == reference(300)


def test_udp_multicast_between_processes_with_the_served_url(serve):
    """`maglev hil serve --link can --port udp_multicast:GROUP?port=N` prints the URL the driver opens."""
    (group,) = _groups(1)
    port = _free_udp_port()
    emu = serve("--link", "can", "--port", f"udp_multicast:{group}?port={port}")
    assert emu.url == f"hil-can:udp_multicast:{group}?port={port}"
    with drivers.open_daq(emu.url + "&timeout=1") as daq:
        assert drive(daq, 100) == reference(100)
        assert wire.bad_frames(daq.stats) == 0


def _frames_heard(bus, seconds=0.3):
    n = 0
    while bus.recv(seconds) is not None:
        n += 1
        seconds = 0.05
    return n


def test_two_rigs_on_two_groups_of_one_port_do_not_hear_each_other(served):
    """Two emulators, each with its controller, on two groups of the same UDP port at once: each run
    matches sim:// with no foreign frame counted, and a listener on a third group hears nothing."""
    g1, g2, g3 = _groups(3)
    port = _free_udp_port()
    emus = [served(f"can:udp_multicast:{g}?port={port}") for g in (g1, g2)]
    outsider = can_bus.open_bus("udp_multicast", g3, port=port)
    try:
        daqs = [drivers.open_daq(e.url + "&timeout=1") for e in emus]
        try:
            runs = [[], []]
            for k in range(200):   # interleaved: both rigs talk during the same 200 periods
                for daq, run in zip(daqs, runs):
                    daq.write_ao(0, 1.0 + 3.0 * ((k * 37) % 101) / 100.0)
                    run.append((daq.read_ai_code(0), tuple(daq.truth())))
            for daq in daqs:
                assert daq.stats["unknown_type"] == daq.stats["seq_gaps"] == daq.stats["stale_samples"] == 0
            for e in emus:
                assert e.link.stats["unknown_type"] == e.link.stats["seq_gaps"] == 0
        finally:
            for daq in daqs:
                daq.close()
        assert _frames_heard(outsider) == 0
    finally:
        outsider.shutdown()
    ref = reference(200)
    assert runs == [ref, ref]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the leak is Linux's default delivery")
def test_without_the_group_limit_a_python_can_bus_hears_other_groups():
    """Why open_bus limits the socket: python-can's own bus on one group hears a frame sent to another
    group of the same port. The bus open_bus makes on that group does not."""
    g1, g2 = _groups(2)
    port = _free_udp_port()
    sender = can.Bus(interface="udp_multicast", channel=g1, port=port)
    plain = can.Bus(interface="udp_multicast", channel=g2, port=port)
    limited = can_bus.open_bus("udp_multicast", g2, port=port)
    try:
        sender.send(can.Message(arbitration_id=0x100, data=b"\x01\x02\x03\x04", is_extended_id=False))
        assert plain.recv(1.0) is not None
        assert limited.recv(0.2) is None
    finally:
        for b in (sender, plain, limited):
            b.shutdown()


@pytest.mark.parametrize("url, what", [
    ("hil-can:virtual:x?port=43113", "udp_multicast only"),
    ("hil-can:udp_multicast:239.74.163.2?port=0", "port"),
    ("hil-can:udp_multicast:239.74.163.2?port=70000", "1..65535"),
])
def test_bad_port_option_is_refused_naming_it(url, what):
    with pytest.raises(drivers.DaqValueError, match=what):
        drivers.open_daq(url)


@pytest.mark.parametrize("arg, what", [
    ("socketcan:vcan0?port=5", "udp_multicast only"),
    ("udp_multicast:239.74.163.2?prot=5", "only option"),
    ("udp_multicast:239.74.163.2?port=x", "UDP port"),
])
def test_bad_emulator_port_option_is_refused_naming_it(arg, what):
    with pytest.raises(ValueError, match=what):
        links.open_link("can", arg, Faults())


# --------------------------------------------------------------------------- truth on physical buses

@pytest.mark.parametrize("interface, channel, physical", [
    ("virtual", "x", False), ("udp_multicast", "239.74.163.2", False),
    ("slcan", "/dev/pts/7", False), ("slcan", "/dev/pts/7@115200", False),
    ("slcan", "/dev/ttyACM0", True), ("pcan", "PCAN_USBBUS1", True), ("kvaser", "0", True),
])
def test_which_buses_are_physical(interface, channel, physical):
    assert hil_can.is_physical(interface, channel) is physical


def test_socketcan_is_physical_when_a_device_backs_the_netdev(tmp_path):
    (tmp_path / "vcan0").mkdir()
    (tmp_path / "can0" / "device").mkdir(parents=True)
    assert not hil_can.is_physical("socketcan", "vcan0", str(tmp_path))
    assert hil_can.is_physical("socketcan", "can0", str(tmp_path))


@pytest.mark.parametrize("mode, truth_arg, want_truth", [
    ("realtime", "", False), ("realtime", "&truth=1", True), ("lockstep", "", True),
])
def test_truth_defaults_off_in_realtime_on_a_physical_bus(served, monkeypatch, mode, truth_arg, want_truth):
    """The virtual bus stands in for a physical one (is_physical says so): a realtime emulator is told
    truth off unless the URL asks for it; lockstep keeps it."""
    monkeypatch.setattr(hil_can, "is_physical", lambda interface, channel: True)
    emu = served(f"can:virtual:maglev-physical-{mode}{truth_arg[1:]}", mode=mode)
    with drivers.open_daq(emu.url + "?timeout=1&silence=1" + truth_arg) as daq:
        for _ in range(5):
            daq.write_ao(0, 1.0)
            daq.read_ai_code(0)
        assert (daq.truth() is not None) is want_truth
        assert emu.emu.truth_on is want_truth


def test_serial_baud_reaches_both_ports(served):
    link = links.open_link("serial", "loop://", Faults(), baud=57600)
    try:
        assert link.port.ser.baudrate == 57600
    finally:
        link.close()
    emu = served("serial")
    with drivers.open_daq(emu.url + "?baud=115200&timeout=1") as daq:
        assert daq._ser.baudrate == 115200
        daq.write_ao(0, 1.0)
