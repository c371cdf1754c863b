"""The parameter checks of every frozen parameter class (the plant's, the sensor's, the rig file's).

Each check coerces what a TOML file or a caller gives (TOML gives ints for whole numbers) and raises
``error`` naming the owner and the field: ValueError by default, the drivers' RigFileError for the
rig file's own sections. One wording everywhere: "must be a real number", "must satisfy <condition>".
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping


def real(owner: str, name: str, value, condition: str = "finite", ok=None, error=ValueError) -> float:
    """A finite real number as a float, for which ok(x) holds (if given)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise error(f"{owner}.{name}: must be a real number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or (ok is not None and not ok(x)):
        raise error(f"{owner}.{name}: must satisfy {condition}, got {value!r}")
    return x


def integer(owner: str, name: str, value, condition: str, ok, error=ValueError) -> int:
    """An integer (not a bool, not a whole float) as an int, for which ok(n) holds."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise error(f"{owner}.{name}: must be an integer, {condition}, got {value!r}")
    n = int(value)
    if not ok(n):
        raise error(f"{owner}.{name}: must satisfy {condition}, got {value!r}")
    return n


def seed(owner: str, value, name: str = "seed", error=ValueError) -> int:
    """A seed of a random stream: a non-negative integer."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
        raise error(f"{owner}: {name} must be a non-negative integer, got {value!r}")
    return int(value)


class FromDict:
    """``from_dict`` for a frozen dataclass whose __post_init__ checks its fields: a TOML table in,
    unknown keys refused with the valid ones listed. ``_error`` is the exception class raised."""

    _error = ValueError

    @classmethod
    def from_dict(cls, mapping):
        """Build from a TOML table; unknown keys and bad values raise cls._error naming the key."""
        if not isinstance(mapping, Mapping):
            raise cls._error(f"{cls.__name__}: expected a table, got {type(mapping).__name__}")
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = [k for k in mapping if k not in valid]
        if unknown:
            raise cls._error(f"{cls.__name__}: unknown key {unknown[0]!r}; valid keys: {', '.join(valid)}")
        try:
            return cls(**mapping)
        except TypeError as exc:  # e.g. a non-string key
            raise cls._error(f"{cls.__name__}: {exc}") from exc
