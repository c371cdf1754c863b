"""A PIL run: the lockstep emulator (``maglev hil serve``), the target (the stand-in under Node, or a
board at a serial port, uploaded with mpremote) and the relay between them, as processes; then the
run's log written as an experiment's outputs (``pil_experiment``).
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import tty
from pathlib import Path

from maglev.errors import UsageError
from maglev.firmware.target import DONE
from maglev.realtime.emulator_process import EmulatorProcess, end_child

from .bundle import CONFIG, INSTALL_HINT, build_bundle
from .relay import Relay, run_frame
from .runtime import RUNTIME_VERSION, ensure_runtime, standin_command

# The emulator's watchdog, in wall seconds. In lockstep the plant does not move between commands, so
# the 0.1 s default protects nothing here; it would only trip on a slow target (a board's period takes
# milliseconds) or a stalled PC, and end a run that is still bit for bit the experiment.
WATCHDOG_S = 5.0
BOOT_S = 10.0          # a board's port back after its reset


def periods_of(duration: float, dt: float) -> int:
    """The run's periods; a UsageError when it is not one."""
    n = int(round(duration / dt))
    if n < 1:
        raise UsageError(f"--duration {duration:g} s is shorter than one period (--dt {dt:g} s)")
    return n


def spawn_emulator(case, seed, dt, rig_arg, log_file) -> EmulatorProcess:
    """The lockstep emulator the target talks to, through the relay; its tty is ``url``'s port."""
    args = ["--link", "serial", "--mode", "lockstep", "--case", str(case), "--seed", str(seed), "--dt", repr(dt),
            "--linger", "0", "--watchdog-periods", str(max(1, round(WATCHDOG_S / dt)))]
    if rig_arg:
        args += ["--rig", str(rig_arg)]
    return EmulatorProcess(args, stderr=log_file)


def _open_tty(path: str, baudrate: int):
    import serial

    return serial.Serial(path, baudrate=baudrate, timeout=0, write_timeout=1.0)


def _mpremote(port: str, *args: str, cwd=None) -> None:
    try:
        r = subprocess.run([sys.executable, "-m", "mpremote", "connect", port, *args], cwd=cwd, capture_output=True,
                           text=True, timeout=120)
    except OSError as exc:
        raise UsageError(f"cannot run mpremote: {exc}") from None
    if r.returncode != 0:
        err = (r.stderr.strip() or r.stdout.strip()).splitlines()
        if any("No module named mpremote" in line for line in err):
            raise UsageError(f"--port needs mpremote; {INSTALL_HINT}")
        raise RuntimeError(f"mpremote connect {port} {' '.join(args)}: {(err or ['failed'])[-1]}")


def upload(port: str, bundle: Path) -> None:
    """The bundle onto the board, as a user would (mpremote fs cp), then a hard reset: main.py runs."""
    _mpremote(port, "fs", "cp", "-r", "lib", f"{CONFIG}.py", "main.py", ":", cwd=bundle)
    _mpremote(port, "reset")


def pil_run(law, *, case, duration, dt, seed, rig, rig_arg, gains, work: Path, port=None, target=None,
            upload_bundle=True, baudrate=1_000_000, quiet=False):
    """One PIL run; returns (log rows (N, 10), the target's report, relay counters, where it ran)."""
    n = periods_of(duration, dt)
    if port is None:
        node, rt = ensure_runtime()
    bundle = work / "bundle"
    # With --no-upload the bundle only gives the config check, which is the same for every target.
    info = build_bundle("unix" if port is None else (target or "rp2"), bundle, rig, gains, dt)
    check = int(info["check"], 16)
    procs = []
    files = []
    emu_log = open(work / "emulator.log", "w+")
    files.append(emu_log)
    tgt_ser = master = slave = emu = None
    try:
        emu = spawn_emulator(case, seed, dt, rig_arg, emu_log)
        emu_ser = _open_tty(emu.url.partition(":")[2], 1_000_000)
        files.append(emu_ser)
        if port is None:
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            err = open(work / "standin.log", "w+")
            files.append(err)
            standin = subprocess.Popen(standin_command(node, rt, bundle, os.ttyname(slave)), stdin=subprocess.DEVNULL,
                                       stdout=err, stderr=err)
            procs.append(standin)
            tgt_fd, where = master, f"stand-in (MicroPython {RUNTIME_VERSION}, WebAssembly)"

            def alive():
                if standin.poll() is None:
                    return None
                err.seek(0)
                tail = err.read().strip().splitlines()
                return f"the stand-in exited ({standin.returncode}): {(tail or ['no message'])[-1]}"
        else:
            if upload_bundle:
                upload(port, bundle)
            tgt_ser = _open_board(port, baudrate, wait=BOOT_S if upload_bundle else 0.0)
            files.append(tgt_ser)
            tgt_fd, where = tgt_ser.fileno(), f"board at {port} ({info['target']})"

            def alive():
                return None
        relay = Relay(emu_ser.fileno(), tgt_fd, n)
        relay.send_target(run_frame(law, n, case, seed, check))
        if not quiet:
            print(f"  {law}: on the {where}", flush=True)
        report = relay.run(alive)
    finally:
        if master is not None:
            os.close(master)       # the stand-in reads end of file and exits
        for p in procs:
            end_child(p)
        if emu is not None:
            emu.stop()
        if slave is not None:
            os.close(slave)
        for f in files:
            f.close()
    if report["status"] != DONE and report["periods"] == 0:
        raise RuntimeError(f"the target refused the run: {report['message']}")
    log = relay.log(min(report["periods"], n))
    return log, report, relay.stats, where, info


def _open_board(port: str, baudrate: int, wait: float):
    import serial

    deadline = time.monotonic() + wait
    while True:
        try:
            return _open_tty(port, baudrate)
        except (serial.SerialException, OSError) as exc:
            if time.monotonic() >= deadline:
                raise RuntimeError(f"cannot open the board's port {port}: {exc}") from None
            time.sleep(0.2)


def pil_experiment(law, *, case, duration, dt, seed, rig, rig_arg, gains, out, port=None, target=None,
                   upload_bundle=True, baudrate=1_000_000, figures=True, fmt="png"):
    """One PIL run (``pil_run``) written into the prepared folder ``out`` as an experiment's outputs:
    metrics.json (its "pil" section: where it ran, the bundle, the target's report, the relay's
    counters), the CSV, and the figures unless the target stopped the run. Returns (metrics, periods
    logged, wall seconds)."""
    from maglev.experiment.core import metrics_document, provenance, write_outputs
    from maglev.experiment.metrics import compute_metrics
    from maglev.outputs.files import deferred_interrupt
    from maglev.firmware.differentiator import make_estimator, spec_of
    from maglev.experiment.estimators import DEFAULT_ESTIMATORS

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="maglev-pil-") as tmp:
        log, report, stats, where, info = pil_run(
            law, case=case, duration=duration, dt=dt, seed=seed, rig=rig, rig_arg=rig_arg,
            gains=gains, work=Path(tmp), port=port, target=target, upload_bundle=upload_bundle,
            baudrate=baudrate)
    wall = time.perf_counter() - t0
    estimator = spec_of(make_estimator(DEFAULT_ESTIMATORS[law], dt))
    ctrl_metrics = {}
    if len(log):
        ctrl_metrics[law] = compute_metrics(law, log, case, dt, rig.safety.u_max_v, gains[law])
        ctrl_metrics[law]["estimator"] = estimator
    pil = {"target": where, "bundle": {k: info[k] for k in ("target", "march", "mpy_cross", "mpy_abi", "check")},
           "report": report, "relay": stats, "wall_s": round(wall, 3)}
    metrics = metrics_document(case, dt, duration, "pil:" + (port or "standin"), ctrl_metrics,
                               seed=seed, observer_form="proof",
                               provenance=provenance(rig, {law: gains[law]}, seed, {law: estimator}), pil=pil)
    failed = report["status"] != DONE
    if failed:
        at = report["periods"] * dt
        metrics["aborted"] = {"controller": law, "at_s": at, "reason": report["message"], "error": "target"}
        metrics["events"].append({"t_s": at, "event": "abort", "controller": law, "detail": report["message"]})
    with deferred_interrupt(who="maglev pil"):
        write_outputs(out, {law: log}, metrics, case, figures=figures and not failed, fmt=fmt)
    return metrics, len(log), wall
