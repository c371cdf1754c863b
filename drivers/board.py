"""Board descriptions (subdevices, channels, ranges) with comedi's code <-> volts conversions.

A board is described the way comedi sees it: numbered subdevices, each with a channel count, a
maxdata (2^bits - 1) and, for analog ones, a table of ranges selected by index. The conversions are
maglev.hil.card's, the ones the emulated card uses too (comedilib's rounding: see there). On an
input, codes 0 and maxdata mean the signal is at or past a rail, so to_phys reports them as out of
range (comedi returns NaN; we raise DaqRangeError) rather than as a plausible voltage.
"""
from __future__ import annotations

import math
import operator
from dataclasses import dataclass

from maglev.hil import card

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
        return card.to_phys(code, rng.lo, rng.hi, md)

    def from_phys(self, volts: float, range_index: int) -> int:
        """Code of a voltage (comedi_from_phys): clamped to 0..maxdata, rounded half up; NaN refused."""
        rng = self.ranges[range_index]
        if volts != volts:
            raise DaqValueError(f"{self.name} voltage is NaN")
        return card.from_phys(volts, rng.lo, rng.hi, self.maxdata)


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


#: Advantech PCI-1711 as comedi's adv_pci1710 driver presents it (maglev.hil.card): AI 0, AO 1, DI 2, DO 3.
PCI1711 = Board(
    name=card.NAME,
    ai=Subdevice("ai", 0, card.AI_CHANNELS, card.AI_MAXDATA, tuple(Range(lo, hi) for lo, hi in card.AI_RANGES),
                 default_range=card.AI_DEFAULT_RANGE, arefs=("ground", "common")),
    ao=Subdevice("ao", 1, card.AO_CHANNELS, card.AO_MAXDATA, tuple(Range(lo, hi) for lo, hi in card.AO_RANGES),
                 default_range=card.AO_DEFAULT_RANGE),
    di=Subdevice("di", 2, card.DI_CHANNELS, 1),
    do=Subdevice("do", 3, card.DO_CHANNELS, 1),
)
