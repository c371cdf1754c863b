"""How a rig is wired to the card, what its sensor volts mean, and its safety limits; the rig TOML file.

A rig file has up to five sections, each optional (a missing one takes its defaults), each refusing
unknown keys:

    [plant]        maglev.hil.params.PlantParams   (the emulated plant; sim:// and the HIL emulator only)
    [sensor]       maglev.hil.params.SensorParams  (the emulated sensor; sim:// and the HIL emulator only)
    [daq]          RigMap                   which AI carries the position sensor, which AO the coil
    [calibration]  Calibration              sensor volts -> metres on the real rig
    [safety]       SafetyLimits             position window and coil voltage limit

Rig checks the safety window against the plant's stops: an edge far past a stop (the ball could
never cross it) or beyond the other stop (the ball could never be inside) is refused.

See tools/config/rigs/feedback-33-942.toml for a commented example.
"""
from __future__ import annotations

import dataclasses
import functools
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from maglev.hil import checks
from maglev.hil.card import AO_V_MAX
from maglev.hil.params import PlantParams, SensorParams

from .board import AREFS
from .errors import DaqValueError


class RigFileError(DaqValueError):
    """A rig file or rig parameter that cannot be used (names the file, section and key)."""


# How far past the plant's stops the safety window may reach, as a fraction of the travel between
# them: the window is read through the sensor, so it needs room for noise and calibration error (the
# default reaches 0.5 mm above the upper stop and 1.5 mm below the stand, so the ball resting on the
# stand reads inside it), but an edge far past a stop can never be crossed and is no limit at all.
WINDOW_SLACK = 0.1

# The checks of the plant's and sensor's parameters, raising this module's error.
_real = functools.partial(checks.real, error=RigFileError)


def _index(cls: str, name: str, value) -> int:
    return checks.integer(cls, name, value, ">= 0 (a channel number)", lambda n: n >= 0, error=RigFileError)


class _FromDict(checks.FromDict):
    _error = RigFileError


@dataclasses.dataclass(frozen=True)
class RigMap(_FromDict):
    """Which card channels the rig uses. Ranges are named by their upper limit in volts:
    ai_range_v 5 = +-5 V, ao_range_v 5 = 0..5 V. Whether the board has them is checked on open."""

    ai_channel: int = 0
    ai_range_v: float = 5.0
    ao_channel: int = 0
    ao_range_v: float = 5.0
    aref: str = "ground"

    def __post_init__(self):
        n = type(self).__name__
        object.__setattr__(self, "ai_channel", _index(n, "ai_channel", self.ai_channel))
        object.__setattr__(self, "ao_channel", _index(n, "ao_channel", self.ao_channel))
        for f in ("ai_range_v", "ao_range_v"):
            object.__setattr__(self, f, _real(n, f, getattr(self, f), "> 0 V", lambda x: x > 0.0))
        if self.aref not in AREFS:
            raise RigFileError(f"{n}.aref: must be one of {', '.join(AREFS)}, got {self.aref!r}")


@dataclasses.dataclass(frozen=True)
class Calibration(_FromDict):
    """Position sensor: V = offset_v + gain_v_per_m*h, so h = (V - offset_v)/gain_v_per_m.

    Defaults: a Feedback-style photo sensor, 0.2 V/mm, -2.6 V at the magnet face (h = 0) so that
    h = 0..26 mm spans -2.6..+2.6 V, inside the +-5 V AI range.
    """

    gain_v_per_m: float = 200.0
    offset_v: float = -2.6

    def __post_init__(self):
        n = type(self).__name__
        # A sensor whose voltage falls with h is a wiring option, so only zero gain is refused.
        object.__setattr__(self, "gain_v_per_m", _real(n, "gain_v_per_m", self.gain_v_per_m, "!= 0",
                                                       lambda x: x != 0.0))
        object.__setattr__(self, "offset_v", _real(n, "offset_v", self.offset_v))

    def metres(self, volts: float) -> float:
        return (volts - self.offset_v) / self.gain_v_per_m

    def volts(self, metres: float) -> float:
        return self.offset_v + self.gain_v_per_m * metres


@dataclasses.dataclass(frozen=True)
class SafetyLimits(_FromDict):
    """Position window h_min_m..h_max_m (outside it the controller must stop, coil to 0 V) and the
    coil voltage limit u_max_v (the amplifier's 0..4.5 V). Rig checks the window against the plant."""

    h_min_m: float = 0.0015
    h_max_m: float = 0.0275
    u_max_v: float = 4.5

    def __post_init__(self):
        n = type(self).__name__
        object.__setattr__(self, "h_min_m", _real(n, "h_min_m", self.h_min_m))
        lo = self.h_min_m
        object.__setattr__(self, "h_max_m", _real(n, "h_max_m", self.h_max_m, f"> h_min_m ({lo})",
                                                  lambda x: x > lo))
        object.__setattr__(self, "u_max_v", _real(n, "u_max_v", self.u_max_v,
                                                  f"> 0 and <= {AO_V_MAX:g} V (the PCI-1711 AO range)",
                                                  lambda x: 0.0 < x <= AO_V_MAX))

    def h_in_window(self, h: float) -> bool:
        return self.h_min_m <= h <= self.h_max_m


@dataclasses.dataclass(frozen=True)
class Rig:
    """Everything a rig file says. plant and sensor describe the emulated rig (maglev.hil.params)."""

    plant: PlantParams = dataclasses.field(default_factory=PlantParams)
    sensor: SensorParams = dataclasses.field(default_factory=SensorParams)
    daq: RigMap = dataclasses.field(default_factory=RigMap)
    calibration: Calibration = dataclasses.field(default_factory=Calibration)
    safety: SafetyLimits = dataclasses.field(default_factory=SafetyLimits)

    def __post_init__(self):
        p, w = self.plant, self.safety
        slack = WINDOW_SLACK * (p.h_stand - p.h_min)
        # Rounded as the message prints them, so that a window edge copied from it is accepted.
        lo, hi = (float(f"{x:g}") for x in (max(p.h_min - slack, 0.0), p.h_stand + slack))
        span = (f"the plant's travel h_min..h_stand ({p.h_min:g}..{p.h_stand:g} m) and {WINDOW_SLACK:.0%} "
                "of it past either stop, not above the magnet face (0)")
        # Each edge must also fall on the travel's side of the other stop, or the ball could never
        # be inside the window.
        if not lo <= w.h_min_m < p.h_stand:
            raise RigFileError(f"[safety] h_min_m: must be in [{lo:g}, {p.h_stand:g}) m ({span}), got {w.h_min_m!r}")
        if not p.h_min < w.h_max_m <= hi:
            raise RigFileError(f"[safety] h_max_m: must be in ({p.h_min:g}, {hi:g}] m ({span}), got {w.h_max_m!r}")


SECTIONS = {"plant": PlantParams, "sensor": SensorParams, "daq": RigMap, "calibration": Calibration,
            "safety": SafetyLimits}


def rig_from_dict(data: Mapping[str, Any], where: str = "rig") -> Rig:
    """Build a Rig from parsed TOML; `where` (the file name) prefixes every error."""
    types = SECTIONS
    unknown = [k for k in data if k not in types]
    if unknown:
        raise RigFileError(f"{where}: unknown section [{unknown[0]}]; valid sections: "
                           + ", ".join(f"[{k}]" for k in types))
    parts = {}
    for name, cls in types.items():
        if name in data:
            try:
                parts[name] = cls.from_dict(data[name])
            except (ValueError, TypeError) as exc:
                # The classes name themselves for callers in Python; in a file the section says which.
                msg = str(exc).removeprefix(f"{cls.__name__}.").removeprefix(f"{cls.__name__}: ")
                raise RigFileError(f"{where}: [{name}] {msg}") from exc
    try:
        return Rig(**parts)
    except RigFileError as exc:
        raise RigFileError(f"{where}: {exc}") from exc


def read_rig(path: str | Path) -> Rig:
    """Read a rig TOML file. Missing sections take their defaults; unknown ones are refused."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise RigFileError(f"rig file {path}: cannot read it: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise RigFileError(f"rig file {path}: not valid TOML: {exc}") from exc
    return rig_from_dict(data, where=f"rig file {path}")
