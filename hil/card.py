"""The Advantech PCI-1711 as comedi's adv_pci1710 driver presents it, and the one volts <-> code conversion.

Dependency-free (no numpy): the drivers (maglev.drivers.board, .base), the emulated rig and the wire
codec's limits all read the card from here, and convert with the two functions below, so a voltage
gives the same code everywhere, half steps included.

The conversions are comedilib's range conversions (lib/range.c):

* ``from_phys(v) = clamp(floor((v - lo)/(hi - lo)*maxdata + 0.5), 0, maxdata)``: rounded half up,
  not half-even as Python's round() (or comedi_from_physical's nearbyint) would;
* ``to_phys(code) = lo + code*(hi - lo)/maxdata``. comedilib computes (code/maxdata)*(hi - lo) + lo,
  which can differ in the last bit; this order is the one the drivers have always used (on a real
  card too). Both give lo and hi exactly at codes 0 and maxdata.
"""
from __future__ import annotations

import numbers

NAME = "PCI-1711"

#: AI ranges (lo, hi) in volts, by comedi range index (comedi_get_range).
AI_RANGES = ((-10.0, 10.0), (-5.0, 5.0), (-2.5, 2.5), (-1.25, 1.25), (-0.625, 0.625))
#: AO ranges (lo, hi) in volts, by comedi range index.
AO_RANGES = ((0.0, 5.0), (0.0, 10.0))
AI_CHANNELS = 16
AO_CHANNELS = 2
DI_CHANNELS = 16
DO_CHANNELS = 16
AI_BITS = 12
AI_MAXDATA = (1 << AI_BITS) - 1
AO_MAXDATA = 4095
#: The range each channel starts at: +-10 V on AI, 0..5 V on AO.
AI_DEFAULT_RANGE = 0
AO_DEFAULT_RANGE = 0
#: No coil voltage past the card's widest AO range.
AO_V_MAX = max(hi for _, hi in AO_RANGES)


def from_phys(volts: float, lo: float, hi: float, maxdata: int) -> int:
    """The code of a voltage on the range lo..hi: clamped to 0..maxdata, rounded half up; NaN gives 0."""
    x = (volts - lo) / (hi - lo) * maxdata
    if not x > 0.0:   # NaN too: the bottom code, the safe one on an output
        return 0
    if x >= maxdata:
        return maxdata
    return int(x + 0.5)


def to_phys(code: int, lo: float, hi: float, maxdata: int) -> float:
    """The voltage of a code on the range lo..hi (no check: the callers check the code)."""
    return lo + code * (hi - lo) / maxdata


# Checked by range index, for the emulated card and its tests.

def ai_code(volts: float, range_index: int, maxdata: int = AI_MAXDATA) -> int:
    """The ADC: the code of `volts` on an AI range (maxdata: an ADC of other than 12 bits)."""
    lo, hi = AI_RANGES[check_range(range_index, AI_RANGES, "AI")]
    return from_phys(volts, lo, hi, maxdata)


def ai_volts(code: int, range_index: int, maxdata: int = AI_MAXDATA) -> float:
    """The voltage an AI code stands for."""
    lo, hi = AI_RANGES[check_range(range_index, AI_RANGES, "AI")]
    return to_phys(check_code(code, maxdata, "AI"), lo, hi, maxdata)


def ao_code(volts: float, range_index: int) -> int:
    """The AO code a driver writes for `volts`."""
    lo, hi = AO_RANGES[check_range(range_index, AO_RANGES, "AO")]
    return from_phys(volts, lo, hi, AO_MAXDATA)


def ao_volts(code: int, range_index: int) -> float:
    """The DAC: the voltage an AO code drives."""
    lo, hi = AO_RANGES[check_range(range_index, AO_RANGES, "AO")]
    return to_phys(check_code(code, AO_MAXDATA, "AO"), lo, hi, AO_MAXDATA)


def _index(value, stop: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not 0 <= value < stop:
        raise ValueError(f"{what} must be an integer 0..{stop - 1}, got {value!r}")
    return int(value)


def check_range(index, table, what: str) -> int:
    """A range index of `table` as an int; ValueError naming `what` (AI, AO) otherwise."""
    return _index(index, len(table), f"{what} range index")


def check_code(code, maxdata: int, what: str) -> int:
    return _index(code, maxdata + 1, f"{what} code")


def check_channel(ch, count: int, what: str) -> int:
    return _index(ch, count, f"{what} channel")
