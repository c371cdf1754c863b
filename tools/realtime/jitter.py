"""``maglev jitter``: how regular the control loop is on this machine, and how much timing jitter
each controller tolerates.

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

import json
import math
import sys
from pathlib import Path

from maglev.firmware import control
from maglev.firmware.executive import SPIN
from maglev.errors import UsageError
from maglev.options import dt_s, duration_s, seed
from maglev.experiment.estimators import parse_estimator_option
from maglev.experiment.metrics import SETTLE_S, onset, windows
from maglev.outputs.files import REFUSE, REMOVE, atomic_write_text, chosen_formats, format_option, prepare_out_dir
from maglev.outputs.progress import LoopBar, bar
from maglev.realtime.session import Session, add_loop_arguments, check_loop_args, estimator_arg, histogram_doc
from maglev.config.rigfile import load_rig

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
    p.add_argument("--format", type=format_option(mat=False), metavar="FMT[,FMT]",
                   help="figure formats: png, svg, pdf, comma-separated (default png)")
    p.add_argument("--no-figures", action="store_true", help="write the JSON only")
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


# -------------------------------------------------------------------------------------------- main

def check_args(args):
    """Everything jitter can refuse before it starts (exit status 2); prepares --out. Returns the
    figure formats."""
    figures, _ = chosen_formats(args.format, args.no_figures)
    if args.sweep:
        parse_spreads(args.spreads)
        duration = 40.0 if args.duration is None else args.duration
        if windows(args.case, duration)["stage2"] is None:
            raise UsageError(f"--duration {duration:g}: a sweep scores stage 2, which starts "
                             f"{SETTLE_S:g} s after the disturbance onset at {onset(args.case):g} s; give a longer "
                             "--duration (default 40)")
    # A sweep is a lockstep simulation, the same every time: its old outputs go. A measurement is not.
    prepare_out_dir(args.out, force=args.force, replace=REMOVE if args.sweep else REFUSE, who="maglev jitter")
    return figures


def _wrote(out, names):
    paths = [str(out / n) for n in names]
    return "wrote " + (", ".join(paths[:-1]) + " and " if len(paths) > 1 else "") + paths[-1]


def main(args):
    figure_formats = check_args(args)
    out = Path(args.out)
    if args.sweep:
        spreads = parse_spreads(args.spreads)
        duration = 40.0 if args.duration is None else args.duration
        if max(spreads) * 1e-6 >= args.dt and args.jitter != "delay":
            print(f"maglev jitter: sampling-instant delays beyond the period ({args.dt * 1e6:g} us) are clipped "
                  "to 0.999 dt; actuation delays may span periods (up to 100)", file=sys.stderr)
        rig = load_rig(args.rig)
        print(f"maglev jitter --sweep: case {args.case}, spreads {', '.join(f'{s:g}' for s in spreads)} us "
              f"({args.dist}, {args.jitter})", flush=True)
        with bar(len(spreads), "sweep", "spread") as spread_bar:
            def progress(spread, m):
                parts = ", ".join(f"{law} {c['rms_error_m']['stage2'] * 1e6:.2f} um"
                                  for law, c in m["controllers"].items())
                # through the bar, which clears itself from the terminal for the line
                spread_bar.write(f"  spread {spread:g} us: stage-2 RMS {parts}", file=sys.stdout)
                spread_bar.update()
            result = sweep(spreads, case=args.case, dist=args.dist, which=args.jitter, duration=duration, dt=args.dt,
                           seed=args.seed, jitter_seed=args.jitter_seed, rig=rig, progress=progress,
                           estimators=parse_estimator_option(args.estimator, control.LAWS) if args.estimator else None)
        atomic_write_text(out / "sweep.json", json.dumps(result, indent=2) + "\n")
        written = ["sweep.json"]
        if figure_formats:
            from maglev.outputs.figures import plot_sweep
            written += [Path(f).name for f in plot_sweep(out, result, figure_formats)]
        for law, r in result["controllers"].items():
            d = r["stage2_rms_doubling_spread_us"]
            print(f"{law}: stage-2 RMS doubles at a spread of {d:.0f} us" if d is not None else
                  f"{law}: stage-2 RMS does not double within the swept range (0..{spreads[-1]:g} us)")
        print(_wrote(out, written))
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
    written = ["jitter.json"]
    if figure_formats:
        from maglev.outputs.figures import plot_jitter
        written += [Path(f).name for f in plot_jitter(out, result, figure_formats)]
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
    print(_wrote(out, written))
    return 0
