"""The Python API's functions that are more than a re-export (docs/api.md): maglev.run_experiment and
maglev.sweeps. They take plain values, print nothing and write files only into the ``out`` they are given.
"""
from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from maglev.errors import UsageError, require
from maglev.options import check, daq_url, dt_s as _dt_s, duration_s as _duration_s, seed as _seed
from maglev.outputs.files import FIGURE_FORMATS
from maglev.config import gains_of, rig_of
from maglev.experiment.core import PAPER_DURATION, check_size, controllers_of, run
from maglev.experiment.estimators import estimators_of

CASES = (1, 2)
OBSERVER_FORMS = ("proof", "literal")


def _outputs(formats, mat):
    """The figure formats as a tuple, checked, and scipy there if ``mat`` asks for a MAT file."""
    formats = (formats,) if isinstance(formats, str) else tuple(formats or ())
    bad = [f for f in formats if f not in FIGURE_FORMATS]
    if bad:
        raise UsageError(f"formats {formats!r}: {bad[0]!r} is not one of {', '.join(FIGURE_FORMATS)}")
    if mat:
        require("scipy", "mat")
    return formats


def run_experiment(case=1, controllers=("proposed", "nftsmc1"), duration_s=PAPER_DURATION, seed=0, rig=None,
                   gains=None, estimators=None, out=None, *, dt_s=1e-3, daq="sim://maglev", observer_form="proof",
                   formats=("png",), mat=False, daq_kwargs=None, progress=None):
    """Run the paper's two-stage experiment for each controller; an ExperimentResult (``.metrics``:
    the metrics.json object, ``.traces[law]``: the CSV's columns as arrays).

    ``controllers``: "all" (proposed, nftsmc1, nftsmc2), one name, or a sequence of names.
    ``rig``: None (the built-in rig), a rig file's path, a bundled rig's name or a Rig.
    ``gains``: None (Table 2), a gains file's path, or {law: {key: value} or gains object} overriding
    Table 2. ``estimators``: None (each controller's default), a spec for all ("svf:40") or
    "law=spec,...", or {law: spec}. ``out``: a folder for the files ``maglev experiment`` writes
    (figures in each of ``formats``, experiment.mat with ``mat``); None writes nothing.
    ``progress(law, wall_s)`` is called as each controller's run ends. Bad values raise UsageError
    (RigFileError, GainError) before anything runs; a run that stops early raises RunAborted."""
    if case not in CASES:
        raise UsageError(f"case {case!r}: must be one of {', '.join(map(str, CASES))}")
    if observer_form not in OBSERVER_FORMS:
        raise UsageError(f"observer_form {observer_form!r}: must be one of {', '.join(OBSERVER_FORMS)}")
    laws = controllers_of(controllers)
    # str() of an int or a float reads back as the same number: the command line's own checks apply
    duration = check(_duration_s, str(duration_s), "duration_s")
    dt = check(_dt_s, str(dt_s), "dt_s")
    seed = check(_seed, str(seed), "seed")
    daq = check(daq_url, daq, "daq")
    formats = _outputs(formats, mat)
    rig, gains, estimators = rig_of(rig), gains_of(gains), estimators_of(estimators, laws)
    check_size(duration, dt, laws, mat, names=("duration_s", "dt_s"))
    return run(case, laws, daq=daq, duration=duration, dt=dt, seed=seed, rig=rig, gains=gains,
               observer_form=observer_form, daq_kwargs=daq_kwargs, estimators=estimators, out=out,
               formats=formats, mat=mat, progress=progress)


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """A finished sweep: ``rows`` (runs.csv's rows as dicts, by point index), ``summary`` (the
    summary.json object) and ``timing`` (wall time, workers, resumed points)."""
    rows: list
    summary: dict
    timing: dict


def sweep(spec, workers=None, out=None, *, scheduler=None, formats=("png",), mat=False):
    """Run a sweep file (a path, or a bundled sweep's name) on Dask: a local cluster of ``workers``
    processes (default: Dask's choice) or the cluster at ``scheduler``. With ``out``, the folder gets
    what ``maglev sweep --out`` writes there: journal.jsonl, runs.csv, summary.json, timing.json, the
    figures in each of ``formats`` and runs.mat with ``mat``. Without it, nothing is kept. A SweepResult."""
    from maglev.sweeps.engine import execute
    from maglev.sweeps.spec import load_sweep
    from maglev.sweeps.stats import finish, ordered_rows, summarize

    sw = load_sweep(spec)
    formats = _outputs(formats, mat)
    if out is None:
        with tempfile.TemporaryDirectory(prefix="maglev-sweep-") as tmp:
            rows, timing = execute(sw, tmp, workers=workers, scheduler=scheduler, progress=False)
        ordered = ordered_rows(sw, rows)
        return SweepResult(ordered, summarize(sw, ordered), timing)
    Path(out).mkdir(parents=True, exist_ok=True)
    rows, timing = execute(sw, out, workers=workers, scheduler=scheduler, progress=False)
    summary, _ = finish(sw, out, rows, timing, fmt=formats, mat=mat, who="maglev.sweep")
    return SweepResult(ordered_rows(sw, rows), summary, timing)
