"""Progress bars (maglev.outputs.progress): on stderr when it is a terminal, absent otherwise, and each bar
counts its command's work to the end."""
from __future__ import annotations

import io
import sys

from maglev.bench import core as bench
from maglev.realtime import jitter
from maglev.cli import jitter as jitter_cli
from maglev.outputs import progress
from maglev.cli import main as cli


class Terminal(io.StringIO):
    def isatty(self):
        return True


class CountingBar:
    """Stands in for a tqdm bar: counts updates, passes written lines through."""

    made = []

    def __init__(self, total, desc, unit="it"):
        self.total, self.desc, self.n, self.closed = total, desc, 0, False
        CountingBar.made.append(self)

    def update(self, n=1):
        self.n += n

    def write(self, text, file=None):
        print(text, file=file or sys.stdout)

    def close(self):
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def test_no_bar_off_a_terminal(tmp_path, capsys):
    assert progress.bar(10, "x").disable
    assert not progress.LoopBar(10, "x").active
    assert cli(["jitter", "--baseline", "--no-rt", "--duration", "0.2", "--no-figures", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err and "period/s" not in err and len(err.splitlines()) == 1


def test_jitter_bar_on_a_terminal_follows_the_loop(tmp_path, monkeypatch):
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    bars = []

    class Recorded(progress.LoopBar):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            bars.append(self)
    monkeypatch.setattr(jitter, "LoopBar", Recorded)
    assert cli(["jitter", "--baseline", "--no-rt", "--duration", "0.3", "--no-figures", "--out", str(tmp_path)]) == 0
    (b,) = bars
    assert b.active and b.bar.total == 300
    assert 100 <= b.bar.n <= 300        # advanced from the slack, at least 100 periods at a time
    assert "jitter:" in term.getvalue()
    # leave=False: the finished bar has cleared its line
    assert term.getvalue().rstrip(" ").endswith("\r")


def test_sweep_bar_counts_every_spread(tmp_path, monkeypatch, capsys):
    CountingBar.made.clear()
    monkeypatch.setattr(jitter_cli, "bar", CountingBar)
    assert cli(["jitter", "--sweep", "--spreads", "0,50,100", "--duration", "23", "--no-figures",
                "--out", str(tmp_path)]) == 0
    (b,) = CountingBar.made
    assert b.total == b.n == 3 and b.closed
    out = capsys.readouterr().out
    assert [line.split(":")[0] for line in out.splitlines() if line.startswith("  spread")] == \
        ["  spread 0 us", "  spread 50 us", "  spread 100 us"]


def test_bench_bar_reaches_its_total(monkeypatch):
    CountingBar.made.clear()
    monkeypatch.setattr(progress, "bar", CountingBar)
    res = bench.run_all(repeats=3, link=False, realtime_seconds=0.05)
    (b,) = CountingBar.made
    assert b.n == b.total == 2 * (3 + 1) + bench.REALTIME_RUNS and b.closed
    assert res["experiment_runs"] == bench.REALTIME_RUNS


def test_a_bar_starts_no_thread(monkeypatch):
    import threading
    monkeypatch.setattr(sys, "stderr", Terminal())
    before = set(threading.enumerate())
    b = progress.bar(10, "x")
    assert not b.disable
    b.update(10)
    b.close()
    assert set(threading.enumerate()) == before
