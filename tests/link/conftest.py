"""Fixtures: an emulator on a real pty in a thread of this process (fast), and `maglev hil serve` as a
real subprocess (the end-to-end tests)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from maglev.hil import emulator
from maglev.hil import links
from maglev.hil.faults import Faults
from maglev.hil.rig import MaglevRig
from maglev.realtime.emulator_process import EmulatorProcess

sys.path.insert(0, str(Path(__file__).parent))   # lockstep.py, the tests' shared drive pattern


class ThreadEmulator:
    """Emulator.run in a thread, serving `port` (a PtyPort or subclass); stop() wakes and joins it."""

    def __init__(self, kind="serial", port=None, mode="lockstep", faults=None, **kw):
        self.faults = faults or Faults()
        if kind.startswith("can:"):     # any python-can bus, e.g. can:virtual:name
            self.link = links.open_link("can", kind[4:], self.faults)
        else:
            port = port or links.PtyPort()
            cls = links.SerialLink if kind == "serial" else links.SlcanPtyLink
            self.link = cls(port, self.faults)
        self.emu = emulator.Emulator(lambda case: MaglevRig(case=case, seed=0), self.link, mode=mode,
                                     faults=self.faults, linger_s=kw.pop("linger_s", 0.0), **kw)
        self.url = self.link.url
        self._r, self._w = os.pipe()
        self.reason = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        self.reason = self.emu.run(wake_fd=self._r)

    def stop(self):
        if self._r is None:
            return
        if self.thread.is_alive():
            os.write(self._w, b"x")
            self.thread.join(5)
        assert not self.thread.is_alive()
        self.link.close()
        os.close(self._r)
        os.close(self._w)
        self._r = None


@pytest.fixture
def served():
    started = []

    def start(*a, **kw):
        t = ThreadEmulator(*a, **kw)
        started.append(t)
        return t

    yield start
    for t in started:
        t.stop()


class Served(EmulatorProcess):
    """`python -m maglev hil serve ...` as a subprocess (the shared helper), its stderr's event lines
    readable as they come."""

    def __init__(self, *args):
        super().__init__(list(args), stderr=subprocess.PIPE)
        self._seen = []

    def wait_event(self, pred, timeout=10.0):
        """Read stderr's event lines as they come until one satisfies pred; returns it. The lines read
        stay available to events(). A guard kills the emulator (and fails the test) after timeout."""
        guard = threading.Timer(timeout, self.proc.kill)
        guard.start()
        try:
            for line in self.proc.stderr:
                self._seen.append(line)
                if line.startswith("{") and pred(json.loads(line)):
                    return json.loads(line)
        finally:
            guard.cancel()
        raise AssertionError(f"the emulator ended without the awaited event: {''.join(self._seen)}")

    def events(self):
        """The JSON event lines of stderr (after the process ended)."""
        self.proc.wait(10)
        lines = self._seen + self.proc.stderr.read().splitlines(keepends=True)
        return [json.loads(x) for x in lines if x.startswith("{")]


class RunProcess:
    """`maglev run --daq URL --duration 20 --out OUT --no-figures` as a subprocess, killed by a guard
    after 60 s (a hung run fails its test instead of hanging the suite)."""

    def __init__(self, url, out):
        self.proc = subprocess.Popen([sys.executable, "-m", "maglev", "run", "--daq", url, "--duration", "20",
                                      "--out", str(out), "--no-figures"], stderr=subprocess.PIPE, text=True)
        self.seen = []
        self._guard = threading.Timer(60.0, self.proc.kill)
        self._guard.start()

    def logged_at_least(self, seconds):
        """Read its progress lines ("t <seconds logged> s ...") until one reaches `seconds`."""
        for line in self.proc.stderr:
            self.seen.append(line)
            if line.startswith("t ") and float(line.split()[1]) >= seconds:
                return
        raise AssertionError("maglev run ended early: " + "".join(self.seen))

    def finish(self):
        """Wait for it; returns (exit status, all of its stderr)."""
        try:
            rc = self.proc.wait(30)
        finally:
            self._guard.cancel()
            if self.proc.poll() is None:
                self.proc.kill()
        err = "".join(self.seen) + self.proc.stderr.read()
        self.proc.stderr.close()
        return rc, err


@pytest.fixture
def maglev_run():
    """A factory of RunProcess (see there)."""
    return RunProcess


@pytest.fixture
def serve():
    started = []

    def start(*args):
        s = Served(*args)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()
