"""The step path creates no object: with gc disabled, 10,000 steps leave gc.get_count() unchanged and
tracemalloc shows no growth.

Memory is read after a first traced run of the same loop, and compared with an empty loop measured
the same way. What may remain is O(1): the last value of a state attribute is a float object where
the initial 0.0 literal was shared (32 bytes). One object per step would be 10,000 x 24 bytes, so the
bound below, 1 KiB, is four orders under any per-step allocation."""
import gc
import tracemalloc

import pytest

import golden
from maglev.firmware.differentiator import FilteredDifference, make_estimator
from maglev.firmware.params import make_arm_controller, make_maglev_controller
from maglev.firmware.period import ControlPeriod, LogRing
from maglev.firmware.reference import Reference

N = 10_000


def inputs():
    h, _ = golden.load()
    return [float(x) for x in h]   # plain floats, made before measuring


def _measure(loop):
    loop(200)                      # warm up: specialisation caches, first-call state
    gc.collect()
    gc.disable()
    try:
        tracemalloc.start()
        loop(N)    # tracing itself allocates once (its tables) in the first traced run
        before_mem = tracemalloc.get_traced_memory()[0]
        before = gc.get_count()
        loop(N)
        after = gc.get_count()
        after_mem = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
    finally:
        gc.enable()
    return before, after, after_mem - before_mem


def measure(loop):
    """gc counts before/after and memory growth of ``loop``, less what measuring itself costs (the tuple
    gc.get_count() returns is itself a tracked allocation), calibrated on an empty loop."""
    def empty(n):
        for _ in range(n):
            pass
    b0, a0, g0 = _measure(empty)
    before, after, grown = _measure(loop)
    overhead = tuple(x - y for x, y in zip(a0, b0))
    return before, tuple(x - o for x, o in zip(after, overhead)), grown - g0


@pytest.mark.parametrize("law", ["proposed", "nftsmc1", "nftsmc2"])
def test_maglev_step_allocates_nothing(law):
    hs = inputs()
    c = make_maglev_controller(law, 1e-3)
    d = FilteredDifference(1e-3)
    r = Reference(1)
    m = len(hs)

    def loop(n):
        for k in range(n):
            h = hs[k % m]
            c.step(h, d.step(h), r.eval(k * 1e-3), r.rd, r.rdd)

    before, after, grown = measure(loop)
    assert after == before, f"gc counts {before} -> {after}"
    assert grown < 1024, f"traced memory grew by {grown} bytes over {N} steps"


@pytest.mark.parametrize("spec", ["svf:40", "fo:5ms", "levant:100"])
def test_estimator_step_allocates_nothing(spec):
    hs = inputs()
    d = make_estimator(spec, 1e-3)
    m = len(hs)

    def loop(n):
        for k in range(n):
            d.step(hs[k % m])

    before, after, grown = measure(loop)
    assert after == before and grown < 1024


@pytest.mark.parametrize("law", ["proposed", "nftsmc1", "nftsmc2"])
def test_arm_step_allocates_nothing(law):
    c = make_arm_controller(law, 1e-3, n=3)
    m_hat = [[2.0, 0.1, 0.0], [0.1, 1.5, 0.2], [0.0, 0.2, 1.0]]
    b_n = [0.1, -0.2, 0.3]
    q, qd, qr, qrd, qrdd = [0.1, 0.2, 0.3], [0.0, 0.1, -0.1], [0.11, 0.19, 0.31], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]

    def loop(n):
        for _ in range(n):
            c.step(q, qd, qr, qrd, qrdd, m_hat, b_n)

    before, after, grown = measure(loop)
    assert after == before and grown < 1024


class _FakeDaq:
    """A DAQ stand-in that replays samples: isolates the period's own allocations from any backend's."""

    def __init__(self, volts):
        self.volts = volts
        self.k = 0
        self.last = 0.0

    def read_ai(self, ch):
        v = self.volts[self.k % len(self.volts)]
        self.k += 1
        return v

    def write_ao(self, ch, v):
        self.last = v

    def truth(self):
        return self


class _Cal:
    def metres(self, v):
        return (v + 2.6) / 200.0


def test_control_period_with_log_allocates_nothing():
    volts = [-2.6 + 200.0 * h for h in inputs()]
    daq = _FakeDaq(volts)
    daq.h = 0.015
    daq.delta_true = 0.0
    log = LogRing(1000)
    p = ControlPeriod(daq, make_maglev_controller("proposed", 1e-3), Reference(1), FilteredDifference(1e-3),
                      _Cal(), 0, 0, log=log, truth=True, h_window=(0.0015, 0.0275))

    def loop(n):
        for k in range(n):
            p.step(k * 1e-3)

    before, after, grown = measure(loop)
    assert after == before and grown < 1024
    # Warm-up, the first traced pass and the measured pass: the ring wrapped, as designed.
    assert log.written == 200 + 2 * N and log.lost == 200 + 2 * N - 1000
