"""The emulator's time: the realtime plant's pace, and the watchdog, both on the wall clock.

Realtime: the plant's time is the wall clock's since the last reset, on the rig's fixed integration
step. Whenever the emulator looks (a conversion, a command, the watchdog, an idle wake-up), the plant
is first integrated through every step that has come due, so plant time is never lost however late
the emulator's process was scheduled.
"""
from __future__ import annotations


class Pacer:
    """Plant steps owed at a wall time: step k is due at origin + k*step_s."""

    def __init__(self, step_s: float):
        if not step_s > 0.0:
            raise ValueError(f"plant step must be > 0 s, got {step_s!r}")
        self.step_s = step_s
        self.origin = 0.0

    def reset(self, now: float) -> None:
        self.origin = now

    def due(self, now: float) -> int:
        """How many steps should have been taken by wall time `now`."""
        # The nanosecond slack keeps a step due at exactly its instant despite the division's rounding.
        x = (now - self.origin) / self.step_s + 1e-6
        return int(x) if x > 0.0 else 0

    def wall(self, k: int) -> float:
        return self.origin + k * self.step_s


class Watchdog:
    """Armed by the first valid coil command, fed by every later one; expires `timeout_s` of wall time
    after the last. Only the coil channel feeds it: commands elsewhere keep nothing alive."""

    def __init__(self, timeout_s: float):
        if not timeout_s > 0.0:
            raise ValueError(f"watchdog time must be > 0 s, got {timeout_s!r}")
        self.timeout_s = timeout_s
        self.last = None      # wall time of the last valid coil command; None = disarmed

    @property
    def armed(self) -> bool:
        return self.last is not None

    def feed(self, now: float) -> None:
        self.last = now

    def disarm(self) -> None:
        self.last = None

    def deadline(self):
        return None if self.last is None else self.last + self.timeout_s

    def expired(self, now: float) -> bool:
        return self.last is not None and now - self.last > self.timeout_s

    def silent(self, now: float):
        """Wall seconds since the last valid coil command (None when disarmed)."""
        return None if self.last is None else now - self.last
