"""The tap: UDP datagrams that cannot block or raise into their sender, the stream's objects, the
publisher process that reads the log's shared ring beside its writer, and the URLs."""
from __future__ import annotations

import argparse
import math
import os
import select
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from maglev.firmware.period import COMMITTED, DRAINED, LOG_COLUMNS, LOST, NCOL
from maglev.hil.tap import UdpTap
from maglev.scope.stream import Target, datagram, tap_url
from maglev.scope.tap import Tap, _Publisher
from maglev.realtime.logstream import LogStream
from udp import GUARD_S, closed_port, drain, listener

REPO = Path(__file__).resolve().parents[2]


def test_a_closed_port_never_raises_into_the_sender():
    port = closed_port()
    tap = UdpTap(("127.0.0.1", port))
    for k in range(200):
        tap.send({"timestamp": k * 1e-3, "h_meas": 0.015})
    assert tap.counts == {"sent": 200, "errors": 0}
    tap.close()
    # What the tap avoids: a connected socket turns the ICMP port-unreachable into an exception.
    conn = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    conn.connect(("127.0.0.1", port))
    with pytest.raises(ConnectionRefusedError):
        for _ in range(200):
            conn.send(b"{}")
    conn.close()


def test_a_failed_send_is_counted_not_raised():
    tap = UdpTap(("127.0.0.1", 9))
    tap.sock.close()         # every sendto now fails (EBADF)
    tap.send({"timestamp": 0.0})
    assert tap.counts == {"sent": 0, "errors": 1}


def test_datagrams_are_strict_json_without_the_non_finite_fields():
    sock, port = listener()
    tap = UdpTap(("127.0.0.1", port))
    tap.send({"timestamp": 1.5, "h_true": math.nan, "h_meas": 0.0151, "u": math.inf, "e": -2e-5})
    got = drain(sock, 1)
    assert got == [{"timestamp": 1.5, "h_meas": 0.0151, "e": -2e-5}]
    tap.close()
    sock.close()


def test_the_object_of_a_row_names_the_log_columns_and_scores_e_like_the_metrics():
    row = [0.25, 0.0151, 0.0149, 0.015, 1.5, 2.25, 0.1, 0.12, 2.0, 1e-4]
    d = datagram(row, 3.5e-5)
    assert d["timestamp"] == 0.25 and [d[c] for c in LOG_COLUMNS[1:]] == row[1:]
    assert d["e"] == 0.0151 - 0.015 and d["period_error_us"] == 3.5e-5 * 1e6
    card = datagram([0.25, math.nan] + row[2:], 0.0)       # no truth: the measured h
    assert card["e"] == 0.0149 - 0.015


def fill(stream, n, dt):
    """n rows as a period fills them (column j of row k = k + j/7), with each slot's period error
    (k us) stored first, as the executive does."""
    ring, errs = stream.ring, stream.period_errors
    for k in range(n):
        errs[k % len(errs)] = k * 1e-6
        o = ring.row_offset()
        ring.data[o] = k * dt
        for j in range(1, NCOL):
            ring.data[o + j] = k + j / 7
        ring.commit()


def test_the_publisher_sends_the_rows_due_at_its_rate_and_leaves_the_writer_alone(tmp_path):
    sock, port = listener()
    dt, n = 1e-3, 1500
    with LogStream(tmp_path / "log.csv", 4000) as stream:
        tap = Tap(stream, dt, Target("127.0.0.1", port, rate_hz=100.0))
        fill(stream, n, dt)
        counts = tap.stop()         # its last pass takes whatever it had not sent
        assert stream._counter[COMMITTED] == n
        stats = stream.close()
    got = drain(sock)
    sock.close()
    assert counts == {"url": f"udp://127.0.0.1:{port}?rate=100", "sent": n // 10, "errors": 0, "torn": 0}
    ks = [round(m["timestamp"] / dt) for m in got]
    assert ks == list(range(0, n, 10))
    for k, m in zip(ks, got):
        assert [m[c] for c in LOG_COLUMNS[1:]] == [k + j / 7 for j in range(1, NCOL)]
        assert m["period_error_us"] == pytest.approx(k, abs=1e-9)
        assert m["e"] == m["h_true"] - m["h_ref"]
    # The writer drained every row, none lost: the publisher reads without taking.
    assert stats == {"rows_written": n, "rows_lost": 0, "error": None}
    assert len((tmp_path / "log.csv").read_text().splitlines()) == n + 1


def test_the_publisher_maps_the_ring_read_only(tmp_path):
    with LogStream(tmp_path / "log.csv", 100) as stream:
        fill(stream, 10, 1e-3)
        pub = _Publisher(os.dup(stream._mem), 100, os.getpid(), 1e-3, Target("127.0.0.1", closed_port(), 1000.0))
        with pytest.raises(TypeError):
            pub.counter[DRAINED] = 0
        pub.publish()
        assert pub.tap.counts["sent"] == 10 and stream._counter[LOST] == 0
        pub.tap.close()


CHILD = """
import signal, sys
from maglev.scope.stream import Target
from maglev.scope.tap import Tap
from maglev.realtime.logstream import LogStream
stream = LogStream(sys.argv[1], 100)
tap = Tap(stream, 1e-3, Target("127.0.0.1", int(sys.argv[2])))
print(tap.proc.pid, flush=True)
signal.pause()
"""


def test_the_publisher_ends_when_the_run_dies(tmp_path):
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path / "log.csv"), str(closed_port())],
                             cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        assert select.select([child.stdout], [], [], GUARD_S)[0]
        pid = int(child.stdout.readline())
        publisher = os.pidfd_open(pid)     # our grandchild: readable once it has exited
        child.kill()                       # kill -9: no cleanup in the run
        child.wait()
        try:
            assert select.select([publisher], [], [], GUARD_S)[0], f"the publisher {pid} outlived its run"
        finally:
            os.close(publisher)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stdout.close()


@pytest.mark.parametrize("text, where", [
    ("udp://127.0.0.1:9870", ("127.0.0.1", 9870, 200.0)),
    ("UDP://localhost:5000?rate=50", ("127.0.0.1", 5000, 50.0)),
    ("udp://10.1.2.3:9000?rate=1000", ("10.1.2.3", 9000, 1000.0)),
])
def test_tap_urls(text, where):
    t = tap_url(text)
    assert (t.host, t.port, t.rate_hz) == where


@pytest.mark.parametrize("text, says", [
    ("tcp://127.0.0.1:9870", "expected udp://HOST:PORT"),
    ("127.0.0.1:9870", "expected udp://HOST:PORT"),
    ("udp://127.0.0.1", "expected udp://HOST:PORT"),
    ("udp://:9870", "expected udp://HOST:PORT"),
    ("udp://127.0.0.1:0", "the port must be a UDP port number"),
    ("udp://127.0.0.1:99999", "the port must be a UDP port number"),
    ("udp://127.0.0.1:9870?rat=5", "unknown option 'rat'; valid: rate"),
    ("udp://127.0.0.1:9870?rate=0", "rate must be"),
    ("udp://127.0.0.1:9870?rate=nan", "rate must be"),
])
def test_bad_tap_urls_say_what_is_wrong(text, says):
    with pytest.raises(argparse.ArgumentTypeError, match=says.replace("?", r"\?")):
        tap_url(text)


def test_publisher_entry_refuses_other_arguments():
    r = subprocess.run([sys.executable, "-m", "maglev.scope.tap"], cwd=REPO, capture_output=True, text=True,
                       timeout=GUARD_S)
    assert r.returncode == 1 and "maglev scope" in r.stderr
