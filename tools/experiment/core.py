"""The paper's two-stage maglev experiments (Section IV.B) on any lockstep DAQ: the code of
``maglev experiment`` and of maglev.run_experiment (maglev.api).

Stage 1 (t < 20 s): no external disturbance; stage 2 (t >= 20 s): eq (42) (case 1) or eq (44)
(case 2), applied by the emulated rig. Each controller runs from the same initial state (ball on the
stand, 26 mm) on a freshly opened DAQ with the same seed, through the same ControlPeriod the
real-time executive uses. Outputs, when asked for: metrics.json (docs/outputs.md), one CSV log per
controller, the figures of Figs 12-16 in each format, and experiment.mat.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from maglev import drivers
from maglev.firmware import control
from maglev.firmware.differentiator import make_estimator
from maglev.firmware.params import TABLE2, MaglevModel, make_maglev_controller
from maglev.firmware.period import LOG_COLUMNS, ControlPeriod, LogRing, stuck_periods
from maglev.firmware.reference import Reference
from maglev.errors import UsageError, refused_before_run
from maglev.outputs.files import (atomic_write_text, check_log_fits, deferred_interrupt, software_provenance,
                                  write_log_csv)
from maglev.experiment.estimators import DEFAULT_ESTIMATORS, estimators_for
from maglev.experiment.metrics import SETTLE_S, compute_metrics, onset, windows
from maglev.config.rigfile import load_rig, rig_of

ALL = control.LAWS
PAPER_DURATION = 40.0


def controllers_of(value) -> tuple:
    """The controllers ``value`` names: "all" (every law, in control.LAWS order), one law's name, or
    a sequence of names (run in that order)."""
    laws = ALL if value == "all" else (value,) if isinstance(value, str) else tuple(value)
    bad = [law for law in laws if law not in ALL]
    if bad or not laws or len(set(laws)) != len(laws):
        why = f"{bad[0]!r} is not one of" if bad else "give each at most once, from"
        raise UsageError(f"controllers {value!r}: {why} {', '.join(ALL)} (or 'all')")
    return laws


def check_size(duration, dt, controllers, mat=False, names=("--duration", "--dt")):
    """Refuse (UsageError), before anything runs, a run shorter than one period or whose logs would
    not fit in memory; ``names`` are what the caller calls the duration and the period."""
    n = int(round(duration / dt))
    if n < 1:
        raise UsageError(f"{names[0]} {duration:g} s is shorter than one period ({names[1]} {dt:g} s)")
    what = f"{names[0]} {duration:g} s at {names[1]} {dt:g} s"
    # every controller's log is kept for the figures, and the one running is copied once
    check_log_fits(n * (len(controllers) + 1), len(LOG_COLUMNS), what)
    if mat:
        from maglev.outputs.matfile import check_fits
        check_fits(n, len(LOG_COLUMNS), what)


def run_controller(law, *, case=1, daq="sim://maglev", duration=PAPER_DURATION, dt=1e-3, seed=0, rig=None,
                   gains=None, observer_form=None, daq_kwargs=None, truth=True, differentiator=None, estimator=None):
    """Run one controller in lockstep for ``duration`` s; returns the log as an (N, 10) array.
    The velocity estimator is ``differentiator`` (an object, for comparisons) or the one ``estimator``
    names (a spec, maglev.firmware.differentiator.make_estimator), by default the controller's own
    (maglev.experiment.estimators.DEFAULT_ESTIMATORS)."""
    rig = rig if rig is not None else load_rig(None)
    n = int(round(duration / dt))
    if n < 1:
        raise UsageError(f"--duration {duration} s is shorter than one period (dt = {dt} s)")
    ctrl = make_maglev_controller(law, dt, gains=gains, model=MaglevModel(u_max=rig.safety.u_max_v),
                                  observer_form=observer_form if law == control.PROPOSED else None)
    log = LogRing(n)
    # The experiment's case, seed, dt and rig go to the backends that take them (sim:// and the HIL
    # links reset the emulated rig with them); a real card takes none of them.
    wanted = dict(case=case, seed=seed, dt=dt, rig=rig)
    accepted = drivers.accepted_options(daq)
    kwargs = {k: v for k, v in wanted.items() if k in accepted}
    kwargs.update(daq_kwargs or {})
    with refused_before_run():
        dev = drivers.open_daq(daq, **kwargs)
    with dev:
        with refused_before_run():
            if getattr(dev, "realtime", False):
                raise UsageError(f"{daq}: this emulator runs in realtime mode; an experiment steps the plant in "
                                 "lockstep (serve it with --mode lockstep), or run this controller in real time "
                                 "with `maglev run --daq URL`")
            if truth and dev.truth() is None:
                raise UsageError(f"{daq}: this DAQ has no truth channel (a real card); experiments need an "
                                 "emulated rig. Use `maglev run` on real hardware")
            diff = differentiator if differentiator is not None else make_estimator(
                estimator or DEFAULT_ESTIMATORS[law], dt)
            period = ControlPeriod(dev, ctrl, Reference(case), diff,
                                   rig.calibration, dev.sensor_channel, dev.coil_channel, log=log, truth=truth,
                                   h_window=(rig.safety.h_min_m, rig.safety.h_max_m), stuck_periods=stuck_periods(dt))
        step = period.step
        try:
            for k in range(n):
                step(k * dt)
        except BaseException as exc:   # Ctrl-C included: the DAQ's with-block has set 0 V by now
            raise RunAborted(law, k * dt, _rows(log), exc) from exc
    return _rows(log)


def _rows(log):
    return np.frombuffer(log.data, dtype=np.float64).reshape(log.capacity, len(LOG_COLUMNS))[:log.written].copy()


class RunAborted(RuntimeError):
    """A run stopped early (a link died, the safety window tripped, Ctrl-C...): carries the rows logged
    so far, so that nothing measured is lost."""

    def __init__(self, law, t, log, cause):
        super().__init__(f"{law} stopped at t = {t:.3f} s: {type(cause).__name__}: {cause}")
        self.law, self.t, self.log, self.cause = law, t, log, cause
        self.result = None   # an experiment's ExperimentResult up to the stop (run() sets it)


class ExperimentResult:
    """What an experiment gives: ``metrics`` (the metrics.json object) and ``logs`` ({law: (N, 10)
    array of maglev.firmware.period.LOG_COLUMNS}); ``traces`` are the same logs by column."""

    def __init__(self, metrics, logs):
        self.metrics = metrics
        self.logs = logs

    @property
    def traces(self):
        """{law: {column: 1-D array}}, the columns of the CSV logs under their LOG_COLUMNS names."""
        return {law: dict(zip(LOG_COLUMNS, log.T)) for law, log in self.logs.items()}

    def __repr__(self):
        return f"<ExperimentResult case {self.metrics['case']}: {', '.join(self.logs)}>"


def run(case=1, controllers=ALL, *, daq="sim://maglev", duration=PAPER_DURATION, dt=1e-3, seed=0, rig=None,
        gains=None, observer_form=None, daq_kwargs=None, estimators=None, out=None, formats=("png",), mat=False,
        progress=None):
    """Run the experiment for each controller, from loaded inputs (a Rig or None, {law: gains} or None,
    {law: spec} or None); write the outputs to ``out`` if given (figures in each of ``formats``,
    experiment.mat with ``mat``) and return an ExperimentResult. ``progress(law, wall_s)`` is called as
    each controller's run ends. A run that stops early raises RunAborted (its ``result`` holds what was
    measured) once the outputs are written; Ctrl-C stays a KeyboardInterrupt."""
    rig = rig if rig is not None else load_rig(None)
    gains = dict(TABLE2) if gains is None else gains
    estimators = estimators_for(controllers, estimators, dt)
    logs, ctrl_metrics = {}, {}
    aborted = None
    for law in controllers:
        t0 = time.perf_counter()
        try:
            logs[law] = run_controller(law, case=case, daq=daq, duration=duration, dt=dt, seed=seed, rig=rig,
                                       gains=gains[law], observer_form=observer_form, daq_kwargs=daq_kwargs,
                                       estimator=estimators[law])
        except RunAborted as exc:
            aborted = exc
            logs[law] = exc.log
        if len(logs[law]):
            ctrl_metrics[law] = compute_metrics(law, logs[law], case, dt, rig.safety.u_max_v, gains[law])
            ctrl_metrics[law]["estimator"] = estimators[law]
        if aborted is not None:
            break
        if progress is not None:
            progress(law, time.perf_counter() - t0)
    metrics = metrics_document(case, dt, duration, daq, ctrl_metrics, seed=seed,
                               observer_form=observer_form or "proof",
                               provenance=provenance(rig, {law: gains[law] for law in controllers}, seed, estimators))
    if aborted is not None:
        metrics["aborted"] = {"controller": aborted.law, "at_s": aborted.t, "reason": str(aborted.cause),
                              "error": type(aborted.cause).__name__}
        metrics["events"].append({"t_s": aborted.t, "event": "abort", "controller": aborted.law,
                                  "detail": str(aborted.cause)})
    result = ExperimentResult(metrics, logs)
    if out is not None:
        with deferred_interrupt(who="maglev experiment"):
            write_outputs(out, logs, metrics, case, figures=bool(formats) and aborted is None, fmt=formats, mat=mat)
    if aborted is not None:
        # Outputs are on disk; now fail as the cause did (Ctrl-C stays Ctrl-C for the CLI's exit 130).
        if isinstance(aborted.cause, KeyboardInterrupt):
            raise aborted.cause
        aborted.result = result
        raise aborted
    return result


def run_experiment(case=1, controllers=ALL, daq="sim://maglev", duration=PAPER_DURATION, dt=1e-3, seed=0,
                   out=None, rig=None, figures=True, gains=None, observer_form=None, daq_kwargs=None,
                   estimators=None, fmt="png", mat=False):
    """run() under the keyword names the package's own callers use (the sweep's points, the jitter
    sweep), returning the metrics.json object only; the public form is maglev.run_experiment."""
    return run(case, controllers, daq=daq, duration=duration, dt=dt, seed=seed, rig=rig_of(rig), gains=gains,
               observer_form=observer_form, daq_kwargs=daq_kwargs, estimators=estimators, out=out,
               formats=fmt if figures else (), mat=mat).metrics


def metrics_document(case, dt, duration, daq, controllers, events=(), **extra):
    """The metrics.json object (``extra`` keys go beside the required ones): the stage windows follow
    the case's disturbance onset; ``events`` are faults, trips and aborts, each with its time."""
    doc = {"case": case, "dt_s": dt, "duration_s": duration, "daq": daq,
           "disturbance_onset_s": onset(case), "windows_s": windows(case, duration)}
    doc.update(extra)
    doc["controllers"] = controllers
    doc["events"] = list(events)
    return doc


def provenance(rig, gains, seed, estimators=None):
    """What reproduces a run: resolved gains and rig, estimator, seed, versions, commit, command line."""
    import dataclasses

    return {"gains": {law: dataclasses.asdict(g) for law, g in gains.items()},
            "rig": dataclasses.asdict(rig), "estimators": estimators, "seed": seed, **software_provenance()}


def write_outputs(out, logs, metrics, case, figures=True, fmt="png", mat=False):
    """One CSV per controller, experiment.mat (``mat``), metrics.json and (``figures``) the figures
    in each ``fmt``, in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for law, log in logs.items():
        write_log_csv(out / f"{law}.csv", log)
    if mat:
        write_log_mat(out / "experiment.mat", logs, metrics)
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    if figures and any(len(log) > 1 for log in logs.values()):
        from maglev.outputs.figures import plot_experiment
        plot_experiment(out, logs, metrics, case, fmt)


def write_log_mat(path, logs, metrics):
    """The logs ({law: rows of LOG_COLUMNS}) and metrics.json as a MAT file (maglev.outputs.matfile)."""
    from maglev.realtime.logstream import HEADER
    from maglev.outputs.matfile import write_mat

    headers = HEADER.strip().split(",")
    write_mat(path, {law: dict(zip(headers, np.asarray(log, dtype=float).reshape(-1, len(headers)).T))
                     for law, log in logs.items()}, metrics)


def stage2_note(metrics):
    """One line when the run ended before stage 2 (its metrics are then null), else None."""
    if metrics["windows_s"]["stage2"] is not None:
        return None
    td = metrics["disturbance_onset_s"]
    when = "the case has no disturbance" if td is None else f"stage 2 starts at {td + SETTLE_S:g} s"
    return f"no stage 2: {when} and this run lasted {metrics['duration_s']:g} s; its stage-2 metrics are null"
