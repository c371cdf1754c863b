"""``maglev experiment``: the paper's two-stage maglev experiments (Section IV.B) on any lockstep DAQ.

Stage 1 (t < 20 s): no external disturbance; stage 2 (t >= 20 s): eq (42) (case 1) or eq (44)
(case 2), applied by the emulated rig. Each controller runs from the same initial state (ball on the
stand, 26 mm) on a freshly opened DAQ with the same seed, through the same ControlPeriod the
real-time executive uses. Outputs in --out: metrics.json (docs/outputs.md), one CSV log per
controller, the figures of Figs 12-16 in each --format, experiment.mat with --format mat, and the
metrics table on stdout.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from maglev import drivers
from maglev.firmware import control
from maglev.firmware.differentiator import make_estimator, spec_of
from maglev.firmware.params import TABLE2, MaglevModel, make_maglev_controller
from maglev.firmware.period import LOG_COLUMNS, ControlPeriod, LogRing, stuck_periods
from maglev.firmware.reference import Reference
from maglev.errors import UsageError, refused_before_run
from maglev.options import daq_url, dt_s, duration_s, seed
from maglev.config.gains import load_gains
from maglev.outputs.files import (REMOVE, atomic_write_text, check_log_fits, chosen_formats, deferred_interrupt,
                           format_option, prepare_out_dir, software_provenance, write_log_csv)
from maglev.experiment.estimators import DEFAULT_ESTIMATORS, parse_estimator_option
from maglev.experiment.metrics import METRICS, PROPOSED_METRICS, SETTLE_S, compute_metrics, onset, windows
from maglev.config.rigfile import load_rig

ALL = control.LAWS
PAPER_DURATION = 40.0


def add_arguments(p):
    p.add_argument("--case", type=int, choices=(1, 2), default=1, help="1: eqs (42)/(43); 2: eqs (44)/(45)")
    p.add_argument("--controller", default="all", choices=ALL + ("all",))
    p.add_argument("--daq", type=daq_url, default="sim://maglev", help="a lockstep DAQ URL (default sim://maglev)")
    p.add_argument("--duration", type=duration_s, default=PAPER_DURATION, help="seconds per controller (default 40)")
    p.add_argument("--dt", type=dt_s, default=1e-3, help="control period, s (default 0.001)")
    p.add_argument("--seed", type=seed, default=0, help="sensor-noise seed (default 0)")
    p.add_argument("--rig", help="rig TOML file or bundled rig name (tools/rigs/)")
    p.add_argument("--gains", help="TOML file with [proposed] / [nftsmc1] / [nftsmc2] tables overriding Table 2")
    p.add_argument("--observer-form", choices=("proof", "literal"), default="proof",
                   help="observer sliding variable: proof form (default) or eq (12) as printed")
    p.add_argument("--estimator", metavar="SPEC",
                   help="velocity estimator: SPEC for all (svf:HZ, fo:MS ms, levant:L) or proposed=SPEC,nftsmc1=SPEC,...; "
                        "default each controller's own, chosen by `maglev estimators scan`")
    p.add_argument("--format", type=format_option(), metavar="FMT[,FMT]",
                   help="png, svg, pdf (figures) and mat (experiment.mat), comma-separated (default png)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--out", required=True, help="output folder")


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


def run_experiment(case=1, controllers=ALL, daq="sim://maglev", duration=PAPER_DURATION, dt=1e-3, seed=0,
                   out=None, rig=None, figures=True, gains=None, observer_form=None, daq_kwargs=None,
                   quiet=True, estimators=None, fmt="png", mat=False):
    """Run the experiment for each controller; write the outputs to ``out`` (if given) and return the
    metrics.json object. ``fmt``: the figure format or formats; ``mat``: write experiment.mat too."""
    rig = load_rig(rig) if rig is None or isinstance(rig, (str, Path)) else rig
    gains = dict(TABLE2) if gains is None else gains
    estimators = {law: spec_of(make_estimator((estimators or {}).get(law) or DEFAULT_ESTIMATORS[law], dt))
                  for law in controllers}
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
        if not quiet:
            print(f"  {law}: {duration:g} s simulated in {time.perf_counter() - t0:.2f} s", flush=True)
    metrics = metrics_document(case, dt, duration, daq, ctrl_metrics, seed=seed,
                               observer_form=observer_form or "proof",
                               provenance=provenance(rig, {law: gains[law] for law in controllers}, seed, estimators))
    if aborted is not None:
        metrics["aborted"] = {"controller": aborted.law, "at_s": aborted.t, "reason": str(aborted.cause),
                              "error": type(aborted.cause).__name__}
        metrics["events"].append({"t_s": aborted.t, "event": "abort", "controller": aborted.law,
                                  "detail": str(aborted.cause)})
    if out is not None:
        with deferred_interrupt(who="maglev experiment"):
            write_outputs(out, logs, metrics, case, figures=figures and aborted is None, fmt=fmt, mat=mat)
    if aborted is not None:
        # Outputs are on disk; now fail as the cause did (Ctrl-C stays Ctrl-C for the CLI's exit 130).
        if isinstance(aborted.cause, KeyboardInterrupt):
            raise aborted.cause
        raise aborted
    return metrics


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


def format_table(metrics):
    laws = list(metrics["controllers"])
    rows = [(m.label, m.get) for m in METRICS + PROPOSED_METRICS]

    def fmt(x):
        return "-" if x is None else (f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.3e}")

    width = max(len(r[0]) for r in rows)
    lines = [f"case {metrics['case']}, {metrics['duration_s']:g} s at dt = {metrics['dt_s']:g} s on {metrics['daq']}",
             " " * width + "".join(f"{law:>13}" for law in laws)]
    for name, get in rows:
        lines.append(f"{name:<{width}}" + "".join(f"{fmt(get(metrics['controllers'][law])):>13}" for law in laws))
    return "\n".join(lines)


def main(args):
    controllers = ALL if args.controller == "all" else (args.controller,)
    rig = load_rig(args.rig)
    gains = load_gains(args.gains)
    estimators = parse_estimator_option(args.estimator, controllers) if args.estimator else None
    figure_formats, mat = chosen_formats(args.format, args.no_figures)
    n = int(round(args.duration / args.dt))
    if n < 1:
        raise UsageError(f"--duration {args.duration:g} s is shorter than one period (--dt {args.dt:g} s)")
    what = f"--duration {args.duration:g} s at --dt {args.dt:g} s"
    # every controller's log is kept for the figures, and the one running is copied once
    check_log_fits(n * (len(controllers) + 1), len(LOG_COLUMNS), what)
    if mat:
        from maglev.outputs.matfile import check_fits
        check_fits(n, len(LOG_COLUMNS), what)
    prepare_out_dir(args.out, replace=REMOVE, who="maglev experiment")
    print(f"maglev experiment: case {args.case}, {', '.join(controllers)} on {args.daq}", flush=True)
    t0 = time.perf_counter()
    metrics = run_experiment(case=args.case, controllers=controllers, daq=args.daq, duration=args.duration,
                             dt=args.dt, seed=args.seed, out=args.out, rig=rig, figures=bool(figure_formats),
                             gains=gains, observer_form=args.observer_form, quiet=False, estimators=estimators,
                             fmt=figure_formats, mat=mat)
    print(format_table(metrics))
    note = stage2_note(metrics)
    if note:
        print(note)
    what = ", ".join(["logs"] + (["experiment.mat"] if mat else []) + (["figures"] if figure_formats else []))
    print(f"wrote {Path(args.out) / 'metrics.json'}, {what} in {time.perf_counter() - t0:.1f} s")
    return 0
