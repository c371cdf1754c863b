"""Real time on the real clock (its timing very loosely checked: the machine is shared) and the two commands'
outputs: ``maglev run`` (files, Ctrl-C) and ``maglev jitter`` (jitter.json schema, histogram)."""
import json
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from maglev.realtime.rtsetup import realtime_setup
from maglev.firmware.period import LOG_COLUMNS
from maglev import cli
from maglev.realtime.session import Session

MAGLEV = [sys.executable, "-m", "maglev"]


def test_smoke_two_seconds_at_1khz_on_sim(tmp_path):
    # In a thread of its own, which may get SCHED_FIFO and a CPU (per-thread on Linux) without
    # touching the pytest process; nothing is locked in memory.
    box = {}

    def work():
        box["rt"] = realtime_setup(lock_memory=False)
        s = Session("sim://maglev", rate=1000.0, wait="spin", duration=2.0, log_path=tmp_path / "log.csv")
        s.run(rt=False)
        box["s"] = s
    th = threading.Thread(target=work)
    th.start()
    th.join(30)
    s = box["s"]
    st = s.exe.stats
    assert s.error is None and not s.interrupted
    assert st.periods + st.skipped == 2000
    # Few misses, checked very loosely: this shared 2-core VM freezes vCPUs for milliseconds (`maglev
    # jitter` prints the real figures). A loop that drifted or slept relative periods would miss nearly
    # every deadline and start late by hundreds of us at the median; the exact scheduling is tested on
    # the fake clock.
    assert st.period_error.n == st.periods and st.period_error.min >= 0.0
    assert st.misses < 1000, f"{st.misses} deadline misses in 2000 periods (> 50 %)"
    assert st.period_error.percentile(0.5) < 200e-6
    log = np.loadtxt(tmp_path / "log.csv", delimiter=",", skiprows=1, ndmin=2)
    assert log.shape == (st.periods, len(LOG_COLUMNS)) and s.log_stats["rows_lost"] == 0
    assert np.all(np.diff(log[:, 0]) > 0) and log[-1, 0] <= (2000 - 1) * 1e-3 + 1e-12
    # The loop did control the ball: it left the stand (26 mm) towards the 12.5..17.5 mm reference.
    assert log[-1, 1] < 0.022
    assert s.daq.closed


def test_run_writes_the_experiment_outputs_plus_timing(tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli.main(["run", "--daq", "sim://maglev", "--duration", "0.3", "--no-rt", "--out", str(out)])
    assert rc == 0
    # (maglev.experiment.core.plot_experiment's Fig 15 needs more than 1 s of log; Figs 12-14 do not.)
    for name in ("proposed.csv", "metrics.json", "timing.json", "fig12_position.png", "fig13_error.png",
                 "fig14_voltage.png"):
        assert (out / name).stat().st_size > 0, name
    rows = (out / "proposed.csv").read_text().splitlines()
    timing = json.loads((out / "timing.json").read_text())
    assert len(rows) - 1 == timing["samples"] and timing["samples"] + timing["skipped"] == 300
    assert rows[0].startswith("t [s],h_true [m]")
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["controllers"]) == {"proposed"} and m["realtime"] is True and m["error_source"] == "truth"
    assert set(m["controllers"]["proposed"]) >= {"rms_error_m", "chattering_v_per_s", "convergence_time_s"}
    assert timing["rate_hz"] == 1000.0 and timing["wait"] == "sleep" and timing["rt_setup"]["skipped"]
    assert "periods" in capsys.readouterr().err


def test_run_refuses_bad_values(capsys):
    assert cli.main(["run", "--daq", "sim://maglev", "--rate", "0", "--out", "/tmp/x"]) == 2
    assert "--rate" in capsys.readouterr().err
    assert cli.main(["run", "--daq", "nope://x", "--duration", "0.1", "--out", "/tmp/x"]) == 2   # a bad URL
    assert "scheme" in capsys.readouterr().err


def test_ctrl_c_sets_0v_writes_the_outputs_and_exits_130(tmp_path):
    out = tmp_path / "ctrlc"
    p = subprocess.Popen(MAGLEV + ["run", "--daq", "sim://maglev", "--no-rt", "--no-figures", "--out", str(out)],
                         stderr=subprocess.PIPE, text=True)
    try:
        first = p.stderr.readline()          # the banner
        assert "until Ctrl-C" in first
        progress = p.stderr.readline()       # the first progress line: the loop is running
        assert "misses" in progress
        p.send_signal(signal.SIGINT)
        err = p.stderr.read()
        rc = p.wait(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert rc == 130, err
    last = err.strip().splitlines()[-1]
    assert "interrupted" in last and "0 V" in last and "Traceback" not in err
    timing = json.loads((out / "timing.json").read_text())
    assert timing["interrupted"] is True and timing["samples"] > 0
    assert len((out / "proposed.csv").read_text().splitlines()) == timing["samples"] + 1


def test_jitter_cli_writes_the_schema(tmp_path):
    out = tmp_path / "jit"
    # In a subprocess: the real-time set-up (SCHED_FIFO, mlockall, affinity) must not touch pytest.
    r = subprocess.run(MAGLEV + ["jitter", "--daq", "sim://maglev", "--rate", "1000", "--duration", "0.5",
                                 "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    j = json.loads((out / "jitter.json").read_text())
    assert j["rate_hz"] == 1000.0 and j["wait"] == "spin"
    assert j["samples"] + j["skipped"] == 500
    assert set(j["period_error_us"]) == {"p50", "p99", "p999", "max"}
    assert set(j["compute_us"]) == {"p50", "p99", "max"} and set(j["io_us"]) == {"p50", "p99", "max"}
    pe = j["period_error_us"]
    assert 0.0 <= pe["p50"] <= pe["p99"] <= pe["p999"] <= pe["max"]
    assert isinstance(j["deadline_misses"], int)
    assert set(j["rt_setup"]) == {"sched_fifo", "mlockall", "timer_slack", "cpu_affinity"}
    assert all(isinstance(v["granted"], bool) and v["detail"] for v in j["rt_setup"].values())
    assert 0.0 < j["cpu_fraction"] < 1.5
    assert (out / "jitter_hist.png").stat().st_size > 0


def test_sweep_cli_short(tmp_path):
    out = tmp_path / "sweep"
    rc = cli.main(["jitter", "--sweep", "--spreads", "0,300", "--duration", "23", "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "sweep.json").read_text())
    assert s["spreads_us"] == [0.0, 300.0] and set(s["controllers"]) == {"proposed", "nftsmc1", "nftsmc2"}
    for r in s["controllers"].values():
        assert len(r["stage2_rms_m"]) == 2 and len(r["chattering_v_per_s"]) == 2
        assert r["stage2_rms_m"][0] != r["stage2_rms_m"][1]    # the jitter reached the plant
    assert (out / "sweep.png").stat().st_size > 0


def test_sweep_refuses_a_duration_without_stage_2(tmp_path):
    with pytest.raises(cli.UsageError, match="stage 2"):
        from maglev.cli import jitter
        jitter.main(cli.build_parser(["jitter"]).parse_args(
            ["jitter", "--sweep", "--spreads", "0,300", "--duration", "21", "--out", str(tmp_path)]))


def test_baseline_measures_the_empty_loop():
    from maglev.realtime.jitter import measure
    j, s = measure(None, rate=1000.0, duration=0.2, wait="sleep", rt=False)
    assert j["samples"] + j["skipped"] == 200 and j["daq"] is None
    assert j["compute_us"]["p50"] < 50.0 and j["io_us"]["max"] == 0.0
