"""What ``maglev jitter`` measures (its command is maglev.cli.jitter, which writes the files): how
regular the control loop is on this machine, and how much timing jitter each controller tolerates.

Measure (real time):

    maglev jitter --daq sim://maglev --rate 1000 --duration 60 --out out/jitter [--wait spin|sleep]

runs the proposed controller's control loop (the same ControlPeriod and executive as ``maglev run``)
on the DAQ and writes ``jitter.json`` (rate_hz, samples, period_error_us {p50, p99, p999, max},
compute_us {p50, p99, max}, io_us {p50, p99, max}, deadline_misses, rt_setup granted/refused, wait
strategy, cpu_fraction = process CPU seconds per wall second, histograms_us: the three histograms'
non-empty bins) and ``jitter_hist.png`` (those histograms, log counts; ``maglev plot DIR`` redraws
it from jitter.json).

Sweep (lockstep emulation, no real time):

    maglev jitter --sweep [--spreads 0,50,100,200,400] [--case 1] [--dist uniform|gaussian] --out DIR

runs the case experiment (maglev.experiment.core.run_experiment) for all three controllers on
``sim://maglev`` with maglev.hil.jitter.JitteredRig at each spread (us) of the sampling instant and of
the actuation delay (``--jitter both``, the default, or only one of them), and writes ``sweep.json``,
``sweep.png`` (stage-2 RMS error and chattering of each controller against the spread) and prints,
per controller, the spread at which its stage-2 RMS doubles relative to spread 0 (linear
interpolation between swept spreads), or that it does not within the swept range.

Figures are written in each format of ``--format`` (png, svg, pdf), or not at all with
``--no-figures``. On a terminal a progress bar on stderr follows the periods or the spreads.
"""
from __future__ import annotations

import math

from maglev.firmware import control
from maglev.firmware.executive import SPIN
from maglev.errors import UsageError
from maglev.outputs.progress import LoopBar
from maglev.realtime.session import Session, histogram_doc

DEFAULT_SPREADS = "0,50,100,200,400"


# ------------------------------------------------------------------------------------- measurement

def _proc_stat():
    """Aggregate CPU ticks from /proc/stat (Linux), or None."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return [int(x) for x in fields[1:9]]   # user nice system idle iowait irq softirq steal
    except (OSError, ValueError):
        return None


def machine_load(before, after, own_cpu_s, wall_s):
    """How busy the whole machine was during the run (the loop shares it): CPUs busy, of which not
    this process, and the hypervisor's steal share. None off Linux."""
    if before is None or after is None or wall_s <= 0:
        return None
    d = [b - a for a, b in zip(before, after)]
    total = sum(d)
    if total <= 0:
        return None
    import os
    ncpu = os.cpu_count() or 1
    busy = (total - d[3] - d[4]) / total * ncpu
    return {"cpus": ncpu, "busy_cpus": busy, "others_busy_cpus": max(0.0, busy - (own_cpu_s or 0.0) / wall_s),
            "steal_fraction": d[7] / total}


def measure(url, rate=1000.0, duration=10.0, wait=SPIN, overrun="skip", margin=200e-6, rig=None, seed=0,
            rt=True, priority=80, cpu=-1, estimator=None, prefetch=500e-6):
    """Run the proposed controller's loop in real time (url None: an empty loop, the baseline);
    returns (jitter dict, session)."""
    progress = LoopBar(int(round(duration * rate)), "jitter")
    progress = progress if progress.active else None
    if url is None:
        s = _Baseline(rate, duration, wait, overrun, margin, progress)
    else:
        s = Session(url, law=control.PROPOSED, case=1, rate=rate, wait=wait, overrun=overrun, margin=margin,
                    rig=rig, seed=seed, duration=duration, estimator=estimator,
                    prefetch=prefetch, progress=progress)
    before = _proc_stat()
    s.run(rt=rt, priority=priority, cpu=cpu)
    t = s.timing()
    load = machine_load(before, _proc_stat(), t["cpu_s"], t["wall_s"])

    def pick(d, keys):
        return {k: d[k] for k in keys}
    out = {
        "rate_hz": t["rate_hz"], "samples": t["samples"],
        "period_error_us": pick(t["period_error_us"], ("p50", "p99", "p999", "max")),
        "compute_us": pick(t["compute_us"], ("p50", "p99", "max")),
        "io_us": pick(t["io_us"], ("p50", "p99", "max")),
        "deadline_misses": t["deadline_misses"], "skipped": t["skipped"], "max_lateness_us": t["max_lateness_us"],
        "rt_setup": t["rt_setup"], "wait": t["wait"], "spin_margin_us": t["spin_margin_us"],
        "overrun": t["overrun"], "cpu_fraction": t["cpu_fraction"], "daq": url, "duration_s": duration,
        "histogram_bin_us": t["histogram_bin_us"], "interrupted": t["interrupted"], "machine_load": load,
        "link": t.get("link", {}), "events": t.get("events", []),
        "estimator": getattr(s, "estimator", None),
        "histograms_us": {key: histogram_doc(getattr(s.exe.stats, key)) for key in ("period_error", "compute", "io")},
    }
    return out, s


class _Idle:
    def step(self, t):
        pass


class _Baseline:
    """The executive with an empty body: the timing of this machine and of the loop alone."""

    def __init__(self, rate, duration, wait, overrun, margin, progress=None):
        from maglev.firmware.executive import Executive, TimingStats
        self.dt = 1.0 / rate
        self.n = max(1, int(round(duration / self.dt)))
        self.progress = progress
        self.exe = Executive(_Idle(), self.dt, wait=wait, overrun=overrun, margin=margin, stats=TimingStats(self.dt),
                             slack=None if progress is None else progress.maybe, slack_guard=300e-6)
        self.error = None
        self.interrupted = False
        self.rt_setup = {}

    def run(self, rt=True, priority=80, cpu=-1):
        from maglev.realtime.rtsetup import realtime_setup
        self.rt_setup = realtime_setup(priority=priority, cpu=cpu) if rt else {
            "skipped": {"granted": False, "detail": "--no-rt"}}
        try:
            self.exe.run(self.n)
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            if self.progress is not None:
                self.progress.done()

    def timing(self):
        d = self.exe.stats.as_dict()
        d.update(rate_hz=1.0 / self.dt, wait=self.exe.wait, overrun=self.exe.overrun,
                 spin_margin_us=self.exe.margin * 1e6, rt_setup=self.rt_setup,
                 interrupted=self.interrupted)
        return d


# ------------------------------------------------------------------------------------------- sweep

def parse_spreads(text):
    try:
        spreads = [float(x) for x in text.split(",") if x.strip() != ""]
    except ValueError as exc:
        raise UsageError(f"--spreads {text!r}: expected comma-separated microseconds, e.g. {DEFAULT_SPREADS}") from exc
    if not spreads or any(not math.isfinite(x) or x < 0 for x in spreads):
        raise UsageError(f"--spreads {text!r}: every spread must be a number of microseconds >= 0")
    return sorted(set(spreads) | {0.0})   # spread 0 is the baseline of the doubling


def doubling_spread(spreads, values):
    """First spread where values reach twice values[0] (spreads[0] == 0), linearly interpolated; None if never."""
    base = values[0]
    target = 2.0 * base
    for i in range(1, len(spreads)):
        if values[i] >= target:
            x0, x1, y0, y1 = spreads[i - 1], spreads[i], values[i - 1], values[i]
            return x0 if y1 == y0 else x0 + (target - y0) * (x1 - x0) / (y1 - y0)
    return None


def sweep(spreads, case=1, dist="uniform", which="both", duration=40.0, dt=1e-3, seed=0, jitter_seed=0, rig=None,
          progress=None, estimators=None):
    from maglev.experiment.core import run_experiment

    laws = control.LAWS
    res = {law: {"stage2_rms_m": [], "chattering_v_per_s": [], "stage1_rms_m": []} for law in laws}
    for spread in spreads:
        kw = {"jitter_sample_us": spread if which in ("both", "sample") else 0.0,
              "jitter_delay_us": spread if which in ("both", "delay") else 0.0,
              "jitter_dist": dist, "jitter_seed": jitter_seed}
        m = run_experiment(case=case, controllers=laws, daq="sim://maglev", duration=duration, dt=dt, seed=seed,
                           out=None, rig=rig, figures=False, daq_kwargs=kw, estimators=estimators)
        for law in laws:
            c = m["controllers"][law]
            res[law]["stage2_rms_m"].append(c["rms_error_m"]["stage2"])
            res[law]["stage1_rms_m"].append(c["rms_error_m"]["stage1"])
            res[law]["chattering_v_per_s"].append(c["chattering_v_per_s"])
        if progress is not None:
            progress(spread, m)
    for law in laws:
        res[law]["stage2_rms_doubling_spread_us"] = doubling_spread(spreads, res[law]["stage2_rms_m"])
    for law in laws:
        res[law]["estimator"] = m["controllers"][law]["estimator"]
    return {"case": case, "dist": dist, "jitter": which, "spreads_us": spreads, "duration_s": duration, "dt_s": dt,
            "seed": seed, "jitter_seed": jitter_seed, "controllers": res}
