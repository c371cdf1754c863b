"""``maglev bench``: measured figures, printed and written as JSON.

Every timing is a median over repeated loops, and every comparison is a ratio within one run (the
machine is shared and noisy). Keys:

* ``controller_step_us``: per controller, one ``step()`` (observer + surface + law), fed the golden
  trace's recorded positions with the velocity (svf:40, as the golden trace) and reference precomputed;
* ``period_us``: per controller, the whole firmware period (its own velocity estimator,
  maglev.experiment.estimators.DEFAULT_ESTIMATORS, + reference + step);
* ``simple_pid_step_us``: simple-pid's ``PID.__call__(x, dt=dt)`` (its fixed-rate form, like ours:
  the period is given, not read from a clock) on the same samples in the same run, and
  ``step_ratio_vs_simple_pid`` per controller (goal for the proposed law: <= 2.5);
  ``simple_pid_clock_step_us`` / ``step_ratio_vs_simple_pid_clock``: the same against
  ``PID.__call__(x)``, which reads time.monotonic() instead;
* ``driver_call_us``: the DAQ layer's ``read_ai`` and ``write_ao`` (AO 1, no plant step) on sim://
  (budget 1.5 us each);
* ``experiment_realtime_factor``: simulated seconds per wall second of one controller (proposed) on
  sim://maglev at dt = 1 ms, full ControlPeriod with logging, the median of five runs (goal >= 50);
* ``estimator_step_us``: per velocity estimator spec (the defaults and the common one), one ``step(h)``.
  Which estimator each controller gets is chosen in the closed loop by ``maglev estimators scan``;
* ``link_rtt_us``: round trips over the HIL links (maglev.realtime.linkbench.bench_link), when available.

On a terminal a progress bar on stderr counts the timed rounds (maglev.outputs.progress); stdout gets the JSON.
"""
from __future__ import annotations

import statistics
import time

from maglev.firmware import control
from maglev.firmware import libm
from maglev.firmware.differentiator import make_estimator
from maglev.firmware.params import make_maglev_controller
from maglev.firmware.reference import Reference
from maglev.experiment.estimators import COMMON_ESTIMATOR, DEFAULT_ESTIMATORS

DT = 1e-3


def _samples(n=4000, seed=0):
    """Recorded closed-loop positions (the golden trace's source: a case 1 run on sim://maglev)."""
    from maglev.experiment.core import run_controller
    log = run_controller("proposed", case=1, duration=n * DT, dt=DT, seed=seed)
    return [float(x) for x in log[:, 2]]


def _inputs(hs):
    d, r = make_estimator("svf:40", DT), Reference(1)
    rows = []
    for k, h in enumerate(hs):
        hd = d.step(h)
        hr = r.eval(k * DT)
        rows.append((h, hd, hr, r.rd, r.rdd))
    return rows


def bench_steps(repeats=15, tick=None):
    import simple_pid

    hs = _samples()
    rows = _inputs(hs)
    n = len(rows)
    pid = simple_pid.PID(2.0, 0.5, 0.01, setpoint=0.015, sample_time=None)  # compute on every call

    def run_pid_dt():
        p = pid
        for h in hs:
            p(h, dt=DT)

    def run_pid_clock():
        p = pid
        for h in hs:
            p(h)

    def run_step(law):
        c = make_maglev_controller(law, DT)
        step = c.step
        for h, hd, hr, hrd, hrdd in rows:
            step(h, hd, hr, hrd, hrdd)

    def run_period(law):
        c = make_maglev_controller(law, DT)
        d, r = make_estimator(DEFAULT_ESTIMATORS[law], DT), Reference(1)
        step, dstep, reval = c.step, d.step, r.eval
        k = 0
        for h in hs:
            hr = reval(k * DT)
            step(h, dstep(h), hr, r.rd, r.rdd)
            k += 1

    def run_estimator(spec):
        step = make_estimator(spec, DT).step
        for h in hs:
            step(h)

    specs = sorted(set(DEFAULT_ESTIMATORS.values()) | {COMMON_ESTIMATOR})
    jobs = {"pid_dt": run_pid_dt, "pid_clock": run_pid_clock}
    for law in control.LAWS:
        jobs["step:" + law] = lambda law=law: run_step(law)
        jobs["period:" + law] = lambda law=law: run_period(law)
    for spec in specs:
        jobs["estimator:" + spec] = lambda spec=spec: run_estimator(spec)
    us = _medians_us(jobs, repeats, n, tick)
    out = {"controller_step_us": {law: us["step:" + law] for law in control.LAWS},
           "period_us": {law: us["period:" + law] for law in control.LAWS},
           "simple_pid_step_us": us["pid_dt"],
           "simple_pid_clock_step_us": us["pid_clock"],
           "estimator_step_us": {spec: us["estimator:" + spec] for spec in specs}}
    out["step_ratio_vs_simple_pid"] = {law: out["controller_step_us"][law] / us["pid_dt"] for law in control.LAWS}
    out["step_ratio_vs_simple_pid_clock"] = {law: out["controller_step_us"][law] / us["pid_clock"]
                                             for law in control.LAWS}
    out["libm"] = libm.NAME
    return out


def _tick(tick):
    if tick is not None:
        tick()


def _medians_us(jobs, repeats, calls, tick):
    """Each job's time per call in us, the median of `repeats` loops. The jobs run round-robin so
    that every figure sees the same machine load; one warm-up pass goes first."""
    times = {k: [] for k in jobs}
    for fn in jobs.values():
        fn()
    _tick(tick)
    for _ in range(repeats):
        for k, fn in jobs.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
        _tick(tick)
    return {k: statistics.median(v) / calls * 1e6 for k, v in times.items()}


def bench_driver(repeats=15, number=20000, tick=None):
    """The DAQ layer's own cost on sim://maglev: read_ai(0), and write_ao on AO 1 (not the coil, so
    no plant step is in the figure); medians of loops, like the rest."""
    from maglev import drivers

    with drivers.open_daq("sim://maglev") as daq:
        read, write = daq.read_ai, daq.write_ao

        def run_read():
            for _ in range(number):
                read(0)

        def run_write():
            for _ in range(number):
                write(1, 1.0)

        jobs = {"read_ai": run_read, "write_ao_aux": run_write}
        us = _medians_us(jobs, repeats, number, tick)
    return {"driver_call_us": us}


REALTIME_RUNS = 5


def bench_realtime(seconds=10.0, repeats=REALTIME_RUNS, tick=None):
    """One run lasts about a tenth of a second, shorter than this VM's stalls: the median of several."""
    from maglev.experiment.core import run_controller
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_controller("proposed", case=1, duration=seconds, dt=DT, seed=0)
        walls.append(time.perf_counter() - t0)
        _tick(tick)
    wall = statistics.median(walls)
    return {"experiment_realtime_factor": seconds / wall, "experiment_wall_s": wall,
            "experiment_simulated_s": seconds, "experiment_runs": repeats}


def bench_links():
    try:
        from maglev.realtime.linkbench import bench_link
    except ImportError as exc:
        return {"error": f"HIL links not available: {exc}"}
    return bench_link()


def run_all(repeats=15, link=True, realtime_seconds=10.0):
    from maglev.outputs.progress import bar

    res = {"machine": {"cores": __import__("os").cpu_count(), "python": __import__("platform").python_version()}}
    # rounds: the steps' and the driver's warm-up and repeats, the realtime runs, the links as one
    with bar(2 * (repeats + 1) + REALTIME_RUNS + int(link), "bench", "round") as rounds:
        res.update(bench_steps(repeats, rounds.update))
        res.update(bench_driver(repeats, tick=rounds.update))
        res.update(bench_realtime(realtime_seconds, tick=rounds.update))
        if link:
            res["link_rtt_us"] = bench_links()
            rounds.update()
    return res
