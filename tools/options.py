"""The shared option values (periods, durations, seeds, counts, DAQ URLs): one check each, used by
the command line's argparse types and by library code alike.

A refusal is an OptionError: a UsageError (so library callers see their usual error) that argparse
also shows verbatim (an ArgumentTypeError).
"""
from __future__ import annotations

import argparse
import math

from .errors import UsageError

# Bounds of the shared option types: a period below a microsecond or above a second is a typo on
# this rig, and a run longer than 1e6 s (11.6 days) is one too (run without --duration until Ctrl-C).
DT_MIN_S, DT_MAX_S = 1e-6, 1.0
DURATION_MAX_S = 1e6


class OptionError(UsageError, argparse.ArgumentTypeError):
    """A bad option value."""


def _integer(text: str, lo: int) -> int:
    try:
        v = int(text)
    except ValueError:
        v = None
    if v is None or v < lo:
        raise OptionError(f"must be an integer >= {lo}, got {text!r}")
    return v


def seed(text: str) -> int:
    """--seed: an integer >= 0 (the PCG64 seeds of the emulated rig)."""
    return _integer(text, 0)


def positive_int(text: str) -> int:
    """A count: an integer >= 1."""
    return _integer(text, 1)


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise OptionError(f"must be a number of seconds, got {text!r}") from None
    if not math.isfinite(v):
        raise OptionError(f"must be a finite number of seconds, got {text!r}")
    return v


def dt_s(text: str) -> float:
    """--dt: a control period in [1 us, 1 s]."""
    v = _finite(text)
    if not DT_MIN_S <= v <= DT_MAX_S:
        raise OptionError(f"must be a period between {DT_MIN_S:g} and {DT_MAX_S:g} s, got {text!r}")
    return v


def duration_s(text: str) -> float:
    """--duration: seconds, > 0 and at most DURATION_MAX_S."""
    v = _finite(text)
    if not 0.0 < v <= DURATION_MAX_S:
        raise OptionError(f"must be > 0 and at most {DURATION_MAX_S:g} s, got {text!r}")
    return v


def daq_url(text: str) -> str:
    """--daq: a URL of a known scheme (its options are checked when it is opened)."""
    from maglev.drivers import DaqValueError, url_scheme

    try:
        url_scheme(text)   # the registry's own check: built-in and installed (maglev.daq) schemes
    except DaqValueError as exc:
        raise OptionError(str(exc).removeprefix("DAQ URL ")) from None   # argparse names the option
    return text


def check(kind, text, option):
    """Apply one of the types above outside argparse (to a value a command computes or defaults
    itself): the same refusal, as a UsageError."""
    try:
        return kind(text)
    except OptionError as exc:
        raise UsageError(f"{option} {text}: {exc}") from None
