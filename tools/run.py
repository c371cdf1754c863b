"""``maglev run``: one controller in real time against any DAQ URL, on the fixed-rate executive.

    maglev run --daq sim://maglev --duration 10 --out out/run
    maglev run --daq comedi:/dev/comedi0 --rig feedback-33-942 --wait spin --out out/rig   # until Ctrl-C

The loop body is firmware_py.period.ControlPeriod, the object the lockstep experiment runs, here on
absolute deadlines (firmware_py.executive). The outputs in --out are those of ``maglev experiment``
for one controller (``<law>.csv``, ``metrics.json``, the figures, written by tools.experiment's
functions) plus ``timing.json`` (period error, compute and I/O time percentiles, deadline misses,
real-time set-up granted/refused, CPU share). A progress line (time, tracking error, voltage,
misses) goes to stderr a few times per second, from the executive's slack (outside the timed part).

Ctrl-C (or SIGTERM) stops the loop at the next period boundary: coil to 0 V, log flushed, outputs
written, one line on stderr, exit status 130. A safety trip (measured h outside the rig's window)
or a DAQ error also writes the outputs recorded so far, then fails with one line (exit 1).

On a DAQ without a truth channel (a real card) the logs' h_true column is NaN, and the metrics and
figures use the measured position instead (metrics.json says so in "error_source").

Against a lockstep emulator (sim://, ``hil serve`` in lockstep mode) the plant advances one period
per write whatever the wall clock does; a skipped slot then only shifts the reference time.
"""
from __future__ import annotations

import json
import math
import signal
import sys
from array import array
from pathlib import Path

import numpy as np

import drivers
from firmware_py import control
from firmware_py.differentiator import make_estimator, spec_of
from firmware_py.executive import CATCHUP, SKIP, SLEEP, SPIN, Executive, TimingStats, realtime_setup
from firmware_py.params import TABLE2, MaglevModel, make_maglev_controller
from firmware_py.period import NCOL, ControlPeriod, LogRing, SafetyTrip, stuck_periods
from firmware_py.reference import Reference
from tools.cli import UsageError
from tools.estimators import DEFAULT_ESTIMATORS, parse_estimator_option
from tools.metrics import compute_metrics
from tools.rigfile import load_rig

DRAIN_EVERY = 100          # slots between two log drains in the slack (about 50 us of work)

RING_SECONDS = 10.0        # log ring capacity when the run has no fixed duration


def add_loop_arguments(p, wait_default):
    """Options shared by ``maglev run`` and ``maglev jitter``."""
    p.add_argument("--daq", help="DAQ URL, e.g. sim://maglev, hil-serial:/dev/pts/5, comedi:/dev/comedi0")
    p.add_argument("--rate", type=float, default=1000.0, help="loop rate, Hz (default 1000)")
    p.add_argument("--wait", choices=(SLEEP, SPIN), default=wait_default,
                   help=f"sleep: sleep to each deadline (little CPU, wake-up latency); spin: sleep to "
                        f"deadline - margin, then busy-wait (about margin/period of a core). Default {wait_default}")
    p.add_argument("--spin-margin-us", type=float, default=200.0, metavar="US",
                   help="spin: how long before the deadline the sleep ends (default 200)")
    p.add_argument("--overrun", choices=(SKIP, CATCHUP), default=SKIP,
                   help="skip (default): drop slots already a period late, keep the grid; catchup: run them back to back")
    p.add_argument("--rig", help="rig TOML file or bundled rig name (tools/rigs/)")
    p.add_argument("--estimator", metavar="SPEC",
                   help="velocity estimator (svf:HZ, fo:MS ms, levant:L); default the controller's own, chosen "
                        "by `maglev estimators scan`")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed of an emulated rig (sim://; default 0)")
    p.add_argument("--priority", type=int, default=80, help="SCHED_FIFO priority to ask for (default 80)")
    p.add_argument("--cpu", type=int, default=-1, help="CPU to pin the loop to (default -1: the last allowed one)")
    p.add_argument("--no-rt", action="store_true", help="skip the real-time set-up (SCHED_FIFO, mlockall, ...)")
    p.add_argument("--out", required=True, help="output folder")


def add_arguments(p):
    add_loop_arguments(p, SLEEP)
    p.add_argument("--controller", default=control.PROPOSED, choices=control.LAWS, help="default proposed")
    p.add_argument("--case", type=int, choices=(1, 2), default=1, help="reference (43) or (45); sim:// also its disturbance")
    p.add_argument("--duration", type=float, help="seconds to run (default: until Ctrl-C)")
    p.add_argument("--gains", help="TOML file with [proposed] / [nftsmc1] / [nftsmc2] tables overriding Table 2")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--force", action="store_true", help="replace the outputs an earlier run left in --out")


def estimator_arg(text, law):
    """--estimator of one controller's loop: its spec, or None for the controller's own."""
    return None if text is None else parse_estimator_option(text, (law,))[law]


def check_loop_args(args):
    if args.daq is None:
        raise UsageError("--daq URL is required")
    if not (math.isfinite(args.rate) and 0.0 < args.rate <= 100e3):
        raise UsageError(f"--rate {args.rate}: must be a rate in Hz, 0 < rate <= 100000")
    margin = args.spin_margin_us * 1e-6
    if not (math.isfinite(margin) and 0.0 <= margin < 1.0 / args.rate):
        raise UsageError(f"--spin-margin-us {args.spin_margin_us}: must be >= 0 and below the period "
                         f"({1e6 / args.rate:g} us)")
    if getattr(args, "duration", None) is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration {args.duration}: must be a positive number of seconds")


class Session:
    """A real-time loop of one controller on one DAQ: set up, run (until done or stopped), results."""

    def __init__(self, daq_url, law=control.PROPOSED, case=1, rate=1000.0, wait=SLEEP, overrun=SKIP,
                 margin=200e-6, rig=None, seed=0, duration=None, gains=None, keep_log=True, progress=None,
                 estimator=None):
        self.url = daq_url
        self.seed = seed
        self.law = law
        self.case = case
        self.dt = 1.0 / rate
        self.rig = rig if rig is not None else load_rig(None)
        self.n = None if duration is None else max(1, int(round(duration / self.dt)))
        self.keep_log = keep_log
        self.progress = progress
        self.store = array("d")         # drained log rows, host side
        model = MaglevModel(u_max=self.rig.safety.u_max_v)
        self.ctrl = make_maglev_controller(law, self.dt, gains=gains, model=model)
        # case/seed/dt only where the backend takes them (an emulator), never to a real card.
        wanted = {"case": case, "seed": seed, "dt": self.dt}
        accepted = drivers.accepted_options(daq_url)
        kwargs = {k: v for k, v in wanted.items() if k in accepted}
        self.daq = drivers.open_daq(daq_url, rig=self.rig, **kwargs)
        try:
            self.has_truth = self.daq.truth() is not None
            if keep_log:
                cap = self.n if self.n is not None else int(RING_SECONDS / self.dt)
            else:
                cap = 1024   # the body logs as in the experiment; the rows are not kept
            self.log = LogRing(cap)
            rm = self.rig.daq
            diff = make_estimator(estimator or DEFAULT_ESTIMATORS[law], self.dt)
            self.estimator = spec_of(diff)
            self.period = ControlPeriod(self.daq, self.ctrl, Reference(case), diff,
                                        self.rig.calibration, rm.ai_channel, rm.ao_channel, log=self.log,
                                        truth=self.has_truth,
                                        h_window=(self.rig.safety.h_min_m, self.rig.safety.h_max_m),
                                        stuck_periods=stuck_periods(self.dt))
            slack = self._slack if (keep_log or progress is not None) else None
            self.exe = Executive(self.period, self.dt, wait=wait, overrun=overrun, margin=margin,
                                 stats=TimingStats(self.dt), slack=slack, slack_guard=300e-6)
        except BaseException:
            self.daq.close()
            raise
        self.rt_setup = {}
        self.error = None
        self.interrupted = False

    def _sink(self, row):
        self.store.frombytes(row.cast("B"))

    def _slack(self, k):
        if self.keep_log and k % DRAIN_EVERY == 0:
            self.log.drain(self._sink)
        if self.progress is not None:
            self.progress.maybe(k, self)

    def run(self, rt=True, priority=80, cpu=-1):
        """Run the loop; Ctrl-C/SIGTERM stop it cleanly. The coil is at 0 V and the DAQ closed after."""
        if rt:
            self.rt_setup = realtime_setup(priority=priority, cpu=cpu)
        else:
            self.rt_setup = {"skipped": {"granted": False, "detail": "--no-rt"}}
        old = {}

        def stop(signum, frame):
            self.interrupted = True
            self.exe.request_stop()
            signal.signal(signum, old[signum])   # a second Ctrl-C interrupts at once
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                old[sig] = signal.signal(sig, stop)
            except ValueError:  # not the main thread: Ctrl-C arrives as KeyboardInterrupt
                pass
        try:
            self.exe.run(self.n)
        except (SafetyTrip, drivers.DaqError, ValueError, OSError, RuntimeError) as exc:
            self.error = exc
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)
            # Coil to 0 V, then close (which drives 0 V again); a dead link must not stop the flush.
            for action in (lambda: self.daq.closed or self.daq.write_ao(self.rig.daq.ao_channel, 0.0),
                           self.daq.close):
                try:
                    action()
                except (drivers.DaqError, OSError) as exc:
                    if self.error is None:
                        self.error = exc
            if self.keep_log:
                self.log.drain(self._sink)
            if self.progress is not None:
                self.progress.done(self)
        return self

    def link_counts(self):
        """What a link DAQ counted of lateness and faults (empty for sim:// and comedi:)."""
        st = self.daq.stats
        keys = ("late_samples", "held_uses", "timeouts", "stale_samples", "watchdog_flags", "crc_errors",
                "seq_gaps", "link_errors")
        return {k: st[k] for k in keys if k in st}

    def events(self):
        """The rig's reported faults and this run's abort, each with its time on the run's grid (s)."""
        t0 = self.exe.t0 if self.exe.t0 is not None else 0.0
        out = [{"t_s": e["at"] - t0, "event": e["event"], "detail": e["detail"]}
               for e in getattr(self.daq, "events", ())]
        if self.error is not None:
            rows = self.log.written
            out.append({"t_s": rows * self.dt, "event": "abort", "detail": str(self.error)})
        return out

    def log_array(self):
        a = np.frombuffer(self.store, dtype=np.float64).reshape(-1, NCOL).copy()
        return a

    def timing(self):
        d = self.exe.stats.as_dict()
        d.update(rate_hz=1.0 / self.dt, wait=self.exe.wait, overrun=self.exe.overrun,
                 spin_margin_us=self.exe.margin * 1e6, daq=self.url, controller=self.law,
                 rt_setup=self.rt_setup, log_rows_lost=self.log.lost, interrupted=self.interrupted,
                 link=self.link_counts(), events=self.events())
        return d


class Progress:
    """The live line on stderr: refreshed in place on a terminal, one line a second otherwise."""

    def __init__(self, stream=None, hz=4.0):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.every_s = 1.0 / hz if self.tty else 1.0
        self.next_t = 0.0

    def line(self, s):
        log = s.log
        if log.written == 0:
            return None
        o = ((log.written - 1) % log.capacity) * NCOL
        d = log.data
        t, h_true, h_meas, h_ref, u = d[o], d[o + 1], d[o + 2], d[o + 3], d[o + 4]
        h = h_true if h_true == h_true else h_meas
        return "t %8.2f s  e %+8.3f mm  u %5.2f V  misses %d" % (t, (h - h_ref) * 1e3, u, s.exe.stats.misses)

    def maybe(self, k, s):
        t = k * s.dt
        if t < self.next_t:
            return
        self.next_t = t + self.every_s
        text = self.line(s)
        if text is not None:
            self.stream.write(("\r" + text) if self.tty else (text + "\n"))
            self.stream.flush()

    def done(self, s):
        text = self.line(s)
        if text is not None and self.tty:
            self.stream.write("\r" + text + "\n")
            self.stream.flush()


def write_run_outputs(out, session, case, figures=True, gains=None):
    """<law>.csv, metrics.json and the figures (tools.experiment's writers), plus timing.json."""
    from tools import experiment

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    law = session.law
    log = session.log_array()
    timing = session.timing()
    (out / "timing.json").write_text(json.dumps(timing, indent=2) + "\n")
    if len(log) < 2:
        experiment.write_csv(out / f"{law}.csv", log)
        return None
    scored = log
    if not session.has_truth:
        scored = log.copy()
        scored[:, 1] = scored[:, 2]
    duration = float(log[-1, 0]) + session.dt   # the grid's span: skipped slots are time too
    law_gains = (gains or TABLE2)[law]
    controllers = {law: compute_metrics(law, scored, case, session.dt, session.rig.safety.u_max_v, law_gains)}
    controllers[law]["estimator"] = session.estimator
    metrics = experiment.metrics_document(case, session.dt, duration, session.url, controllers, realtime=True,
                                          error_source="truth" if session.has_truth else "measured",
                                          events=timing["events"],
                                          provenance=experiment.provenance(session.rig, {law: law_gains}, session.seed,
                                                                           {law: session.estimator}))
    experiment.write_outputs(out, {law: scored}, metrics, case, figures=figures)
    return metrics


def main(args):
    check_loop_args(args)
    from tools.experiment import load_gains
    gains = load_gains(args.gains)
    rig = load_rig(args.rig)
    s = Session(args.daq, law=args.controller, case=args.case, rate=args.rate, wait=args.wait,
                overrun=args.overrun, margin=args.spin_margin_us * 1e-6, rig=rig, seed=args.seed,
                duration=args.duration, gains=gains[args.controller], keep_log=True, progress=Progress())
    until = f"for {args.duration:g} s" if args.duration else "until Ctrl-C"
    print(f"maglev run: {args.controller} on {args.daq} at {args.rate:g} Hz ({args.wait}, {args.overrun}) {until}",
          file=sys.stderr, flush=True)
    s.run(rt=not args.no_rt, priority=args.priority, cpu=args.cpu)
    metrics = write_run_outputs(args.out, s, args.case, figures=not args.no_figures, gains=gains)
    from tools.experiment import stage2_note
    note = metrics and stage2_note(metrics)
    if note:
        print(f"maglev run: {note}", file=sys.stderr)
    st = s.exe.stats
    rows = len(s.store) // NCOL
    if s.error is not None:
        raise RuntimeError(f"stopped after {rows} periods, outputs written to {args.out}: {s.error}") from s.error
    if s.interrupted:
        print(f"maglev run: interrupted at t = {rows * s.dt:.3f} s; coil set to 0 V, {rows} periods "
              f"({st.misses} deadline misses) written to {args.out}", file=sys.stderr)
        return 130
    print(f"maglev run: {rows} periods, {st.misses} deadline misses; wrote {args.out}", file=sys.stderr)
    return 0
