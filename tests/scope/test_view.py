"""The scope's drawing, headless: the Agg canvas renders frames from a stream, and the frames hold the
stream's values (line data, labels, line count, the pixels of a screenshot). Time is a fake clock."""
from __future__ import annotations

import json
import math
import socket

import numpy as np
import pytest
from matplotlib import colors, image

from maglev.scope.bench import synthetic_stream
from maglev.scope.view import Scope, offscreen_figure
from maglev.scope.viewer import Receiver
from maglev.errors import UsageError

RATE = 200.0
CHUNK = 50      # datagrams per frame: 4 frames per second of stream (drawing dominates the tests' time)


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def play(view, stream, clock, per_frame=CHUNK):
    """Feed the stream as the live loop would, in real time: the datagrams of one frame's interval,
    then the frame."""
    for i in range(0, len(stream), per_frame):
        for msg in stream[i:i + per_frame]:
            view.feed(msg)
        clock.now += per_frame / RATE
        view.frame()


def make(kind="run", window_s=5.0):
    clock = Clock()
    return Scope(offscreen_figure(kind), kind, window_s, clock=clock, source="test"), clock


def line_pixels(png, ax):
    """Pixels inside ``ax`` of a screenshot in the colour of one of its lines (rows from the top)."""
    img = image.imread(png)[:, :, :3]
    h = img.shape[0]
    x0, y0, x1, y1 = ax.get_window_extent().extents
    region = img[int(h - y1) + 2:int(h - y0) - 2, int(x0) + 2:int(x1) - 2]
    hit = np.zeros(region.shape[:2], bool)
    for line in ax.get_lines():
        hit |= np.abs(region - np.array(colors.to_rgb(line.get_color()))).max(axis=2) < 0.08
    return int(hit.sum())


def test_a_frame_shows_every_signal_of_the_stream_in_its_panel(tmp_path):
    view, clock = make()
    stream = synthetic_stream(int(12 * RATE), RATE, seed=3)
    play(view, stream, clock)
    assert [ax.get_ylabel() for ax in view.axes] == ["h [mm]", "e [um]", "u [V]", "Delta [m/s^2]", "Delta* [m/s^3]",
                                                  "period error [us]"]
    assert view.axes[-1].get_xlabel() == "t - t_newest [s]"
    fields = [field for _, _, field, _ in view.lines]
    assert fields == ["h_meas", "h_true", "h_ref", "e", "u", "Delta_hat", "Delta_true", "Delta_star",
                      "period_error_us"]
    assert [len(ax.get_lines()) for ax in view.axes] == [3, 1, 1, 2, 1, 1]
    # Each line holds the last 5 s of its field, at t - t_newest, in the panel's unit.
    t_new = stream[-1]["timestamp"]
    shown = [m for m in stream if m["timestamp"] >= t_new - 5.0]
    x_want = np.array([m["timestamp"] for m in shown]) - t_new
    scale = {"h_meas": 1e3, "h_true": 1e3, "h_ref": 1e3, "e": 1e6}
    for _, line, field, _ in view.lines:
        x, y = line.get_data()
        np.testing.assert_array_equal(x, x_want)
        np.testing.assert_allclose(y, [m[field] * scale.get(field, 1.0) for m in shown], rtol=1e-12)
    for ax, (_, line, _, _) in zip(view.axes, [view.lines[k] for k in (0, 3, 4, 5, 7, 8)]):
        lo, hi = ax.get_ylim()
        y = line.get_ydata()
        assert lo <= y.min() and y.max() <= hi, ax.get_ylabel()
    assert view.status.get_text().startswith("t = 11.995 s   ")
    assert "maglev scope (run)  test" in [t.get_text() for t in view.fig.texts]
    png = tmp_path / "scope.png"
    view.screenshot(png)
    assert image.imread(png).shape[:2] == (860, 800)
    # The blitted lines are in the screenshot: their colours fill every panel, which they did not
    # before any data came (only the legends' samples had them then).
    empty, _ = make()
    empty.frame()
    blank = tmp_path / "blank.png"
    empty.screenshot(blank)
    for ax, ax0 in zip(view.axes, empty.axes):
        assert line_pixels(png, ax) > 300 + line_pixels(blank, ax0), ax.get_ylabel()


def test_the_window_rolls_and_keeps_only_its_seconds():
    view, clock = make(window_s=2.0)
    play(view, synthetic_stream(int(10 * RATE), RATE), clock)
    x = view.lines[0][1].get_xdata()
    assert x[-1] == 0.0 and -2.0 <= x[0] < -2.0 + 1.0 / RATE
    assert len(view.t) == len(x) == int(2.0 * RATE) + 1


def test_a_stream_that_starts_over_clears_the_old_one():
    view, clock = make()
    play(view, synthetic_stream(int(3 * RATE), RATE), clock)
    play(view, synthetic_stream(int(1 * RATE), RATE, seed=1), clock)
    assert view.t[0] == 0.0 and len(view.t) == int(1 * RATE)


def test_blits_until_the_data_leaves_its_axis_then_rescales_once():
    view, clock = make()
    stream = synthetic_stream(int(4 * RATE), RATE)
    play(view, stream, clock)
    full, frames = view.full_draws, view.frames
    play(view, [dict(m, timestamp=4.0 + m["timestamp"]) for m in stream[:int(RATE)]], clock)
    assert view.full_draws == full and view.frames == frames + RATE / CHUNK      # the same ranges: blits only
    jump = [dict(m, timestamp=5.0 + m["timestamp"], u=m["u"] + 3.0) for m in stream[:int(RATE)]]
    play(view, jump, clock)
    assert view.full_draws == full + 1
    lo, hi = view.axes[2].get_ylim()
    assert lo <= min(m["u"] for m in jump) and max(m["u"] for m in jump) <= hi


def test_an_axis_the_data_has_shrunk_in_is_rescaled_after_a_while():
    view, clock = make()
    stream = synthetic_stream(int(10 * RATE), RATE)
    big = [dict(m, period_error_us=1000.0 if i == 10 else m["period_error_us"]) for i, m in enumerate(stream)]
    play(view, big[:int(2 * RATE)], clock)
    assert view.axes[5].get_ylim()[1] > 1000.0
    play(view, big[int(2 * RATE):], clock)      # the spike left the 5 s window at t = 5 s
    assert view.axes[5].get_ylim()[1] < 200.0


def test_missing_and_non_finite_fields_leave_gaps_not_errors():
    view, clock = make()
    stream = [{k: v for k, v in m.items() if k not in ("h_true", "Delta_true")} for m in synthetic_stream(400)]
    play(view, stream, clock)
    by_field = {field: line for _, line, field, _ in view.lines}
    assert np.isnan(by_field["h_true"].get_ydata()).all() and np.isfinite(by_field["h_meas"].get_ydata()).all()
    assert not view.feed({"timestamp": math.nan, "h_meas": 0.01})
    assert not view.feed({"h_meas": 0.01}) and not view.feed([1, 2]) and not view.feed({"timestamp": True})


def test_the_hil_view_draws_the_emulators_truth(tmp_path):
    view, clock = make("hil")
    stream = synthetic_stream(int(6 * RATE), RATE, kind="hil")
    play(view, stream, clock)
    assert [ax.get_ylabel() for ax in view.axes] == ["h [mm]", "u applied [V]", "Delta [m/s^2]"]
    assert [field for _, _, field, _ in view.lines] == ["h_true", "u_applied", "Delta_true"]
    np.testing.assert_allclose(view.lines[1][1].get_ydata()[-1], stream[-1]["u_applied"])
    view.screenshot(tmp_path / "hil.png")
    assert image.imread(tmp_path / "hil.png").shape[:2] == (470, 800)


def test_the_receiver_feeds_datagrams_and_counts_the_rest():
    view, clock = make()
    # A free port: bind to 0, read it, then let the Receiver have it.
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    rx = Receiver(port)
    try:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        good = synthetic_stream(5)
        for m in good:
            tx.sendto(json.dumps(m).encode(), ("127.0.0.1", port))
        for junk in (b"not json", b"[1, 2]", b'{"h_meas": 1}', b'{"timestamp": NaN}'):
            tx.sendto(junk, ("127.0.0.1", port))
        tx.close()
        rx.pump(view)
        assert view.datagrams == 5 and rx.bad == 4
        assert list(view.t) == [m["timestamp"] for m in good]
        with pytest.raises(UsageError, match=f"--port {port}: cannot listen"):
            Receiver(port)
    finally:
        rx.close()
