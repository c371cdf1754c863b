"""The real-time session of ``maglev run`` (its command is maglev.cli.run): one controller in real
time against any DAQ URL, on the fixed-rate executive.

    maglev run --daq sim://maglev --duration 10 --out out/run
    maglev run --daq comedi:/dev/comedi0 --rig feedback-33-942 --wait spin --out out/rig   # until Ctrl-C

The loop body is maglev.firmware.period.ControlPeriod, the object the lockstep experiment runs, here on
absolute deadlines (maglev.firmware.executive). The outputs in --out are those of ``maglev experiment``
for one controller (``<law>.csv``, ``metrics.json``, the figures in each --format, ``run.mat`` with
--format mat, read from the CSV after the run) plus ``timing.json`` (period error,
compute and I/O time percentiles, deadline misses, the link's late samples, the rig's events,
real-time set-up granted/refused, CPU share). A progress line (time, tracking error, voltage,
misses) goes to stderr a few times per second, from the executive's slack (outside the timed part).

The log streams to ``<law>.csv`` during the run (maglev.realtime.logstream: a writer process drains the
period's ring, flushed every 0.1 s, fsync'd every second), so a kill -9 loses at most the last
moment and memory does not grow with the run's length. The metrics are computed from that file,
in chunks, after the run; metrics.json is written last, whole (a temporary name, then a rename).
The output folder is checked before the DAQ is opened, and an earlier run's outputs in it are
refused unless --force: a rig run is not reproducible, so nothing of one is replaced by accident.

Ctrl-C (or SIGTERM) stops the loop at the next period boundary: coil to 0 V, log flushed, outputs
written, one line on stderr, exit status 130. A safety trip (measured h outside the rig's window, a
stuck sensor), a fault the rig reports (its watchdog, a frozen sensor), a DAQ error or a log that
could not be written (a full disk) also writes the outputs recorded so far, then fails with one
line (exit 1).

``--scope`` opens the live scope (maglev.scope) beside the run, ``--tap`` publishes its stream without
a window (for PlotJuggler): a process of their own reads the log's shared ring, so the period does
no more than store its period error in a slot beside it.

On a DAQ without a truth channel (a real card) the logs' h_true column is NaN, and the metrics and
figures use the measured position instead (metrics.json says so in "error_source").

Against a lockstep emulator (sim://, ``hil serve`` in lockstep mode) the plant advances one period
per write whatever the wall clock does; a skipped slot then only shifts the reference time.
"""
from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

from maglev import drivers
from maglev.firmware import control
from maglev.firmware.differentiator import make_estimator, spec_of
from maglev.firmware.executive import SKIP, SLEEP, Executive, TimingStats
from maglev.realtime.rtsetup import realtime_setup
from maglev.firmware.params import TABLE2, MaglevModel, make_maglev_controller
from maglev.firmware.period import NCOL, ControlPeriod, LogRing, SafetyTrip, stuck_periods
from maglev.firmware.reference import Reference
from maglev.scope.tap import Tap
from maglev.experiment.estimators import DEFAULT_ESTIMATORS
from maglev.realtime.logstream import LogStream
from maglev.experiment.metrics import metrics_from_csv, read_csv_decimated
from maglev.outputs.files import atomic_write_text
from maglev.config.rigfile import load_rig

POLL_EVERY = 100           # slots between two looks at the log writer's health, in the slack
RING_SECONDS = 10.0        # the streamed log's ring: how far the writer may fall behind
FIGURE_ROWS = 400_000      # rows drawn at most; a longer run's figures take every k-th row


class Session:
    """A real-time loop of one controller on one DAQ: set up, run (until done or stopped), results."""

    def __init__(self, daq_url, law=control.PROPOSED, case=1, rate=1000.0, wait=SLEEP, overrun=SKIP,
                 margin=200e-6, rig=None, seed=0, duration=None, gains=None, log_path=None, progress=None,
                 estimator=None, prefetch=500e-6, tap=None):
        """``log_path``: stream the log there (maglev.realtime.logstream); None keeps only a short ring (jitter).
        ``tap``: a maglev.scope.stream.Target to publish the live stream to (needs ``log_path``)."""
        self.url = daq_url
        self.seed = seed
        self.law = law
        self.case = case
        self.dt = 1.0 / rate
        self.rig = rig if rig is not None else load_rig(None)
        self.n = None if duration is None else max(1, int(round(duration / self.dt)))
        self.progress = progress
        self.stream = None
        self.log_stats = None
        self.tap = None
        model = MaglevModel(u_max=self.rig.safety.u_max_v)
        self.ctrl = make_maglev_controller(law, self.dt, gains=gains, model=model)
        # case/seed/dt only where the backend takes them (an emulator), never to a real card.
        wanted = {"case": case, "seed": seed, "dt": self.dt}
        accepted = drivers.accepted_options(daq_url)
        kwargs = {k: v for k, v in wanted.items() if k in accepted}
        self.daq = drivers.open_daq(daq_url, rig=self.rig, **kwargs)
        try:
            self.has_truth = self.daq.truth() is not None
            if log_path is not None:
                self.stream = LogStream(log_path, int(RING_SECONDS / self.dt))
                self.log = self.stream.ring
            else:
                self.log = LogRing(1024)   # the body logs as in the experiment; the rows are not kept
            rm = self.rig.daq
            diff = make_estimator(estimator or DEFAULT_ESTIMATORS[law], self.dt)
            self.estimator = spec_of(diff)
            self.period = ControlPeriod(self.daq, self.ctrl, Reference(case), diff,
                                        self.rig.calibration, rm.ai_channel, rm.ao_channel, log=self.log,
                                        truth=self.has_truth,
                                        h_window=(self.rig.safety.h_min_m, self.rig.safety.h_max_m),
                                        stuck_periods=stuck_periods(self.dt))
            slack = self._slack if (self.stream is not None or progress is not None) else None
            # Only a realtime link gains from starting the conversion early: on sim:// and a card it is
            # instantaneous, and the read stays at the deadline.
            self.prefetch = prefetch if getattr(self.daq, "realtime", False) else 0.0
            self.exe = Executive(self.period, self.dt, wait=wait, overrun=overrun, margin=margin,
                                 stats=TimingStats(self.dt), slack=slack, slack_guard=300e-6,
                                 prefetch_lead=self.prefetch,
                                 errors=self.stream.period_errors if tap is not None else None)
            if tap is not None:
                self.tap = Tap(self.stream, self.dt, tap)
        except BaseException:
            if self.tap is not None:
                self.tap.stop()
            if self.stream is not None:
                self.stream.close()
            self.daq.close()
            raise
        self.rt_setup = {}
        self.error = None
        self.interrupted = False

    def _slack(self, k):
        if self.stream is not None and k % POLL_EVERY == 0 and self.error is None:
            err = self.stream.poll()
            if err is not None:     # a full disk: stop, 0 V, keep what was written
                self.error = OSError(err)
                self.exe.request_stop()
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
            if self.tap is not None:
                self.tap.stop()
            if self.stream is not None:
                self.log_stats = self.stream.close()
                if self.log_stats["error"] and self.error is None:
                    self.error = OSError(self.log_stats["error"])
            if self.progress is not None:
                self.progress.done(self)
        return self

    @property
    def last_t(self):
        """Grid time of the last period logged (0.0 before any)."""
        log = self.log
        if log.written == 0:
            return 0.0
        return log.data[((log.written - 1) % log.capacity) * NCOL]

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
            out.append({"t_s": self.last_t, "event": "abort", "detail": str(self.error)})
        return out

    def timing(self):
        d = self.exe.stats.as_dict()
        d.update(rate_hz=1.0 / self.dt, wait=self.exe.wait, overrun=self.exe.overrun,
                 spin_margin_us=self.exe.margin * 1e6, daq=self.url, controller=self.law,
                 rt_setup=self.rt_setup, interrupted=self.interrupted, link=self.link_counts(),
                 events=self.events(), estimator=self.estimator, prefetch_us=self.prefetch * 1e6)
        if self.log_stats is not None:
            d.update(log_rows_written=self.log_stats["rows_written"], log_rows_lost=self.log_stats["rows_lost"])
        if self.tap is not None:
            d["tap"] = self.tap.counts
        # The I/O time's histogram itself, where a link's lateness shows its shape.
        d["io_histogram_us"] = histogram_doc(self.exe.stats.io)
        return d


def histogram_doc(h):
    """A maglev.firmware.executive.Histogram of seconds as JSON, in us: bin width, the non-empty bins as
    [lower edge, count], and the count beyond the last bin."""
    edges, counts = h.edges_counts()
    return {"bin_us": h.width * 1e6, "over_us": (h.lo + h.nbins * h.width) * 1e6, "over": h.counts[h.nbins + 1],
            "bins": [[round(e * 1e6, 3), c] for e, c in zip(edges, counts) if c]}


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


def write_run_outputs(out, session, case, figures=True, gains=None, fmt="png", mat=False):
    """timing.json, metrics.json (from the streamed CSV, in chunks), run.mat (``mat``) and the figures
    in each ``fmt``; the CSV is already on disk. metrics.json goes last: a log too long for a MAT
    file is an OSError after it."""
    from maglev.experiment import core as experiment

    out = Path(out)
    law = session.law
    timing = session.timing()
    atomic_write_text(out / "timing.json", json.dumps(timing, indent=2) + "\n")
    rows = (session.log_stats or {}).get("rows_written") or 0
    if rows < 2:
        return None
    csv = session.stream.path
    law_gains = (gains or TABLE2)[law]
    # On a real card (no truth) the metrics score the measured position, and metrics.json says so.
    m = metrics_from_csv(csv, law, case, session.dt, session.rig.safety.u_max_v, law_gains,
                         use_measured=not session.has_truth)
    m["estimator"] = session.estimator
    duration = session.last_t + session.dt     # the grid's span: skipped slots are time too
    metrics = experiment.metrics_document(case, session.dt, duration, session.url, {law: m}, realtime=True,
                                          error_source="truth" if session.has_truth else "measured",
                                          events=timing["events"],
                                          provenance=experiment.provenance(session.rig, {law: law_gains}, session.seed,
                                                                           {law: session.estimator}),
                                          log={"rows": rows, "rows_lost": session.log_stats["rows_lost"]})
    if session.error is not None or session.interrupted:
        metrics["aborted"] = {"controller": law, "at_s": session.last_t,
                              "reason": str(session.error) if session.error is not None else "interrupted (Ctrl-C)"}
    if figures:
        from maglev.outputs.figures import plot_experiment
        log = read_csv_decimated(csv, FIGURE_ROWS)
        if not session.has_truth:
            log[:, 1] = log[:, 2]
        plot_experiment(out, {law: log}, metrics, case, fmt)
    too_long = None
    if mat:
        from maglev.outputs.matfile import MAX_BYTES
        if rows * NCOL * 8 > MAX_BYTES:
            too_long = (f"cannot write {out / 'run.mat'}: {rows} rows exceed what a MAT file's variable holds "
                        f"({MAX_BYTES >> 30} GiB); {Path(csv).name} has them all")
        else:
            import numpy as np

            from maglev.experiment.core import write_log_mat
            from maglev.experiment.metrics import read_csv_chunks
            write_log_mat(out / "run.mat", {law: np.concatenate(list(read_csv_chunks(csv)))}, metrics)
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    if too_long:
        raise OSError(too_long)
    return metrics
