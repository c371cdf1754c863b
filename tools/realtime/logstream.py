"""A log that leaves the control process while the run goes on: a LogRing in shared memory, drained
into a CSV by a writer process.

    stream = LogStream(path, capacity_rows)
    period = ControlPeriod(..., log=stream.ring)     # the period fills stream.ring.data, then commit()s
    ...  err = stream.poll()                         # in the executive's slack: None or one line
    stats = stream.close(timeout)                    # {"rows_written", "rows_lost", "error"}

Why a process and not a thread: a thread formatting rows would hold the GIL for up to the switch
interval (5 ms) at a time and so delay the 1 kHz loop. The writer is a fresh interpreter (not a fork:
it inherits none of the DAQ's file descriptors, locks or real-time settings); the ring is a memfd
mapped by both, so no named segment exists and nothing is left behind whatever kills either process.

The CSV is the one ``maglev experiment`` writes (header ``t [s],h_true [m],...``, values as repr, which
reads back to the same double, NaN as ``nan``). The writer only ever writes whole rows; each pass
(every POLL_S) goes straight to the kernel with os.write, so a kill -9 of both processes loses at most
that pass, and it fsyncs every FSYNC_S. When the control process dies, the writer sees its pipe close
(or its parent change), drains what is left in the ring, fsyncs and exits: a kill -9 of the control
process loses nothing it had committed.

Rows the control process overwrote before the writer took them are counted (``rows_lost``), never
dropped silently. A full disk (ENOSPC) or the file-size limit (EFBIG; SIGXFSZ is ignored so that the
write fails instead of killing the writer) truncates the file back to its last whole row and stops
the writing; ``poll()`` then returns the error, which names the file.

After the rows the map holds one double per row slot, ``period_errors``, which the executive fills
with each slot's lateness when a live view is on (maglev.scope.tap). ``spawn_reader`` starts such a view's
publisher beside the writer, on the same map: it only reads, so the writer's slots stay the writer's.
"""
from __future__ import annotations

import errno
import json
import mmap
import os
import select
import signal
import subprocess
import sys
import time

from maglev.firmware.period import COMMITTED, COUNTER_SLOTS, DRAINED, LOG_COLUMNS, LOG_UNITS, LOST, NCOL, LogRing

POLL_S = 0.1           # the writer's pass: rows reach the kernel at most this late
FSYNC_S = 1.0          # and the disk at most this late
READY_S = 10.0         # how long LogStream waits for its writer to start
ERROR = 3              # counter slot the writer sets to 1 when it has stopped on an error
_SLOTS = COUNTER_SLOTS + 1
_HEAD = 8 * _SLOTS     # the counter slots, then the rows
HEADER = ",".join(f"{c} [{u}]" for c, u in zip(LOG_COLUMNS, LOG_UNITS)) + "\n"


def shared_size(capacity_rows):
    """Bytes of the shared map: the counter slots, the rows, one period error per row slot."""
    return _HEAD + 8 * (NCOL + 1) * capacity_rows


def shared_views(buf, capacity_rows):
    """(counter as int64, rows as doubles, period errors as doubles) over a map of shared_size bytes."""
    mv = memoryview(buf)
    rows_end = _HEAD + 8 * NCOL * capacity_rows
    return (mv[:_HEAD].cast("q"), mv[_HEAD:rows_end].cast("d"),
            mv[rows_end:rows_end + 8 * capacity_rows].cast("d"))


def format_rows(values, nrows):
    """CSV text of ``nrows`` rows from a flat sequence of doubles: repr reads back to the same double."""
    r = repr
    return "".join(",".join(map(r, values[i * NCOL:(i + 1) * NCOL])) + "\n" for i in range(nrows))


class LogStream:
    """The control side: owns the shared ring and the writer process."""

    def __init__(self, path, capacity_rows):
        capacity_rows = int(capacity_rows)
        if capacity_rows < 1:
            raise ValueError(f"log stream {path}: the ring needs at least one row, got {capacity_rows}")
        self.path = os.fspath(path)
        size = shared_size(capacity_rows)
        # Opened here, so that a file that cannot be written is refused at once, by name.
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise OSError(f"cannot write the log {self.path}: {exc.strerror or exc}") from None
        mem = -1
        try:
            try:
                os.write(fd, HEADER.encode())
            except OSError as exc:
                raise OSError(f"cannot write the log {self.path}: {exc.strerror or exc}") from None
            try:
                mem = os.memfd_create("maglev-log", 0)
                os.ftruncate(mem, size)
                self._map = mmap.mmap(mem, size)
                ctl_r, self._ctl_w = os.pipe()          # closed by us (or by our death): the writer's cue
                self._status_r, status_w = os.pipe()    # the writer's error line and final stats
                try:
                    self._proc = subprocess.Popen(
                        [sys.executable, "-m", "maglev.realtime.logstream", "--writer", str(mem), str(fd), str(ctl_r),
                         str(status_w), str(capacity_rows), str(os.getpid()), self.path],
                        pass_fds=(mem, fd, ctl_r, status_w), stdin=subprocess.DEVNULL,
                        stdout=subprocess.DEVNULL)
                finally:
                    os.close(ctl_r)
                    os.close(status_w)
            except OSError as exc:
                raise OSError(f"cannot start the log writer for {self.path}: {exc.strerror or exc}") from None
        except BaseException:
            if mem >= 0:
                os.close(mem)
            raise
        finally:
            os.close(fd)
        self._mem = mem               # kept for spawn_reader until close()
        self.capacity = capacity_rows
        os.set_blocking(self._status_r, False)
        self._counter, rows, self.period_errors = shared_views(self._map, capacity_rows)
        self.ring = LogRing(capacity_rows, buffer=rows, counter=self._counter)
        self.error = None
        self._status = b""
        self._stats = None
        self._checks = 0
        # Wait until the writer has the ring mapped, so that a ring of a few seconds is enough from the
        # first row on (starting an interpreter takes a few tens of milliseconds).
        deadline = time.monotonic() + READY_S
        while not any(m.get("ready") for m in self._messages()):
            if self._read_status(block_until=deadline) or time.monotonic() >= deadline:
                self._proc.kill()
                self._proc.wait()
                os.close(self._mem)
                raise OSError(f"the log writer for {self.path} did not start within {READY_S:g} s")

    @property
    def pid(self):
        return self._proc.pid

    def spawn_reader(self, argv, **popen):
        """Start a process that reads the ring beside the writer: ``argv`` + the map's memfd, the
        ring's capacity and this process's pid (so that it can stop when we die). It must not write
        the map; stopping it is the caller's."""
        if self._stats is not None:
            raise ValueError(f"log stream {self.path} is closed")
        return subprocess.Popen([*argv, str(self._mem), str(self.capacity), str(os.getpid())],
                                pass_fds=(self._mem,), stdin=subprocess.DEVNULL, **popen)

    def poll(self):
        """None while the writer is writing; otherwise one line saying why it is not. Never blocks:
        one shared-memory read, and a waitpid every 64 calls."""
        if self.error is not None or self._stats is not None:
            return self.error
        if self._counter[ERROR]:
            self._read_status()
            self.error = self._error_line() or f"the log writer for {self.path} stopped"
            return self.error
        self._checks += 1
        if self._checks & 63 == 0 and self._proc.poll() is not None:
            self._read_status()
            self.error = self._error_line() or (f"the log writer for {self.path} died "
                                                f"(exit status {self._proc.returncode})")
        return self.error

    def _read_status(self, block_until=None):
        """Take what the writer has sent; with ``block_until`` wait for something first. True at EOF."""
        if block_until is not None:
            left = block_until - time.monotonic()
            if left <= 0 or not select.select([self._status_r], [], [], left)[0]:
                return False
        while True:
            try:
                chunk = os.read(self._status_r, 65536)
            except BlockingIOError:
                return False
            if not chunk:
                return True
            self._status += chunk

    def _messages(self):
        out = []
        for line in self._status.decode(errors="replace").splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                continue
        return out

    def _error_line(self):
        return next((m["error"] for m in self._messages() if m.get("error")), None)

    def close(self, timeout=5.0):
        """Let the writer drain the ring, fsync and exit; its counts. Idempotent."""
        if self._stats is not None:
            return self._stats
        os.close(self._mem)
        os.close(self._ctl_w)     # rows are published by commit() only: a half-filled row stays out
        deadline = time.monotonic() + timeout
        finished = False
        while not finished and time.monotonic() < deadline:
            finished = self._read_status(block_until=deadline)
        try:
            self._proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
            finished = False
        os.close(self._status_r)
        final = next((m for m in reversed(self._messages()) if "rows_written" in m), None)
        error = self._error_line()
        if final is None or not finished:
            error = error or f"the log writer for {self.path} did not finish within {timeout:g} s"
            final = {"rows_written": None, "rows_lost": int(self._counter[LOST])}
        self._stats = {"rows_written": final["rows_written"], "rows_lost": final["rows_lost"], "error": error}
        self.error = error
        return self._stats

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --------------------------------------------------------------------------------------- the writer

class _Writer:
    def __init__(self, mem, fd, ctl, status, capacity, parent, path):
        self.fd, self.ctl, self.status, self.capacity, self.parent, self.path = fd, ctl, status, capacity, parent, path
        self.map = mmap.mmap(mem, shared_size(capacity))
        os.close(mem)
        self.counter, self.rows, _ = shared_views(self.map, capacity)
        self.drained = 0
        self.lost = 0
        self.written = 0
        self.failed = None
        self.size = os.lseek(fd, 0, os.SEEK_END)    # the header the control side wrote
        self.synced_at = time.monotonic()

    def report(self, **msg):
        try:
            os.write(self.status, (json.dumps(msg) + "\n").encode())
        except OSError:
            pass     # the control process is gone: the file is what counts

    def take(self):
        """The rows committed since the last pass, as text; counts the ones overwritten meanwhile."""
        committed = self.counter[COMMITTED]
        start = max(self.drained, committed - self.capacity)
        if committed <= start:
            return "", 0
        cap = self.capacity
        values = []
        k = start
        while k < committed:            # at most two contiguous pieces of the ring
            off = k % cap
            n = min(committed - k, cap - off)
            values.extend(self.rows[off * NCOL:(off + n) * NCOL].tolist())
            k += n
        # Rows the producer may have overwritten while they were copied are not trusted.
        now = self.counter[COMMITTED]
        torn = max(0, now - cap - start)
        if torn:
            del values[:min(torn, committed - start) * NCOL]
        self.lost += (start - self.drained) + min(torn, committed - start)
        self.drained = committed
        self.counter[DRAINED] = committed
        self.counter[LOST] = self.lost
        return format_rows(values, len(values) // NCOL), len(values) // NCOL

    def write(self, text, nrows):
        if self.failed or not nrows:
            return
        data = text.encode()
        done = 0
        try:
            while done < len(data):
                done += os.write(self.fd, data[done:])
        except OSError as exc:
            # Back to the last whole row that reached the file, then stop writing.
            whole = data.rfind(b"\n", 0, done) + 1
            os.ftruncate(self.fd, self.size + whole)
            self.size += whole
            self.written += data.count(b"\n", 0, whole)
            why = {errno.ENOSPC: "the disk is full", errno.EFBIG: "the file-size limit was reached",
                   errno.EDQUOT: "the disk quota is exhausted"}.get(exc.errno, exc.strerror or str(exc))
            self.failed = (f"log {self.path}: {why}; kept the {self.written} whole rows written before, "
                           "the rest of the run is not in it")
            self.counter[ERROR] = 1
            self.report(error=self.failed)
            return
        self.size += len(data)
        self.written += nrows

    def sync(self, force=False):
        now = time.monotonic()
        if force or now - self.synced_at >= FSYNC_S:
            try:
                os.fsync(self.fd)
            except OSError:
                pass     # a file system without fsync (a pipe, /dev/null) keeps what the kernel has
            self.synced_at = now

    def run(self):
        self.report(ready=True)
        while True:
            ready = select.select([self.ctl], [], [], POLL_S)[0]
            gone = os.getppid() != self.parent
            if ready:
                gone = gone or os.read(self.ctl, 64) == b""
            self.write(*self.take())
            self.sync(force=gone)
            if gone:
                break
        self.report(rows_written=self.written, rows_lost=self.lost)
        os.close(self.fd)


def yield_to_the_loop():
    """For a helper process of the control loop (the writer, a live view's publisher): inherited
    SCHED_FIFO or a pinned CPU belong to the loop, not to its helpers; and a helper has the ring's
    seconds of slack where the loop has none, so it yields to it."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    except (OSError, AttributeError):
        pass
    try:
        os.nice(10)
    except OSError:
        pass


def _writer_main(argv):
    # Ctrl-C reaches the whole foreground group; the writer stops when the control process does.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    yield_to_the_loop()
    mem, fd, ctl, status, capacity, parent = (int(a) for a in argv[:6])
    try:
        _Writer(mem, fd, ctl, status, capacity, parent, argv[6]).run()
    except Exception as exc:     # a bug or an unforeseen error: one line to the control side, no traceback
        try:
            os.write(status, (json.dumps({"error": f"the log writer for {argv[6]} failed: {exc}"}) + "\n").encode())
        except OSError:
            pass
        return 1
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--writer"]:
        sys.exit(_writer_main(sys.argv[2:]))
    sys.exit("python -m maglev.realtime.logstream is the log writer of maglev.realtime.logstream.LogStream")
