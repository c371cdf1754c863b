"""``maglev sweep``: Monte Carlo robustness and gain sweeps on Dask distributed.

    maglev sweep SPEC --out DIR [--workers N | --scheduler ADDRESS] [--resume] [--dashboard]
    maglev sweep SPEC --out DIR --export INDEX     # the rig and gains files of one point
    maglev sweep SPEC --out DIR --bench            # throughput 1 vs 2 workers, overhead vs direct

SPEC is a sweep file (maglev.sweep.spec, docs/sweeps.md) or the name of one in tools/sweeps/. Each point
runs maglev.experiment.core.run_experiment, the code of ``maglev experiment``, once per controller (a
controller that fails does not stop the others), so a row equals that experiment run with the same
inputs bit for bit; ``--export`` writes the files that make ``maglev experiment`` run it.

Engine: without --scheduler a LocalCluster of --workers processes, one thread each, on 127.0.0.1 and
without a dashboard unless --dashboard; with it, the cluster at that address (its workers need this
project installed). Points go to Dask as tasks; a worker that dies has its tasks run again elsewhere
(Dask reschedules them). Every finished point is appended to DIR/journal.jsonl, flushed and fsync'd
before the next is taken, so a Ctrl-C or a kill loses at most the points in flight; --resume reads
the journal and submits only the points it lacks. runs.csv, summary.json and the figures are written
from the journal at the end, sorted by point index: the same bytes whatever the worker count, the
order or the engine. timing.json holds what does differ (wall time, workers, resumed points).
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
from maglev.experiment.metrics import metrics_of
from maglev.options import positive_int
from maglev.outputs.files import REMOVE, atomic_write_text, chosen_formats, format_option, prepare_out_dir
from maglev.sweep.spec import experiment_command, inputs_of, load_sweep, point_files

JOURNAL = "journal.jsonl"
OUTPUT_KINDS = ("runs", "summary", "figures", "timing")
INSTALL_HINT = "pip install 'maglev-ftdo[sweep]'"
CONNECT_TIMEOUT_S = 20
# What a point's row says when the engine, not the run, lost it (a worker died too often, a bug):
# --resume runs such points again, unlike a run that failed on the rig.
ENGINE_ERROR = "error"


def add_arguments(p):
    p.add_argument("spec", metavar="SPEC", help="sweep TOML file, or a bundled sweep name (tools/sweeps/)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--workers", type=positive_int,
                   help="local worker processes (default: the usable cores); not with --scheduler")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--dashboard", action="store_true", help="serve the local cluster's dashboard (:8787)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="keep the runs already recorded in --out; run the rest")
    mode.add_argument("--export", type=int, metavar="INDEX",
                      help="write point INDEX's rig and gains files in --out and print its maglev experiment command")
    mode.add_argument("--bench", action="store_true",
                      help="measure runs/s with 1 and 2 workers and the overhead against run_experiment")
    p.add_argument("--format", type=format_option(), metavar="FMT[,FMT]",
                   help="png, svg, pdf (figures) and mat (runs.mat), comma-separated (default png)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


# ------------------------------------------------------------------------------ one point (on a worker)

def run_point(point):
    """Run every controller of a point; returns {law: {"status", "cause", "metrics"}} and "_meta"."""
    from maglev.drivers.rig import rig_from_dict
    from maglev.firmware.params import GAIN_CLASSES
    from maglev.experiment.core import RunAborted, run_experiment

    t0 = time.perf_counter()
    rig = rig_from_dict(point["rig"], where=f"point {point['index']}")
    gains = {law: GAIN_CLASSES[law](**g) for law, g in point["gains"].items()}
    out = {}
    for law in point["controllers"]:
        try:
            m = run_experiment(case=point["case"], controllers=(law,), duration=point["duration"], dt=point["dt"],
                               seed=point["seed"], rig=rig, gains=gains, estimators=point["estimators"],
                               figures=False)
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
    lost the point)."""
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


def _dask():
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

        distributed = _dask()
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
    """Run the sweep's missing points into out/journal.jsonl; returns (journal rows, timing dict)."""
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


# ------------------------------------------------------------------------------ the command

def _check_engine_args(args):
    if args.scheduler is not None and args.workers is not None:
        raise UsageError("--workers sizes the local cluster; with --scheduler the cluster's own workers run "
                         "the sweep: give one of them")
    if args.scheduler is not None and args.dashboard:
        raise UsageError("--dashboard serves the local cluster's dashboard; a --scheduler serves its own")
    if args.scheduler is not None:
        addr = args.scheduler
        host, sep, port = addr.split("://", 1)[-1].rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536 or \
                ("://" in addr and not addr.startswith(("tcp://", "tls://", "inproc://"))):
            raise UsageError(f"--scheduler {addr!r}: expected tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)")


def export_point(sweep, index, out):
    if not 0 <= index < len(sweep.points):
        raise UsageError(f"--export {index}: the sweep has points 0..{len(sweep.points) - 1}")
    point = sweep.points[index]
    folder = prepare_out_dir(Path(out) / f"point-{index}", who="maglev sweep")
    rig_text, gains_text = point_files(point)
    atomic_write_text(folder / "rig.toml", rig_text)
    atomic_write_text(folder / "gains.toml", gains_text)
    print(f"maglev sweep: point {index}: wrote {folder / 'rig.toml'} and {folder / 'gains.toml'}; its run:")
    for line in experiment_command(point, folder / "rig.toml", folder / "gains.toml", folder):
        print(line)
    return 0


def finish(sweep, out, rows, timing, *, fmt=("png",), mat=False, who="maglev sweep"):
    """Write runs.csv, summary.json, the figures in each of ``fmt``, runs.mat (``mat``) and timing.json
    from the journal's rows."""
    from maglev.outputs.files import deferred_interrupt
    from maglev.sweep.stats import format_summary, summarize, write_runs_csv

    ordered = [rows[p["index"]] for p in sweep.points if p["index"] in rows]
    summary = summarize(sweep, ordered)
    with deferred_interrupt(who=who):
        write_runs_csv(Path(out) / "runs.csv", ordered, sweep)
        atomic_write_text(Path(out) / "summary.json", json.dumps(summary, indent=2) + "\n")
        if fmt:
            from maglev.sweep.stats import plot_sweep
            plot_sweep(out, sweep, ordered, fmt)
        if mat:
            from maglev.outputs.matfile import write_mat
            from maglev.sweep.stats import columns
            write_mat(Path(out) / "runs.mat", {"runs": {c: [r.get(c) for r in ordered] for c in columns(sweep)}},
                      summary)
        atomic_write_text(Path(out) / "timing.json", json.dumps(timing, indent=2) + "\n")
    return summary, format_summary(summary)


def main(args):
    sweep = load_sweep(args.spec)
    _check_engine_args(args)
    figure_formats, mat = chosen_formats(args.format, args.no_figures)
    if args.export is not None:
        return export_point(sweep, args.export, args.out)
    _dask()
    if args.bench:
        from maglev.sweep.bench import bench
        return bench(sweep, args.out, workers=args.workers, scheduler=args.scheduler, progress=not args.no_progress)
    if args.resume:
        check_resumable(Path(args.out) / JOURNAL, sweep.digest)
    kinds = OUTPUT_KINDS if args.resume else OUTPUT_KINDS + ("journal",)
    prepare_out_dir(args.out, kinds=kinds, replace=REMOVE, who="maglev sweep")
    workers = args.workers or (None if args.scheduler else usable_cores())
    where = args.scheduler or f"a local cluster of {workers} worker{'s' * (workers != 1)}"
    print(f"maglev sweep: {len(sweep.points)} runs of {', '.join(sweep.controllers)} from {sweep.path} on {where}",
          flush=True)
    try:
        rows, timing = execute(sweep, args.out, workers=workers, scheduler=args.scheduler, dashboard=args.dashboard,
                               resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        n = _recorded(Path(args.out) / JOURNAL)
        print(f"maglev sweep: {n} of {len(sweep.points)} runs recorded in {Path(args.out) / JOURNAL}; "
              "the same command with --resume runs the rest", file=sys.stderr, flush=True)
        raise
    if timing["resumed"]:
        print(f"maglev sweep: {timing['resumed']} runs were already recorded; ran {timing['ran']}", flush=True)
    summary, table = finish(sweep, args.out, rows, timing, fmt=figure_formats, mat=mat)
    print(table)
    lost = [r["index"] for r in rows.values() if r["status"] == ENGINE_ERROR]
    failed = sum(r["status"] == "failed" for r in rows.values())
    rate = f", {timing['runs_per_s']:.2f} runs/s" if timing["runs_per_s"] else ""
    extra = (", figures" if figure_formats else "") + (", runs.mat" if mat else "")
    print(f"wrote {Path(args.out) / 'runs.csv'}, summary.json{extra} "
          f"in {timing['wall_s']:.1f} s{rate}; {failed} of {len(rows)} runs failed (runs.csv: status, cause)")
    if lost:
        print(f"maglev sweep: the engine lost {len(lost)} runs (first: point {lost[0]}); --resume runs them "
              "again", file=sys.stderr)
        return 1
    return 0


def _recorded(path):
    try:
        with open(path) as f:
            return max(0, sum(1 for _ in f) - 1)
    except OSError:
        return 0
