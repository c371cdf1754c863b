"""The metrics of a run, from its log rows (maglev.firmware.period.LOG_COLUMNS), in one pass over chunks.

One implementation serves the lockstep experiment (one chunk: the whole log) and the streamed
real-time run (chunks read back from its CSV, so memory does not grow with the run's length).

Definitions (all lengths in m, times in s; e = h_true - h_r, or h_meas - h_r on a DAQ without truth):

* stages follow the disturbance onset t_d of the case (20 s): stage 1 is [2, t_d), stage 2 is
  [t_d + 2, end]. A run that ends before t_d + 2 has no stage 2: its stage-2 figures are null.
* convergence_time_s: the first time after which |e| < 0.5 mm until the end (null if never).
* chattering_v_per_s: total variation sum |u_k - u_(k-1)| of the applied voltage over [2, end),
  divided by that span.
* saturation_fraction: share of the periods after 1 s at 0 V or at u_max.
* observer_rms (proposed only): RMS of Delta_hat - Delta_true over [1, end).
* theorem1_violated_fraction (proposed only, needs truth): share of stage 2 in which
  Delta* <= |dDelta/dt|, the condition of Theorem 1 (Assumption 2) failing. dDelta/dt is the slope of
  Delta_true over the last 20 ms: a per-period difference would measure the input's ZOH steps
  (Delta_true holds (Gamma_hat - Gamma) u^2/h^2), not the lumped uncertainty's rate.
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import math

import numpy as np

from maglev.firmware import bounds
from maglev.firmware import control
from maglev.firmware.params import TABLE2
from maglev.hil.disturbance import DISTURBANCE_ONSET_S

CONV_TOL = 5e-4               # |e| < 0.5 mm
SETTLE_S = 2.0                # stage windows start this long after the start and after the onset
OBSERVER_FROM_S = 1.0
SLOPE_S = 0.02                # window of the dDelta/dt slope


class Metric(NamedTuple):
    """One number of a controller's run: its flat name (runs.csv, the estimator scan), its label in
    the printed table, and where metrics.json keeps it."""
    name: str
    label: str
    get: Callable[[dict], object]


#: Every controller's metrics, in table order; the proposed controller's adds PROPOSED_METRICS.
METRICS = (
    Metric("convergence_time_s", "convergence time [s]", lambda m: m["convergence_time_s"]),
    Metric("rms_stage1_m", "RMS error stage 1 [m]", lambda m: m["rms_error_m"]["stage1"]),
    Metric("rms_stage2_m", "RMS error stage 2 [m]", lambda m: m["rms_error_m"]["stage2"]),
    Metric("max_stage1_m", "max error stage 1 [m]", lambda m: m["max_error_m"]["stage1"]),
    Metric("max_stage2_m", "max error stage 2 [m]", lambda m: m["max_error_m"]["stage2"]),
    Metric("chattering_v_per_s", "chattering [V/s]", lambda m: m["chattering_v_per_s"]),
    Metric("saturation_fraction", "saturation fraction", lambda m: m["saturation_fraction"]),
)
PROPOSED_METRICS = (
    Metric("observer_rms", "observer RMS [m/s^2]", lambda m: m["observer_rms"]),
    Metric("settling_bound_s", "settling bound (31) [s]", lambda m: m["settling_bound_s"]),
    Metric("theorem1_violated_fraction", "Theorem 1 fails, stage 2", lambda m: m.get("theorem1_violated_fraction")),
)


def metrics_of(law):
    """The Metric list of a controller."""
    return METRICS + (PROPOSED_METRICS if law == control.PROPOSED else ())


def metric_names(law):
    return [m.name for m in metrics_of(law)]


def flat(metrics, names=None):
    """{flat name: value} of one controller's metrics.json entry (``names``: a subset, in order)."""
    by_name = {m.name: m for m in METRICS + PROPOSED_METRICS}
    return {n: by_name[n].get(metrics) for n in (names or [m.name for m in METRICS])}


def onset(case):
    return DISTURBANCE_ONSET_S[case]


def windows(case, duration):
    """{"stage1": [lo, hi), "stage2": [lo, hi] or None} for a run of `duration` s of `case`."""
    td = onset(case)
    if td is None:   # no disturbance: all of the run after the settling time is stage 1
        return {"stage1": [SETTLE_S, duration], "stage2": None}
    return {"stage1": [SETTLE_S, min(td, duration)], "stage2": [td + SETTLE_S, duration] if duration > td + SETTLE_S
            else None}


def delta_slope(delta, dt):
    """|dDelta/dt| of a Delta_true series as its slope over the last SLOPE_S (NaN until then)."""
    w = max(1, int(round(SLOPE_S / dt)))
    out = np.full(len(delta), np.nan)
    if len(delta) > w:
        out[w:] = np.abs(delta[w:] - delta[:-w]) / (w * dt)
    return out


class MetricsAccumulator:
    """Feed log chunks (N, 10) in time order with add(); result() gives the metrics.json entry."""

    def __init__(self, law, case, dt, u_max=4.5, gains=None, use_measured=False):
        self.law = law
        self.case = case
        self.dt = dt
        self.u_max = u_max
        self.gains = gains
        self.use_measured = use_measured
        self.td = onset(case)
        self.n = 0
        self.t_first = None
        self.t_last = None
        self.e0 = None                # e at the first row (for the settling bound)
        self.conv_after = 0.0         # t of the row after the last one with |e| >= tol
        self.last_bad = False
        self.sq = [0.0, 0.0]          # per stage: sum e^2, count, max |e|
        self.cnt = [0, 0]
        self.mx = [0.0, 0.0]
        self.tv = 0.0                 # total variation of u over [2, end)
        self.u_prev = None
        self.sat = 0
        self.sat_n = 0
        self.obs_sq = 0.0
        self.obs_n = 0
        self.th1_bad = 0
        self.th1_n = 0
        self._slope_w = max(1, int(round(SLOPE_S / dt)))
        self._dtail = np.empty(0)     # Delta_true of the last rows, for the slope across chunks

    def add(self, rows):
        rows = np.asarray(rows, dtype=np.float64)
        if rows.size == 0:
            return
        t = rows[:, 0]
        h = rows[:, 2] if self.use_measured else rows[:, 1]
        e = h - rows[:, 3]
        u = rows[:, 4]
        if self.t_first is None:
            self.t_first = float(t[0])
            self.e0 = float(rows[0, 2] - rows[0, 3])
        n0 = self.n
        self.n += len(t)
        self.t_last = float(t[-1])
        bad = np.nonzero(~(np.abs(e) < CONV_TOL))[0]
        if bad.size:
            i = bad[-1]
            self.last_bad = i == len(t) - 1
            if not self.last_bad:
                self.conv_after = float(t[i + 1])
        elif self.last_bad and n0:
            self.conv_after = float(t[0])
            self.last_bad = False
        stages = [(t >= SETTLE_S) & (t < self.td) if self.td is not None else t >= SETTLE_S,
                  t >= self.td + SETTLE_S if self.td is not None else np.zeros(len(t), bool)]
        for i, m in enumerate(stages):
            if m.any():
                em = e[m]
                self.sq[i] += float(np.dot(em, em))
                self.cnt[i] += int(m.sum())
                self.mx[i] = max(self.mx[i], float(np.max(np.abs(em))))
        m = t >= SETTLE_S
        if m.any():
            um = u[m]
            if self.u_prev is not None:
                um = np.concatenate(([self.u_prev], um))
            self.tv += float(np.sum(np.abs(np.diff(um))))
            self.u_prev = float(u[-1])
        m1 = t >= OBSERVER_FROM_S
        self.sat += int(np.sum((u[m1] <= 0.0) | (u[m1] >= self.u_max)))
        self.sat_n += int(m1.sum())
        if self.law == control.PROPOSED:
            d = rows[m1, 6] - rows[m1, 7]
            d = d[np.isfinite(d)]
            self.obs_sq += float(np.dot(d, d))
            self.obs_n += len(d)
            if self.td is not None:
                self._theorem1(t, rows[:, 7], rows[:, 8])

    def _theorem1(self, t, delta, dstar):
        full = np.concatenate((self._dtail, delta))
        slope = delta_slope(full, self.dt)[len(self._dtail):]
        self._dtail = full[-self._slope_w:]
        ok = (t >= self.td + SETTLE_S) & np.isfinite(slope)
        if not ok.any():
            return
        self.th1_bad += int(np.sum(dstar[ok] <= slope[ok]))
        self.th1_n += int(ok.sum())

    def result(self):
        if self.n == 0:
            return None
        end = self.t_last + self.dt
        out = {}
        out["convergence_time_s"] = None if self.last_bad else self.conv_after
        rms, mx = {}, {}
        for i, stage in enumerate(("stage1", "stage2")):
            c = self.cnt[i]
            rms[stage] = math.sqrt(self.sq[i] / c) if c else None
            mx[stage] = self.mx[i] if c else None
        out["rms_error_m"] = rms
        out["max_error_m"] = mx
        span = end - SETTLE_S
        out["chattering_v_per_s"] = self.tv / span if span > 0 and self.u_prev is not None else None
        out["saturation_fraction"] = self.sat / self.sat_n if self.sat_n else None
        if self.law == control.PROPOSED:
            out["observer_rms"] = math.sqrt(self.obs_sq / self.obs_n) if self.obs_n else None
            b = bounds.total_bound(self.e0, self.gains or TABLE2[self.law])
            out["settling_bound_s"] = b.seconds
            out["settling_bound_note"] = b.note or None
            out["theorem1_violated_fraction"] = self.th1_bad / self.th1_n if self.th1_n else None
        else:
            out["observer_rms"] = None
            out["settling_bound_s"] = None
        return out


def compute_metrics(law, log, case, dt, u_max=4.5, gains=None, use_measured=False):
    """Metrics of a whole in-memory log (one chunk)."""
    acc = MetricsAccumulator(law, case, dt, u_max, gains, use_measured)
    acc.add(log)
    return acc.result()


def metrics_from_csv(path, law, case, dt, u_max=4.5, gains=None, use_measured=False, chunk_rows=200_000):
    """Metrics of a streamed CSV log, read back in chunks (bounded memory for any run length)."""
    acc = MetricsAccumulator(law, case, dt, u_max, gains, use_measured)
    for rows in read_csv_chunks(path, chunk_rows):
        acc.add(rows)
    return acc.result()


def read_csv_chunks(path, chunk_rows=200_000):
    """The rows of a log CSV (header line first), as float arrays of up to chunk_rows rows."""
    with open(path) as f:
        f.readline()
        while True:
            lines = []
            for line in f:
                lines.append(line)
                if len(lines) >= chunk_rows:
                    break
            if not lines:
                return
            yield np.loadtxt(lines, delimiter=",", ndmin=2)
            if len(lines) < chunk_rows:
                return


def read_csv_decimated(path, max_rows, chunk_rows=200_000):
    """A log CSV as one array of at most about max_rows rows: every k-th row of a longer one (for
    figures), so that drawing a day-long run needs no day-long array."""
    with open(path, "rb") as f:
        n = sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) - 1
    k = max(1, -(-n // max_rows))
    parts, seen = [], 0
    for rows in read_csv_chunks(path, chunk_rows):
        first = (-seen) % k
        parts.append(rows[first::k])
        seen += len(rows)
    return np.concatenate(parts) if parts else np.empty((0, 10))
