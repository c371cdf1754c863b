"""One point of a sweep, run on a worker: every controller through maglev.experiment.core.run_experiment,
the code of ``maglev experiment``, and the runs.csv row of its result.

A controller that fails does not stop the others: its row says ``failed`` and why. A point the
engine lost (a worker that died too often, a bug) says ``error``; --resume runs it again.
"""
from __future__ import annotations

import os
import time

from maglev.drivers.rig import rig_from_dict
from maglev.errors import message_of
from maglev.experiment.metrics import metrics_of
from maglev.firmware.params import GAIN_CLASSES
from maglev.sweeps.spec import inputs_of

# What a point's row says when the engine, not the run, lost it: --resume runs such points again,
# unlike a run that failed on the rig.
ENGINE_ERROR = "error"


def experiment_inputs(point):
    """(rig, gains) of a point, as run_experiment takes them."""
    rig = rig_from_dict(point["rig"], where=f"point {point['index']}")
    gains = {law: GAIN_CLASSES[law](**g) for law, g in point["gains"].items()}
    return rig, gains


def run(point, controllers, rig, gains):
    """run_experiment's metrics for ``controllers`` at this point's inputs (RunAborted if one stops)."""
    from maglev.experiment.core import run_experiment

    return run_experiment(case=point["case"], controllers=tuple(controllers), duration=point["duration"],
                          dt=point["dt"], seed=point["seed"], rig=rig, gains=gains, estimators=point["estimators"],
                          figures=False)


def run_point(point):
    """Run every controller of a point; returns {law: {"status", "cause", "metrics"}} and "_meta"."""
    from maglev.experiment.core import RunAborted

    t0 = time.perf_counter()
    rig, gains = experiment_inputs(point)
    out = {}
    for law in point["controllers"]:
        try:
            m = run(point, (law,), rig, gains)
            out[law] = {"status": "ok", "cause": None, "metrics": m["controllers"][law]}
        except RunAborted as exc:
            out[law] = {"status": "failed", "cause": f"stopped at t = {exc.t:.3f} s: {message_of(exc.cause)}",
                        "metrics": None}
        except Exception as exc:   # a failed run is a row with its cause, never a crashed sweep
            out[law] = {"status": "failed", "cause": message_of(exc), "metrics": None}
    out["_meta"] = {"pid": os.getpid(), "host": os.uname().nodename, "wall_s": time.perf_counter() - t0}
    return out


def make_row(point, result, gain_columns):
    """The runs.csv row of a point: its inputs, then per controller its estimator, status, cause and
    metrics; ``status`` is ok, failed (a controller's run failed: see ``cause``) or error (the engine
    lost the point: ``result`` is then the text saying how)."""
    row = inputs_of(point, gain_columns)
    causes = []
    for law in point["controllers"]:
        r = result.get(law) if isinstance(result, dict) else None
        if r is None:
            r = {"status": ENGINE_ERROR, "cause": str(result), "metrics": None}
        row[f"{law}.estimator"] = point["estimators"][law]
        row[f"{law}.status"] = r["status"]
        row[f"{law}.cause"] = r["cause"]
        for m in metrics_of(law):
            row[f"{law}.{m.name}"] = m.get(r["metrics"]) if r["metrics"] else None
        if r["status"] != "ok":
            causes.append(f"{law}: {r['cause']}")
    statuses = {row[f"{law}.status"] for law in point["controllers"]}
    row["status"] = ENGINE_ERROR if ENGINE_ERROR in statuses else "failed" if causes else "ok"
    row["cause"] = "; ".join(causes) or None
    return row
