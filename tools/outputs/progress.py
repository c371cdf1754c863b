"""Progress bars of the slow commands (tqdm), on stderr and only on a terminal.

tqdm's ``disable=None`` turns a bar off when stderr is not a tty, so logs, pipes and the tests see
nothing of them; ``leave=False`` clears a finished bar, so the command's own lines stay as they were.
"""
from __future__ import annotations

import sys

from tqdm import tqdm

# No monitor thread: it wakes every 10 s and would take the GIL (and allocate) inside a real-time
# loop's process; the bars here are updated often enough not to need it.
tqdm.monitor_interval = 0


def bar(total, desc, unit="it"):
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=None, leave=False, dynamic_ncols=True)


class LoopBar:
    """A bar over a real-time loop's periods, advanced from the executive's slack (outside the timed
    part of the period) once every ``every`` periods. ``active`` is False off a terminal: then the
    loop is given no slack work at all, and runs as it would without a bar."""

    def __init__(self, total, desc, every=100):
        self.bar = bar(total, desc, "period")
        self.active = not self.bar.disable
        self.every = every
        self.shown = 0

    def maybe(self, k, session=None):
        if k - self.shown >= self.every:
            self.bar.update(k - self.shown)
            self.shown = k

    def done(self, session=None):
        self.bar.close()
