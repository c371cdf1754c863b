"""End to end: a run's stream is its log (the same doubles), the scope draws a recorded stream, the
viewer process of ``maglev run --scope`` starts, draws what it is sent and stops, and the emulator's
truth stream flows without anyone listening."""
from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from matplotlib import image

from maglev.firmware.period import LOG_COLUMNS
from maglev.hil.tap import UdpTap
from maglev.realtime.emulator_process import EmulatorProcess
from maglev.scope.bench import synthetic_stream
from maglev.scope.stream import RATE_HZ
from maglev.scope.view import Scope, offscreen_figure
from maglev.scope.viewer import Viewer
from maglev.errors import UsageError
from udp import closed_port, drain, listener

REPO = Path(__file__).resolve().parents[2]
MAGLEV = [sys.executable, "-m", "maglev"]
GUARD_S = 60


def maglev(*args, env=None):
    return subprocess.run([*MAGLEV, *args], cwd=REPO, capture_output=True, text=True, timeout=GUARD_S,
                          stdin=subprocess.DEVNULL, env=env)


def test_a_runs_stream_is_its_log_and_the_scope_draws_it(tmp_path):
    sock, port = listener()
    out = tmp_path / "run"
    r = maglev("run", "--daq", "sim://maglev", "--duration", "1.5", "--no-rt", "--no-figures",
               "--tap", f"udp://127.0.0.1:{port}", "--out", str(out))
    assert r.returncode == 0, r.stderr
    got = drain(sock)
    sock.close()
    timing = json.loads((out / "timing.json").read_text())
    assert timing["tap"] == {"url": f"udp://127.0.0.1:{port}?rate=200", "sent": len(got), "errors": 0, "torn": 0}
    log = np.loadtxt(out / "proposed.csv", delimiter=",", skiprows=1, ndmin=2)
    rows = {row[0]: row for row in log}
    ts = [m["timestamp"] for m in got]
    # One datagram per 5 ms of run time (skipped slots aside), each one the CSV's row, bit for bit.
    assert len(got) >= 0.9 * 1.5 * RATE_HZ and np.all(np.diff(ts) >= 5e-3 - 0.5e-3)
    for m in got:
        row = rows[m["timestamp"]]
        assert [m[c] for c in LOG_COLUMNS[1:]] == row[1:].tolist()
        assert m["e"] == m["h_true"] - m["h_ref"]
        assert 0.0 <= m["period_error_us"] <= timing["max_lateness_us"] + 1e-6
    # The recorded stream, drawn headless: a screenshot of the run's last 5 s.
    view = Scope(offscreen_figure("run"), "run", clock=lambda: 0.0, source="recorded")
    for m in got:
        view.feed(m)
    view.frame()
    by_field = {field: line for _, line, field, _ in view.lines}
    np.testing.assert_allclose(by_field["u"].get_ydata(), [m["u"] for m in got])
    np.testing.assert_allclose(by_field["h_true"].get_ydata(), [m["h_true"] * 1e3 for m in got])
    view.screenshot(tmp_path / "run-scope.png")
    assert image.imread(tmp_path / "run-scope.png").shape[:2] == (860, 800)


def test_run_scope_without_a_display_is_refused_before_anything_starts(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND",
                                                             "MAGLEV_TRACEBACK")}
    out = tmp_path / "run"
    r = maglev("run", "--daq", "sim://maglev", "--duration", "0.05", "--no-rt", "--scope",
               "--scope-port", str(closed_port()), "--out", str(out), env=env)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("maglev run: --scope: no window to draw in (DISPLAY is not set)")
    assert not (out / "proposed.csv").exists()


def test_the_viewer_process_draws_what_it_was_sent_and_stops_on_request(tmp_path, capfd):
    port = closed_port()
    png = tmp_path / "viewer.png"
    viewer = Viewer(port, extra=["--offscreen", "--screenshot", str(png)])
    assert viewer.url == f"udp://127.0.0.1:{port}"
    stream = synthetic_stream(150)
    tx = UdpTap(("127.0.0.1", port))
    for m in stream:
        tx.send(m)
    tx.close()
    viewer.stop()
    assert viewer.proc.returncode == 0
    said = capfd.readouterr().err.strip().splitlines()
    assert len(said) == 1 and said[0].startswith("maglev scope: ") and said[0].endswith(
        "frames/s), 150 datagrams (0 not understood)")
    assert image.imread(png).shape[:2] == (860, 800)


def test_a_busy_port_is_refused_with_its_number(capfd):
    sock, port = listener()
    try:
        with pytest.raises(UsageError, match=f"--scope: --port {port}: cannot listen on 127.0.0.1:{port}"):
            Viewer(port, extra=["--offscreen"])
    finally:
        sock.close()


def serve(*args):
    err = tempfile.TemporaryFile("w+")     # its event lines, read once it has ended
    emu = EmulatorProcess(["--link", "serial", "--linger", "0", *args], stderr=err, ready_timeout_s=GUARD_S)
    emu.events = err
    return emu, emu.url


def exit_event(emu):
    emu.stop(GUARD_S)
    emu.events.seek(0)
    return [json.loads(x) for x in emu.events.read().splitlines() if x.startswith("{")][-1]


def test_the_emulator_publishes_its_truth_in_realtime():
    sock, port = listener()
    proc, _ = serve("--mode", "realtime", "--no-rt", "--tap", f"udp://127.0.0.1:{port}?rate=500")
    try:
        got = drain(sock, 20)       # idle, it looks every 10 ms: one datagram each time
    finally:
        ev = exit_event(proc)
        sock.close()
    assert all(set(m) == {"timestamp", "h_true", "h_dot_true", "u_applied", "Delta_true", "disturbance"} for m in got)
    ts = [m["timestamp"] for m in got]
    assert ts == sorted(ts) and ts[-1] > ts[0]
    assert all(0.0 < m["h_true"] < 0.03 and m["u_applied"] == 0.0 for m in got)   # on the stand, coil off
    assert ev["event"] == "exit" and ev["tap"]["sent"] >= len(got) and ev["tap"]["errors"] == 0


def test_a_run_against_an_emulator_nobody_watches_completes(tmp_path):
    proc, url = serve("--tap", f"udp://127.0.0.1:{closed_port()}")
    try:
        r = maglev("run", "--daq", url, "--duration", "0.5", "--no-rt", "--no-figures", "--out", str(tmp_path / "run"))
    finally:
        ev = exit_event(proc)
    assert r.returncode == 0, r.stderr
    samples = json.loads((tmp_path / "run" / "timing.json").read_text())["samples"]
    # Every period's command reached it (lockstep: one per period), and its tap kept sending.
    assert ev["rx"]["frames_ok"] >= samples > 0 and ev["tap"]["sent"] > 0 and ev["tap"]["errors"] == 0


def test_ctrl_c_ends_the_scope_with_130_and_its_count():
    proc = subprocess.Popen([*MAGLEV, "scope", "--offscreen", "--port", str(closed_port())],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert select.select([proc.stdout], [], [], GUARD_S)[0] and proc.stdout.readline().startswith('{"scope"')
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=GUARD_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert lines[-1] == "maglev scope: interrupted (Ctrl-C)" and " frames in " in lines[-2]
