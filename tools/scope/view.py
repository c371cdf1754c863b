"""The scope's figure (Scope), which draws a stream's objects, and the canvases it draws on: an
off-screen Agg one or a window. Nothing here touches a socket (maglev.scope.viewer feeds it).
"""
from __future__ import annotations

import math
import os
import sys
import time
from collections import deque

from maglev.errors import UsageError

FPS = 25.0               # the viewer's frame rate
WINDOW_S = 5.0           # the viewer's rolling window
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
