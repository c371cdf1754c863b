"""sim://maglev: the emulated maglev rig (maglev.hil.rig.MaglevRig) in this process, lockstep.

URL grammar:

    sim://maglev[?name=value[&name=value...]]

    case=0|1|2     disturbance schedule: 0 none, 1 eq (42), 2 eq (44) (default 1)
    seed=N         seed of the sensor noise (default 0)
    dt=S           control period in seconds (default 0.001)
    rig=PATH       rig TOML file: its [plant], [sensor] and [daq] sections
    jitter_sample_us=US  spread of the sampling-instant delay, us (maglev.hil.jitter.JitteredRig; default 0)
    jitter_delay_us=US   spread of the actuation delay, us (default 0)
    jitter_dist=uniform|gaussian  U[0, spread] or |N(0, spread)|, clipped inside the period (default uniform)
    jitter_seed=N        seed of the injected delays (default 0)
    + the common options of maglev.drivers.base: ai_channel, ai_range, ao_channel, ao_range, aref

Keyword arguments of drivers.open_daq override the URL: case, seed, dt, rig (a path or a
maglev.drivers.rig.Rig), plant (maglev.hil.params.PlantParams), sensor (maglev.hil.params.SensorParams), rig_map, and the
common options. plant and sensor given as keywords win over the rig file's sections. Any jitter_*
option makes the emulator a maglev.hil.jitter.JitteredRig (with zero spreads it equals the plain rig).

Lockstep: a write_ao on the coil channel holds that voltage for one period, advances the plant to
the next sample instant and takes the next sensor sample; reads return the held sample. Writes to
the other AO channel only set its DAC. The DI lines read back the DO lines (a loopback, like
pyserial's loop://). truth() gives the plant's maglev.hil.truth.Truth at the held sample.
"""
from __future__ import annotations

import dataclasses

from maglev.hil import card
from maglev.hil.jitter import JitteredRig
from maglev.hil.params import PlantParams, SensorParams
from maglev.hil.rig import MaglevRig

from .base import DAQ
from .board import PCI1711
from .errors import DaqValueError


class SimDAQ(DAQ):
    scheme = "sim"
    url_options = {"case": int, "seed": int, "dt": float, "jitter_sample_us": float, "jitter_delay_us": float,
                   "jitter_dist": str, "jitter_seed": int}
    kwarg_options = ("plant", "sensor")

    def __init__(self, target: str = "maglev", *, case: int = 1, seed: int = 0, dt: float = 1e-3,
                 plant: PlantParams | None = None, sensor: SensorParams | None = None,
                 jitter_sample_us: float | None = None, jitter_delay_us: float | None = None,
                 jitter_dist: str | None = None, jitter_seed: int | None = None, **common):
        url = common.get("url") or "sim://maglev"
        if target != "maglev":
            raise DaqValueError(f"{url}: unknown sim target {target!r}; valid: maglev")
        rig = common.get("rig")
        if rig is not None:
            plant = plant if plant is not None else rig.plant
            sensor = sensor if sensor is not None else rig.sensor
        sensor = sensor if sensor is not None else SensorParams()
        board = PCI1711
        if not isinstance(sensor, SensorParams):
            raise DaqValueError(f"{url}: sensor must be a maglev.hil.params.SensorParams, got {type(sensor).__name__}")
        if sensor.ai_bits != card.AI_BITS:
            ai = dataclasses.replace(board.ai, maxdata=(1 << sensor.ai_bits) - 1)
            board = dataclasses.replace(board, name=f"{card.NAME} ({sensor.ai_bits}-bit AI)", ai=ai)
        super().__init__(board, **common)
        try:
            #: the emulated rig itself (plant, sensor, ADC/DAC models)
            rig_kw = dict(plant=plant, sensor=sensor, case=case, seed=seed, dt=dt,
                          ai_channel=self.sensor_channel, ao_channel=self.coil_channel)
            jitter = (jitter_sample_us, jitter_delay_us, jitter_dist, jitter_seed)
            if any(v is not None for v in jitter):
                self.emulator = JitteredRig(sample_us=jitter_sample_us or 0.0, delay_us=jitter_delay_us or 0.0,
                                            dist=jitter_dist or "uniform", jitter_seed=jitter_seed or 0, **rig_kw)
            else:
                self.emulator = MaglevRig(**rig_kw)
        except ValueError as exc:
            raise DaqValueError(f"{url}: {exc}") from exc
        self._do_mask = 0

    def _read_ai_code(self, channel: int, range_index: int, aref: int) -> int:
        return self.emulator.read_ai_code(channel, range_index)

    def _write_ao_code(self, channel: int, range_index: int, code: int) -> None:
        self.emulator.write_ao_code(channel, code, range_index)

    def _read_di(self) -> int:
        return self._do_mask

    def _write_do(self, mask: int) -> None:
        self._do_mask = mask

    def _truth(self):
        return self.emulator.truth

    def _close(self) -> None:
        pass
