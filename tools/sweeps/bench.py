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

from maglev.outputs.files import REMOVE, atomic_write_text, prepare_out_dir
from maglev.sweeps.engine import Engine, execute
from maglev.sweeps.point import experiment_inputs, run, run_point
from maglev.sweeps.stats import finish


def direct(point):
    """Wall seconds of run_experiment on one point, in this process."""
    from maglev.experiment.core import RunAborted

    t0 = time.perf_counter()
    rig, gains = experiment_inputs(point)
    try:
        run(point, point["controllers"], rig, gains)
    except RunAborted:
        pass   # a failed run costs what it cost, as in the sweep
    return time.perf_counter() - t0


def overhead(points):
    """(direct seconds, worker seconds) over the points, interleaved on a 1-worker LocalCluster."""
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


def bench(sweep, out, workers=2, progress=True):
    """Measure the engine on the points of ``sweep`` into the folder ``out`` (emptied first): 1 worker
    against ``workers`` (>= 2); returns bench.json's dict (its ``runs_csv_identical`` is the verdict)."""
    out = prepare_out_dir(out, replace=REMOVE, who="maglev sweep")
    n = len(sweep.points)
    print(f"maglev sweep --bench: {n} runs of {', '.join(sweep.controllers)} from {sweep.path}", flush=True)
    res = {"runs": n, "spec": str(sweep.path)}
    d, w = overhead(sweep.points)
    res.update(direct_wall_s=d, worker_wall_s=w, direct_runs_per_s=n / d, overhead_vs_direct=w / d - 1.0)
    print(f"  run_experiment directly: {n / d:.2f} runs/s; the same points each submitted to 1 worker in "
          f"turn: {n / w:.2f} runs/s", flush=True)
    csvs = {}
    for k in (1, workers):
        folder = prepare_out_dir(out / f"bench-w{k}", replace=REMOVE, who="maglev sweep")
        rows, timing = execute(sweep, folder, workers=k, progress=progress)
        finish(sweep, folder, rows, timing, fmt=())
        csvs[k] = (folder / "runs.csv").read_bytes()
        res[f"w{k}"] = {"wall_s": timing["wall_s"], "cluster_start_s": timing["cluster_start_s"],
                        "runs_per_s": timing["runs_per_s"]}
        print(f"  sweep, {k} worker{'s' * (k > 1)}: {timing['runs_per_s']:.2f} runs/s "
              f"(cluster start {timing['cluster_start_s']:.2f} s, not counted)", flush=True)
    res[f"speedup_w{workers}_vs_w1"] = res["w1"]["wall_s"] / res[f"w{workers}"]["wall_s"]
    res["runs_csv_identical"] = csvs[1] == csvs[workers]
    atomic_write_text(Path(out) / "bench.json", json.dumps(res, indent=2) + "\n")
    print(f"per-run overhead of the engine (1 worker vs direct): {res['overhead_vs_direct']:+.1%} (goal <= 10 %); "
          f"{workers} workers vs 1: {res[f'speedup_w{workers}_vs_w1']:.2f}x (goal >= 1.7x); runs.csv identical: "
          f"{res['runs_csv_identical']}; wrote {Path(out) / 'bench.json'}")
    return res
