"""``maglev jitter``: how regular the control loop is on this machine, and how much timing jitter
each controller tolerates.

Measure (real time):

    maglev jitter --daq sim://maglev --rate 1000 --duration 60 --out out/jitter [--wait spin|sleep]

runs the proposed controller's control loop (the same ControlPeriod and executive as ``maglev run``)
on the DAQ and writes ``jitter.json`` (rate_hz, samples, period_error_us {p50, p99, p999, max},
compute_us {p50, p99, max}, io_us {p50, p99, max}, deadline_misses, rt_setup granted/refused, wait
strategy, cpu_fraction = process CPU seconds per wall second) and ``jitter_hist.png`` (histograms of
period error, compute time and I/O time, log counts).

Sweep (lockstep emulation, no real time):

    maglev jitter --sweep [--spreads 0,50,100,200,400] [--case 1] [--dist uniform|gaussian] --out DIR

runs the case experiment (tools.experiment.run_experiment) for all three controllers on
``sim://maglev`` with hil.jitter.JitteredRig at each spread (us) of the sampling instant and of
the actuation delay (``--jitter both``, the default, or only one of them), and writes ``sweep.json``,
``sweep.png`` (stage-2 RMS error and chattering of each controller against the spread) and prints,
per controller, the spread at which its stage-2 RMS doubles relative to spread 0 (linear
interpolation between swept spreads), or that it does not within the swept range.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from firmware_py import control
from firmware_py.executive import SPIN
from tools.cli import UsageError, dt_s, duration_s, seed
from tools.estimators import parse_estimator_option
from tools.metrics import SETTLE_S, onset, windows
from tools.outputs import REFUSE, REMOVE, atomic_write_text, prepare_out_dir
from tools.run import Session, add_loop_arguments, check_loop_args, estimator_arg
from tools.rigfile import load_rig

DEFAULT_SPREADS = "0,50,100,200,400"


def add_arguments(p):
    # What to measure: a DAQ's loop, the empty loop or a lockstep sweep; --daq joins the other two so
    # that the usage line shows the three as one required choice.
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--sweep", action="store_true", help="sweep injected jitter in lockstep instead of measuring")
    what.add_argument("--baseline", action="store_true",
                      help="measure the executive with an empty body (no DAQ, no controller): this machine's own jitter")
    add_loop_arguments(p, SPIN, daq_group=what)
    p.add_argument("--duration", type=duration_s, default=None,
                   help="seconds: of the timing measurement (default 10) or of each sweep run (default 40)")
    p.add_argument("--spreads", default=DEFAULT_SPREADS, help=f"sweep: spreads in us (default {DEFAULT_SPREADS})")
    p.add_argument("--case", type=int, choices=(1, 2), default=1, help="sweep: experiment case (default 1)")
    p.add_argument("--dist", choices=("uniform", "gaussian"), default="uniform",
                   help="sweep: U[0, spread] or |N(0, spread)| (default uniform)")
    p.add_argument("--jitter", choices=("both", "sample", "delay"), default="both",
                   help="sweep: perturb the sampling instant, the actuation delay or both (default both)")
    p.add_argument("--jitter-seed", type=seed, default=0, help="sweep: seed of the injected delays (default 0)")
    p.add_argument("--dt", type=dt_s, default=1e-3, help="sweep: control period, s (default 0.001)")
    p.add_argument("--force", action="store_true",
                   help="replace an earlier measurement's outputs in --out (a sweep, being reproducible, "
                        "always replaces them)")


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
    if url is None:
        s = _Baseline(rate, duration, wait, overrun, margin)
    else:
        s = Session(url, law=control.PROPOSED, case=1, rate=rate, wait=wait, overrun=overrun, margin=margin,
                    rig=rig, seed=seed, duration=duration, estimator=estimator,
                    prefetch=prefetch)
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
    }
    return out, s


class _Idle:
    def step(self, t):
        pass


class _Baseline:
    """The executive with an empty body: the timing of this machine and of the loop alone."""

    def __init__(self, rate, duration, wait, overrun, margin):
        from firmware_py.executive import Executive, TimingStats
        self.dt = 1.0 / rate
        self.n = max(1, int(round(duration / self.dt)))
        self.exe = Executive(_Idle(), self.dt, wait=wait, overrun=overrun, margin=margin, stats=TimingStats(self.dt))
        self.error = None
        self.interrupted = False
        self.rt_setup = {}

    def run(self, rt=True, priority=80, cpu=-1):
        from firmware_py.executive import realtime_setup
        self.rt_setup = realtime_setup(priority=priority, cpu=cpu) if rt else {
            "skipped": {"granted": False, "detail": "--no-rt"}}
        try:
            self.exe.run(self.n)
        except KeyboardInterrupt:
            self.interrupted = True

    def timing(self):
        d = self.exe.stats.as_dict()
        d.update(rate_hz=1.0 / self.dt, wait=self.exe.wait, overrun=self.exe.overrun,
                 spin_margin_us=self.exe.margin * 1e6, rt_setup=self.rt_setup,
                 interrupted=self.interrupted)
        return d


def plot_histograms(path, session, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    st = session.exe.stats
    fig, axes = plt.subplots(3, 1, figsize=(8, 8))
    for ax, (name, h) in zip(axes, (("period error (start - deadline)", st.period_error),
                                    ("compute time (body minus DAQ I/O)", st.compute),
                                    ("DAQ I/O time (read + write)", st.io))):
        if h.n == 0:
            continue
        edges, counts = h.edges_counts()
        edges = np.asarray(edges) * 1e6
        counts = np.asarray(counts)
        nz = np.nonzero(counts)[0]
        hi = edges[nz[-1]] + h.width * 1e6 if nz.size else edges[-1]
        # Re-bin to about 200 bars across the occupied range, so the plot stays readable.
        step = max(1, int(math.ceil((nz[-1] + 1 if nz.size else len(counts)) / 200)))
        m = (len(counts) // step) * step
        c2 = counts[:m].reshape(-1, step).sum(axis=1)
        e2 = edges[:m:step]
        ax.bar(e2, np.where(c2 > 0, c2, np.nan), width=step * h.width * 1e6, align="edge", color="tab:blue")
        over = h.counts[h.nbins + 1]
        ax.set_yscale("log")
        ax.set_xlim(0, max(hi, 1.0))
        ax.set_xlabel("us")
        ax.set_ylabel("periods")
        p99 = h.percentile(0.99) * 1e6
        ax.set_title(f"{name}: p50 {h.percentile(0.5) * 1e6:.2f}, p99 {p99:.2f}, max {h.max * 1e6:.1f} us"
                     + (f", {over} beyond {h.nbins * h.width * 1e6:.0f} us" if over else ""), fontsize=9)
        ax.axvline(p99, color="tab:red", ls="--", lw=1)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    from tools.experiment import run_experiment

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


def plot_sweep(path, result):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    colours = {"proposed": "tab:red", "nftsmc1": "tab:blue", "nftsmc2": "tab:green"}
    labels = {"proposed": "Proposed", "nftsmc1": "NFTSMC1 (47)", "nftsmc2": "NFTSMC2 (48)"}
    x = np.asarray(result["spreads_us"])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for law, r in result["controllers"].items():
        rms = np.asarray(r["stage2_rms_m"], dtype=float) * 1e3
        ax[0].plot(x, rms, "o-", color=colours.get(law), label=labels.get(law, law))
        ax[0].plot(x, np.full_like(x, 2 * rms[0]), ":", color=colours.get(law), lw=0.8)
        ax[1].plot(x, r["chattering_v_per_s"], "o-", color=colours.get(law), label=labels.get(law, law))
    ax[0].set_yscale("log")
    ax[0].set_ylabel("stage-2 RMS error [mm]  (dotted: 2x spread-0 value)")
    ax[1].set_ylabel("chattering [V/s]")
    what = {"both": "sampling instant and actuation delay", "sample": "sampling instant",
            "delay": "actuation delay"}[result["jitter"]]
    for a in ax:
        a.set_xlabel("injected jitter spread [us]")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f"Case {result['case']} experiment under injected timing jitter of the {what} "
                 f"({result['dist']}; dt = {result['dt_s'] * 1e3:g} ms, {result['duration_s']:g} s per run)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -------------------------------------------------------------------------------------------- main

def check_args(args):
    """Everything jitter can refuse before it starts (exit status 2); prepares --out."""
    if args.sweep:
        parse_spreads(args.spreads)
        duration = 40.0 if args.duration is None else args.duration
        if windows(args.case, duration)["stage2"] is None:
            raise UsageError(f"--duration {duration:g}: a sweep scores stage 2, which starts "
                             f"{SETTLE_S:g} s after the disturbance onset at {onset(args.case):g} s; give a longer "
                             "--duration (default 40)")
    # A sweep is a lockstep simulation, the same every time: its old outputs go. A measurement is not.
    prepare_out_dir(args.out, force=args.force, replace=REMOVE if args.sweep else REFUSE, who="maglev jitter")


def main(args):
    check_args(args)
    out = Path(args.out)
    if args.sweep:
        spreads = parse_spreads(args.spreads)
        duration = 40.0 if args.duration is None else args.duration
        if max(spreads) * 1e-6 >= args.dt and args.jitter != "delay":
            print(f"maglev jitter: sampling-instant delays beyond the period ({args.dt * 1e6:g} us) are clipped "
                  "to 0.999 dt; actuation delays may span periods (up to 100)", file=sys.stderr)
        rig = load_rig(args.rig)

        def progress(spread, m):
            parts = ", ".join(f"{law} {c['rms_error_m']['stage2'] * 1e6:.2f} um"
                              for law, c in m["controllers"].items())
            print(f"  spread {spread:g} us: stage-2 RMS {parts}", flush=True)
        print(f"maglev jitter --sweep: case {args.case}, spreads {', '.join(f'{s:g}' for s in spreads)} us "
              f"({args.dist}, {args.jitter})", flush=True)
        result = sweep(spreads, case=args.case, dist=args.dist, which=args.jitter, duration=duration, dt=args.dt,
                       seed=args.seed, jitter_seed=args.jitter_seed, rig=rig, progress=progress,
                       estimators=parse_estimator_option(args.estimator, control.LAWS) if args.estimator else None)
        atomic_write_text(out / "sweep.json", json.dumps(result, indent=2) + "\n")
        plot_sweep(out / "sweep.png", result)
        for law, r in result["controllers"].items():
            d = r["stage2_rms_doubling_spread_us"]
            print(f"{law}: stage-2 RMS doubles at a spread of {d:.0f} us" if d is not None else
                  f"{law}: stage-2 RMS does not double within the swept range (0..{spreads[-1]:g} us)")
        print(f"wrote {out / 'sweep.json'} and {out / 'sweep.png'}")
        return 0

    if args.baseline:
        args.daq = "none (baseline: empty loop body)"
    check_loop_args(args)
    duration = 10.0 if args.duration is None else args.duration
    rig = load_rig(args.rig)
    print(f"maglev jitter: {args.daq} at {args.rate:g} Hz for {duration:g} s ({args.wait})", file=sys.stderr,
          flush=True)
    result, s = measure(None if args.baseline else args.daq, rate=args.rate, duration=duration, wait=args.wait, overrun=args.overrun,
                        margin=args.spin_margin_us * 1e-6, rig=rig, seed=args.seed, rt=not args.no_rt,
                        priority=args.priority, cpu=args.cpu, estimator=estimator_arg(args.estimator, control.PROPOSED),
                        prefetch=args.prefetch_us * 1e-6)
    atomic_write_text(out / "jitter.json", json.dumps(result, indent=2) + "\n")
    plot_histograms(out / "jitter_hist.png", s,
                    f"{args.daq} at {args.rate:g} Hz, {args.wait}, {result['samples']} periods, "
                    f"{result['deadline_misses']} deadline misses")
    pe = result["period_error_us"]
    cu = result["compute_us"]
    print(f"period error p50 {pe['p50']:.2f} p99 {pe['p99']:.2f} p99.9 {pe['p999']:.2f} max {pe['max']:.1f} us; "
          f"compute p99 {cu['p99']:.2f} us; misses {result['deadline_misses']}; CPU {result['cpu_fraction']:.0%}"
          + (f"; other processes kept {result['machine_load']['others_busy_cpus']:.2f} of "
             f"{result['machine_load']['cpus']} CPUs busy" if result["machine_load"] else ""))
    if s.error is not None:
        raise RuntimeError(f"the loop stopped after {result['samples']} periods: {s.error}") from s.error
    if s.interrupted:
        print("maglev jitter: interrupted; coil set to 0 V, partial results written", file=sys.stderr)
        return 130
    print(f"wrote {out / 'jitter.json'} and {out / 'jitter_hist.png'}")
    return 0
