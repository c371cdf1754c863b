"""``maglev hil soak``: the real-time path held to soak runs, reported as counts.

    maglev hil soak --links serial,can --runs 10 --duration 60 --out out/soak
    maglev hil soak --links serial,can --runs 10 --duration 60 --hogs 2 --out out/soak-hogs
    maglev hil soak --no-reader --out out/soak-idle

Each run is what a user types: ``maglev hil serve --link L --mode realtime`` in its own process, its
URL taken from its first stdout line, then ``maglev run --daq URL --duration S --out DIR
--no-figures``. Runs on ``sim://maglev`` (the same loop with in-process I/O) are interleaved with
them, so their deadline misses are measured on the same machine in the same minutes, and one
lockstep ``maglev experiment`` of the same controller and length gives the reference tracking.
``--hogs N`` starts N busy-loop processes for the whole soak.

Reported per link: runs completed (rc 0), runs that tripped and why, deadline misses per run against
sim://'s, late samples, and stage-1/stage-2 RMS as ratios to the lockstep run's. Everything lands in
``soak.json``; each run keeps its own outputs in DIR.

``--no-reader``: an emulator whose client opened the link, commanded the coil once and then stopped
reading for ``--idle`` seconds (10 by default): the watchdog's trip against its configured time, on
the emulator's wall clock, and how long SIGINT then takes to end it.
"""
from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import time

from maglev.realtime.emulator_process import EmulatorProcess


def _cli(*args):
    return [sys.executable, "-m", "maglev", *args]


class _Hogs:
    def __init__(self, n):
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]

    def stop(self):
        for p in self.procs:
            p.kill()
            p.wait()


def _serve(link, watchdog_periods, log):
    return EmulatorProcess(["--link", link, "--mode", "realtime", "--watchdog-periods", str(watchdog_periods)],
                           stderr=log)


def _one_run(url, duration, controller, out, prefetch_us=500.0):
    r = subprocess.run(_cli("run", "--daq", url, "--duration", f"{duration:g}", "--controller", controller,
                            "--out", str(out), "--no-figures", "--force", "--prefetch-us", f"{prefetch_us:g}"),
                       capture_output=True, text=True, timeout=duration + 120)
    res = {"daq": url, "rc": r.returncode, "stderr_last": (r.stderr.strip().splitlines() or [""])[-1]}
    try:
        t = json.loads((out / "timing.json").read_text())
        res.update(deadline_misses=t["deadline_misses"], samples=t["samples"], link=t.get("link", {}),
                   events=t.get("events", []), io_p99_us=t["io_us"]["p99"])
    except (OSError, ValueError, KeyError):
        pass
    try:
        m = json.loads((out / "metrics.json").read_text())
        c = m["controllers"][controller]
        res.update(stage1_rms_m=c["rms_error_m"]["stage1"], stage2_rms_m=c["rms_error_m"]["stage2"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return res


def _ratio(x, ref):
    return None if x is None or not ref else x / ref


def soak(links, runs, duration, controller, out, hogs=0, sim=True, watchdog_periods=100, progress=print,
         prefetch_us=500.0):
    out.mkdir(parents=True, exist_ok=True)
    hog = _Hogs(hogs)
    try:
        ref = subprocess.run(_cli("experiment", "--case", "1", "--controller", controller, "--duration",
                                  f"{duration:g}", "--no-figures", "--out", str(out / "lockstep")),
                             capture_output=True, text=True, timeout=600)
        if ref.returncode != 0:
            raise RuntimeError(f"the lockstep reference run failed: {ref.stderr.strip()}")
        lock = json.loads((out / "lockstep" / "metrics.json").read_text())["controllers"][controller]
        lock_rms = lock["rms_error_m"]
        results = {link: [] for link in links}
        if sim:
            results["sim"] = []
        for i in range(runs):
            for link in results:
                d = out / f"{link}-{i:02d}"
                if link == "sim":
                    res = _one_run("sim://maglev", duration, controller, d, prefetch_us)
                else:
                    with open(out / f"{link}-{i:02d}.emulator.jsonl", "w") as log, \
                            _serve(link, watchdog_periods, log) as emu:
                        res = _one_run(emu.url, duration, controller, d, prefetch_us)
                    res["emulator_rc"] = emu.proc.returncode
                results[link].append(res)
                progress(f"  {link} run {i + 1}/{runs}: rc {res['rc']}, {res.get('deadline_misses')} misses, "
                         f"{res.get('link', {}).get('late_samples', '-')} late samples"
                         + ("" if res["rc"] == 0 else f": {res['stderr_last']}"))
    finally:
        hog.stop()
    summary = {}
    sim_misses = [r.get("deadline_misses") for r in results.get("sim", []) if r.get("deadline_misses") is not None]
    sim_median = statistics.median(sim_misses) if sim_misses else None
    for link, rs in results.items():
        done = [r for r in rs if r["rc"] == 0]
        misses = [r["deadline_misses"] for r in rs if r.get("deadline_misses") is not None]
        s = {"runs": len(rs), "completed": len(done),
             "tripped": [{"run": i, "rc": r["rc"], "why": r["stderr_last"]} for i, r in enumerate(rs) if r["rc"]],
             "deadline_misses": misses,
             "deadline_misses_median": statistics.median(misses) if misses else None,
             "late_samples": [r.get("link", {}).get("late_samples") for r in rs],
             "held_uses": [r.get("link", {}).get("held_uses") for r in rs],
             "stage1_rms_over_lockstep": [_ratio(r.get("stage1_rms_m"), lock_rms["stage1"]) for r in done],
             "stage2_rms_over_lockstep": [_ratio(r.get("stage2_rms_m"), lock_rms["stage2"]) for r in done]}
        if link != "sim" and sim_median is not None and s["deadline_misses_median"] is not None:
            s["misses_median_over_sim_median"] = _ratio(s["deadline_misses_median"], max(sim_median, 1))
        summary[link] = s
    return {"duration_s": duration, "controller": controller, "hogs": hogs, "prefetch_us": prefetch_us,
            "lockstep_rms_m": lock_rms,
            "summary": summary, "runs": results}


def no_reader(out, idle, watchdog_periods=100):
    """A client that opens the link, commands the coil once, asks for thousands of conversions and
    then never reads for `idle` s."""
    from maglev.hil import wire

    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "emulator.jsonl"
    with open(log_path, "w") as log, _serve("serial", watchdog_periods, log) as emu:
        proc = emu.proc
        fd = os.open(emu.url.partition(":")[2], os.O_RDWR | os.O_NOCTTY)
        import tty
        tty.setraw(fd)
        os.write(fd, wire.encode(wire.Control(0, wire.OP_RESET, 0)) + wire.encode(wire.Command(1, 0, 2000, 0)))
        t_cmd = time.monotonic()
        for tag in range(2, 3000):   # answers pile up unread: the old emulator blocked in this write
            os.write(fd, wire.encode(wire.Control(tag, wire.OP_CONVERT, tag)))
        time.sleep(idle)          # the stalled client: its pty fills, the emulator must not care
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
        stop_s = time.monotonic() - t0
        os.close(fd)
    events = [json.loads(x) for x in log_path.read_text().splitlines() if x.startswith("{")]
    trips = [e for e in events if e["event"] == "coil_off" and e.get("reason") == "watchdog"]
    exit_ev = next((e for e in events if e["event"] == "exit"), {})
    return {"idle_s": idle, "watchdog_s": watchdog_periods * 1e-3,
            "watchdog_silent_s": trips[0]["silent_s"] if trips else None,
            "watchdog_error_ms": (trips[0]["silent_s"] - watchdog_periods * 1e-3) * 1e3 if trips else None,
            "client_commanded_at_s_before_sigint": t0 - t_cmd,
            "sigint_to_exit_ms": stop_s * 1e3, "emulator_rc": proc.returncode,
            "tx_units_dropped": exit_ev.get("tx", {}).get("units_dropped")}
