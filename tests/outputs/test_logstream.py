"""maglev.realtime.logstream: the log leaves the control process while it runs and survives its death."""
from __future__ import annotations

import csv
import gc
import inspect
import json
import os
import resource
import signal
import subprocess
import sys
import time
import tracemalloc
from array import array
from pathlib import Path

import numpy as np
import pytest

from maglev.firmware.period import COUNTER_SLOTS, LOG_COLUMNS, LOG_UNITS, NCOL, LogRing
from maglev.realtime.logstream import HEADER, LogStream


def fill(ring, k):
    """Row k of the fake run: t = k ms, column j = k + j/7 (17 significant digits), h_true NaN (a real
    card), as the ControlPeriod fills a row: then commit()."""
    o = ring.row_offset()
    d = ring.data
    d[o] = k * 1e-3
    for j in range(2, 10):
        d[o + j] = k + j / 7
    d[o + 1] = float("nan")
    ring.commit()


FILL = inspect.getsource(fill)   # the child scripts fill the same rows


def expected(n):
    k = np.arange(n, dtype=float)
    out = np.empty((n, NCOL))
    out[:, 0] = k * 1e-3
    out[:, 1] = np.nan
    for j in range(2, 10):
        out[:, j] = [i + j / 7 for i in range(n)]
    return out


def experiment_csv(log):
    header = ",".join(f"{c} [{u}]" for c, u in zip(LOG_COLUMNS, LOG_UNITS))
    return header + "\n" + "".join(",".join(map(repr, row)) + "\n" for row in log.tolist())


def read_log(path):
    text = Path(path).read_text()
    assert text.startswith(HEADER) and HEADER.startswith("t [s],h_true [m],h_meas [m],")
    assert text.endswith("\n"), "a partial last row"
    rows = list(csv.reader(text.splitlines()[1:]))
    assert all(len(r) == NCOL for r in rows)
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    assert a.shape == (len(rows), NCOL)
    return a


def same(a, b):
    return np.array_equal(a, b, equal_nan=True)


def gone(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"   # a zombie wrote its last byte
    except FileNotFoundError:
        return True


def wait_gone(pid, limit=20.0):
    end = time.monotonic() + limit
    while not gone(pid):
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


def test_rows_stream_in_the_experiment_format(tmp_path):
    path = tmp_path / "proposed.csv"
    with LogStream(path, 500) as s:      # room for every row: nothing can be lost, however slow the writer
        assert Path(path).read_text() == HEADER     # the header is there before the first row
        for k in range(500):
            fill(s.ring, k)
            assert s.poll() is None
        stats = s.close()
    assert stats == {"rows_written": 500, "rows_lost": 0, "error": None}
    assert same(read_log(path), expected(500))
    # Bit for bit the experiment's CSV: the units header, then repr of every double
    assert Path(path).read_text() == experiment_csv(expected(500))


CHILD = FILL + """
import sys, time
from maglev.realtime.logstream import LogStream
s = LogStream(sys.argv[1], 2000)
print(s.pid, flush=True)
t0 = time.monotonic()
for k in range(10**7):
    fill(s.ring, k)
    if k % 100 == 99:
        print(k + 1, flush=True)         # rows committed so far
    # 1 kHz on absolute deadlines; the rows' own t is the fake clock k * 1 ms
    time.sleep(max(0.0, t0 + (k + 1) * 1e-3 - time.monotonic()))
"""


def test_kill_9_of_the_control_process_keeps_every_committed_row(tmp_path):
    path = tmp_path / "proposed.csv"
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        writer = int(p.stdout.readline())
        committed = 0
        while committed < 700:
            committed = int(p.stdout.readline())
    finally:
        p.kill()
        p.wait()
    assert wait_gone(writer), "the writer did not exit after its parent died"
    a = read_log(path)
    assert len(a) >= committed
    assert same(a, expected(len(a)))
    assert np.all(np.diff(a[:, 0]) > 0)


FULL = FILL + """
import json, sys
from maglev.realtime.logstream import LogStream
# 200 rows (16 kB: the ring is a memfd, a file under the limit too) hold more than 20 kB of text
s = LogStream(sys.argv[1], 200)
import time
for k in range(200):
    fill(s.ring, k)
end = time.monotonic() + 30
while s.poll() is None and time.monotonic() < end:   # the executive would poll in its slack
    time.sleep(0.01)
print(json.dumps({"poll": s.poll(), "stats": s.close()}))
"""


def test_file_size_limit_stops_at_a_whole_row_and_names_the_file(tmp_path):
    path = tmp_path / "proposed.csv"
    limit = 20_000

    def cap():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    r = subprocess.run([sys.executable, "-c", FULL, str(path)], capture_output=True, text=True,
                       preexec_fn=cap, timeout=60)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    out = json.loads(r.stdout)
    err = out["stats"]["error"]
    assert out["poll"] == err and str(path) in err and "file-size limit" in err and "\n" not in err
    assert os.path.getsize(path) <= limit
    a = read_log(path)
    assert out["stats"]["rows_written"] == len(a) > 0
    assert same(a, expected(len(a)))


def test_a_writer_that_falls_behind_counts_the_rows_it_lost(tmp_path):
    path = tmp_path / "proposed.csv"
    s = LogStream(path, 8)
    os.kill(s.pid, signal.SIGSTOP)       # the writer takes nothing while 100 rows go through 8 slots
    try:
        for k in range(100):
            fill(s.ring, k)
    finally:
        os.kill(s.pid, signal.SIGCONT)
    stats = s.close()
    assert stats == {"rows_written": 8, "rows_lost": 92, "error": None}
    assert s.ring.lost == 92
    assert same(read_log(path), expected(100)[92:])


def test_a_log_that_cannot_be_created_is_one_line_naming_it(tmp_path):
    bad = tmp_path / "no" / "such" / "dir" / "x.csv"
    with pytest.raises(OSError) as e:
        LogStream(bad, 10)
    assert str(bad) in str(e.value) and "\n" not in str(e.value)


def _allocations(loop):
    loop(200)
    gc.collect()
    gc.disable()
    try:
        tracemalloc.start()
        loop(10_000)
        before_mem = tracemalloc.get_traced_memory()[0]
        before = gc.get_count()
        loop(10_000)
        after = gc.get_count()
        grown = tracemalloc.get_traced_memory()[0] - before_mem
        tracemalloc.stop()
    finally:
        gc.enable()
    return before, after, grown


@pytest.mark.parametrize("shared", [False, True])
def test_row_offset_and_commit_allocate_nothing(shared):
    cap = 1000
    if shared:
        ring = LogRing(cap, buffer=memoryview(bytearray(8 * NCOL * cap)).cast("d"),
                       counter=memoryview(bytearray(8 * COUNTER_SLOTS)).cast("q"))
    else:
        ring = LogRing(cap)

    def loop(n):
        for _ in range(n):
            ring.data[ring.row_offset()] = 1.5
            ring.commit()

    def empty(n):
        for _ in range(n):
            pass
    b0, a0, g0 = _allocations(empty)
    before, after, grown = _allocations(loop)
    # the tuple gc.get_count() returns is itself tracked: compare with the empty loop's
    assert tuple(x - y for x, y in zip(after, before)) == tuple(x - y for x, y in zip(a0, b0))
    assert grown - g0 < 1024
    if shared:
        assert ring.counter[0] == ring.written == 200 + 20_000


def test_ring_buffer_must_hold_its_rows():
    with pytest.raises(ValueError, match="holds 10 doubles"):
        LogRing(2, buffer=array("d", [0.0] * 10))
    assert len(LOG_COLUMNS) == NCOL
