"""The scope's process: it binds the stream's port on 127.0.0.1, drains it before each frame and draws
at FPS frames/s (``show``, the body of ``maglev scope``), and ``Viewer``, which starts it beside a run
(``maglev run --scope``).
"""
from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time

from maglev.realtime.emulator_process import end_child
from maglev.errors import UsageError

from .stream import HIL_PORT, READY_S, RUN_PORT
from .view import FPS, WINDOW_S, Scope, offscreen_figure, window_figure


class Receiver:
    """The viewer's end of the stream: a UDP socket bound to 127.0.0.1:port, drained without waiting."""

    def __init__(self, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # Room for a second of a stalled viewer's datagrams (the kernel caps it at net.core.rmem_max).
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind(("127.0.0.1", port))
        except OSError as exc:
            self.sock.close()
            raise UsageError(f"--port {port}: cannot listen on 127.0.0.1:{port} ({exc.strerror or exc}; another "
                             "scope or PlotJuggler on it?)") from None
        self.sock.setblocking(False)
        self.port = port
        self.bad = 0

    def pump(self, scope):
        """Feed every datagram waiting to ``scope``; counts the ones that are not stream objects."""
        sock = self.sock
        while True:
            try:
                data = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            try:
                ok = scope.feed(json.loads(data))
            except ValueError:
                ok = False
            if not ok:
                self.bad += 1

    def close(self):
        self.sock.close()


def live(scope, receiver, fps=FPS, duration=None, window=False, clock=time.monotonic, stop=None):
    """Pump and draw at ``fps`` until ``stop`` (a list) gets an item, the window is closed, or
    ``duration`` s have passed; then a last frame of what had come. The window's GUI events are
    served between frames."""
    stop = stop if stop is not None else []
    closed = []
    if window:
        scope.fig.canvas.mpl_connect("close_event", lambda _: closed.append(True))
    period = 1.0 / fps
    start = clock()
    end = start + duration if duration is not None else math.inf
    due = start
    while not stop and not closed:
        receiver.pump(scope)
        scope.frame()
        if window:
            scope.fig.canvas.flush_events()
        due += period
        now = clock()
        if now >= end:
            break
        if due < now:
            due = now        # late: the next frame at once, no burst to catch up
        elif window:
            scope.fig.canvas.start_event_loop(due - now)
        else:
            time.sleep(due - now)
    if not closed:
        receiver.pump(scope)
        scope.frame()


class Viewer:
    """``maglev scope`` as a child process of ``maglev run --scope``: started and ready (its port
    bound, its window up) before the run opens its DAQ, ended when the run ends."""

    def __init__(self, port, extra=()):
        self._err = tempfile.TemporaryFile(mode="w+")    # a pipe nobody reads could fill and block it
        self.proc = subprocess.Popen([sys.executable, "-m", "maglev", "scope", "--port", str(port), *extra],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._err,
                                     text=True)
        line = ""
        if select.select([self.proc.stdout], [], [], READY_S)[0]:
            line = self.proc.stdout.readline()
        if not line.startswith("{"):
            status = self._end()
            text = self._stderr().strip().splitlines()
            why = text[-1].removeprefix("maglev scope: ") if text else "no message"
            if status == 2:
                raise UsageError(f"--scope: {why}")
            raise RuntimeError(f"--scope: the viewer did not start within {READY_S:g} s "
                               f"(status {status}): {why}")
        self.url = json.loads(line)["scope"]

    def _end(self):
        status = end_child(self.proc, sig=signal.SIGTERM)   # a closed window, not a Ctrl-C: status 0
        self.proc.stdout.close()
        return status

    def _stderr(self):
        self._err.seek(0)
        text = self._err.read()
        self._err.close()
        return text

    def stop(self):
        """End the viewer; what it said (its frame count) goes to our stderr."""
        self._end()
        sys.stderr.write(self._stderr())


def show(kind="run", port=None, window_s=WINDOW_S, fps=FPS, offscreen=False, duration=None, screenshot=None) -> int:
    """Listen on 127.0.0.1:``port`` (default by ``kind``: RUN_PORT, or HIL_PORT for the emulator's
    truth) and draw until SIGTERM, the window is closed or ``duration`` s have passed. The first stdout
    line, once the port is bound and the window up, is {"scope": URL}; the frame count goes to stderr
    at the end, and the last frame to ``screenshot`` (a PNG) when given."""
    port = port or (HIL_PORT if kind == "hil" else RUN_PORT)
    fig = offscreen_figure(kind) if offscreen else window_figure(kind)
    receiver = Receiver(port)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    try:
        scope = Scope(fig, kind, window_s, source=f"udp://127.0.0.1:{port}")
        if not offscreen:
            import matplotlib.pyplot as plt
            plt.show(block=False)
        scope.frame()
        try:
            os.nice(10)      # beside a run, the loop comes first
        except OSError:
            pass
        t0 = time.monotonic()
        try:
            print(json.dumps({"scope": f"udp://127.0.0.1:{port}"}), flush=True)
            live(scope, receiver, fps=fps, duration=duration, window=not offscreen, stop=stop)
        finally:
            wall = time.monotonic() - t0
            rate = scope.frames / wall if wall > 0 else 0.0
            print(f"maglev scope: {scope.frames} frames in {wall:.1f} s ({rate:.1f} frames/s), {scope.datagrams} "
                  f"datagrams ({receiver.bad} not understood)", file=sys.stderr, flush=True)
            if screenshot:
                scope.screenshot(screenshot)
    finally:
        receiver.close()
    return 0
