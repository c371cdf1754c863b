"""``maglev sweep SPEC --out DIR --bench``: what the engine costs and what a second worker buys.

Passes over the same points, one after the other in one session:

1. direct: tools.experiment.run_experiment for each point in this process, no Dask;
2. the sweep on a LocalCluster of 1 worker (DIR/bench-w1), 3. of N workers (default 2, DIR/bench-wN);
4. direct again. The direct figure is the mean of 1 and 4, so that a load that drifts during the
   session (a shared machine) weighs on it as on the sweep passes between them.

Each engine pass is timed from the first submission to the last row on disk (the cluster's start
is reported beside it). Printed and written to DIR/bench.json: runs/s of each pass, the per-run
overhead of the engine (1 worker against direct, goal <= 10 %), the speed-up of N workers against 1
(goal >= 1.7x on two cores), and whether the two passes' runs.csv are byte-identical.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from drivers.rig import rig_from_dict
from firmware_py.params import GAIN_CLASSES
from tools.outputs import REMOVE, atomic_write_text, prepare_out_dir


def direct(points):
    """Wall seconds of run_experiment over the points, serially in this process."""
    from tools.experiment import run_experiment, RunAborted

    t0 = time.perf_counter()
    for p in points:
        rig = rig_from_dict(p["rig"])
        gains = {law: GAIN_CLASSES[law](**g) for law, g in p["gains"].items()}
        try:
            run_experiment(case=p["case"], controllers=tuple(p["controllers"]), duration=p["duration"], dt=p["dt"],
                           seed=p["seed"], rig=rig, gains=gains, estimators=p["estimators"], figures=False)
        except RunAborted:
            pass   # a failed run costs what it cost, as in the sweep
    return time.perf_counter() - t0


def bench(sweep, out, workers=None, scheduler=None, progress=True):
    from tools.cli import UsageError
    from tools.sweep import execute, finish

    if scheduler is not None:
        raise UsageError("--bench measures local clusters of 1 and --workers workers; it takes no --scheduler")
    many = workers or 2
    if many < 2:
        raise UsageError("--bench compares 1 worker with --workers N: N must be >= 2")
    out = prepare_out_dir(out, replace=REMOVE, who="maglev sweep")
    n = len(sweep.points)
    print(f"maglev sweep --bench: {n} runs of {', '.join(sweep.controllers)} from {sweep.path}", flush=True)
    res = {"runs": n, "spec": str(sweep.path)}
    before = direct(sweep.points)
    print(f"  direct run_experiment: {n / before:.2f} runs/s", flush=True)
    csvs = {}
    for w in (1, many):
        folder = prepare_out_dir(out / f"bench-w{w}", replace=REMOVE, who="maglev sweep")
        rows, timing = execute(sweep, folder, workers=w, progress=progress)
        finish(sweep, folder, rows, timing, figures=False)
        csvs[w] = (folder / "runs.csv").read_bytes()
        res[f"w{w}"] = {"wall_s": timing["wall_s"], "cluster_start_s": timing["cluster_start_s"],
                        "runs_per_s": timing["runs_per_s"]}
        print(f"  sweep, {w} worker{'s' * (w > 1)}: {timing['runs_per_s']:.2f} runs/s "
              f"(cluster start {timing['cluster_start_s']:.2f} s, not counted)", flush=True)
    after = direct(sweep.points)
    print(f"  direct run_experiment again: {n / after:.2f} runs/s", flush=True)
    res["direct_wall_s"] = (before + after) / 2
    res["direct_passes_wall_s"] = [before, after]
    res["direct_runs_per_s"] = n / res["direct_wall_s"]
    res["overhead_vs_direct"] = res["w1"]["wall_s"] / res["direct_wall_s"] - 1.0
    res[f"speedup_w{many}_vs_w1"] = res["w1"]["wall_s"] / res[f"w{many}"]["wall_s"]
    res["runs_csv_identical"] = csvs[1] == csvs[many]
    atomic_write_text(Path(out) / "bench.json", json.dumps(res, indent=2) + "\n")
    print(f"per-run overhead of the engine (1 worker vs direct): {res['overhead_vs_direct']:+.1%} (goal <= 10 %); "
          f"{many} workers vs 1: {res[f'speedup_w{many}_vs_w1']:.2f}x (goal >= 1.7x); runs.csv identical: "
          f"{res['runs_csv_identical']}; wrote {Path(out) / 'bench.json'}")
    return 0 if res["runs_csv_identical"] else 1
