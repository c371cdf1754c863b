"""The realtime path, each case that broke in use: late links counted and budgeted, an emulator that
never blocks, faults that reach the controller, one client per rig, and experiment's refusal."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tty
from pathlib import Path

import pytest

from maglev import drivers
from maglev.hil import wire

REPO = Path(__file__).resolve().parents[2]

LINKS = ["serial", "can"]


def _poll_until(daq, pred, what, limit=5.0):
    """Let the driver take what arrives until pred() holds (a wait on an event, bounded)."""
    end = time.monotonic() + limit
    while not pred():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        daq._poll(0.01)


@pytest.mark.parametrize("kind", LINKS)
def test_a_second_opener_is_refused_because_the_rig_is_in_use(served, kind):
    emu = served(kind, mode="realtime", linger_s=5.0)
    with drivers.open_daq(emu.url + "?silence=1") as first:
        first.write_ao(0, 1.0)
        with pytest.raises(drivers.DaqBusyError, match="in use"):
            drivers.open_daq(emu.url + "?silence=1")
        first.read_ai(0)                         # the running controller is untouched
        first.write_ao(0, 1.0)
        # The emulator (a thread here) answers the read's conversion in its own time; not the plant's
        # step count either: the whole exchange may take less than one plant step.
        _poll_until(first, lambda: emu.emu.counts["conversions"] >= 1, "the emulator's answer to the read")
        assert emu.emu.counts["busy_refused"] == 0 and emu.emu.session_live
    with drivers.open_daq(emu.url + "?silence=1") as again:   # released on close: the next one may
        again.read_ai(0)


def test_a_shared_bus_second_session_is_refused_by_the_emulator(served):
    emu = served("can:virtual:maglev-busy", mode="realtime")
    with drivers.open_daq(emu.url + "?silence=1") as first:
        first.write_ao(0, 1.0)
        with pytest.raises(drivers.DaqBusyError, match="in use"):
            drivers.open_daq(emu.url + "?silence=1")
        assert emu.emu.counts["busy_refused"] >= 1 and emu.emu.rig.seed == 0
        first.read_ai(0)
        assert first.events[-1]["event"] == "busy"   # the running controller is told, not stopped


def test_a_silent_link_is_counted_then_trips_past_its_budget_naming_it(served):
    emu = served("serial", mode="realtime", watchdog_s=100)
    with drivers.open_daq(emu.url) as daq:
        daq.read_ai(0)
        daq.write_ao(0, 1.0)
        emu.faults.drop, emu.faults.active = 1.0, True       # the emulator's answers stop arriving
        with pytest.raises(drivers.DaqTimeoutError, match=r"silence budget of 50 ms") as exc:
            for _ in range(1000):
                daq.read_ai(0)
        late = daq.stats["late_samples"]
        # Every held value was counted; one late read may instead have got the answer that was already
        # on its way when the drop began (it failed 1 run in 8 on a loaded machine before this allowed it).
        assert late >= 2 and late - 1 <= daq.stats["held_uses"] <= late
        silent_ms = float(str(exc.value).split("no sample for ")[1].split(" ms")[0])
        assert silent_ms >= 50


def test_a_late_answer_keeps_the_grid_and_is_used_when_it_comes(served):
    emu = served("serial", mode="realtime", watchdog_s=100)
    with drivers.open_daq(emu.url + "?silence=1") as daq:
        daq.read_ai(0)
        emu.faults.delay_s = 0.002                   # every answer from now on arrives 2 ms late
        periods = []
        for _ in range(200):
            daq.read_ai(0)
            periods.append(daq._period)
            daq.write_ao(0, 1.0)
        st = daq.stats
        assert st["late_samples"] >= 150 and st["timeouts"] == 0
        assert periods[-1] > periods[0] + 100        # the late answers were taken as they came
        assert st["held_uses"] < st["late_samples"]  # ... so most late reads still got a new sample


def test_timeout_past_the_silence_budget_is_refused(served):
    emu = served("serial", mode="realtime")
    with pytest.raises(drivers.DaqValueError, match="exceeds the silence budget"):
        drivers.open_daq(emu.url + "?timeout=0.08")


@pytest.mark.parametrize("kind", LINKS)
def test_a_watchdog_trip_reaches_the_realtime_controller_as_a_fault(served, kind):
    emu = served(kind, mode="realtime", watchdog_s=0.03)
    with drivers.open_daq(emu.url + "?silence=1") as daq:
        daq.read_ai(0)
        daq.write_ao(0, 2.0)
        _poll_until(daq, lambda: daq.status.flags & wire.FLAG_WATCHDOG, "the watchdog's Status")
        with pytest.raises(drivers.DaqFaultError, match="watchdog cut the coil"):
            daq.read_ai(0)
        assert [e["event"] for e in daq.events] == ["watchdog"]


def test_commands_on_ao1_alone_do_not_keep_the_coil_on(served):
    emu = served("serial", mode="realtime", watchdog_s=0.03)
    with drivers.open_daq(emu.url + "?silence=1") as daq:
        daq.write_ao(0, 3.0)
        with pytest.raises(drivers.DaqFaultError, match="watchdog"):
            end = time.monotonic() + 5
            while time.monotonic() < end:
                daq.write_ao(1, 3.0)
                daq.read_ai(0)
        assert emu.emu.coil_v == 0.0


def test_experiment_refuses_a_realtime_emulator_up_front(serve, tmp_path):
    emu = serve("--link", "serial", "--mode", "realtime")
    r = subprocess.run([sys.executable, "-m", "maglev", "experiment", "--daq", emu.url, "--out", str(tmp_path)],
                       cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "maglev run" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "metrics.json").exists()


@pytest.mark.parametrize("link", LINKS)
def test_maglev_run_against_a_realtime_emulator_completes_and_counts_lateness(serve, tmp_path, link):
    emu = serve("--link", link, "--mode", "realtime")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "maglev", "run", "--daq", emu.url + "?silence=0.5", "--duration", "3",
                        "--out", str(out), "--no-figures"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    t = json.loads((out / "timing.json").read_text())
    assert t["samples"] + t["skipped"] == 3000 and "late_samples" in t["link"] and t["events"] == []
    m = json.loads((out / "metrics.json").read_text())
    assert m["events"] == [] and m["controllers"]["proposed"]["rms_error_m"]["stage1"] < 1e-4


def test_maglev_run_stopped_past_the_watchdog_exits_1_and_records_the_trip(serve, tmp_path, maglev_run):
    emu = serve("--link", "serial", "--mode", "realtime", "--watchdog-periods", "100")
    out = tmp_path / "run"
    run = maglev_run(emu.url, out)
    run.logged_at_least(1.0)
    run.proc.send_signal(signal.SIGSTOP)                  # alive, port open, silent
    emu.wait_event(lambda e: e["event"] == "coil_off" and e["reason"] == "watchdog")
    run.proc.send_signal(signal.SIGCONT)
    rc, err = run.finish()
    assert rc == 1, err
    assert "watchdog" in err.strip().splitlines()[-1]
    m = json.loads((out / "metrics.json").read_text())
    assert [e["event"] for e in m["events"]][:1] == ["watchdog"] and m["events"][-1]["event"] == "abort"
    t = json.loads((out / "timing.json").read_text())
    assert t["events"][0]["event"] == "watchdog" and t["events"][0]["t_s"] > 1.0


def test_an_emulator_nobody_reads_keeps_its_watchdog_and_stops_on_a_signal(serve):
    emu = serve("--link", "serial", "--mode", "realtime", "--watchdog-periods", "50")
    fd = os.open(emu.url.partition(":")[2], os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd)
        os.write(fd, wire.encode(wire.Control(0, wire.OP_RESET, 0)) + wire.encode(wire.Command(1, 0, 2000, 0)))
        for tag in range(2, 3000):        # a client that asks and asks but never reads the answers
            os.write(fd, wire.encode(wire.Control(tag, wire.OP_CONVERT, tag)))
        trip = emu.wait_event(lambda e: e["event"] == "coil_off" and e["reason"] == "watchdog")
        assert 0.05 <= trip["silent_s"] < 1.0          # wall time, on the emulator's clock
        emu.proc.send_signal(signal.SIGINT)
        assert emu.proc.wait(10) == 0
        ev = emu.events()
        assert ev[-1]["event"] == "exit" and ev[-1]["reason"] == "signal"
        assert ev[-1]["tx"]["units_dropped"] > 0       # it dropped the oldest answers instead of waiting
    finally:
        os.close(fd)
