"""The sweep engine: a sweep's points as Dask tasks, their rows in a journal, a resume from it.

Without a scheduler, a LocalCluster of ``workers`` processes, one thread each, on 127.0.0.1 and
without a dashboard unless asked; with one, the cluster at that address (its workers need this
project installed). A worker that dies has its tasks run again elsewhere (Dask reschedules them).
Every finished point is appended to OUT/journal.jsonl, flushed and fsync'd before the next is taken,
so a Ctrl-C or a kill loses at most the points in flight; a resumed sweep reads the journal and
submits only the points it lacks. maglev.sweeps.stats writes runs.csv, summary.json and the figures
from the journal's rows, sorted by point index: the same bytes whatever the worker count, the order
or the engine. timing.json holds what does differ (wall time, workers, resumed points).
"""
from __future__ import annotations

import json
import os
import re
import secrets
import sys
import time
from pathlib import Path

from maglev.errors import UsageError, message_of
from maglev.sweeps.point import ENGINE_ERROR, make_row, run_point

JOURNAL = "journal.jsonl"
INSTALL_HINT = "pip install 'maglev-ftdo[sweep]'"
CONNECT_TIMEOUT_S = 20


# ------------------------------------------------------------------------------ the journal

class Journal:
    """DIR/journal.jsonl: a header line naming the sweep (its points' digest), then one line per
    finished point, each flushed and fsync'd. A torn last line (a kill mid-write) is dropped on read."""

    def __init__(self, path, digest, total, resume):
        """Opened with resume, an existing journal must be this sweep's (check_resumable)."""
        self.path = Path(path)
        self.rows = {}
        self.lines = 0
        existing = resume and self.path.exists()
        if existing:
            self._read(digest)
        self.f = open(self.path, "a" if existing else "w")
        if not self.lines:
            self._append({"sweep": digest, "points": total})

    def _read(self, digest):
        with open(self.path, "rb") as f:
            raw = f.read()
        good = raw[:raw.rfind(b"\n") + 1]
        if len(good) != len(raw):   # a line that was being written when the process died
            with open(self.path, "r+b") as f:
                f.truncate(len(good))
        for n, line in enumerate(good.decode().splitlines()):
            rec = json.loads(line)
            if n:
                self.rows[rec["row"]["index"]] = rec["row"]
            self.lines += 1

    def _append(self, rec):
        self.f.write(json.dumps(rec) + "\n")
        self.f.flush()
        os.fsync(self.f.fileno())
        self.lines += 1

    def add(self, row, meta):
        self._append({"row": row, **meta})
        self.rows[row["index"]] = row

    def close(self):
        self.f.close()


def check_resumable(path, digest):
    """Refuse (UsageError) to resume into a journal that another sweep wrote; nothing is touched."""
    try:
        with open(path) as f:
            header = f.readline()
    except FileNotFoundError:
        return
    except OSError as exc:
        raise UsageError(f"--resume: cannot read {path}: {exc.strerror or exc}") from None
    try:
        ours = json.loads(header).get("sweep") == digest
    except (ValueError, AttributeError):
        ours = header == ""     # a journal cut before its header was written holds nothing
    if not ours:
        raise UsageError(f"--resume: {path} records another sweep (its points differ from this file's); "
                         "give another --out, or run without --resume to start over")


def done_indices(journal):
    """Points finished for good: ok or failed on the rig (an engine error is tried again)."""
    return {i for i, r in journal.rows.items() if r["status"] != ENGINE_ERROR}


# ------------------------------------------------------------------------------ the engine

_REPR = re.compile(r"""^[A-Za-z_][\w.]*\((['"])(.*)\1,?\)$""", re.S)


def _remote_text(exc):
    """The message of an error raised on a worker, without the repr dask wraps it in."""
    text = message_of(exc)
    m = _REPR.match(text)
    return m.group(2) if m else text


def _warm_up():
    import maglev.experiment.core  # noqa: F401


def require_dask():
    """dask.distributed, or a UsageError naming the extra that installs it."""
    try:
        import dask  # noqa: F401
        from dask import distributed
    except ImportError:
        raise UsageError(f"needs Dask distributed, which is not installed: {INSTALL_HINT}") from None
    return distributed


def usable_cores():
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:   # not Linux
        return os.cpu_count() or 1


class Engine:
    """A Dask client on a LocalCluster (workers) or on an existing scheduler (address)."""

    def __init__(self, workers=None, scheduler=None, dashboard=False):
        import logging

        distributed = require_dask()
        t0 = time.perf_counter()
        self.cluster = None
        if scheduler:
            try:
                self.client = distributed.Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
            except (OSError, TimeoutError) as exc:
                raise RuntimeError(f"--scheduler {scheduler}: cannot reach the Dask scheduler: "
                                   f"{message_of(exc)}") from None
        else:
            import dask
            # The workers' statistical profiler samples the running task's stack 100 times a second;
            # nobody reads it in a sweep, and it costs the runs' time.
            dask.config.set({"distributed.worker.profile.enabled": False})
            # Without the dashboard the scheduler still serves HTTP (health, metrics): on a free port
            # of 127.0.0.1, not on 8787 where another sweep's may be.
            self.cluster = distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address="127.0.0.1:8787" if dashboard else None,
                scheduler_kwargs={} if dashboard else {"dashboard_address": "127.0.0.1:0"},
                silence_logs=logging.ERROR)
            self.client = distributed.Client(self.cluster)
            if dashboard:
                print(f"maglev sweep: dashboard at {self.client.dashboard_link}", flush=True)
        where = f"the cluster at {scheduler}" if scheduler else "the local cluster"
        try:
            self.client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
            # Each worker imports the experiment's modules now, so that the first run of each is
            # not charged for them, and a worker without this project fails here rather than per run.
            self.client.run(_warm_up)
        except TimeoutError:
            self.close()
            raise RuntimeError(f"no worker joined {where} in {CONNECT_TIMEOUT_S} s") from None
        except Exception as exc:   # dask sends a worker's error back as Exception('ImportError("...")')
            self.close()
            raise RuntimeError(f"the workers of {where} cannot import this project ({_remote_text(exc)}): "
                               f"install it on each with {INSTALL_HINT}") from None
        self.start_s = time.perf_counter() - t0
        self.distributed = distributed

    def workers(self):
        return len(self.client.nthreads())

    def run(self, points, on_row, gain_columns):
        """Submit the points; call on_row(row, meta) in the order they finish."""
        tag = secrets.token_hex(4)   # keys unique on a shared cluster, so two sweeps never share a result
        futures = self.client.map(run_point, points, key=[f"maglev-point-{tag}-{p['index']}" for p in points],
                                  pure=False)
        by_key = {f.key: p for f, p in zip(futures, points)}
        for fut in self.distributed.as_completed(futures):
            point = by_key[fut.key]
            try:
                result = fut.result()
                meta = result.pop("_meta")
            except Exception as exc:   # the engine lost it (KilledWorker after repeated deaths, ...)
                result, meta = f"engine: {message_of(exc)}", {}
            on_row(make_row(point, result, gain_columns), meta)
            fut.release()

    def close(self):
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


def _progress(total, initial, disabled):
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, unit="run", desc="maglev sweep", file=sys.stderr,
                disable=disabled, smoothing=0.1, dynamic_ncols=True)


def execute(sweep, out, *, workers=None, scheduler=None, dashboard=False, resume=False, progress=True):
    """Run the points of ``sweep`` (maglev.sweeps.spec.load_sweep) that out/journal.jsonl lacks, with
    ``resume``, or all of them into a new journal; ``out`` is a folder that exists. Returns (rows, timing):
    the journal's rows ({point index: runs.csv row}) and timing.json's dict. maglev.sweeps.stats.finish
    writes the outputs from them."""
    session = secrets.token_hex(4)
    journal = Journal(Path(out) / JOURNAL, sweep.digest, len(sweep.points), resume)
    try:
        done = done_indices(journal)
        todo = [p for p in sweep.points if p["index"] not in done]
        timing = {"points": len(sweep.points), "resumed": len(done), "ran": 0, "session": session,
                  "scheduler": scheduler, "workers": None, "cluster_start_s": None, "wall_s": 0.0,
                  "runs_per_s": None}
        if not todo:
            return journal.rows, timing
        engine = Engine(workers, scheduler, dashboard)
        timing["cluster_start_s"] = engine.start_s
        bar = _progress(len(sweep.points), len(done), not progress)
        t0 = time.perf_counter()
        try:
            timing["workers"] = workers if scheduler is None else engine.workers()

            def on_row(row, meta):
                journal.add(row, {"session": session, **meta})
                timing["ran"] += 1
                bar.update(1)
            engine.run(todo, on_row, sweep.gain_columns)
        finally:
            timing["wall_s"] = time.perf_counter() - t0
            bar.close()
            engine.close()
        timing["runs_per_s"] = timing["ran"] / timing["wall_s"] if timing["wall_s"] > 0 else None
        return journal.rows, timing
    finally:
        journal.close()


def recorded(path):
    """How many points the journal at ``path`` holds (0 if it cannot be read)."""
    try:
        with open(path) as f:
            return max(0, sum(1 for _ in f) - 1)
    except OSError:
        return 0
