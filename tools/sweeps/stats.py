"""A sweep's outputs from its rows: runs.csv, summary.json (and its table), the figures, runs.mat
and timing.json.

Statistics, per controller and metric, over the runs in which that controller completed and the
metric exists (a run shorter than 22 s has no stage 2): the median, the 5th and 95th percentiles
(numpy's linear interpolation) and the mean with its 95 % confidence interval, mean +- 1.96 s/sqrt(n)
(the normal approximation; null below two runs).

Comparisons of the proposed controller with each baseline, run by run (the same point: the same
plant, noise and disturbance). In a run where the baseline failed and the proposed controller did
not, the proposed controller beats it; where the proposed one failed it does not; where both failed,
or the metric does not exist, the run is left out (``runs`` says how many were compared).

* ``beats``: the fraction of runs in which the proposed controller's stage-2 RMS error (chattering) is
  below the baseline's;
* ``lead``: the fraction in which it leads by LEAD_RMS2 (2x) in stage-2 RMS *and* by LEAD_CHATTERING
  (5x) in chattering (the baseline's figure at least that multiple of the proposed one's), per
  baseline and against both at once; over runs, and over perturbed plants: a plant is one draw at one
  grid cell, the runs that differ only in the noise seed, and it counts when the lead holds in every
  one of its runs.
"""
from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np

from maglev.experiment.metrics import metric_names
from maglev.firmware import control
from maglev.outputs.files import atomic_open, atomic_write_text, deferred_interrupt
from maglev.sweeps.point import ENGINE_ERROR
from maglev.sweeps.spec import inputs_of

LEAD_RMS2 = 2.0
LEAD_CHATTERING = 5.0
Z95 = 1.96
RMS2, CHAT = "rms_stage2_m", "chattering_v_per_s"
# The metrics the figures draw (the others are in runs.csv and summary.json).
FIGURE_METRICS = ("rms_stage1_m", "rms_stage2_m", "max_stage2_m", "chattering_v_per_s", "convergence_time_s",
                  "saturation_fraction")
# The files finish writes (kinds of maglev.outputs.files.KINDS).
OUTPUT_KINDS = ("runs", "summary", "figures", "timing")
LOG_METRICS = ("rms_stage1_m", "rms_stage2_m", "max_stage1_m", "max_stage2_m", "chattering_v_per_s")


def columns(sweep):
    """runs.csv's columns: the inputs, the point's status and cause, then per controller its own."""
    cols = _input_cols(sweep) + ["status", "cause"]
    for law in sweep.controllers:
        cols += [f"{law}.estimator", f"{law}.status", f"{law}.cause"] + [f"{law}.{m}" for m in metric_names(law)]
    return cols


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)   # the shortest text that reads back as the same double
    return str(v)


def write_runs_csv(path, rows, sweep):
    cols = columns(sweep)
    with atomic_open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in cols])


def _stats(values):
    x = np.asarray(values, dtype=np.float64)
    n = len(x)
    if n == 0:
        return {"n": 0, "median": None, "p5": None, "p95": None, "mean": None, "ci95": None}
    mean = float(np.mean(x))
    ci = None
    if n >= 2:
        half = Z95 * float(np.std(x, ddof=1)) / math.sqrt(n)
        ci = [mean - half, mean + half]
    return {"n": n, "median": float(np.median(x)), "p5": float(np.percentile(x, 5)),
            "p95": float(np.percentile(x, 95)), "mean": mean, "ci95": ci}


def _ok(row, law, metric):
    return row[f"{law}.status"] == "ok" and row.get(f"{law}.{metric}") is not None


def _compare(row, base, better):
    """True/False: the proposed controller wins this run against ``base``; None: not comparable."""
    p, b = row["proposed.status"], row[f"{base}.status"]
    if ENGINE_ERROR in (p, b) or (p != "ok" and b != "ok"):
        return None
    if p != "ok":
        return False
    if b != "ok":
        return True
    return better(row)


def _fraction(results):
    seen = [r for r in results if r is not None]
    return {"fraction": sum(seen) / len(seen) if seen else None, "runs": len(seen)}


def _lead_test(base):
    def better(row):
        need = [(base, RMS2), (base, CHAT), ("proposed", RMS2), ("proposed", CHAT)]
        if not all(_ok(row, law, m) for law, m in need):
            return None
        return (row[f"{base}.{RMS2}"] >= LEAD_RMS2 * row[f"proposed.{RMS2}"]
                and row[f"{base}.{CHAT}"] >= LEAD_CHATTERING * row[f"proposed.{CHAT}"])
    return better


def _beats_test(base, metric):
    def better(row):
        if not (_ok(row, base, metric) and _ok(row, "proposed", metric)):
            return None
        return row[f"proposed.{metric}"] < row[f"{base}.{metric}"]
    return better


def _plant_key(row, cols):
    # The runs of one plant differ only in their noise seed (and index).
    return tuple(repr(row[c]) for c in cols if c not in ("index", "seed"))


def _input_cols(sweep):
    return list(inputs_of(sweep.points[0], sweep.gain_columns))


def _lead_block(rows, sweep, bases):
    def per_run(row):
        results = [_compare(row, b, _lead_test(b)) for b in bases]
        if any(r is False for r in results):
            return False
        return None if any(r is None for r in results) else True

    tests = {b: (lambda row, b=b: _compare(row, b, _lead_test(b))) for b in bases}
    tests["all_baselines"] = per_run
    cols = _input_cols(sweep)
    out = {}
    for name, test in tests.items():
        results = [test(r) for r in rows]
        plants = {}
        for r, res in zip(rows, results):
            plants.setdefault(_plant_key(r, cols), []).append(res)
        verdicts = [None if any(x is None for x in v) else all(v) for v in plants.values()]
        seen = [v for v in verdicts if v is not None]
        out[name] = {**_fraction(results), "plant_fraction": sum(seen) / len(seen) if seen else None,
                     "plants": len(seen)}
    return out


def summarize(sweep, rows):
    """The summary.json object."""
    status = {s: sum(r["status"] == s for r in rows) for s in ("ok", "failed", "error")}
    ctrls = {}
    for law in sweep.controllers:
        ok = [r for r in rows if r[f"{law}.status"] == "ok"]
        ctrls[law] = {"completed": len(ok), "failed": sum(r[f"{law}.status"] == "failed" for r in rows),
                      "metrics": {m: _stats([r[f"{law}.{m}"] for r in ok if r[f"{law}.{m}"] is not None])
                                  for m in metric_names(law)}}
    doc = {"sweep": str(sweep.path), "digest": sweep.digest, "seed": sweep.seed, "points": len(sweep.points),
           "runs": len(rows), "status": status, "swept": list(sweep.axes), "controllers": ctrls}
    bases = [b for b in sweep.controllers if b != control.PROPOSED]
    if control.PROPOSED in sweep.controllers and bases:
        doc["beats"] = {b: {m: _fraction([_compare(r, b, _beats_test(b, m)) for r in rows]) for m in (RMS2, CHAT)}
                        for b in bases}
        doc["lead"] = {"rms_stage2_factor": LEAD_RMS2, "chattering_factor": LEAD_CHATTERING,
                       **_lead_block(rows, sweep, bases)}
    return doc


def _g(x):
    return "-" if x is None else f"{x:.3g}"


def format_summary(summary):
    """The summary as a table for stdout."""
    lines = [f"{summary['runs']} runs: {summary['status']['ok']} ok, {summary['status']['failed']} failed"
             + (f", {summary['status']['error']} lost by the engine" if summary["status"]["error"] else "")]
    lines.append(f"{'controller':<10} {'metric':<27} {'median':>10} {'p5':>10} {'p95':>10} {'mean +- 95% CI':>22}")
    for law, c in summary["controllers"].items():
        for m in ("rms_stage1_m", RMS2, "max_stage2_m", CHAT, "convergence_time_s"):
            s = c["metrics"][m]
            ci = "-" if s["ci95"] is None else f"{_g(s['mean'])} +- {_g((s['ci95'][1] - s['ci95'][0]) / 2)}"
            lines.append(f"{law:<10} {m:<27} {_g(s['median']):>10} {_g(s['p5']):>10} {_g(s['p95']):>10} {ci:>22}")
    for b, by in summary.get("beats", {}).items():
        lines.append(f"proposed beats {b}: stage-2 RMS in {_pct(by[RMS2])}, chattering in {_pct(by[CHAT])}")
    lead = summary.get("lead")
    if lead:
        for name in [k for k in lead if k not in ("rms_stage2_factor", "chattering_factor")]:
            v = lead[name]
            plants = "-" if v["plant_fraction"] is None else f"{v['plant_fraction']:.1%} of {v['plants']}"
            lines.append(f"proposed leads {name.replace('_', ' ')} by >= {lead['rms_stage2_factor']:g}x stage-2 RMS "
                         f"and >= {lead['chattering_factor']:g}x chattering: {_pct(v)}, {plants} plants")
    return "\n".join(lines)


def _pct(frac):
    return "- (no run to compare)" if frac["fraction"] is None else f"{frac['fraction']:.1%} of {frac['runs']} runs"


def ordered_rows(sweep, rows):
    """The journal's rows ({point index: row}, maglev.sweeps.engine.execute) in point order: the order
    of every output, whatever order the points finished in."""
    return [rows[p["index"]] for p in sweep.points if p["index"] in rows]


def finish(sweep, out, rows, timing, *, fmt=("png",), mat=False, who="maglev sweep"):
    """Write runs.csv, summary.json, the figures in each of ``fmt``, runs.mat (``mat``) and timing.json
    in ``out`` from the journal's rows (maglev.sweeps.engine.execute); returns (summary, its table)."""
    ordered = ordered_rows(sweep, rows)
    summary = summarize(sweep, ordered)
    with deferred_interrupt(who=who):
        write_runs_csv(Path(out) / "runs.csv", ordered, sweep)
        atomic_write_text(Path(out) / "summary.json", json.dumps(summary, indent=2) + "\n")
        if fmt:
            plot_sweep(out, sweep, ordered, fmt)
        if mat:
            from maglev.outputs.matfile import write_mat
            write_mat(Path(out) / "runs.mat", {"runs": {c: [r.get(c) for r in ordered] for c in columns(sweep)}},
                      summary)
        atomic_write_text(Path(out) / "timing.json", json.dumps(timing, indent=2) + "\n")
    return summary, format_summary(summary)


# ------------------------------------------------------------------------------ figures

def _safe(name):
    return re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-")


def plot_sweep(out, sweep, rows, fmt=("png",)):
    """In each figure format of ``fmt``: fig_sweep_box.FMT (a box per controller, a panel per metric) and, per swept axis,
    fig_sweep_<axis>.FMT (each metric against that axis)."""
    from maglev.outputs.figures import COLOURS, LABELS, FigureSaver, _pyplot

    plt = _pyplot()
    save = FigureSaver(plt, out, fmt)
    laws = list(sweep.controllers)
    data = {m: {law: [r[f"{law}.{m}"] for r in rows if _ok(r, law, m)] for law in laws} for m in FIGURE_METRICS}
    metrics = [m for m in FIGURE_METRICS if any(data[m][law] for law in laws)]
    if not metrics:
        return
    fig, axs = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.8), squeeze=False)
    for ax, m in zip(axs[0], metrics):
        present = [law for law in laws if data[m][law]]
        box = ax.boxplot([data[m][law] for law in present], patch_artist=True)
        ax.set_xticks(range(1, len(present) + 1), [LABELS[law] for law in present], rotation=20, fontsize=8)
        for patch, law in zip(box["boxes"], present):
            patch.set_facecolor(COLOURS[law])
            patch.set_alpha(0.5)
        _axis_scale(ax, m, [v for law in present for v in data[m][law]])
        ax.set_title(m, fontsize=9)
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{len(rows)} runs of {sweep.path.name}", fontsize=10)
    save(fig, "fig_sweep_box")
    for axis in sweep.axes:
        _plot_axis(plt, save, axis, laws, metrics, rows, COLOURS, LABELS)


def _plot_axis(plt, save, axis, laws, metrics, rows, colours, labels):
    values = [r[axis] for r in rows]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    cats = None if numeric else sorted({str(v) for v in values})
    fig, axs = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.6), squeeze=False)
    for ax, m in zip(axs[0], metrics):
        ys = []
        for law in laws:
            pts = [(r[axis], r[f"{law}.{m}"]) for r in rows if _ok(r, law, m)]
            if not pts:
                continue
            x = [p[0] if numeric else cats.index(str(p[0])) for p in pts]
            y = [p[1] for p in pts]
            ys += y
            ax.scatter(x, y, s=10, alpha=0.6, color=colours[law], label=labels[law])
        if not numeric:
            ax.set_xticks(range(len(cats)), cats, rotation=20, fontsize=7)
        _axis_scale(ax, m, ys)
        ax.set_xlabel(axis, fontsize=8)
        ax.set_title(m, fontsize=9)
        ax.grid(True, alpha=0.3)
    axs[0][0].legend(fontsize=7)
    save(fig, f"fig_sweep_{_safe(axis)}")


def _axis_scale(ax, metric, values):
    if metric in LOG_METRICS and values and min(values) > 0:
        ax.set_yscale("log")

