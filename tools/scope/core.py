"""``maglev scope``: the live scope of a run (or of the emulator's truth), and the tap that feeds it.

    maglev run --daq hil-serial:/dev/pts/N --scope --out runs/1     # the run, with the scope window beside it
    maglev run --daq hil-serial:/dev/pts/N --tap --out runs/1       # the stream only (PlotJuggler, maglev scope)
    maglev scope                                                    # attach to a run's stream (port 9870)
    maglev hil serve --link serial --mode realtime --tap            # the emulator's truth stream (port 9871) ...
    maglev scope --hil                                              # ... and its scope
    maglev scope --offscreen --duration 30 --screenshot scope.png   # draw without a display
    maglev scope --bench                                            # frames/s of the drawing loop

The stream is JSON over UDP, one flat object per datagram with a ``timestamp`` in seconds (maglev.hil.tap),
which PlotJuggler's UDP server reads as it is. A run's objects carry the log's columns by their CSV
names, plus ``e`` (the tracking error the metrics score: true h - h_r where the rig has a truth,
measured h - h_r on a real card) and ``period_error_us`` (the slot's start minus its deadline, as in
timing.json); the emulator's carry its truth (h_true, h_dot_true, u_applied, Delta_true,
disturbance). docs/scope.md has the fields, the PlotJuggler set-up and the design.

Nothing of this runs in the control period. The period already writes each row to the log's shared
ring (maglev.realtime.logstream), and the executive stores each slot's period error beside it; the publisher is
a process of its own that maps the same memory read-only, takes the new rows every TAP_S, and sends
every row due at the stream's rate (200 per second by default). The viewer is another process: it
binds the port, drains it before each frame and draws at FPS frames/s with blitting, the axes and
their limits drawn only when the data leaves them (or has shrunk inside them for a while).
"""
from __future__ import annotations

import argparse
import json
import math
import mmap
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import deque
from urllib.parse import parse_qsl

from maglev.firmware.period import COMMITTED, LOG_COLUMNS, NCOL
from maglev.hil.tap import UdpTap
from maglev.errors import UsageError
from maglev.realtime.logstream import shared_size, shared_views, yield_to_the_loop

RUN_PORT = 9870          # PlotJuggler's UDP server's own default
HIL_PORT = 9871          # the emulator's truth stream
RATE_HZ = 200.0          # datagrams per second of stream time, by default
TAP_S = 0.02             # the publisher's pass: the stream is at most this late
FPS = 25.0               # the viewer's frame rate
WINDOW_S = 5.0           # the viewer's rolling window
READY_S = 30.0           # how long `maglev run --scope` waits for its viewer (matplotlib's first import is slow)
MAX_POINTS = 20_000      # per series: the window's points at up to 4 kHz; a bound on memory, not a view setting
REDRAW_MIN_S = 0.5       # at most two full redraws a second, whatever the data does
SHRINK_S = 2.0           # an axis whose data has used under a quarter of it for this long is rescaled
PAD = 0.25               # of the data's span, either side, when an axis is rescaled

# The panels: (y label, ((field, legend label, scale to the label's unit, matplotlib format), ...)).
PANELS = {
    "run": (
        ("h [mm]", (("h_meas", "h measured", 1e3, "C0"), ("h_true", "h true", 1e3, "C1"),
                    ("h_ref", "h_r", 1e3, "k--"))),
        ("e [um]", (("e", "e = h - h_r", 1e6, "C0"),)),
        ("u [V]", (("u", "u", 1.0, "C0"),)),
        ("Delta [m/s^2]", (("Delta_hat", "Delta_hat", 1.0, "C0"), ("Delta_true", "Delta true", 1.0, "k--"))),
        ("Delta* [m/s^3]", (("Delta_star", "Delta*", 1.0, "C0"),)),
        ("period error [us]", (("period_error_us", "start - deadline", 1.0, "C3"),)),
    ),
    "hil": (
        ("h [mm]", (("h_true", "h true", 1e3, "C1"),)),
        ("u applied [V]", (("u_applied", "u applied", 1.0, "C0"),)),
        ("Delta [m/s^2]", (("Delta_true", "Delta true", 1.0, "k"),)),
    ),
}


# ----------------------------------------------------------------------------------- stream URLs

def port_number(text: str) -> int:
    """--port, --scope-port: a UDP port, 1..65535."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"must be a UDP port number 1..65535, got {text!r}")
    return v


class Target:
    """Where a tap sends: a resolved IPv4 (host, port) and the datagram rate."""

    def __init__(self, host, port, rate_hz=RATE_HZ):
        self.host, self.port, self.rate_hz = host, port, rate_hz

    @property
    def address(self):
        return (self.host, self.port)

    @property
    def url(self):
        return f"udp://{self.host}:{self.port}?rate={self.rate_hz:g}"


def tap_url(text: str) -> Target:
    """--tap: ``udp://HOST:PORT[?rate=HZ]`` (HOST an IPv4 address or a name, resolved once here, so
    that sending never waits for a resolver)."""
    scheme, sep, rest = text.partition("://")
    if not sep or scheme.lower() != "udp":
        raise argparse.ArgumentTypeError(f"{text!r}: expected udp://HOST:PORT, e.g. udp://127.0.0.1:{RUN_PORT}")
    where, _, query = rest.partition("?")
    host, sep, port = where.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"{text!r}: expected udp://HOST:PORT, e.g. udp://127.0.0.1:{RUN_PORT}")
    try:
        port = port_number(port)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: the port {exc}") from None
    rate = RATE_HZ
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key != "rate":
            raise argparse.ArgumentTypeError(f"{text!r}: unknown option {key!r}; valid: rate")
        try:
            rate = float(value)
        except ValueError:
            rate = math.nan
        if not (math.isfinite(rate) and 0.0 < rate <= 1e5):
            raise argparse.ArgumentTypeError(f"{text!r}: rate must be datagrams per second, 0 < rate <= 100000, "
                                             f"got {value!r}")
    try:
        info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: cannot resolve the host {host!r} to an IPv4 address "
                                         f"({exc})") from None
    return Target(info[0][4][0], port, rate)


def run_target(args):
    """The tap of ``maglev run`` from --scope, --scope-port and --tap (None: no stream)."""
    if args.scope and args.tap is not None:
        raise UsageError("--scope and --tap: give one (--scope publishes to 127.0.0.1:--scope-port and shows it; "
                         "--tap publishes without a window)")
    if args.scope_port is not None and not args.scope:
        raise UsageError(f"--scope-port {args.scope_port}: only with --scope (--tap takes the address in its URL)")
    if args.scope:
        return Target("127.0.0.1", args.scope_port or RUN_PORT)
    return args.tap


def add_run_arguments(p):
    """The options ``maglev run`` takes for its live stream."""
    p.add_argument("--scope", action="store_true",
                   help="show the live scope beside the run (a matplotlib window: h and h_r, e, u, Delta_hat, "
                        "Delta*, period error); it closes when the run ends")
    p.add_argument("--scope-port", type=port_number, metavar="P",
                   help=f"--scope: the loopback UDP port between the run and its window (default {RUN_PORT})")
    p.add_argument("--tap", nargs="?", const=tap_url(f"udp://127.0.0.1:{RUN_PORT}"), type=tap_url, metavar="URL",
                   help=f"publish the live stream without a window, to udp://HOST:PORT[?rate=HZ] (default "
                        f"udp://127.0.0.1:{RUN_PORT}, {RATE_HZ:g} datagrams/s): for PlotJuggler's UDP server "
                        "or `maglev scope`")


def datagram(row, period_error):
    """The stream's object of one log row (LOG_COLUMNS order) and its slot's period error (s)."""
    d = {"timestamp": row[0]}
    d.update(zip(LOG_COLUMNS[1:], row[1:]))
    h_true = d["h_true"]
    d["e"] = (h_true if h_true == h_true else d["h_meas"]) - d["h_ref"]
    d["period_error_us"] = period_error * 1e6
    return d


# ------------------------------------------------------------------------------------- the tap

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
        self.proc = stream.spawn_reader([sys.executable, "-m", "maglev.scope.core", "--publish", target.host,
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



# ------------------------------------------------------------------------------------- the view

class Scope:
    """The scope's figure: one panel per PANELS entry, a rolling window of ``window_s`` seconds of
    stream time ending at the newest datagram (x = t - t_newest), lines redrawn by blitting.

    ``figure``: a matplotlib Figure with a canvas (a pyplot window's, or an Agg one off-screen).
    ``clock``: seconds, for the rescaling schedule and the frame rate shown.
    """

    def __init__(self, figure, kind="run", window_s=WINDOW_S, clock=time.monotonic, source=""):
        self.fig = figure
        self.kind = kind
        self.panels = PANELS[kind]
        self.window_s = window_s
        self.clock = clock
        self.source = source
        self.t = deque(maxlen=MAX_POINTS)
        self.series = {line[0]: deque(maxlen=MAX_POINTS) for _, lines in self.panels for line in lines}
        self.datagrams = 0
        self.frames = 0
        self.full_draws = 0
        self._bg = None
        self._last_full = -math.inf
        self._frame_times = deque(maxlen=64)
        self.axes = figure.subplots(len(self.panels), 1, sharex=True, squeeze=False)[:, 0]
        self.lines = []        # (axes index, line, field, scale)
        for i, (ax, (ylabel, lines)) in enumerate(zip(self.axes, self.panels)):
            for field, label, scale, fmt in lines:
                line, = ax.plot([], [], fmt, lw=1.0, label=label, animated=True)
                self.lines.append((i, line, field, scale))
            ax.set_ylabel(ylabel)
            ax.grid(True, lw=0.4, alpha=0.5)
            ax.set_xlim(-window_s, 0.0)
            ax.set_ylim(0.0, 1.0)
            if len(lines) > 1:
                ax.legend(loc="upper left", fontsize="small", ncol=len(lines))
        self.axes[-1].set_xlabel("t - t_newest [s]")
        self._ylim = [None] * len(self.axes)
        self._tight_since = [None] * len(self.axes)
        figure.text(0.01, 0.995, f"maglev scope ({kind})  {source}", va="top", ha="left", fontsize="small")
        # Redrawn every frame, so kept short: glyphs are rendered anew each time.
        self.status = figure.text(0.99, 0.995, "", va="top", ha="right", fontsize="small", animated=True)
        # Fixed margins, not tight_layout: that would fit the empty axes' tick labels, not the data's.
        figure.subplots_adjust(left=0.12, right=0.98, top=0.95, bottom=0.6 / _figsize(kind)[1], hspace=0.3)
        figure.align_ylabels(self.axes)
        figure.canvas.mpl_connect("draw_event", self._on_draw)

    # ------------------------------------------------------------------------------ data
    def feed(self, msg) -> bool:
        """Take one stream object; False (and nothing kept) without a finite numeric timestamp."""
        t = msg.get("timestamp") if isinstance(msg, dict) else None
        if not _number(t):
            return False
        if self.t and t < self.t[-1]:       # a new run, or the emulator was reset: start over
            self.t.clear()
            for d in self.series.values():
                d.clear()
        self.t.append(t)
        for field, d in self.series.items():
            v = msg.get(field)
            d.append(float(v) if _number(v) else math.nan)
        self.datagrams += 1
        return True

    def _trim(self):
        t = self.t
        if not t:
            return
        start = t[-1] - self.window_s
        while t[0] < start:
            t.popleft()
            for d in self.series.values():
                d.popleft()

    # ----------------------------------------------------------------------------- drawing
    def frame(self):
        """Draw one frame: the lines' new data, then a blit (or a full draw when an axis is rescaled)."""
        import numpy as np

        now = self.clock()
        self._frame_times.append(now)
        self._trim()
        n = len(self.t)
        x = np.fromiter(self.t, float, n) - (self.t[-1] if n else 0.0)
        ys = [[] for _ in self.axes]
        for i, line, field, scale in self.lines:
            y = np.fromiter(self.series[field], float, n) * scale
            line.set_data(x, y)
            ys[i].append(y)
        rescaled = self._rescale(now, [np.concatenate(v) for v in ys])
        self.status.set_text(self._status_text())
        canvas = self.fig.canvas
        if rescaled or self._bg is None:
            self._last_full = now
            self.full_draws += 1
            canvas.draw()               # the background, then (draw_event) the lines on it
        else:
            canvas.restore_region(self._bg)
            self._draw_animated()
            # Only what changed goes to the screen: the panels and the status line, not the margins,
            # ticks and labels around them (a window toolkit's copy costs by the pixel).
            for ax in self.axes:
                canvas.blit(ax.bbox)
            canvas.blit(self.status.get_window_extent())
        self.frames += 1

    def _on_draw(self, event):
        self._bg = self.fig.canvas.copy_from_bbox(self.fig.bbox)
        self._draw_animated()

    def _draw_animated(self):
        for i, line, _, _ in self.lines:
            self.axes[i].draw_artist(line)
        self.fig.draw_artist(self.status)

    def _rescale(self, now, ys):
        """New y limits where the data left an axis, or used under a quarter of it for SHRINK_S;
        at most once per REDRAW_MIN_S. True when one changed."""
        import numpy as np

        if now - self._last_full < REDRAW_MIN_S and self._bg is not None:
            return False
        changed = False
        for i, y in enumerate(ys):
            y = y[np.isfinite(y)]
            if y.size == 0:
                continue
            lo, hi = float(y.min()), float(y.max())
            cur = self._ylim[i]
            out = cur is None or lo < cur[0] or hi > cur[1]
            tight = cur is not None and (hi - lo) < 0.25 * (cur[1] - cur[0])
            if tight and self._tight_since[i] is None:
                self._tight_since[i] = now
            elif not tight:
                self._tight_since[i] = None
            if out or (tight and now - self._tight_since[i] >= SHRINK_S):
                span = hi - lo
                if span <= 1e-9 * max(1.0, abs(lo), abs(hi)):    # a constant: a band around it
                    span = max(abs(lo), abs(hi)) or 1.0
                self._ylim[i] = (lo - PAD * span, hi + PAD * span)
                self.axes[i].set_ylim(*self._ylim[i])
                self._tight_since[i] = None
                changed = True
        return changed

    def _status_text(self):
        ft = self._frame_times
        fps = (len(ft) - 1) / (ft[-1] - ft[0]) if len(ft) > 1 and ft[-1] > ft[0] else 0.0
        if not self.t:
            return "waiting for data"
        return f"t = {self.t[-1]:.3f} s   {fps:.0f} frames/s"

    def screenshot(self, path):
        """The canvas as last drawn (background and lines), as a PNG."""
        import numpy as np
        from matplotlib import image

        image.imsave(path, np.asarray(self.fig.canvas.buffer_rgba()))


def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def offscreen_figure(kind):
    """A Figure on an Agg canvas, no display needed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=_figsize(kind), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _figsize(kind):
    return (8.0, 1.3 * len(PANELS[kind]) + 0.8)


def window_figure(kind):
    """A figure in a window of matplotlib's interactive backend; UsageError when there is none."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=_figsize(kind), num="maglev scope")
    if getattr(fig.canvas, "required_interactive_framework", None) is None:
        plt.close(fig)
        where = "DISPLAY is not set" if sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) else \
            f"matplotlib's backend is {plt.get_backend()}"
        raise UsageError(f"no window to draw in ({where}): --offscreen draws without one, or point "
                         "PlotJuggler at the stream (docs/scope.md)")
    return fig


# ------------------------------------------------------------------------------ the live loop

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
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdout.close()
        return self.proc.returncode

    def _stderr(self):
        self._err.seek(0)
        text = self._err.read()
        self._err.close()
        return text

    def stop(self):
        """End the viewer; what it said (its frame count) goes to our stderr."""
        self._end()
        sys.stderr.write(self._stderr())


# --------------------------------------------------------------------------------------- bench

def synthetic_stream(n, rate=RATE_HZ, seed=0, kind="run"):
    """``n`` stream objects at ``rate`` per second that look like a run's (or the emulator's): the
    reference's shape, noise of the rig's size from a seeded generator. For the bench and tests."""
    import numpy as np

    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    h_ref = 0.015 + 0.0025 * np.sin(2 * math.pi * 0.2 * t)
    h_true = h_ref + 2e-5 * rng.standard_normal(n)
    delta = 0.5 * np.sin(2 * math.pi * 0.5 * t) + (t >= 20.0) * 1.5
    u = 1.8 + 0.05 * rng.standard_normal(n)
    if kind == "hil":
        cols = {"h_true": h_true, "h_dot_true": np.gradient(h_true, t) if n > 1 else 0 * t, "u_applied": u,
                "Delta_true": delta, "disturbance": delta}
    else:
        cols = {"h_true": h_true, "h_meas": h_true + 1.5e-5 * rng.standard_normal(n), "h_ref": h_ref,
                "u": u, "u_d": u * u, "Delta_hat": delta + 0.05 * rng.standard_normal(n), "Delta_true": delta,
                "Delta_star": 2.0 + 0.2 * np.abs(rng.standard_normal(n)), "s": 1e-4 * rng.standard_normal(n),
                "period_error_us": np.abs(20.0 + 15.0 * rng.standard_normal(n))}
        cols["e"] = cols["h_true"] - h_ref
    names = list(cols)
    return [{"timestamp": float(t[i]), **{k: float(cols[k][i]) for k in names}} for i in range(n)]


def bench(kind="run", frames=300, fps=FPS, rate=RATE_HZ, window_s=WINDOW_S):
    """Frames/s of the drawing loop off-screen (Agg), fed a synthetic stream at ``rate``: per frame,
    1/fps s of datagrams, then one frame. Reports the frame time's percentiles and the full redraws."""
    per_frame = max(1, int(round(rate / fps)))
    warm = int(window_s * rate)                 # a full window before the clock starts
    stream = synthetic_stream(warm + frames * per_frame, rate, seed=0, kind=kind)
    scope = Scope(offscreen_figure(kind), kind, window_s, clock=time.perf_counter, source="bench")
    for msg in stream[:warm]:
        scope.feed(msg)
    scope.frame()
    full0 = scope.full_draws
    times = []
    full_times = []
    clock = time.perf_counter
    t_all = clock()
    for i in range(frames):
        t0 = clock()
        for msg in stream[warm + i * per_frame:warm + (i + 1) * per_frame]:
            scope.feed(msg)
        before = scope.full_draws
        scope.frame()
        dt = clock() - t0
        (full_times if scope.full_draws > before else times).append(dt)
    total = clock() - t_all
    times.sort()

    def ms(xs, q):
        return round(xs[min(len(xs) - 1, int(q * len(xs)))] * 1e3, 3) if xs else None
    return {"kind": kind, "frames": frames, "frames_per_s": round(frames / total, 1),
            "points_per_line": len(scope.t), "lines": len(scope.lines), "datagrams_per_frame": per_frame,
            "blit_frame_ms": {"p50": ms(times, 0.5), "p99": ms(times, 0.99), "max": ms(times, 1.0)},
            "full_redraws": scope.full_draws - full0,
            "full_redraw_ms_mean": round(sum(full_times) / len(full_times) * 1e3, 3) if full_times else None,
            "backend": "agg (off-screen)"}


# ----------------------------------------------------------------------------------------- CLI

def add_arguments(p):
    p.add_argument("--port", type=port_number,
                   help=f"the UDP port on 127.0.0.1 to listen on (default {RUN_PORT}, or {HIL_PORT} with --hil)")
    p.add_argument("--hil", action="store_true",
                   help="show the emulator's truth stream (maglev hil serve --tap): h, u applied, Delta true")
    p.add_argument("--window", type=_positive("seconds", 3600), default=WINDOW_S, metavar="S",
                   help=f"rolling window, seconds of stream time (default {WINDOW_S:g})")
    p.add_argument("--fps", type=_positive("frames per second", 200), default=FPS,
                   help=f"frames per second (default {FPS:g})")
    p.add_argument("--offscreen", action="store_true", help="draw without a window (Agg): no display needed")
    p.add_argument("--duration", type=_positive("seconds", 1e6), metavar="S", help="stop after S s (default: until "
                   "the window is closed, Ctrl-C or SIGTERM)")
    p.add_argument("--screenshot", metavar="FILE.png", help="write the last frame as a PNG when it stops")
    p.add_argument("--bench", action="store_true",
                   help="measure the drawing loop's frames/s off-screen on a synthetic stream; JSON on stdout")
    p.add_argument("--frames", type=_positive("frames", 1e6, integer=True), default=300,
                   help="--bench: frames to draw (default 300)")


def _positive(what, hi, integer=False):
    def parse(text):
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and 0 < v <= hi):
            raise argparse.ArgumentTypeError(f"must be a positive number of {what}, at most {hi:g}, got {text!r}")
        return v
    return parse


def main(args) -> int:
    kind = "hil" if args.hil else "run"
    if args.bench:
        print(json.dumps(bench(kind, frames=args.frames, fps=args.fps, window_s=args.window), indent=2))
        return 0
    if args.screenshot:
        from maglev.outputs.files import prepare_out_file
        prepare_out_file(args.screenshot, option="--screenshot")
    port = args.port or (HIL_PORT if args.hil else RUN_PORT)
    fig = offscreen_figure(kind) if args.offscreen else window_figure(kind)
    receiver = Receiver(port)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    try:
        scope = Scope(fig, kind, args.window, source=f"udp://127.0.0.1:{port}")
        if not args.offscreen:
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
            live(scope, receiver, fps=args.fps, duration=args.duration, window=not args.offscreen, stop=stop)
        finally:
            wall = time.monotonic() - t0
            fps = scope.frames / wall if wall > 0 else 0.0
            print(f"maglev scope: {scope.frames} frames in {wall:.1f} s ({fps:.1f} frames/s), {scope.datagrams} "
                  f"datagrams ({receiver.bad} not understood)", file=sys.stderr, flush=True)
            if args.screenshot:
                scope.screenshot(args.screenshot)
    finally:
        receiver.close()
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--publish"] and len(sys.argv) == 9:
        sys.exit(_publisher_main(sys.argv[2:]))
    sys.exit("python -m maglev.scope.core --publish is the tap of a run (maglev.scope.core.Tap); the scope is `maglev scope`")
