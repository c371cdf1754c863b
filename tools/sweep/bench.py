"""``maglev sweep SPEC --out DIR --bench``: what the engine costs and what a second worker buys.

Measured in one session on the same points (the lead re-runs it on a quiet machine):

* **overhead**: on a LocalCluster of 1 worker, each point runs twice in turn: maglev.experiment.core.
  run_experiment in this process (direct), then submitted to the worker and waited for (the sweep's
  run_point: serialization, scheduling, the row's return). Interleaving point by point makes a load
  that drifts during the session weigh on both alike. ``overhead_vs_direct`` = worker time / direct
  time - 1 (goal <= 10 %);
* **throughput**: the whole sweep (journal and all) on a LocalCluster of 1 worker (DIR/bench-w1),
  then of N (default 2, DIR/bench-wN): runs/s of each, ``speedup_wN_vs_w1`` (goal >= 1.7x on two
  cores), and whether the two runs.csv are byte-identical. The clusters' start is reported apart.

Printed, and written to DIR/bench.json.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from maglev.drivers.rig import rig_from_dict
from maglev.firmware.params import GAIN_CLASSES
from maglev.outputs.files import REMOVE, atomic_write_text, prepare_out_dir


def direct(point):
    """Wall seconds of run_experiment on one point, in this process."""
    from maglev.experiment.core import RunAborted, run_experiment

    t0 = time.perf_counter()
    rig = rig_from_dict(point["rig"])
    gains = {law: GAIN_CLASSES[law](**g) for law, g in point["gains"].items()}
    try:
        run_experiment(case=point["case"], controllers=tuple(point["controllers"]), duration=point["duration"],
                       dt=point["dt"], seed=point["seed"], rig=rig, gains=gains, estimators=point["estimators"],
                       figures=False)
    except RunAborted:
        pass   # a failed run costs what it cost, as in the sweep
    return time.perf_counter() - t0


def overhead(points):
    """(direct seconds, worker seconds) over the points, interleaved on a 1-worker LocalCluster."""
    from maglev.sweep.engine import Engine, run_point

    engine = Engine(workers=1)
    try:
        d = w = 0.0
        for p in points:
            d += direct(p)
            t0 = time.perf_counter()
            engine.client.submit(run_point, p, pure=False).result()
            w += time.perf_counter() - t0
    finally:
        engine.close()
    return d, w


def bench(sweep, out, workers=None, scheduler=None, progress=True):
    from maglev.errors import UsageError
    from maglev.sweep.engine import execute, finish

    if scheduler is not None:
        raise UsageError("--bench measures local clusters of 1 and --workers workers; it takes no --scheduler")
    many = workers or 2
    if many < 2:
        raise UsageError("--bench compares 1 worker with --workers N: N must be >= 2")
    out = prepare_out_dir(out, replace=REMOVE, who="maglev sweep")
    n = len(sweep.points)
    print(f"maglev sweep --bench: {n} runs of {', '.join(sweep.controllers)} from {sweep.path}", flush=True)
    res = {"runs": n, "spec": str(sweep.path)}
    d, w = overhead(sweep.points)
    res.update(direct_wall_s=d, worker_wall_s=w, direct_runs_per_s=n / d, overhead_vs_direct=w / d - 1.0)
    print(f"  run_experiment directly: {n / d:.2f} runs/s; the same points each submitted to 1 worker in "
          f"turn: {n / w:.2f} runs/s", flush=True)
    csvs = {}
    for k in (1, many):
        folder = prepare_out_dir(out / f"bench-w{k}", replace=REMOVE, who="maglev sweep")
        rows, timing = execute(sweep, folder, workers=k, progress=progress)
        finish(sweep, folder, rows, timing, fmt=())
        csvs[k] = (folder / "runs.csv").read_bytes()
        res[f"w{k}"] = {"wall_s": timing["wall_s"], "cluster_start_s": timing["cluster_start_s"],
                        "runs_per_s": timing["runs_per_s"]}
        print(f"  sweep, {k} worker{'s' * (k > 1)}: {timing['runs_per_s']:.2f} runs/s "
              f"(cluster start {timing['cluster_start_s']:.2f} s, not counted)", flush=True)
    res[f"speedup_w{many}_vs_w1"] = res["w1"]["wall_s"] / res[f"w{many}"]["wall_s"]
    res["runs_csv_identical"] = csvs[1] == csvs[many]
    atomic_write_text(Path(out) / "bench.json", json.dumps(res, indent=2) + "\n")
    print(f"per-run overhead of the engine (1 worker vs direct): {res['overhead_vs_direct']:+.1%} (goal <= 10 %); "
          f"{many} workers vs 1: {res[f'speedup_w{many}_vs_w1']:.2f}x (goal >= 1.7x); runs.csv identical: "
          f"{res['runs_csv_identical']}; wrote {Path(out) / 'bench.json'}")
    return 0 if res["runs_csv_identical"] else 1
