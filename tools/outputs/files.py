"""Output folders and files that are either whole or absent, and refusals made before a run starts.

    out = prepare_out_dir(args.out, force=args.force, replace=REFUSE, who="maglev run")   # before the run
    check_log_fits(rows, NCOL, "--duration 1e9 s at 1000 Hz")                            # before allocating
    with deferred_interrupt():                 # Ctrl-C while writing: files complete, then exit 130
        with atomic_open(out / "metrics.json") as f:
            f.write(text)
        write_log_csv(out / "proposed.csv", log)

Every refusal is a maglev.errors.UsageError (exit status 2) of one line naming the path; every write
error is an OSError of one line naming the final file (never the temporary one).

``--format`` is one rule for every command that draws: a comma-separated set of figure formats
(png, svg, pdf: each figure is written in each) and, where the command writes one, ``mat`` (a MAT
file, maglev.outputs.matfile). The CSV logs are always written: they are what the run streams.
"""
from __future__ import annotations

import contextlib
import fnmatch
import functools
import os
import signal
import sys
import tempfile
from pathlib import Path

from maglev.firmware.control import LAWS
from maglev.errors import UsageError, require
from maglev.options import OptionError

FIGURE_FORMATS = ("png", "svg", "pdf")
MAT = "mat"

# The files the project's commands write, by kind: what an earlier run may have left in a folder.
KINDS = {
    "logs": tuple(f"{law}.csv" for law in LAWS) + tuple(f"log_{law}.csv" for law in LAWS),
    "metrics": ("metrics.json",),
    "timing": ("timing.json",),
    "jitter": ("jitter.json", "jitter_hist.*", "sweep.json", "sweep.*"),
    "figures": ("fig*.png", "fig*.svg", "fig*.pdf"),
    "mat": ("*.mat",),
    "runs": ("runs.csv",),
    "summary": ("summary.json",),
    "journal": ("journal.jsonl",),
}
REMOVE = "remove"    # a deterministic simulation can be run again: replace what it left, say so
REFUSE = "refuse"    # a rig measurement cannot: keep it unless --force
_KERNEL_FS = ("/proc", "/sys", "/dev")
LOG_CAP_BYTES = 8 << 30


def _say(who, text):
    print(f"{who}: {text}", file=sys.stderr, flush=True)


def stale_files(folder, kinds=None):
    """The files of the given kinds (all by default) already in ``folder``, sorted by name."""
    patterns = [p for k in (KINDS if kinds is None else kinds) for p in KINDS[k]]
    try:
        names = [e.name for e in os.scandir(folder) if e.is_file(follow_symlinks=False) or e.is_symlink()]
    except FileNotFoundError:
        return []
    return sorted(n for n in names if any(fnmatch.fnmatchcase(n, p) for p in patterns))


def prepare_out_dir(path, kinds=None, force=False, replace=REMOVE, who="maglev"):
    """Make ``path`` a writable folder free of an earlier run's outputs, or refuse (UsageError).

    Checks, in this order, none of which starts anything: a kernel file system (/proc, /sys, /dev), a
    path that is not a folder, a folder that cannot be created, one that cannot be written (probed by
    creating and removing a file, which also finds a read-only file system). Then the files of the
    project's ``kinds`` already there: with ``replace=REMOVE`` (or ``force``) they are removed, with one
    line on stderr naming them; with ``replace=REFUSE`` the folder is refused unless ``force``."""
    if path is None or str(path) == "":
        raise UsageError("--out: an output folder is needed")
    p = Path(path)
    real = os.path.realpath(p)
    kernel = next((k for k in _KERNEL_FS if real == k or real.startswith(k + "/")), None)
    if kernel is not None:
        raise UsageError(f"--out {path}: {kernel} is a kernel file system, not a place for outputs")
    if p.exists() and not p.is_dir():
        raise UsageError(f"--out {path}: is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {path}: cannot create the folder: {exc.strerror or exc}") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".maglev-probe-", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UsageError(f"--out {path}: cannot write in this folder: {exc.strerror or exc}") from None
    stale = stale_files(p, kinds)
    if not stale:
        return p
    listed = ", ".join(stale)
    if replace == REFUSE and not force:
        raise UsageError(f"--out {path} holds the outputs of an earlier run ({listed}): "
                         "pass --force to replace them, or choose another folder")
    for name in stale:
        try:
            os.unlink(p / name)
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise UsageError(f"--out {path}: cannot remove the earlier run's {name}: {exc.strerror or exc}") from None
    _say(who, f"removed the earlier run's {listed} from {path}")
    return p


def prepare_out_file(path, option="--out"):
    """Check that a single output file can be written at ``path`` (its folder is created), or refuse
    (UsageError) before anything runs."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {path}: is a folder; give a file name")
    if p.parent.exists() and not p.parent.is_dir():
        raise UsageError(f"{option} {path}: {p.parent} is a file, not a folder")
    try:
        prepare_out_dir(p.parent, kinds=())
    except UsageError as exc:
        raise UsageError(str(exc).replace(f"--out {p.parent}", f"{option} {path}", 1)) from None
    return p


def format_option(mat=True):
    """The argparse type of --format: a tuple of the formats named, in the order of FIGURE_FORMATS
    then mat. ``mat``: whether this command writes a MAT file. Asking for one without scipy is refused
    here, at once, with the extra that installs it."""
    valid = FIGURE_FORMATS + ((MAT,) if mat else ())

    def parse(text):
        names = [n.strip().lower() for n in text.split(",")]
        bad = [n for n in names if n not in valid]
        if bad or not text.strip():
            raise OptionError(f"{text!r}: give one or more of {', '.join(valid)}, comma-separated (e.g. svg,mat)")
        if MAT in names:
            try:
                require("scipy", "mat")
            except UsageError as exc:
                raise OptionError(str(exc)) from None
        return tuple(f for f in valid if f in names)
    return parse


def chosen_formats(formats, no_figures):
    """(figure formats, whether to write the MAT file) from --format (None: png) and --no-figures,
    which contradict each other when --format names a figure format."""
    if formats is None:
        return (() if no_figures else FIGURE_FORMATS[:1]), False
    figures = tuple(f for f in formats if f != MAT)
    if no_figures and figures:
        raise UsageError(f"--no-figures and --format {','.join(figures)}: choose one (--format mat alone writes "
                         "no figures)")
    return figures, MAT in formats


@contextlib.contextmanager
def atomic_open(path, mode="w", **kwargs):
    """A file that appears at ``path`` only once it is complete: written under a temporary name in the
    same folder, fsync'd, then renamed over ``path``. On any failure (Ctrl-C included) the temporary
    file is removed and ``path`` keeps what it had; an OSError names ``path``."""
    path = Path(path)
    if "r" in mode or "+" in mode or "a" in mode:
        raise ValueError(f"atomic_open: mode {mode!r} must be a write mode ('w' or 'wb')")
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
        with os.fdopen(fd, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)     # mkstemp's 0600 is for a name nobody should see, not for the result
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise OSError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def atomic_write_text(path, text):
    with atomic_open(path, "w") as f:
        f.write(text)


def write_log_csv(path, log):
    """A log (rows of LOG_COLUMNS, e.g. an (N, 10) numpy array) as the CSV maglev.realtime.logstream streams,
    atomically."""
    from maglev.realtime.logstream import HEADER, format_rows

    step = 10_000   # rows per chunk: neither the text nor the floats of a long log exist all at once
    with atomic_open(path, "w") as f:
        f.write(HEADER)
        for i in range(0, len(log), step):
            chunk = log[i:i + step]
            values = chunk.ravel().tolist() if hasattr(chunk, "ravel") else [x for row in chunk for x in row]
            f.write(format_rows(values, len(chunk)))


@contextlib.contextmanager
def deferred_interrupt(signals=(signal.SIGINT, signal.SIGTERM), who="maglev"):
    """While the block writes outputs, SIGINT/SIGTERM are remembered instead of raised; after it, if
    one came, KeyboardInterrupt is raised (exit status 130) with the files complete. A second signal
    of the same kind still interrupts at once, for a write that hangs."""
    came = []
    old = {}

    def remember(signum, frame):
        came.append(signum)
        signal.signal(signum, old[signum])
        _say(who, "interrupt received: finishing the output files first")
    try:
        for sig in signals:
            old[sig] = signal.signal(sig, remember)
    except ValueError:   # not the main thread: signals are not delivered here anyway
        pass
    try:
        yield came
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    if came:
        raise KeyboardInterrupt


def software_provenance():
    """The software half of a run's provenance: package version, git commit, command line, Python
    and numpy versions."""
    import platform
    from importlib import metadata

    import numpy

    try:
        version = metadata.version("maglev-ftdo")
    except metadata.PackageNotFoundError:
        version = None
    return {"version": version, "commit": _git_commit(), "command": sys.argv,
            "python": platform.python_version(), "numpy": numpy.__version__}


@functools.lru_cache(maxsize=1)
def _git_commit():
    """HEAD of the checkout the package runs from, or None (an installed wheel, no git). Asked once
    per process: a sweep's worker runs thousands of experiments."""
    import subprocess

    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                           text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() or None if r.returncode == 0 else None


def mem_available():
    """MemAvailable in bytes, or None where /proc/meminfo does not say."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _size(n):
    for unit, scale in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n:.0f} B"


def check_log_fits(rows, cols, what, bytes_per_value=8):
    """Refuse (UsageError) a log of ``rows`` x ``cols`` values kept in memory that would take more
    than half of the available memory or 8 GiB; ``what`` says which options asked for it."""
    need = rows * cols * bytes_per_value
    avail = mem_available()
    limit = LOG_CAP_BYTES if avail is None else min(LOG_CAP_BYTES, avail // 2)
    if need > limit:
        which = "8 GiB" if limit == LOG_CAP_BYTES else f"half of the {_size(avail)} of memory available"
        raise UsageError(f"{what}: the log would need {_size(need)} ({rows:.4g} rows of {cols} values), "
                         f"more than {which}; shorten the run")
