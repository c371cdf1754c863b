"""maglev sweep without its optional dependency, and what a finished sweep leaves in --out."""
from __future__ import annotations

import json
import os
import subprocess
import sys

from helpers import REPO, HANG_GUARD_S, maglev


def test_without_dask_the_command_says_how_to_install_it(tmp_path):
    fake = tmp_path / "site" / "dask"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError(\"No module named 'dask'\")\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    env.pop("MAGLEV_TRACEBACK", None)
    r = subprocess.run([sys.executable, "-m", "maglev", "sweep", "smoke", "--out", str(tmp_path / "out")],
                       cwd=REPO, capture_output=True, text=True, env=env, timeout=HANG_GUARD_S)
    assert r.returncode == 2
    assert r.stderr.splitlines() == ["maglev sweep: needs Dask distributed, which is not installed: "
                                     "pip install 'maglev-ftdo[sweep]'"]
    assert not (tmp_path / "out").exists()     # refused before anything was made


def test_a_sweep_writes_its_outputs_and_a_rerun_replaces_them(reference, tmp_path):
    spec, ref, out = reference
    names = sorted(p.name for p in out.iterdir())
    assert names == ["journal.jsonl", "runs.csv", "summary.json", "timing.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["points"] == summary["runs"] == 16 and summary["status"]["ok"] == 16 and summary["seed"] == 5
    assert summary["swept"] == ["seed", "mass", "gamma", "sensor_noise_v"]
    timing = json.loads((out / "timing.json").read_text())
    assert timing["ran"] == 16 and timing["workers"] == 2 and timing["resumed"] == 0

    again = tmp_path / "again"
    maglev("sweep", spec, "--out", again, "--workers", 1, "--no-progress", "--format", "svg,mat")
    figures = sorted(p.name for p in again.glob("fig_sweep_*.svg"))
    assert figures == ["fig_sweep_box.svg", "fig_sweep_gamma.svg", "fig_sweep_mass.svg",
                       "fig_sweep_seed.svg", "fig_sweep_sensor_noise_v.svg"]
    _check_runs_mat(again)
    r = maglev("sweep", spec, "--out", again, "--workers", 1, "--no-progress", "--no-figures")
    assert "removed the earlier run's" in r.stderr and "journal.jsonl" in r.stderr
    assert not list(again.glob("fig_sweep_*")) and (again / "runs.csv").read_bytes() == ref


def test_bench_runs_every_pass_and_compares_the_two_runs_csv(tmp_path):
    from helpers import write_spec
    spec = write_spec(tmp_path, "[sweep]\nduration = 0.5\nseeds = 4\ncontrollers = [\"nftsmc1\"]\n")
    r = maglev("sweep", spec, "--out", tmp_path / "b", "--bench", "--no-progress")
    doc = json.loads((tmp_path / "b" / "bench.json").read_text())
    assert doc["runs"] == 4 and doc["runs_csv_identical"] is True
    assert set(doc) >= {"direct_wall_s", "worker_wall_s", "w1", "w2", "overhead_vs_direct", "speedup_w2_vs_w1"}
    assert (tmp_path / "b" / "bench-w1" / "runs.csv").read_bytes() == (tmp_path / "b" / "bench-w2" / "runs.csv").read_bytes()
    assert "per-run overhead of the engine" in r.stdout.splitlines()[-1]


def _check_runs_mat(out):
    """runs.mat holds runs.csv column by column (numbers to the bit, text as cells) and summary.json."""
    import csv

    import numpy as np
    from scipy.io import loadmat

    from maglev.outputs.matfile import identifier

    with open(out / "runs.csv", newline="") as f:
        header, *rows = list(csv.reader(f))
    mat = loadmat(out / "runs.mat", squeeze_me=False, struct_as_record=False)
    runs = mat["runs"][0, 0]
    taken = {}
    for j, name in enumerate(header):
        field = identifier(name, taken)
        taken[field] = None
        got = getattr(runs, field).ravel()
        assert len(got) == len(rows) == 16
        cells = [r[j] for r in rows]
        try:
            want = np.array([float(c) if c else np.nan for c in cells])
        except ValueError:
            assert [str(g[0]) if g.size else "" for g in got] == cells, name
        else:
            np.testing.assert_array_equal(got.astype(float), want, err_msg=name)
    summary = json.loads((out / "summary.json").read_text())
    assert float(mat["metrics"][0, 0].runs[0, 0]) == summary["runs"] == 16
