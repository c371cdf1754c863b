"""The tap of a run: a process of its own beside the log writer that maps the log's shared ring
read-only (maglev.realtime.logstream), takes the new rows every TAP_S and sends every row due at the
stream's rate. Nothing of it runs in the control period.

The publisher is started as ``python -m maglev.scope.tap --publish ...`` by ``Tap``.
"""
from __future__ import annotations

import json
import math
import mmap
import os
import select
import signal
import subprocess
import sys
import time

from maglev.firmware.period import COMMITTED, NCOL
from maglev.hil.tap import UdpTap
from maglev.realtime.logstream import shared_size, shared_views, yield_to_the_loop

from .stream import READY_S, Target, datagram

TAP_S = 0.02             # the publisher's pass: the stream is at most this late


class _Publisher:
    """The tap process: reads the log's shared map (read-only) every TAP_S and sends the rows due."""

    def __init__(self, mem, capacity, parent, dt, target):
        self.map = mmap.mmap(mem, shared_size(capacity), prot=mmap.PROT_READ)
        os.close(mem)
        self.counter, self.rows, self.errors = shared_views(self.map, capacity)
        self.capacity, self.parent, self.dt = capacity, parent, dt
        self.every_s = 1.0 / target.rate_hz
        self.tap = UdpTap(target.address)
        self.next_row = 0
        self.next_t = -math.inf
        self.torn = 0

    def publish(self):
        c, rows, cap, dt = self.counter, self.rows, self.capacity, self.dt
        committed = c[COMMITTED]
        # Rows older than half the ring are history, not worth the race with the period overwriting them.
        r = max(self.next_row, committed - cap // 2)
        while r < committed:
            o = (r % cap) * NCOL
            t = rows[o]
            if t >= self.next_t:
                row = rows[o:o + NCOL].tolist()
                err = self.errors[int(t / dt + 0.5) % cap]
                if c[COMMITTED] - cap > r:     # the period overwrote it while we read: not trusted
                    self.torn += 1
                else:
                    self.next_t = t + self.every_s - 0.5 * dt
                    self.tap.send(datagram(row, err))
            r += 1
            self.next_row = r

    def run(self):
        stop = []
        signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
        print(json.dumps({"ready": True}), flush=True)
        while not stop and os.getppid() == self.parent:
            self.publish()
            time.sleep(TAP_S)
        self.publish()      # the run's last rows
        print(json.dumps({**self.tap.counts, "torn": self.torn}), flush=True)


def _publisher_main(argv):
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C is the run's; it stops us after its own
    yield_to_the_loop()
    host, port, dt, rate, mem, capacity, parent = argv
    try:
        _Publisher(int(mem), int(capacity), int(parent), float(dt),
                   Target(host, int(port), float(rate))).run()
    except Exception as exc:    # a bug: one line, and the run goes on without its stream
        print(f"maglev run: the scope's publisher failed: {exc}", file=sys.stderr)
        return 1
    return 0


class Tap:
    """The control side of a run's tap: the publisher process beside the log writer, started and
    ready (its map taken, its stop signal handled) when this returns."""

    def __init__(self, stream, dt, target):
        self.target = target
        self.counts = None
        self.proc = stream.spawn_reader([sys.executable, "-m", "maglev.scope.tap", "--publish", target.host,
                                         str(target.port), repr(dt), repr(target.rate_hz)],
                                        stdout=subprocess.PIPE, text=True)
        line = ""
        if select.select([self.proc.stdout], [], [], READY_S)[0]:
            line = self.proc.stdout.readline()
        if not line.startswith("{"):
            self.stop()
            raise RuntimeError(f"the scope's publisher did not start within {READY_S:g} s "
                               f"(status {self.proc.returncode})")

    def stop(self, timeout=5.0):
        """End the publisher (after its last pass); {"url", "sent", "errors", "torn"}. Idempotent."""
        if self.counts is not None:
            return self.counts
        self.proc.terminate()
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        last = (out or "").strip().splitlines()[-1:]
        try:
            counts = json.loads(last[0]) if last else None
        except ValueError:
            counts = None
        if counts is None:
            counts = {"sent": None, "errors": None, "failed": f"the publisher ended with status {self.proc.returncode}"}
        self.counts = {"url": self.target.url, **counts}
        return self.counts


if __name__ == "__main__":
    if sys.argv[1:2] == ["--publish"] and len(sys.argv) == 9:
        sys.exit(_publisher_main(sys.argv[2:]))
    sys.exit("python -m maglev.scope.tap --publish is the tap of a run (maglev.scope.tap.Tap); the scope is `maglev scope`")
