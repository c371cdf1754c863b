"""``maglev plot DIR [--format png|svg|pdf]``: redraw the figures of a finished run from its files,
without simulating again.

DIR is the --out folder of ``maglev experiment`` or ``maglev run`` (metrics.json and one ``<law>.csv``
per controller: Figs 12-16) or of ``maglev robot`` (metrics.json and ``log_<law>.csv``: Figs 3-9).
The CSVs are read as written: one header line, then rows of numbers (``nan`` where a column has no
value).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from firmware_py.period import LOG_COLUMNS
from tools import figures
from tools.cli import UsageError

# tools.robot's log columns, in CSV order: name and width.
ROBOT_FIELDS = (("t", 1), ("q", 3), ("qd", 3), ("qr", 3), ("qrd", 3), ("p", 3), ("p_ref", 3), ("e", 3),
                ("tau", 3), ("delta_true", 3), ("delta_hat", 3), ("delta_star", 3), ("s", 3))


def add_arguments(p):
    p.add_argument("dir", metavar="DIR", help="the output folder of a finished run")
    p.add_argument("--format", choices=figures.FORMATS, default="png", help="figure format (default png)")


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


def redraw(folder, fmt="png") -> list:
    """The figures of the run in ``folder``; returns the paths written."""
    folder = Path(folder)
    mpath = folder / "metrics.json"
    if not mpath.is_file():
        raise UsageError(f"{folder}: no metrics.json here; give the --out folder of a finished maglev "
                         "experiment, run or robot")
    try:
        metrics = json.loads(mpath.read_text())
        laws = list(metrics["controllers"])
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{mpath}: not a metrics.json of this project ({exc})") from None
    robot = "elbow" in metrics
    logs = {}
    for law in laws:
        path = folder / (f"log_{law}.csv" if robot else f"{law}.csv")
        if not path.is_file():
            raise UsageError(f"{folder}: metrics.json lists {law} but {path.name} is missing")
        if robot:
            logs[law] = robot_log(read_csv(path, sum(w for _, w in ROBOT_FIELDS)))
        else:
            logs[law] = read_csv(path, len(LOG_COLUMNS))
    if not logs:
        raise UsageError(f"{mpath}: lists no controller; nothing to draw")
    if robot:
        return figures.plot_robot(folder, logs, fmt, window_start=metrics.get("window_start_s", 1.0))
    return figures.plot_experiment(folder, logs, metrics, metrics.get("case"), fmt)


def main(args):
    files = redraw(args.dir, args.format)
    print(f"wrote {len(files)} figures in {args.dir}: {', '.join(Path(f).name for f in files)}")
    return 0
