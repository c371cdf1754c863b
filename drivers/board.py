"""Board descriptions (subdevices, channels, ranges) and comedi-like code <-> volts conversions.

A board is described the way comedi sees it: numbered subdevices, each with a channel count, a
maxdata (2^bits - 1) and, for analog ones, a table of ranges selected by index. The conversions
follow comedilib:

* ``to_phys(code) = lo + code*(hi - lo)/maxdata``; on an input, codes 0 and maxdata mean the signal
  is at or past a rail, so they are reported as out of range (comedi returns NaN; we raise
  DaqRangeError) rather than as a plausible voltage;
* ``from_phys(v) = clamp(floor((v - lo)/(hi - lo)*maxdata + 0.5), 0, maxdata)``: comedi rounds half up,
  not half-even as Python's round() does.
"""
from __future__ import annotations

import math
import operator
from dataclasses import dataclass

from .errors import DaqRangeError, DaqValueError

# comedi's analog references (comedi.h AREF_*), by the names used in URLs and rig files.
AREFS = {"ground": 0, "common": 1, "diff": 2, "other": 3}
AREF_NAMES = {v: k for k, v in AREFS.items()}


@dataclass(frozen=True)
class Range:
    """One comedi range: lo..hi volts."""

    lo: float
    hi: float

    def __str__(self) -> str:
        if self.lo == -self.hi:
            return f"+-{self.hi:g} V"
        return f"{self.lo:g}..{self.hi:g} V"


@dataclass(frozen=True)
class Subdevice:
    """One comedi subdevice: kind 'ai', 'ao', 'di' or 'do', its comedi index and its channels."""

    kind: str
    index: int
    n_channels: int
    maxdata: int
    ranges: tuple[Range, ...] = ()
    default_range: int = 0
    arefs: tuple[str, ...] = ("ground",)

    @property
    def name(self) -> str:
        return self.kind.upper()

    def check_channel(self, channel, board_name: str = "this board") -> int:
        """The channel as an int, or DaqValueError naming the subdevice and the valid channels."""
        try:
            ch = None if isinstance(channel, bool) else operator.index(channel)
        except TypeError:
            ch = None
        if ch is None or not 0 <= ch < self.n_channels:
            raise DaqValueError(
                f"{self.name} channel {channel!r} does not exist on {board_name} "
                f"(valid: 0..{self.n_channels - 1})")
        return ch

    def range_index(self, range_v) -> int:
        """Index of the range named by its upper limit in volts (5.0 -> +-5 V or 0..5 V) or by (lo, hi)."""
        if isinstance(range_v, tuple) and len(range_v) == 2:
            matches = [i for i, r in enumerate(self.ranges) if (r.lo, r.hi) == tuple(map(float, range_v))]
        elif isinstance(range_v, (int, float)) and not isinstance(range_v, bool):
            matches = [i for i, r in enumerate(self.ranges) if math.isclose(r.hi, range_v, rel_tol=1e-9)]
        else:
            matches = []
        if len(matches) != 1:
            valid = ", ".join(f"{r.hi:g} ({r})" for r in self.ranges)
            raise DaqValueError(f"{self.name} range {range_v!r} is not one of this board's ranges: {valid}")
        return matches[0]

    def to_phys(self, code: int, range_index: int) -> float:
        """Volts of a code (comedi_to_phys); on an AI, codes 0 and maxdata raise DaqRangeError."""
        rng = self.ranges[range_index]
        md = self.maxdata
        if self.kind == "ai" and not 0 < code < md:
            raise DaqRangeError(out_of_range_text(self, None, code, rng))
        if not 0 <= code <= md:
            raise DaqValueError(f"{self.name} code {code!r} is not in 0..{md}")
        return rng.lo + code * (rng.hi - rng.lo) / md

    def from_phys(self, volts: float, range_index: int) -> int:
        """Code of a voltage (comedi_from_phys): clamped to 0..maxdata, rounded half up; NaN refused."""
        rng = self.ranges[range_index]
        if volts != volts:
            raise DaqValueError(f"{self.name} voltage is NaN")
        x = (volts - rng.lo) / (rng.hi - rng.lo) * self.maxdata
        if x <= 0.0:
            return 0
        if x >= self.maxdata:
            return self.maxdata
        return int(x + 0.5)


def out_of_range_text(sub: Subdevice, channel, code: int, rng: Range) -> str:
    where = f"{sub.name} {channel}" if channel is not None else sub.name
    side = f"below {rng.lo:g} V" if code <= 0 else f"above {rng.hi:g} V"
    return (f"{where} reads code {code}: out of range (input at or {side}, range {rng}); "
            f"select a wider range or check the wiring")


@dataclass(frozen=True)
class Board:
    """A multifunction card as four comedi subdevices."""

    name: str
    ai: Subdevice
    ao: Subdevice
    di: Subdevice
    do: Subdevice


_BIPOLAR = tuple(Range(-v, v) for v in (10.0, 5.0, 2.5, 1.25, 0.625))

#: Advantech PCI-1711 as comedi's adv_pci1710 driver presents it: AI 0, AO 1, DI 2, DO 3.
PCI1711 = Board(
    name="PCI-1711",
    ai=Subdevice("ai", 0, 16, 4095, _BIPOLAR, default_range=0, arefs=("ground", "common")),
    ao=Subdevice("ao", 1, 2, 4095, (Range(0.0, 5.0), Range(0.0, 10.0)), default_range=0),
    di=Subdevice("di", 2, 16, 1),
    do=Subdevice("do", 3, 16, 1),
)
