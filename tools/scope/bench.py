"""The scope's drawing loop measured off-screen (``maglev scope --bench``), on a synthetic stream that
looks like a run's or the emulator's (``synthetic_stream``, for the tests as well)."""
from __future__ import annotations

import math
import time

from .stream import RATE_HZ
from .view import FPS, WINDOW_S, Scope, offscreen_figure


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
