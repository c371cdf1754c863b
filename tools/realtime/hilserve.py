"""The emulated rig served over a serial or CAN link, in this process: what ``maglev hil serve`` runs.

``serve(link, ...)`` assembles the rig (maglev.hil.rig), the faults, the link and the truth tap
from plain values, prints the URL line ``{"daq": URL}`` on ``out``, and serves until SIGINT/SIGTERM
or until the peer has gone; the events go to ``log`` as JSON lines (maglev.hil.emulator). A bad value
is a UsageError before anything is served. From another process, start it with
maglev.realtime.emulator_process.EmulatorProcess.
"""
from __future__ import annotations

import dataclasses
import json
import sys

from maglev.errors import UsageError


def rig_factory(rig=None, *, mode="lockstep", seed=0, dt=1e-3, plant_dt=1e-4):
    """make_rig(case) -> the emulated rig of ``rig`` (a rig file or bundled rig name; None: the
    defaults): its [plant], [sensor] and [daq] channels."""
    from maglev.hil.params import PlantParams
    from maglev.hil.rig import MaglevRig

    plant = sensor = None
    ai_channel = ao_channel = 0
    if rig:
        from maglev.config.rigfile import load_rig

        loaded = load_rig(rig)
        plant, sensor = loaded.plant, loaded.sensor
        ai_channel, ao_channel = loaded.daq.ai_channel, loaded.daq.ao_channel
    if sensor is not None and sensor.ai_bits != 12:
        raise UsageError(f"--rig {rig}: [sensor] ai_bits = {sensor.ai_bits}, but the HIL links carry "
                         "12-bit codes (PCI-1711)")

    # Realtime integrates on a finer step: a conversion then sees the plant at most plant_dt old.
    # The RK4 step stays what the rig file asks of a period (dt / substeps) or finer.
    step = plant_dt if mode == "realtime" else dt
    if mode == "realtime":
        base = plant if plant is not None else PlantParams()
        plant = dataclasses.replace(base, substeps=max(1, round(base.substeps * step / dt)))

    def make_rig(case: int):
        return MaglevRig(plant=plant, sensor=sensor, case=case, seed=seed, dt=step,
                         ai_channel=ai_channel, ao_channel=ao_channel)

    return make_rig


def serve(link, *, mode="lockstep", case=1, rig=None, seed=0, dt=1e-3, watchdog_periods=100, fault=None,
          port=None, plant_dt=1e-4, baud=None, rt=True, linger_s=2.0, tap=None, out=None, log=None) -> int:
    """Serve the emulated rig on ``link`` ("serial" or "can"), as ``maglev hil serve`` documents each
    value; ``tap``: a maglev.scope.stream.Target to publish the truth to, or None. Returns the exit
    status: 0, or 1 if some event lines could not be written."""
    from maglev.hil import emulator
    from maglev.hil.faults import Faults, parse_fault_spec
    from maglev.hil.links import open_link
    from maglev.hil.tap import UdpTap
    from maglev.hil.wire import DEFAULT_BAUD
    from maglev.realtime.rtsetup import realtime_setup

    out = sys.stdout if out is None else out
    log = sys.stderr if log is None else log
    if not (1e-6 <= plant_dt <= dt):
        raise UsageError(f"--plant-dt {plant_dt}: must be in [1e-6, --dt] s")
    if baud is not None and (link != "serial" or port is None):
        raise UsageError("--baud: only for --link serial with --port (a pty and a CAN bus have no baud rate)")
    if not linger_s >= 0.0:
        raise UsageError(f"--linger {linger_s}: must be >= 0")
    try:
        spec = parse_fault_spec(fault)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    make_rig = rig_factory(rig, mode=mode, seed=seed, dt=dt, plant_dt=plant_dt)
    try:
        make_rig(case)
    except ValueError as exc:
        raise UsageError(f"rig: {exc}") from exc
    faults = Faults(spec, seed=seed)
    wake = emulator.install_signal_wakeup()
    try:
        served = open_link(link, port, faults, baud=baud or DEFAULT_BAUD)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    emu = None
    udp = UdpTap(tap.address) if tap is not None else None
    try:
        if mode == "realtime" and rt:
            # Not pinned: a controller spinning on its own pinned CPU must not starve its emulator.
            realtime_setup(priority=70, cpu=None)
        emu = emulator.Emulator(make_rig, served, case=case, mode=mode, watchdog_s=watchdog_periods * dt,
                                faults=faults, linger_s=linger_s, log=log, tap=udp,
                                tap_every_s=1.0 / tap.rate_hz if udp is not None else 0.0)
        print(json.dumps({"daq": served.url}), file=out, flush=True)
        emu.run(wake_fd=wake)
    finally:
        served.close()
        if udp is not None:
            udp.close()
    return 1 if emu is not None and emu.counts["events_lost"] else 0
