"""``maglev robot``: the paper's 3-DOF manipulator simulation (Section IV.A, Figs 3-9).

The end effector tracks the Cartesian path (37); the analytic inverse kinematics (elbow-up branch)
turns it into joint references. Each controller (proposed (24)-(26), NFTSMC1 (38), NFTSMC2 (39), gains
of Table 1) gets the measured joint positions and velocities (full state, as in the paper), the
nominal model M_hat = 0.8 M and b_n of (34), and drives the true plant (32) with friction (35) and
disturbance (36), integrated with RK4.

The arm starts at rest, offset from the reference by --offset rad on every joint (signs +, -, +; or
drawn uniformly in +-offset when --seed is given), so that the figures show the reaching phase as the
paper's do. Scoring windows start at 1 s (or at half the run when it is shorter than 2 s).

Outputs in --out: ``log_<law>.csv``, metrics.json, Figs 3-9 in each --format and, with --format mat,
robot.mat. The arm's dynamics come from pinocchio, the ``[robot]`` extra: this module imports it
(through maglev.hil.arm) only when a simulation runs, and ``maglev robot`` without it is refused at once
with the command that installs it.
"""
from __future__ import annotations

import csv
import json
import math
import os
import time

import numpy as np

from maglev.errors import UsageError, require
from maglev.options import dt_s, duration_s, seed
from maglev.outputs.files import (REMOVE, atomic_open, atomic_write_text, check_log_fits, chosen_formats, deferred_interrupt,
                           format_option, prepare_out_dir, software_provenance)

LAWS = ("proposed", "nftsmc1", "nftsmc2")
LABELS = {"proposed": "Proposed", "nftsmc1": "NFTSMC1 (38)", "nftsmc2": "NFTSMC2 (39)"}
CONVERGED_M = 1e-3  # all three Cartesian errors below 1 mm
WINDOW_S = 1.0

# log columns: (name with unit, for the CSV header)
COLUMNS = (["t [s]"] + [f"q{i} [rad]" for i in (1, 2, 3)] + [f"qd{i} [rad/s]" for i in (1, 2, 3)]
           + [f"qr{i} [rad]" for i in (1, 2, 3)] + [f"qr_d{i} [rad/s]" for i in (1, 2, 3)]
           + [f"{a} [m]" for a in ("x", "y", "z")] + [f"{a}_ref [m]" for a in ("x", "y", "z")]
           + [f"e_{a} [m]" for a in ("x", "y", "z")] + [f"tau{i} [N m]" for i in (1, 2, 3)]
           + [f"delta_true{i} [rad/s^2]" for i in (1, 2, 3)] + [f"delta_hat{i} [rad/s^2]" for i in (1, 2, 3)]
           + [f"delta_star{i} [rad/s^3]" for i in (1, 2, 3)] + [f"s{i} [rad/s]" for i in (1, 2, 3)])


def add_arguments(parser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output folder (created if missing; an earlier run's outputs in it are replaced)")
    parser.add_argument("--duration", type=duration_s, default=20.0, metavar="S", help="run length, s (default 20)")
    parser.add_argument("--dt", type=dt_s, default=1e-3, metavar="S",
                        help="control period = plant step, s (default 0.001)")
    parser.add_argument("--substeps", type=int, default=1, metavar="N",
                        help="RK4 steps of the plant per control period (default 1)")
    parser.add_argument("--controller", choices=LAWS + ("all",), default="all",
                        help="which law to run (default all)")
    parser.add_argument("--offset", type=float, default=0.05, metavar="RAD",
                        help="initial joint offset from the reference, rad (default 0.05)")
    parser.add_argument("--seed", type=seed, default=None,
                        help="draw the initial offsets uniformly in +-offset from this seed "
                             "(default: fixed offsets +offset, -offset, +offset)")
    parser.add_argument("--format", type=format_option(), metavar="FMT[,FMT]",
                        help="png, svg, pdf (figures) and mat (robot.mat), comma-separated (default png)")
    parser.add_argument("--no-figures", action="store_true", help="write metrics and logs only")


def _make_controller(law: str, dt: float):
    try:
        from maglev.firmware.params import make_arm_controller
    except ImportError as exc:
        raise RuntimeError("maglev.firmware.params.make_arm_controller is not available") from exc
    return make_arm_controller(law, dt, n=3)


def reference(n_steps: int, dt: float, params):
    """Cartesian path (37) and joint references (elbow up) at t_k = k dt, k = 0..n_steps, for the
    arm of ``params`` (maglev.hil.arm.ArmParams)."""
    from maglev.hil.arm import inverse_kinematics, reference_path

    t = np.arange(n_steps + 1) * dt
    p, pd, pdd = reference_path(t)
    q, qd, qdd = inverse_kinematics(p, pd, pdd, params, elbow="up")
    return t, p, q, qd, qdd


def initial_offset(offset: float, seed: int | None) -> np.ndarray:
    if seed is None:
        return offset * np.array([1.0, -1.0, 1.0])
    rng = np.random.Generator(np.random.PCG64(seed))
    return rng.uniform(-offset, offset, 3)


def simulate(law: str, dt: float, duration: float, q_offset, substeps: int = 1,
             params=None, model=None, ref=None) -> dict:
    """One closed-loop run of the arm of ``params`` (maglev.hil.arm.ArmParams, default the paper's) and its
    ``model`` (maglev.hil.arm.ArmModel); returns the log as arrays (the CSV columns, by name)."""
    from maglev.hil.arm import ArmModel, ArmParams, ArmPlant, lumped_uncertainty

    params = params or ArmParams()
    n = int(round(duration / dt))
    t, p_ref, qr, qrd, qrdd = ref if ref is not None else reference(n, dt, params)
    model = model or ArmModel(params)
    plant = ArmPlant(params, dt=dt, substeps=substeps, q0=qr[0] + np.asarray(q_offset, float),
                     qd0=(0.0, 0.0, 0.0), model=model)
    ctrl = _make_controller(law, dt)
    qr_l, qrd_l, qrdd_l = qr.tolist(), qrd.tolist(), qrdd.tolist()
    rows = []
    append = rows.append
    for k in range(n + 1):
        q, qd = plant.q, plant.qd
        m_hat, minv_hat, b_n = plant.nominal()
        ql, qdl = q.tolist(), qd.tolist()
        tau = ctrl.step(ql, qdl, qr_l[k], qrd_l[k], qrdd_l[k], m_hat.tolist(), b_n.tolist())
        tau = [tau[0], tau[1], tau[2]]  # the controller reuses its output list
        qdd = plant.step(tau)
        delta = lumped_uncertainty(qdd, tau, minv_hat, b_n)  # (34) at t_k, applied torque
        append(ql + qdl + tau + delta.tolist() + list(ctrl.delta_hat) + list(ctrl.delta_star) + list(ctrl.s))
    a = np.array(rows)
    q = a[:, 0:3]
    tip = np.array([model.tip_position(qk) for qk in q])
    return {"t": t, "q": q, "qd": a[:, 3:6], "qr": qr, "qrd": qrd, "p": tip, "p_ref": p_ref,
            "e": tip - p_ref, "tau": a[:, 6:9], "delta_true": a[:, 9:12], "delta_hat": a[:, 12:15],
            "delta_star": a[:, 15:18], "s": a[:, 18:21]}


def window_start(duration: float) -> float:
    return WINDOW_S if duration >= 2.0 * WINDOW_S else 0.5 * duration


def metrics(log: dict, law: str, duration: float) -> dict:
    t, e, tau = log["t"], log["e"], log["tau"]
    w = t >= window_start(duration) - 1e-12
    axes = ("x", "y", "z")
    over = np.nonzero(np.any(np.abs(e) >= CONVERGED_M, axis=1))[0]
    if over.size == 0:
        conv = 0.0
    elif over[-1] == len(t) - 1:
        conv = None
    else:
        conv = float(t[over[-1] + 1])
    span = float(t[w][-1] - t[w][0])
    tv = float(np.sum(np.abs(np.diff(tau[w], axis=0))))
    obs = None
    if law == "proposed":
        err = log["delta_hat"][w] - log["delta_true"][w]
        obs = {f"joint{i + 1}": float(np.sqrt(np.mean(err[:, i] ** 2))) for i in range(3)}
    return {
        "rms_error_m": {a: float(np.sqrt(np.mean(e[w, i] ** 2))) for i, a in enumerate(axes)},
        "max_error_m": {a: float(np.max(np.abs(e[w, i]))) for i, a in enumerate(axes)},
        "convergence_time_s": conv,
        "chattering_nm_per_s": tv / span if span > 0.0 else None,
        "max_torque_nm": {f"joint{i + 1}": float(np.max(np.abs(tau[w, i]))) for i in range(3)},
        "observer_rms": obs,
    }


def _table(log: dict) -> np.ndarray:
    """The log's columns in CSV order (COLUMNS)."""
    return np.column_stack([log["t"], log["q"], log["qd"], log["qr"], log["qrd"], log["p"], log["p_ref"],
                            log["e"], log["tau"], log["delta_true"], log["delta_hat"], log["delta_star"],
                            log["s"]])


def write_csv(path: str, log: dict) -> None:
    with atomic_open(path, "w", newline="") as f:
        csv.writer(f).writerow(COLUMNS)
        np.savetxt(f, _table(log), fmt="%.17g", delimiter=",")   # reads back to the same doubles


def _fmt(v, scale=1.0, digits=3):
    return "-" if v is None else f"{v * scale:.{digits}f}"


def table(result: dict) -> str:
    laws = list(result["controllers"])
    rows = []
    for a in ("x", "y", "z"):
        rows.append((f"RMS error {a} [um]", [_fmt(result["controllers"][k]["rms_error_m"][a], 1e6, 4) for k in laws]))
    for a in ("x", "y", "z"):
        rows.append((f"max error {a} [um]", [_fmt(result["controllers"][k]["max_error_m"][a], 1e6, 3) for k in laws]))
    rows.append(("convergence (<1 mm) [s]", [_fmt(result["controllers"][k]["convergence_time_s"]) for k in laws]))
    rows.append(("chattering [N m/s]", [_fmt(result["controllers"][k]["chattering_nm_per_s"], 1, 1) for k in laws]))
    for j in (1, 2, 3):
        rows.append((f"observer RMS j{j} [rad/s^2]",
                     [_fmt((result["controllers"][k]["observer_rms"] or {}).get(f"joint{j}")) for k in laws]))
    w0 = max(len(r[0]) for r in rows)
    head = " " * w0 + "".join(f"{LABELS[k]:>16}" for k in laws)
    return "\n".join([head] + [f"{name:<{w0}}" + "".join(f"{v:>16}" for v in vals) for name, vals in rows])


# Doubles held per simulated step while the last law runs: its rows as Python lists (about 90), their
# array (21), the reference and its lists (about 70), and the finished logs of every law (40 each).
_DOUBLES_PER_STEP = 190
_DOUBLES_PER_STEP_PER_LAW = 40


def _check_args(args):
    if not (math.isfinite(args.dt) and 0.0 < args.dt <= 0.01):
        raise UsageError(f"--dt must be in (0, 0.01] s, got {args.dt!r}")
    n = round(args.duration / args.dt)
    if n < 2 or abs(n * args.dt - args.duration) > 1e-9 * max(1.0, args.duration):
        raise UsageError(f"--duration ({args.duration!r} s) must be a whole number (>= 2) of --dt ({args.dt!r} s)")
    if args.substeps < 1:
        raise UsageError(f"--substeps must be >= 1, got {args.substeps!r}")
    if not (math.isfinite(args.offset) and abs(args.offset) <= 0.5):
        raise UsageError(f"--offset must be within +-0.5 rad, got {args.offset!r}")


def write_mat(path, logs: dict, result: dict) -> None:
    """The logs (as simulate returns them, by law) under their CSV columns and metrics.json, as a
    MAT file (maglev.outputs.matfile)."""
    from maglev.outputs.matfile import write_mat as write

    write(path, {law: dict(zip(COLUMNS, _table(log).T)) for law, log in logs.items()}, result)


def main(args) -> int:
    pinocchio = require("pinocchio", "the arm simulation")
    from maglev.hil.arm import ArmModel, ArmParams

    _check_args(args)
    figure_formats, mat = chosen_formats(args.format, args.no_figures)
    laws = LAWS if args.controller == "all" else (args.controller,)
    n = int(round(args.duration / args.dt))
    what = f"--duration {args.duration:g} s at --dt {args.dt:g} s"
    check_log_fits(n + 1, _DOUBLES_PER_STEP + _DOUBLES_PER_STEP_PER_LAW * len(laws), what)
    if mat:
        from maglev.outputs.matfile import check_fits
        check_fits(n + 1, len(COLUMNS), what)
    prepare_out_dir(args.out, replace=REMOVE, who="maglev robot")
    params = ArmParams()
    model = ArmModel(params)
    ref = reference(n, args.dt, params)
    offset = initial_offset(args.offset, args.seed)
    qr = ref[2]
    result = {
        "dt_s": args.dt, "duration_s": args.duration, "substeps": args.substeps,
        "integrator": "RK4, torque held over dt", "elbow": "up", "seed": args.seed,
        "initial_offset_rad": offset.tolist(), "initial_velocity_rad_s": [0.0, 0.0, 0.0],
        "window_start_s": window_start(args.duration), "convergence_threshold_m": CONVERGED_M,
        "reference": {"min_abs_sin_q3": float(np.min(np.abs(np.sin(qr[:, 2])))),
                      "min_radius_m": float(np.min(np.hypot(ref[1][:, 0], ref[1][:, 1])))},
        "controllers": {},
        "provenance": {"seed": args.seed, **software_provenance(),
                       "pinocchio": pinocchio.__version__},
    }
    logs = {}
    t_start = time.perf_counter()
    for law in laws:
        t0 = time.perf_counter()
        log = simulate(law, args.dt, args.duration, offset, args.substeps, params, model, ref)
        logs[law] = log
        result["controllers"][law] = metrics(log, law, args.duration)
        print(f"{law}: {n} steps in {time.perf_counter() - t0:.2f} s wall")
    # Ctrl-C from here on waits for the files: each is whole or absent, never cut
    with deferred_interrupt(who="maglev robot"):
        for law, log in logs.items():
            write_csv(os.path.join(args.out, f"log_{law}.csv"), log)
        if mat:
            write_mat(os.path.join(args.out, "robot.mat"), logs, result)
        atomic_write_text(os.path.join(args.out, "metrics.json"), json.dumps(result, indent=2) + "\n")
        if figure_formats:
            from maglev.outputs.figures import plot_robot
            plot_robot(args.out, logs, figure_formats, window_start=window_start(args.duration))
    print(table(result))
    what = ", ".join(["logs", "metrics"] + (["robot.mat"] if mat else []) + (["figures"] if figure_formats else []))
    print(f"total {time.perf_counter() - t_start:.2f} s wall; wrote {what} to {args.out}")
    return 0
