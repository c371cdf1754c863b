"""The figures of a finished run redrawn from its files (``maglev plot``), without running again, in
any of the figure formats (png, svg, pdf), and with ``mat`` the MAT file of a run that has CSV logs
(maglev.outputs.matfile).

The folder is the --out folder of

* ``maglev experiment`` or ``maglev run``: metrics.json and one ``<law>.csv`` per controller, Figs
  12-16 (and experiment.mat or run.mat);
* ``maglev robot``: metrics.json and ``log_<law>.csv``, Figs 3-9 (and robot.mat);
* ``maglev jitter``: jitter.json, its histograms (jitter_hist); ``maglev jitter --sweep``: sweep.json,
  its figure (sweep).

The CSVs are read as written: one header line, then rows of numbers (``nan`` where a column has no
value).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from maglev.firmware.period import LOG_COLUMNS
from maglev.outputs import figures
from maglev.errors import UsageError
from maglev.outputs.files import MAT

# maglev.experiment.arm's log columns, in CSV order: name and width.
ROBOT_FIELDS = (("t", 1), ("q", 3), ("qd", 3), ("qr", 3), ("qrd", 3), ("p", 3), ("p_ref", 3), ("e", 3),
                ("tau", 3), ("delta_true", 3), ("delta_hat", 3), ("delta_star", 3), ("s", 3))


def read_csv(path: Path, ncol: int) -> np.ndarray:
    try:
        a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise UsageError(f"{path}: cannot read the log ({exc})") from None
    if a.shape[1] != ncol or len(a) < 2:
        raise UsageError(f"{path}: expected at least 2 rows of {ncol} columns, found {a.shape[0]} x {a.shape[1]}")
    return a


def robot_log(a: np.ndarray) -> dict:
    out, i = {}, 0
    for name, width in ROBOT_FIELDS:
        out[name] = a[:, i] if width == 1 else a[:, i:i + width]
        i += width
    return out


def _json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UsageError(f"{path}: cannot read it ({exc})") from None


def redraw(folder, fmt="png") -> list:
    """The figures of the run in ``folder`` in each format of ``fmt`` (a name or a sequence; ``mat``
    among them writes the MAT file too); returns the paths written."""
    folder = Path(folder)
    fmts = (fmt,) if isinstance(fmt, str) else tuple(fmt)
    figure_formats = tuple(f for f in fmts if f != MAT)
    mpath = folder / "metrics.json"
    if not mpath.is_file():
        timing = [name for name in ("jitter.json", "sweep.json") if (folder / name).is_file()]
        if not timing:
            raise UsageError(f"{folder}: no metrics.json, jitter.json or sweep.json here; give the --out folder "
                             "of a finished maglev experiment, run, robot or jitter")
        if MAT in fmts:
            raise UsageError(f"{folder}: a jitter measurement has no logs for a MAT file; drop mat from --format")
        draw = {"jitter.json": figures.plot_jitter, "sweep.json": figures.plot_sweep}
        return [f for name in timing for f in draw[name](folder, _json(folder / name), figure_formats)]
    metrics = _json(mpath)
    try:
        laws = list(metrics["controllers"])
    except (KeyError, TypeError) as exc:
        raise UsageError(f"{mpath}: not a metrics.json of this project ({exc})") from None
    robot = "elbow" in metrics
    logs = {}
    for law in laws:
        path = folder / (f"log_{law}.csv" if robot else f"{law}.csv")
        if not path.is_file():
            raise UsageError(f"{folder}: metrics.json lists {law} but {path.name} is missing")
        if robot:
            logs[law] = read_csv(path, sum(w for _, w in ROBOT_FIELDS))
        else:
            logs[law] = read_csv(path, len(LOG_COLUMNS))
    if not logs:
        raise UsageError(f"{mpath}: lists no controller; nothing to draw")
    files = []
    if MAT in fmts:
        files.append(write_mat(folder, logs, metrics, robot))
    if not figure_formats:
        return files
    if robot:
        return files + figures.plot_robot(folder, {law: robot_log(a) for law, a in logs.items()}, figure_formats,
                                          window_start=metrics.get("window_start_s", 1.0))
    return files + figures.plot_experiment(folder, logs, metrics, metrics.get("case"), figure_formats)


def write_mat(folder: Path, logs: dict, metrics: dict, robot: bool) -> str:
    """The MAT file the run would have written with --format mat, from its CSVs and metrics.json."""
    if robot:
        from maglev.experiment.arm import write_mat as write_robot_mat
        path = folder / "robot.mat"
        write_robot_mat(path, {law: robot_log(a) for law, a in logs.items()}, metrics)
    else:
        from maglev.experiment.core import write_log_mat
        path = folder / ("run.mat" if metrics.get("realtime") else "experiment.mat")
        write_log_mat(path, logs, metrics)
    return str(path)
