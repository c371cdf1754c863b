"""End to end, with `maglev hil serve` spawned as a real subprocess (sys.executable -m maglev)."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from lockstep import drive, reference

from maglev import drivers
from maglev.hil import wire

REPO = Path(__file__).resolve().parents[2]

LINKS = ["serial", "can"]


@pytest.mark.parametrize("link", LINKS)
def test_lockstep_sequence_identical_to_sim(serve, link):
    emu = serve("--link", link)
    assert emu.url.startswith(f"hil-{link}:") and "/dev/pts/" in emu.url
    ref = reference(1000)
    with drivers.open_daq(emu.url + "?timeout=1") as daq:
        got = drive(daq, 1000)
        assert daq.stats["timeouts"] == daq.stats["crc_errors"] == daq.stats["seq_gaps"] == 0
    assert got == ref


def test_experiment_metrics_bit_identical_on_both_links(serve, tmp_path):
    """5 s of the proposed controller: metrics.json from sim:// and over each link, byte for byte."""
    from maglev.experiment.core import run_experiment

    def metrics(daq, sub):
        kw = {} if daq.startswith("sim:") else {"daq_kwargs": {"timeout": 1.0}}
        run_experiment(case=1, controllers=["proposed"], daq=daq, duration=5.0, out=tmp_path / sub,
                       figures=False, **kw)
        m = json.loads((tmp_path / sub / "metrics.json").read_text())
        m.pop("daq")
        return json.dumps(m, sort_keys=True), (tmp_path / sub / "proposed.csv").read_bytes()

    ref = metrics("sim://maglev", "sim")
    for link in LINKS:
        emu = serve("--link", link)
        assert metrics(emu.url, link) == ref, link


@pytest.mark.parametrize("link", LINKS)
def test_emulator_killed_driver_raises_within_three_periods_naming_the_link(serve, link):
    emu = serve("--link", link)
    daq = drivers.open_daq(emu.url)          # default deadline: 3 ms = three 1 ms periods
    for _ in range(200):
        daq.write_ao(0, 2.0)
    emu.proc.kill()
    emu.proc.wait(5)
    calls = 0
    with pytest.raises((drivers.DaqLinkError, drivers.DaqTimeoutError)) as ei:
        for _ in range(10_000):
            calls += 1
            daq.write_ao(0, 2.0)
    # Counted in periods, not timed here: the very next period fails, either on the hang-up at once
    # or at the deadline, which is three periods by construction (maglev bench times both).
    assert calls == 1
    assert emu.url in str(ei.value)
    if isinstance(ei.value, drivers.DaqTimeoutError):
        assert "3 ms" in str(ei.value)
    daq.close()        # it tries 0 V; the link is known dead, so the failure is counted, not raised again
    assert daq.closed and daq.stats["io_errors"] >= 2 and daq.stats["safe_state_writes"] == 0


def test_maglev_run_emulator_killed_exits_nonzero_naming_the_link_keeps_its_log(serve, tmp_path, maglev_run):
    emu = serve("--link", "serial")
    out = tmp_path / "run"
    run = maglev_run(emu.url, out)
    run.logged_at_least(1.0)
    emu.proc.kill()
    rc, err = run.finish()
    assert rc not in (0, None)
    assert emu.url in err, err
    assert (out / "proposed.csv").stat().st_size > 1000


def _events_of(emu):
    emu.proc.send_signal(signal.SIGTERM)
    return emu.events()


def _commanding_controller(emu):
    """A controller process sending coil commands as fast as the lockstep emulator answers; returned
    once the emulator has answered the first, so its watchdog is armed."""
    ctl = subprocess.Popen([sys.executable, "-c", (
        "from maglev import drivers\n"
        f"d = drivers.open_daq({emu.url!r} + '?timeout=1')\n"
        "d.write_ao(0, 3.0); print('up', flush=True)\n"
        "while True: d.write_ao(0, 3.0)\n")], cwd=REPO, stdout=subprocess.PIPE, text=True)
    if ctl.stdout.readline() != "up\n":
        ctl.kill()
        ctl.wait(5)
        ctl.stdout.close()
        raise AssertionError("the controller process did not get its first command answered")
    return ctl


def test_controller_killed_coil_zero_within_the_watchdog_time(serve):
    emu = serve("--link", "serial", "--watchdog-periods", "100")    # 100 ms
    ctl = _commanding_controller(emu)
    ctl.kill()
    ctl.wait(5)
    ctl.stdout.close()
    off = emu.wait_event(lambda e: e["event"] == "coil_off")
    assert off["reason"] in ("peer_gone", "watchdog") and off["coil_v"] == 0.0, off
    # The emulator's own clock, from the last command it took to the coil going off.
    assert off["silent_s"] < 0.1, off
    ev = _events_of(emu)
    assert ev[-1]["event"] == "exit"


def test_controller_stalled_watchdog_trips_within_its_time(serve):
    emu = serve("--link", "serial", "--watchdog-periods", "50")     # 50 ms
    ctl = _commanding_controller(emu)
    try:
        t_stop = time.time()
        ctl.send_signal(signal.SIGSTOP)          # alive, port open, silent
        # (A trip before the stop, if this machine froze the controller for 50 ms, is not the one.)
        trip = emu.wait_event(lambda e: e["event"] == "coil_off" and e["reason"] == "watchdog"
                              and e["wall"] >= t_stop - 0.01)
    finally:
        ctl.kill()
        ctl.wait(5)
        ctl.stdout.close()
    assert trip["coil_v"] == 0.0
    # Never early, on the emulator's own clock. How late it may be is the scheduler's business: the
    # period count is tested on an injected clock (test_emulator.py).
    assert trip["silent_s"] >= 0.05


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
@pytest.mark.parametrize("link", LINKS)
def test_signal_exits_cleanly(serve, link, sig):
    emu = serve("--link", link)
    daq = drivers.open_daq(emu.url + "?timeout=1")
    daq.write_ao(0, 2.0)
    emu.proc.send_signal(sig)
    assert emu.proc.wait(5) == 0
    with pytest.raises(drivers.DaqLinkError, match="could not all be driven to 0 V"):
        daq.close()                          # the first the driver hears of it: said, not hidden
    ev = emu.events()
    assert ev[-1]["event"] == "exit" and ev[-1]["reason"] == "signal"
    assert [e for e in ev if e["event"] == "coil_off"][-1]["coil_v"] == 0.0


def test_realtime_conversions_see_the_plant_on_the_wall_clock(serve):
    emu = serve("--link", "serial", "--mode", "realtime")
    with drivers.open_daq(emu.url + "?timeout=0.5&silence=1") as daq:
        assert daq.realtime
        daq.write_ao(0, 2.0)
        daq.read_ai_code(0)
        t0, w0 = daq.truth().t, time.monotonic()
        n = 0
        while time.monotonic() - w0 < 0.3:       # back to back: the plant keeps wall time
            daq.read_ai_code(0)
            daq.write_ao(0, 2.0)
            n += 1
        t1, w1 = daq.truth().t, time.monotonic()
        assert n > 10 and daq.stats["held_uses"] == 0
        assert abs((t1 - t0) - (w1 - w0)) < 0.05


def test_fault_injection_is_seen_by_the_driver(serve):
    emu = serve("--link", "serial", "--mode", "realtime", "--fault", "drop=0.05,corrupt=0.05")
    with drivers.open_daq(emu.url + "?timeout=0.01&silence=5&truth=0", open_timeout=5) as daq:
        for _ in range(400):
            daq.read_ai_code(0)
        assert daq.stats["seq_gaps"] > 0 and daq.stats["crc_errors"] + daq.stats["framing_errors"] > 0
        assert daq.stats["late_samples"] > 0        # each lost answer is counted, never silent


def test_freeze_fault_reaches_the_driver_as_a_fault(serve):
    emu = serve("--link", "serial", "--fault", "freeze=0.05")
    with drivers.open_daq(emu.url + "?timeout=1") as daq:
        codes = []
        with pytest.raises(drivers.DaqFaultError, match="sensor frozen"):
            for _ in range(150):
                daq.write_ao(0, 4.5)
                codes.append(daq.read_ai_code(0))
        assert 40 < len(codes) < 60 and len(set(codes[:40])) > 1
        assert daq.events[-1]["event"] == "sensor_frozen"


@pytest.mark.parametrize("args, what", [
    (["--fault", "drop=2"], "drop"), (["--dt", "0"], "--dt"), (["--watchdog-periods", "0"], "watchdog"),
    (["--port", "nocolon"], "--port"), (["--rig", "/nonexistent.toml"], "nonexistent"),
])
def test_bad_options_one_line_exit_2_or_1(args, what):
    link = "can" if "--port" in args else "serial"
    r = subprocess.run([sys.executable, "-m", "maglev", "hil", "serve", "--link", link, *args], cwd=REPO,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode in (1, 2) and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and what in r.stderr and "Traceback" not in r.stderr


@pytest.mark.skipif(not Path("/sys/class/net/vcan0").exists(), reason="no vcan0 on this machine")
def test_socketcan_vcan0_unchanged(serve):
    emu = serve("--link", "can", "--port", "socketcan:vcan0")
    assert emu.url == "hil-can:socketcan:vcan0"
    ref = reference(300)
    with drivers.open_daq(emu.url + "?timeout=1") as daq:
        assert drive(daq, 300) == ref


def test_bench_link_reports_both_links_and_the_raw_pty():
    from maglev.realtime.linkbench import bench_link

    r = bench_link(duration_s=0.6)
    for key in ("serial", "can", "raw_pty"):
        assert 0 < r[key]["p50"] <= r[key]["p99"] and r[key]["n"] >= 100
        cpu = r[key]["cpu_us_per_rt"]
        assert cpu["driver_user"] + cpu["driver_sys"] > 0 and r[key]["wakeups_per_rt"]["driver"] > 0
        assert cpu["peer_user"] is not None and r[key]["wakeups_per_rt"]["peer"] > 0   # Linux: /proc
    assert r["serial_p99_over_raw_pty_p99"] > 0 and r["can_p99_over_raw_pty_p99"] > 0
    # bytes per round trip, from the codecs: a Command and a one-channel Sample each way
    assert r["serial"]["bytes_per_rt"] == len(wire.encode_command(0, 0, 0, 0)) + len(wire.encode_sample(0, 0, ((0, 0, 0),)))
    assert r["can"]["frames_per_rt"] == 2 and r["raw_pty"]["bytes_per_rt"] == 28
    assert r["cobs_us"]["in_use"] == wire.COBS_IMPL
    assert r["cobs_us"]["command"]["ours_encode"] > 0 and r["cobs_us"]["command"]["cobs_package_encode"] > 0
    for link in ("serial", "can"):
        dead = r["emulator_killed"][link]
        assert dead["error"] in ("DaqLinkError", "DaqTimeoutError") and dead["raised_after_us"] > 0
