"""A fake clock (advances on sleep, on each read by ``tick``, and on simulated compute time) and a
body whose compute time per slot is scripted. No real sleeping."""


class FakeClock:
    def __init__(self, start=100.0, tick=1e-7, wake_late=0.0):
        self.now = start
        self.tick = tick            # each clock read costs this much time
        self.wake_late = wake_late  # each sleep overshoots by this much (wake-up latency)
        self.sleeps = 0

    def clock(self):
        self.now += self.tick
        return self.now

    def sleep(self, s):
        self.sleeps += 1
        if s > 0.0:
            self.now += s + self.wake_late

    def advance(self, s):
        self.now += s


class ScriptedBody:
    """step(t) records t and its start time, then 'computes' for compute(k) seconds; an optional
    read/write pair costs io seconds each, so the executive can time them."""

    def __init__(self, fake, compute, n, io=None):
        from array import array
        self.fake = fake
        self.compute = compute       # array of seconds per call index
        self.ts = array("d", [0.0]) * n
        self.starts = array("d", [0.0]) * n
        self.calls = 0
        if io is not None:
            self.io_s = io
            self.read = self._read
            self.write = self._write

    def _read(self, ch):
        self.fake.advance(self.io_s)
        return 0.0

    def _write(self, ch, v):
        self.fake.advance(self.io_s)

    def step(self, t):
        i = self.calls
        self.starts[i] = self.fake.now
        self.ts[i] = t
        if hasattr(self, "read"):
            self.read(0)
        self.fake.advance(self.compute[i])
        if hasattr(self, "write"):
            self.write(0, 0.0)
        self.calls = i + 1
