"""The paper's 3-DOF manipulator simulation (Section IV.A, Figs 3-9).

The end effector tracks the Cartesian path (37); the analytic inverse kinematics (elbow-up branch)
turns it into joint references. Each controller (proposed (24)-(26), NFTSMC1 (38), NFTSMC2 (39), gains
of Table 1) gets the measured joint positions and velocities (full state, as in the paper), the
nominal model M_hat = 0.8 M and b_n of (34), and drives the true plant (32) with friction (35) and
disturbance (36), integrated with RK4.

The arm starts at rest, offset from the reference by --offset rad on every joint (signs +, -, +; or
drawn uniformly in +-offset when --seed is given), so that the figures show the reaching phase as the
paper's do. Scoring windows start at 1 s (or at half the run when it is shorter than 2 s).

Outputs (write_outputs): ``log_<law>.csv``, metrics.json, Figs 3-9 in each format and robot.mat. The
arm's dynamics come from pinocchio, the ``[robot]`` extra: this module imports it (through
maglev.hil.arm) only when a simulation runs, and ``maglev robot`` without it is refused at once with
the command that installs it.
"""
from __future__ import annotations

import csv
import json
import os
import time

import numpy as np

from maglev.errors import require
from maglev.outputs.files import atomic_open, atomic_write_text, check_log_fits, deferred_interrupt, software_provenance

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


# Doubles held per simulated step while the last law runs: its rows as Python lists (about 90), their
# array (21), the reference and its lists (about 70), and the finished logs of every law (40 each).
_DOUBLES_PER_STEP = 190
_DOUBLES_PER_STEP_PER_LAW = 40


def write_mat(path, logs: dict, result: dict) -> None:
    """The logs (as simulate returns them, by law) under their CSV columns and metrics.json, as a
    MAT file (maglev.outputs.matfile)."""
    from maglev.outputs.matfile import write_mat as write

    write(path, {law: dict(zip(COLUMNS, _table(log).T)) for law, log in logs.items()}, result)


def pinocchio():
    """The pinocchio module (the [robot] extra), or the UsageError that says how to install it."""
    return require("pinocchio", "the arm simulation")


def check_size(n_steps: int, laws, mat: bool, what: str) -> None:
    """Refuse (UsageError) a run whose logs would not fit in memory; ``what`` names the options."""
    check_log_fits(n_steps + 1, _DOUBLES_PER_STEP + _DOUBLES_PER_STEP_PER_LAW * len(laws), what)
    if mat:
        from maglev.outputs.matfile import check_fits
        check_fits(n_steps + 1, len(COLUMNS), what)


def run(laws, dt: float, duration: float, substeps: int = 1, offset: float = 0.05, seed: int | None = None,
        progress=None):
    """Simulate each law from the same initial offset; returns (the metrics.json object, {law: log}).
    ``progress(law, n_steps, wall_s)`` is called as each law's run ends."""
    module = pinocchio()
    from maglev.hil.arm import ArmModel, ArmParams

    n = int(round(duration / dt))
    params = ArmParams()
    model = ArmModel(params)
    ref = reference(n, dt, params)
    q_offset = initial_offset(offset, seed)
    qr = ref[2]
    result = {
        "dt_s": dt, "duration_s": duration, "substeps": substeps,
        "integrator": "RK4, torque held over dt", "elbow": "up", "seed": seed,
        "initial_offset_rad": q_offset.tolist(), "initial_velocity_rad_s": [0.0, 0.0, 0.0],
        "window_start_s": window_start(duration), "convergence_threshold_m": CONVERGED_M,
        "reference": {"min_abs_sin_q3": float(np.min(np.abs(np.sin(qr[:, 2])))),
                      "min_radius_m": float(np.min(np.hypot(ref[1][:, 0], ref[1][:, 1])))},
        "controllers": {},
        "provenance": {"seed": seed, **software_provenance(), "pinocchio": module.__version__},
    }
    logs = {}
    for law in laws:
        t0 = time.perf_counter()
        log = simulate(law, dt, duration, q_offset, substeps, params, model, ref)
        logs[law] = log
        result["controllers"][law] = metrics(log, law, duration)
        if progress is not None:
            progress(law, n, time.perf_counter() - t0)
    return result, logs


def write_outputs(out, logs: dict, result: dict, formats=("png",), mat=False) -> None:
    """log_<law>.csv, robot.mat (``mat``), metrics.json and Figs 3-9 in each of ``formats``, in
    ``out``; Ctrl-C meanwhile waits for the files (each is whole or absent, never cut)."""
    with deferred_interrupt(who="maglev robot"):
        for law, log in logs.items():
            write_csv(os.path.join(out, f"log_{law}.csv"), log)
        if mat:
            write_mat(os.path.join(out, "robot.mat"), logs, result)
        atomic_write_text(os.path.join(out, "metrics.json"), json.dumps(result, indent=2) + "\n")
        if formats:
            from maglev.outputs.figures import plot_robot
            plot_robot(out, logs, formats, window_start=window_start(result["duration_s"]))
