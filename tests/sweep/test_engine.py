"""The sweep on real Dask clusters: a LocalCluster of 1 or 2 workers, and a `dask scheduler` with two
`dask worker` processes on 127.0.0.1 reached through --scheduler. runs.csv is the same bytes on
every one, through a worker killed mid-sweep, and through a Ctrl-C and --resume."""
from __future__ import annotations

import collections
import csv
import io
import signal
import subprocess
import sys

from helpers import HANG_GUARD_S, REPO, Cluster, journal_rows, maglev, wait_for


def test_one_worker_gives_the_same_runs_csv_as_two(reference, tmp_path):
    spec, ref, _ = reference
    maglev("sweep", spec, "--out", tmp_path, "--workers", 1, "--no-progress", "--no-figures")
    assert (tmp_path / "runs.csv").read_bytes() == ref
    rows = list(csv.DictReader(io.StringIO(ref.decode())))
    assert [int(r["index"]) for r in rows] == list(range(16))
    assert {r["status"] for r in rows} == {"ok"}
    assert len({r["mass"] for r in rows}) == 8       # 8 plants, each under 2 noise seeds


def test_an_existing_cluster_gives_the_same_runs_csv(reference, cluster, tmp_path):
    spec, ref, _ = reference
    r = maglev("sweep", spec, "--out", tmp_path, "--scheduler", cluster.address, "--no-progress", "--no-figures")
    assert cluster.address in r.stdout
    assert (tmp_path / "runs.csv").read_bytes() == ref
    hosts = {rec["pid"] for rec in journal_rows(tmp_path / "journal.jsonl")}
    assert len(hosts) == 2     # both workers of the cluster ran points


def test_a_worker_killed_mid_sweep_loses_no_row(reference, cluster, tmp_path):
    spec, ref, _ = reference
    journal = tmp_path / "journal.jsonl"
    p = subprocess.Popen([sys.executable, "-m", "maglev", "sweep", str(spec), "--out", str(tmp_path),
                          "--scheduler", cluster.address, "--no-progress", "--no-figures"], cwd=REPO,
                         stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: len(journal_rows(journal)) >= 3 or p.poll() is not None, "three rows on disk")
        cluster.kill_worker(0)
        out, err = p.communicate(timeout=HANG_GUARD_S)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err
    done_before_kill = 3
    assert len(journal_rows(journal)) == 16 > done_before_kill
    assert (tmp_path / "runs.csv").read_bytes() == ref


def test_resume_after_ctrl_c_runs_only_the_missing_points(reference, tmp_path):
    spec, ref, _ = reference
    journal = tmp_path / "journal.jsonl"
    p = subprocess.Popen([sys.executable, "-m", "maglev", "sweep", str(spec), "--out", str(tmp_path),
                          "--workers", "2", "--no-progress", "--no-figures"], cwd=REPO, stdin=subprocess.DEVNULL,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: len(journal_rows(journal)) >= 3 or p.poll() is not None, "three rows on disk")
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=HANG_GUARD_S)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    assert "--resume" in err
    first = journal_rows(journal)
    assert 3 <= len(first) < 16, "the sweep finished before the Ctrl-C: nothing left to resume"
    assert not (tmp_path / "runs.csv").exists()

    r = maglev("sweep", spec, "--out", tmp_path, "--resume", "--workers", 2, "--no-progress", "--no-figures")
    assert f"{len(first)} runs were already recorded; ran {16 - len(first)}" in r.stdout
    rows = journal_rows(journal)
    assert rows[:len(first)] == first                      # nothing recorded was touched
    runs_of = collections.Counter(rec["row"]["index"] for rec in rows)
    assert sorted(runs_of) == list(range(16)) and set(runs_of.values()) == {1}   # each point ran once
    sessions = {rec["session"] for rec in rows[len(first):]}
    assert len(sessions) == 1 and sessions.isdisjoint({rec["session"] for rec in first})
    assert (tmp_path / "runs.csv").read_bytes() == ref


def test_resume_refuses_a_journal_of_another_sweep(reference, tmp_path):
    import shutil
    spec, _, out = reference
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    other = tmp_path / "other.toml"
    other.write_text(spec.read_text().replace("seed = 5", "seed = 6"))
    r = maglev("sweep", other, "--out", copy, "--resume", "--workers", 1, "--no-progress", check=False)
    assert r.returncode == 2, r.stderr
    assert "records another sweep" in r.stderr and len(r.stderr.splitlines()) == 1
    assert sorted(p.name for p in copy.iterdir()) == sorted(p.name for p in out.iterdir())   # refused first


def test_resume_of_a_finished_sweep_runs_nothing(reference, tmp_path):
    import shutil
    spec, ref, out = reference
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    before = (copy / "journal.jsonl").read_bytes()
    r = maglev("sweep", spec, "--out", copy, "--resume", "--no-progress", "--no-figures")
    assert "16 runs were already recorded; ran 0" in r.stdout
    assert (copy / "journal.jsonl").read_bytes() == before
    assert (copy / "runs.csv").read_bytes() == ref


def test_a_cluster_whose_workers_lack_the_project_is_refused_in_one_line(reference, tmp_path):
    import os
    site = tmp_path / "site" / "maglev"
    site.mkdir(parents=True)
    (site / "__init__.py").write_text("raise ImportError(\"No module named \'maglev\'\")\n")
    cluster = Cluster(tmp_path, workers=1, worker_env={**os.environ, "PYTHONPATH": str(tmp_path / "site")})
    try:
        r = maglev("sweep", reference[0], "--out", tmp_path / "out", "--scheduler", cluster.address,
                   "--no-progress", check=False)
    finally:
        cluster.close()
    assert r.returncode == 1, r.stderr
    assert r.stderr.splitlines()[-1] == (f"maglev sweep: the workers of the cluster at {cluster.address} cannot "
                                         "import this project (No module named 'maglev'): install it on each with "
                                         "pip install 'maglev-ftdo[sweep]'")
    assert not (tmp_path / "out" / "journal.jsonl").read_text().splitlines()[1:]   # no run was recorded
