"""Helpers of the sweep tests: tiny sweep files, the CLI as a subprocess, a real Dask cluster."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HANG_GUARD_S = 120
POLL_S = 0.02

# 16 runs (8 perturbed plants x 2 noise seeds) of 2 s per controller: long enough to be caught in
# flight, short enough for the whole file to take seconds.
SMALL = """
[sweep]
seed = 5
seeds = 2
draws = 8
duration = 2.0

[perturb]
mass = { pct = 10 }
gamma = { pct = 10 }
noise = { pct = 30, dist = "normal" }
"""


def write_spec(folder, text=SMALL, name="small.toml"):
    p = Path(folder) / name
    p.write_text(text)
    return p


def maglev(*argv, check=True, **kw):
    env = {k: v for k, v in os.environ.items() if k != "MAGLEV_TRACEBACK"}
    r = subprocess.run([sys.executable, "-m", "maglev", *map(str, argv)], cwd=REPO, capture_output=True,
                       text=True, stdin=subprocess.DEVNULL, env=env, timeout=HANG_GUARD_S, **kw)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def journal_rows(path):
    """The journal's point lines (header skipped), as parsed JSON."""
    import json
    try:
        lines = Path(path).read_text().splitlines()
    except FileNotFoundError:
        return []
    return [json.loads(x) for x in lines[1:] if x.endswith("}")]


def wait_for(predicate, what, timeout=HANG_GUARD_S):
    """Poll until predicate() is true; the timeout only guards a hang."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(POLL_S)


class Cluster:
    """A real `dask scheduler` and `dask worker` processes on 127.0.0.1, each in its own session so
    that one worker (its nanny and its process) can be killed alone."""

    def __init__(self, tmp, workers=2, worker_env=None):
        self.file = Path(tmp) / "scheduler.json"
        self.procs = []
        self.scheduler = self._spawn("distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                                     "--no-dashboard", "--scheduler-file", self.file)
        wait_for(lambda: self.file.exists() and self.file.read_text().strip().endswith("}"), "the scheduler file")
        import json
        self.address = json.loads(self.file.read_text())["address"]
        self.workers = [self._spawn("distributed.cli.dask_worker", "--scheduler-file", self.file, "--host",
                                    "127.0.0.1", "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                                    env=worker_env) for _ in range(workers)]
        from distributed import Client
        with Client(self.address, timeout="30s") as c:
            c.wait_for_workers(workers, timeout=60)

    def _spawn(self, module, *args, env=None):
        # Not from the repository's folder: a worker imports the project as installed (or not at all).
        p = subprocess.Popen([sys.executable, "-m", module, *map(str, args)], cwd=self.file.parent,
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True, env=env)
        self.procs.append(p)
        return p

    def kill_worker(self, i):
        os.killpg(self.workers[i].pid, signal.SIGKILL)
        self.workers[i].wait(timeout=HANG_GUARD_S)

    def close(self):
        for p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
                except ProcessLookupError:
                    pass


