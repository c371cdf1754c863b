"""The figures: the maglev experiment's Figs 12-16 (``plot_experiment``), the arm's Figs 3-9
(``plot_robot``), the loop-timing histograms (``plot_jitter``) and the jitter sweep (``plot_sweep``),
drawn so that every trace can be read.

The controllers' errors differ by an order of magnitude and the baselines' voltages chatter over
the proposed law's, so one shared linear axis hides traces: positions, errors and voltages get one
panel per controller, and the errors a shared log-scale panel of their running RMS as well. Each
figure is written in every format of ``fmt`` (one of png, svg, pdf, or a sequence of them), with
the same bytes for the same data; matplotlib is imported only here, and only when drawing.
"""
from __future__ import annotations

import os

import numpy as np

from maglev.firmware.period import LOG_COLUMNS
from maglev.experiment.metrics import SETTLE_S, SLOPE_S, delta_slope
from maglev.hil.disturbance import DISTURBANCE_ONSET_S
from maglev.outputs.files import FIGURE_FORMATS as FORMATS
LABELS = {"proposed": "Proposed", "nftsmc1": "NFTSMC1 (47)", "nftsmc2": "NFTSMC2 (48)"}
ARM_LABELS = {"proposed": "Proposed", "nftsmc1": "NFTSMC1 (38)", "nftsmc2": "NFTSMC2 (39)"}
COLOURS = {"proposed": "tab:red", "nftsmc1": "tab:blue", "nftsmc2": "tab:green"}
ORDER = ("proposed", "nftsmc1", "nftsmc2")
RMS_WINDOW_S = 0.5
COL = {name: i for i, name in enumerate(LOG_COLUMNS)}


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _formats(fmt):
    fmts = (fmt,) if isinstance(fmt, str) else tuple(fmt)
    bad = [f for f in fmts if f not in FORMATS]
    if bad or not fmts:
        raise ValueError(f"figure format {fmt!r}: valid formats are {', '.join(FORMATS)}")
    return fmts


def stage_onset(metrics, t_end):
    """The disturbance onset to mark, or None when the run ended before it."""
    onset = (metrics or {}).get("disturbance_onset_s", DISTURBANCE_ONSET_S[1])   # an old metrics.json
    return onset if onset is not None and t_end >= onset else None


def running_rms(x, n):
    """RMS over the last n samples (fewer at the start), same length as x."""
    c = np.concatenate([[0.0], np.cumsum(np.asarray(x, float) ** 2)])
    k = np.arange(1, len(x) + 1)
    lo = np.maximum(k - n, 0)
    return np.sqrt((c[k] - c[lo]) / (k - lo))


def _robust_ylim(ax, values, pad=0.15):
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size:
        lo, hi = np.percentile(v, [0.1, 99.9])
        span = max(hi - lo, 1e-12)
        ax.set_ylim(lo - pad * span, hi + pad * span)


def _sorted(logs):
    return [law for law in ORDER if law in logs] + [law for law in logs if law not in ORDER]


class FigureSaver:
    """save(fig, stem): lay out, write stem.FMT in each format, close; ``files`` lists what it wrote."""

    def __init__(self, plt, out, fmt):
        self.plt, self.out, self.fmts, self.files = plt, str(out), _formats(fmt), []

    def __call__(self, fig, stem):
        fig.tight_layout()
        for fmt in self.fmts:
            path = os.path.join(self.out, f"{stem}.{fmt}")
            # No date and a fixed id salt (svg ids are random otherwise): the same logs give the same bytes.
            meta = {"png": {"Software": None}, "svg": {"Date": None}, "pdf": {"CreationDate": None}}[fmt]
            with self.plt.rc_context({"svg.hashsalt": "maglev-ftdo"}):
                fig.savefig(path, dpi=110, metadata=meta)
            self.files.append(path)
        self.plt.close(fig)


def plot_experiment(out_dir, logs, metrics, case, fmt="png"):
    """Figs 12-16 of one experiment from its logs ({law: (N, 10) array, columns LOG_COLUMNS}) and its
    metrics.json object; returns the paths written."""
    save = FigureSaver(_pyplot(), out_dir, fmt)
    plt = save.plt
    laws = _sorted(logs)
    any_log = logs[laws[0]]
    t_end = max(float(logs[law][-1, 0]) for law in laws)
    onset = stage_onset(metrics, t_end)
    # A real card has no truth channel: the figures then use the measured position.
    use_true = all(np.isfinite(logs[law][:, COL["h_true"]]).all() for law in laws)
    hcol = COL["h_true"] if use_true else COL["h_meas"]
    hname = "h" if use_true else "h measured"
    dt = float(any_log[1, 0] - any_log[0, 0]) if len(any_log) > 1 else 1e-3

    def stage(ax):
        if onset is not None:
            ax.axvline(onset, color="k", ls=":", lw=1)

    def panels(n, height=2.2):
        fig, axs = plt.subplots(n, 1, figsize=(9, 1.2 + height * n), sharex=True, squeeze=False)
        return fig, axs[:, 0]

    def finish(axs, title, loc="upper right"):
        for a in axs:
            stage(a)
            a.grid(alpha=0.3)
            a.legend(loc=loc, fontsize=8)
        axs[0].set_title(title)
        axs[-1].set_xlabel("t [s]")

    onset_text = f"; disturbance from {onset:g} s (dotted)" if onset is not None else ""

    # Fig 12: position, one panel per controller, each over the reference.
    fig, axs = panels(len(laws))
    for a, law in zip(axs, laws):
        log = logs[law]
        a.plot(log[:, 0], log[:, COL["h_ref"]] * 1e3, "k--", lw=1.2, label="reference h_r")
        a.plot(log[:, 0], log[:, hcol] * 1e3, color=COLOURS.get(law), lw=0.9, label=f"{LABELS.get(law, law)}: {hname}")
        a.set_ylabel("h [mm]")
    finish(axs, f"Fig 12: position tracking, case {case}{onset_text}")
    save(fig, "fig12_position")

    # Fig 13: error in um, one panel per controller (y fitted after lift-off), and the running RMS of
    # all controllers on one log axis, in the same unit.
    fig, axs = panels(len(laws) + 1)
    n_rms = max(1, int(round(RMS_WINDOW_S / dt)))
    for a, law in zip(axs, laws):
        log = logs[law]
        e = (log[:, hcol] - log[:, COL["h_ref"]]) * 1e6
        a.plot(log[:, 0], e, color=COLOURS.get(law), lw=0.6, label=LABELS.get(law, law))
        _robust_ylim(a, e[log[:, 0] >= min(SETTLE_S, 0.5 * t_end)])
        a.set_ylabel("e [um]")
    for law in laws:
        log = logs[law]
        e = (log[:, hcol] - log[:, COL["h_ref"]]) * 1e6
        axs[-1].semilogy(log[:, 0], np.maximum(running_rms(e, n_rms), 1e-3), color=COLOURS.get(law), lw=1.0,
                         label=LABELS.get(law, law))
    axs[-1].set_ylabel(f"RMS e, {RMS_WINDOW_S:g} s [um]")
    finish(axs, f"Fig 13: tracking error e = {hname} - h_r, case {case} (panels fitted after lift-off)")
    save(fig, "fig13_error")

    # Fig 14: applied voltage, one panel per controller on the same y range.
    fig, axs = panels(len(laws))
    for a, law in zip(axs, laws):
        log = logs[law]
        a.plot(log[:, 0], log[:, COL["u"]], color=COLOURS.get(law), lw=0.5, label=LABELS.get(law, law))
        a.set_ylabel("u [V]")
    lo = min(float(np.nanmin(logs[law][:, COL["u"]])) for law in laws)
    hi = max(float(np.nanmax(logs[law][:, COL["u"]])) for law in laws)
    for a in axs:
        a.set_ylim(lo - 0.05 * (hi - lo + 1e-9), hi + 0.05 * (hi - lo + 1e-9))
    finish(axs, f"Fig 14: applied coil voltage, case {case}")
    save(fig, "fig14_voltage")

    prop = logs.get("proposed")
    if prop is not None:
        t = prop[:, 0]
        truth = prop[:, COL["Delta_true"]]
        has_truth = np.isfinite(truth).any()
        # Fig 15: the true lumped uncertainty and the observer's estimate; their difference below.
        fig, axs = panels(2 if has_truth else 1, height=2.6)
        if has_truth:
            axs[0].plot(t, truth, "k", lw=1.4, label="Delta true (free-flight model)")
        axs[0].plot(t, prop[:, COL["Delta_hat"]], color=COLOURS["proposed"], lw=0.7, label="Proposed: Delta_hat")
        axs[0].set_ylabel("Delta [m/s^2]")
        if has_truth:
            axs[1].plot(t, prop[:, COL["Delta_hat"]] - truth, color=COLOURS["proposed"], lw=0.6,
                        label="Delta_hat - Delta")
            axs[1].set_ylabel("error [m/s^2]")
        finish(axs, f"Fig 15: lumped uncertainty and its estimate, case {case}", loc="lower left")
        save(fig, "fig15_observer")

        # Fig 16: Delta*(t) beside |dDelta/dt| (finite difference of the Delta_true column): Theorem 1
        # asks Delta* > |dDelta/dt|. Log scale: the two span decades.
        fig, axs = panels(1, height=3.4)
        a = axs[0]
        if has_truth and len(t) > 1:
            rate = np.abs(np.diff(truth)) / np.diff(t)
            tm = t[1:]
            a.semilogy(tm, np.maximum(rate, 1e-4), color="0.7", lw=0.4, label="|dDelta/dt| per period")
            a.semilogy(t, np.maximum(delta_slope(truth, dt), 1e-4), color="k", lw=1.0,
                       label=f"|dDelta/dt|, slope over {SLOPE_S * 1e3:g} ms (what metrics.json counts)")
        dstar = prop[:, COL["Delta_star"]]
        a.semilogy(t, np.maximum(dstar, 1e-4), color=COLOURS["proposed"], lw=1.4, label="Proposed: Delta*(t) of (17)")
        # The per-period rate dips towards 0 at every sign change; a floor a decade under Delta* keeps
        # the comparison with Delta* in view.
        pos = dstar[dstar > 0]
        if pos.size:
            a.set_ylim(bottom=0.1 * float(np.min(pos)))
        a.set_ylabel("[m/s^3]")
        finish(axs, f"Fig 16: adaptive gain Delta*(t) and |dDelta/dt|, case {case} (Theorem 1: Delta* > |dDelta/dt|)")
        save(fig, "fig16_adaptive_gain")
    return save.files


def plot_robot(out_dir, logs, fmt="png", window_start=1.0):
    """Figs 3-9 of the arm simulation from maglev.experiment.arm.simulate's logs ({law: dict of arrays});
    returns the paths written."""
    save = FigureSaver(_pyplot(), out_dir, fmt)
    plt = save.plt
    laws = _sorted(logs)

    def per_joint(stem, key, ylabel, title, truth=None, only_proposed=False, log_abs=False):
        fig, axs = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
        for i, ax in enumerate(axs):
            if truth is not None:
                ax.plot(truth["t"], truth["delta_true"][:, i], color="k", lw=1.6, label="true (proposed run)")
            # Baselines first: the proposed law's smooth curve stays visible over their chattering.
            for law in laws[::-1]:
                if only_proposed and law != "proposed":
                    continue
                y = logs[law][key][:, i]
                plot = ax.semilogy if log_abs else ax.plot
                plot(logs[law]["t"], np.abs(y) if log_abs else y, color=COLOURS.get(law), lw=0.8,
                     ls="--" if truth is not None else "-", label=ARM_LABELS.get(law, law))
            ax.set_ylabel(f"joint {i + 1}\n{ylabel}")
            ax.grid(True, alpha=0.3)
        axs[0].legend(loc="upper right", fontsize=8)
        axs[0].set_title(title)
        axs[-1].set_xlabel("t [s]")
        save(fig, stem)

    prop = logs.get("proposed")
    if prop is not None:
        per_joint("fig3_lumped_uncertainty", "delta_hat", "Delta [rad/s^2]",
                  "Lumped uncertainty (34): true and estimated by the FTDO (Fig. 3)", truth=prop, only_proposed=True)

    # Fig 4: the paths differ from the reference by micrometres, far below the line widths; each
    # controller is drawn with its own line style and markers so that none hides another.
    fig = plt.figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    ref = logs[laws[0]]["p_ref"]
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], color="k", lw=3.0, alpha=0.35, label="reference (37)")
    styles = {"proposed": ("-", None), "nftsmc1": ("--", "o"), "nftsmc2": (":", "x")}
    for j, law in enumerate(laws):
        p = logs[law]["p"]
        ls, mk = styles.get(law, ("-", None))
        every = max(1, len(p) // 25)
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=COLOURS.get(law), lw=1.2, ls=ls, marker=mk, ms=4,
                markevery=(j * every // 3, every), label=ARM_LABELS.get(law, law))
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_zlabel("Z [m]")
    ax.set_title("End-effector path (Fig. 4); errors in Figs 5-7")
    ax.legend(fontsize=8)
    save(fig, "fig4_path_3d")

    # Figs 5-7: the reaching phase in mm, then the running RMS of the error on a log scale: the proposed
    # law's nanometres and both baselines' micrometres on one readable axis.
    t_end = float(logs[laws[0]]["t"][-1])
    w0 = window_start if t_end >= 2 * window_start else 0.5 * t_end
    for i, (axis, num) in enumerate((("X", 5), ("Y", 6), ("Z", 7))):
        fig, axs = plt.subplots(2, 1, figsize=(8, 6))
        for law in laws:
            t, e = logs[law]["t"], logs[law]["e"][:, i]
            dt = float(t[1] - t[0])
            axs[0].plot(t, e * 1e3, color=COLOURS.get(law), lw=0.9, label=ARM_LABELS.get(law, law))
            w = t >= w0
            rms = running_rms(e[w], max(1, int(round(0.1 / dt))))
            axs[1].semilogy(t[w], np.maximum(rms, 1e-13), color=COLOURS.get(law), lw=0.9,
                            label=ARM_LABELS.get(law, law))
        axs[0].set_xlim(0.0, min(t_end, 2 * w0))
        axs[0].set_title(f"End-effector error along {axis} (Fig. {num}): reaching phase")
        axs[0].set_ylabel(f"e_{axis.lower()} [mm]")
        axs[1].set_title(f"from t = {w0:g} s: RMS of e_{axis.lower()} over 0.1 s, log scale")
        axs[1].set_ylabel(f"RMS e_{axis.lower()} [m]")
        for ax in axs:
            ax.set_xlabel("t [s]")
            ax.grid(True, alpha=0.3)
        axs[0].legend(loc="upper right", fontsize=8)
        axs[1].legend(loc="center right", fontsize=8)
        save(fig, f"fig{num}_error_{axis.lower()}")

    # Fig 8: the baselines' torques chatter over the whole band, so one overlay hides all but the last
    # drawn: one column per controller, the same y range along each joint's row.
    fig, axs = plt.subplots(3, len(laws), figsize=(4 * len(laws), 7.5), sharex=True, sharey="row", squeeze=False)
    for j, law in enumerate(laws):
        for i in range(3):
            ax = axs[i, j]
            ax.plot(logs[law]["t"], logs[law]["tau"][:, i], color=COLOURS.get(law), lw=0.5)
            ax.grid(True, alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"joint {i + 1}\ntau [N m]")
        axs[0, j].set_title(ARM_LABELS.get(law, law))
        axs[-1, j].set_xlabel("t [s]")
    fig.suptitle("Joint torques (Fig. 8)")
    save(fig, "fig8_torques")
    if prop is not None:
        per_joint("fig9_delta_star", "delta_star", "Delta* [rad/s^3]", "Adaptive gain Delta*(t) of (17) (Fig. 9)",
                  only_proposed=True)
    return save.files


# The three histograms of a jitter.json: its key, the key of their percentiles, the panel's title.
JITTER_PANELS = (("period_error", "period_error_us", "period error (start - deadline)"),
                 ("compute", "compute_us", "compute time (body minus DAQ I/O)"),
                 ("io", "io_us", "DAQ I/O time (read + write)"))
HIST_STEPS = 400              # steps at most per histogram: the drawing costs the same for any run
HIST_FLOOR = 0.5              # log axis: empty bins sit on this floor, under the one-count level


def plot_jitter(out_dir, result, fmt="png"):
    """``jitter_hist``: the period error, compute and I/O time histograms of a jitter.json object
    (``histograms_us``, non-empty bins of the loop's fixed-width counts), each re-binned to at most
    HIST_STEPS steps over its occupied range and drawn as one filled step outline on log counts."""
    save = FigureSaver(_pyplot(), out_dir, fmt)
    fig, axes = save.plt.subplots(3, 1, figsize=(8, 8))
    for ax, (key, summary, name) in zip(axes, JITTER_PANELS):
        h, s = result["histograms_us"][key], result[summary]
        ax.set_xlabel("us")
        ax.set_ylabel("periods")
        ax.grid(alpha=0.3)
        if not h["bins"]:
            ax.set_title(f"{name}: no periods", fontsize=9)
            continue
        width = h["bin_us"]
        index = np.rint(np.array([e for e, _ in h["bins"]]) / width).astype(np.int64)
        counts = np.array([c for _, c in h["bins"]], dtype=float)
        per_step = max(1, -(-(int(index[-1]) + 1) // HIST_STEPS))
        n = int(index[-1]) // per_step + 1
        c = np.bincount(index // per_step, weights=counts, minlength=n)
        edges = np.arange(n + 1) * (per_step * width)
        ax.stairs(np.maximum(c, HIST_FLOOR), edges, baseline=HIST_FLOOR, fill=True, color="tab:blue")
        ax.set_yscale("log")
        ax.set_ylim(bottom=HIST_FLOOR, top=max(2.0, 2.0 * float(c.max())))
        ax.set_xlim(0.0, max(float(edges[-1]), 1.0))
        ax.axvline(s["p99"], color="tab:red", ls="--", lw=1)
        over = f", {h['over']} beyond {h['over_us']:.0f} us" if h["over"] else ""
        ax.set_title(f"{name}: p50 {s['p50']:.2f}, p99 {s['p99']:.2f}, max {s['max']:.1f} us{over}", fontsize=9)
    what = result["daq"] or "baseline (empty loop body)"
    fig.suptitle(f"{what} at {result['rate_hz']:g} Hz, {result['wait']}, {result['samples']} periods, "
                 f"{result['deadline_misses']} deadline misses", fontsize=10)
    save(fig, "jitter_hist")
    return save.files


def plot_sweep(out_dir, result, fmt="png"):
    """``sweep``: stage-2 RMS error and chattering of each controller against the injected jitter's
    spread, from a sweep.json object (maglev.realtime.jitter.sweep)."""
    save = FigureSaver(_pyplot(), out_dir, fmt)
    x = np.asarray(result["spreads_us"], dtype=float)
    fig, ax = save.plt.subplots(1, 2, figsize=(11, 4))
    for law in _sorted(result["controllers"]):
        r = result["controllers"][law]
        rms = np.asarray(r["stage2_rms_m"], dtype=float) * 1e3
        ax[0].plot(x, rms, "o-", color=COLOURS.get(law), label=LABELS.get(law, law))
        ax[0].plot(x, np.full_like(x, 2 * rms[0]), ":", color=COLOURS.get(law), lw=0.8)
        ax[1].plot(x, r["chattering_v_per_s"], "o-", color=COLOURS.get(law), label=LABELS.get(law, law))
    ax[0].set_yscale("log")
    ax[0].set_ylabel("stage-2 RMS error [mm]  (dotted: 2x spread-0 value)")
    ax[1].set_ylabel("chattering [V/s]")
    what = {"both": "sampling instant and actuation delay", "sample": "sampling instant",
            "delay": "actuation delay"}[result["jitter"]]
    for a in ax:
        a.set_xlabel("injected jitter spread [us]")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f"Case {result['case']} experiment under injected timing jitter of the {what} "
                 f"({result['dist']}; dt = {result['dt_s'] * 1e3:g} ms, {result['duration_s']:g} s per run)",
                 fontsize=10)
    save(fig, "sweep")
    return save.files
