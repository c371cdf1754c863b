"""Seeded fault injection of the emulator: what it does to the frames it sends, and the sensor freeze.

    drop=P, corrupt=P   probability per frame the emulator sends (0..1)
    delay_ms=D          every frame is sent D ms later
    freeze=T            from plant time T (s) on, the sensor codes stop changing

Faults draw from their own random stream (seeded beside the rig's), so switching one on never shifts
the rig's sensor noise.
"""
from __future__ import annotations

import math

import numpy as np


def parse_fault_spec(spec: str | None) -> dict:
    """`drop=0.1,delay_ms=2,corrupt=0.01,freeze=5.0` -> dict; ValueError naming the bad item."""
    faults = {"drop": 0.0, "delay_ms": 0.0, "corrupt": 0.0, "freeze": None}
    if not spec:
        return faults
    for item in spec.split(","):
        key, sep, value = item.strip().partition("=")
        if key not in faults or not sep:
            raise ValueError(f"--fault {item!r}: expected key=value with key one of {', '.join(faults)}")
        try:
            x = float(value)
        except ValueError as exc:
            raise ValueError(f"--fault {key}: {value!r} is not a number") from exc
        prob = key in ("drop", "corrupt")
        if not math.isfinite(x) or x < 0.0 or (prob and x > 1.0):
            raise ValueError(f"--fault {key}={value}: must be {'in 0..1' if prob else 'finite and >= 0'}")
        faults[key] = x
    return faults


class Faults:
    """Seeded fault injection on the frames the emulator sends (own stream: the rig's is untouched)."""

    def __init__(self, spec: dict | None = None, seed: int = 0):
        spec = spec or parse_fault_spec(None)
        self.drop = spec["drop"]
        self.corrupt = spec["corrupt"]
        self.delay_s = spec["delay_ms"] * 1e-3
        self.freeze = spec["freeze"]
        self.active = self.drop > 0.0 or self.corrupt > 0.0
        self._rng = np.random.Generator(np.random.PCG64([seed, 0xFA0175]))
        self.counts = {"dropped": 0, "corrupted": 0}

    def apply(self, unit, corrupt_fn):
        """A unit to send -> None (dropped), corrupt_fn(unit, rng) or the unit itself."""
        rng = self._rng
        if self.drop and rng.random() < self.drop:
            self.counts["dropped"] += 1
            return None
        if self.corrupt and rng.random() < self.corrupt:
            self.counts["corrupted"] += 1
            return corrupt_fn(unit, rng)
        return unit


def corrupt_bytes(frame: bytes, rng) -> bytes:
    """Flip bits of one byte of a serial frame (never its delimiter, so the damage stays local)."""
    b = bytearray(frame)
    i = int(rng.integers(0, len(b) - 1))
    b[i] ^= int(rng.integers(1, 256))
    return bytes(b)


def corrupt_line(line: bytes, rng) -> bytes:
    """Damage an slcan line the way a CAN controller's CRC would catch it: a non-hex character."""
    b = bytearray(line)
    b[int(rng.integers(1, len(b) - 1))] = ord("G")
    return bytes(b)
