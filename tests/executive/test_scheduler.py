"""The executive's scheduling logic on a fake clock: absolute deadlines, wait strategies, overrun
policies, miss counting, I/O timing, slack work. No real sleeping."""
from array import array

import numpy as np
import pytest
from fakes import FakeClock, ScriptedBody

from maglev.firmware.executive import Executive

P = 1e-3


def compute_times(n, lo, hi, seed=1):
    rng = np.random.Generator(np.random.PCG64(seed))
    return array("d", rng.uniform(lo, hi, n).tolist())


def make(n, compute, wait="sleep", overrun="skip", tick=1e-7, wake_late=0.0, io=None, **kw):
    fake = FakeClock(tick=tick, wake_late=wake_late)
    body = ScriptedBody(fake, compute, n + 8, io=io)
    exe = Executive(body, P, clock=fake.clock, sleep=fake.sleep, wait=wait, overrun=overrun, disable_gc=False, **kw)
    return fake, body, exe


@pytest.mark.parametrize("wait", ["sleep", "spin"])
def test_deadlines_are_absolute_no_drift_over_10000_periods(wait):
    n = 10_000
    # Varying compute time and a 30 us wake-up latency on every sleep: a relative sleep(period) loop
    # would drift by their sum (several seconds); the grid must not move at all.
    tick = 1e-7 if wait == "sleep" else 1e-6     # spin reads the clock ~170 times a slot: keep it quick
    fake, body, exe = make(n, compute_times(n, 50e-6, 800e-6), wait=wait, wake_late=30e-6, tick=tick)
    exe.start()
    t0 = exe.t0
    exe.run_slots(n)
    starts = np.frombuffer(body.starts, dtype=np.float64)[:n]
    err = starts - (t0 + np.arange(n) * P)
    # sleep: late by the wake-up latency plus clock ticks; spin: only by clock ticks.
    bound = 31e-6 if wait == "sleep" else 2e-6
    assert err.min() >= 0.0
    assert err.max() < bound
    assert abs(err[-1] - err[0]) < bound          # no drift between slot 0 and slot 9999
    np.testing.assert_array_equal(np.frombuffer(body.ts, dtype=np.float64)[:n], np.arange(n) * P)
    st = exe.stats
    assert st.periods == n and st.misses == 0 and st.skipped == 0
    assert st.period_error.max < bound and st.period_error.n == n


def test_spin_wakes_before_the_deadline_by_the_margin_and_is_on_time():
    n = 100
    # Wake-up latency 150 us < margin 200 us: spin absorbs it, sleep does not.
    fake, body, exe = make(n, compute_times(n, 10e-6, 20e-6), wait="spin", wake_late=150e-6, margin=200e-6)
    exe.run(n)
    assert exe.stats.period_error.max < 1e-6
    fake, body, exe = make(n, compute_times(n, 10e-6, 20e-6), wait="sleep", wake_late=150e-6)
    exe.run(n)
    assert 150e-6 <= exe.stats.period_error.min < 151e-6


def overrun_script(n, at, factor):
    c = array("d", [100e-6]) * (n + 8)
    c[at] = factor * P
    return c


def run_with_overrun(n, overrun):
    """n slots, slot 10 computing for 3.5 periods: (executive, t0, slot of each call, call starts)."""
    fake, body, exe = make(n, overrun_script(n, 10, 3.5), overrun=overrun)
    exe.start()
    t0 = exe.t0
    exe.run_slots(n)
    ts = np.round(np.frombuffer(body.ts, dtype=np.float64)[:body.calls] / P).astype(int).tolist()
    return exe, t0, ts, np.frombuffer(body.starts, dtype=np.float64)


def test_skip_drops_the_missed_slots_and_keeps_the_grid():
    n = 30
    exe, t0, ts, starts = run_with_overrun(n, "skip")
    # Slot 10 runs 3.5 periods: slots 11 and 12 are dropped, slot 13 runs half a period late.
    assert ts[:12] == list(range(11)) + [13]
    assert ts[-1] == n - 1 and len(ts) == n - 2
    st = exe.stats
    assert st.skipped == 2
    assert st.misses == 3                          # slot 10 finished late + the two dropped ones
    assert starts[11] - (t0 + 13 * P) == pytest.approx(0.5 * P, abs=2e-6)
    assert starts[12] - (t0 + 14 * P) < 1e-6       # back on the grid at once


def test_catchup_runs_every_slot_back_to_back_then_returns_to_the_grid():
    n = 30
    exe, t0, ts, starts = run_with_overrun(n, "catchup")
    assert ts == list(range(n))                    # no slot dropped
    # Slots 11, 12, 13 start back to back right after slot 10 ends (3.5 periods after its deadline).
    for k in (11, 12, 13):
        assert starts[k] - (t0 + 10 * P) == pytest.approx(3.5 * P + (k - 11) * 100e-6, abs=2e-6)
    assert starts[14] - (t0 + 14 * P) < 1e-6        # in phase again
    st = exe.stats
    assert st.skipped == 0
    assert st.misses == 3                          # slots 10, 11 and 12 end after their own period
    assert st.period_error.max == pytest.approx(2.5 * P, abs=2e-6)   # slot 11's lateness


def test_a_late_start_inside_its_period_is_not_a_miss_but_a_late_finish_is():
    n = 20
    fake, body, exe = make(n, overrun_script(n, 5, 1.2), overrun="skip")
    exe.run(n)
    st = exe.stats
    assert st.misses == 1 and st.skipped == 0 and st.periods == n
    assert st.period_error.max == pytest.approx(0.2 * P, abs=2e-6)   # slot 6 starts 0.2 P late, still runs


def test_io_time_is_measured_apart_from_compute_time():
    n = 50
    fake, body, exe = make(n, array("d", [300e-6]) * (n + 8), io=40e-6, tick=0.0)
    exe.run(n)
    st = exe.stats
    assert st.io.mean() == pytest.approx(80e-6, abs=1e-9)       # a read and a write of 40 us each
    assert st.compute.mean() == pytest.approx(300e-6, abs=1e-9)
    assert st.io.n == st.compute.n == n


def test_slack_work_runs_only_when_time_remains_and_can_stop_the_loop():
    n = 100
    compute = array("d", [100e-6]) * (n + 8)
    compute[7] = 950e-6                               # leaves less than the guard before slot 8
    seen = []
    fake, body, exe = make(n, compute, slack=seen.append, slack_guard=100e-6)
    exe.run(n)
    assert 8 not in seen and seen == [k for k in range(1, n + 1) if k != 8]
    fake, body, exe = make(n, array("d", [100e-6]) * (n + 8))
    exe.slack = lambda k: exe.request_stop() if k == 42 else None
    exe.run(n)
    assert exe.stats.periods == 42


def test_duration_and_resumed_slots():
    fake, body, exe = make(300, array("d", [10e-6]) * 308)
    exe.run(duration=0.1)
    assert exe.stats.periods == 100
    exe.run_slots(50)                                   # continue the same grid
    assert exe.stats.periods == 150 and body.ts[149] == 149 * P


@pytest.mark.parametrize("kw, text", [({"wait": "busy"}, "wait"), ({"overrun": "drop"}, "overrun"),
                                      ({"margin": 2e-3}, "margin")])
def test_bad_configuration_is_refused(kw, text):
    fake = FakeClock()
    with pytest.raises(ValueError, match=text):
        Executive(ScriptedBody(fake, array("d", [0.0]), 1), P, clock=fake.clock, sleep=fake.sleep, **kw)
    with pytest.raises(ValueError, match="period"):
        Executive(ScriptedBody(fake, array("d", [0.0]), 1), 0.0)


def test_a_stall_past_the_end_counts_only_the_slots_that_were_left():
    n = 20
    fake, body, exe = make(n, overrun_script(n, 17, 6.5), overrun="skip")
    exe.run(n)
    st = exe.stats
    # Slot 17 ends 6.5 periods late: slots 18 and 19 are the only ones left to drop.
    assert st.periods == 18 and st.skipped == 2 and st.periods + st.skipped == n
    assert st.misses == 3 and exe.k == n


@pytest.mark.parametrize("wait", ["sleep", "spin"])
def test_prefetch_runs_its_lead_before_each_deadline_and_leaves_the_step_on_the_grid(wait):
    fake = FakeClock()
    P, n, lead = 1e-3, 500, 400e-6

    class Body(ScriptedBody):
        def __init__(self):
            super().__init__(fake, array("d", [20e-6]) * n, n)
            self.pre = array("d", [0.0]) * n
            self.pre_calls = 0

        def prefetch(self, t):
            self.pre[self.pre_calls] = fake.now
            self.pre_calls += 1

    body = Body()
    exe = Executive(body, P, clock=fake.clock, sleep=fake.sleep, wait=wait, disable_gc=False, prefetch_lead=lead)
    exe.run(n)
    assert body.pre_calls == body.calls == n
    deadlines = exe.t0 + P * np.arange(n)
    lead_seen = deadlines - np.frombuffer(body.pre, dtype=np.float64)
    assert np.all((lead_seen > lead - 5e-6) & (lead_seen <= lead))       # each one its lead ahead
    starts = np.frombuffer(body.starts, dtype=np.float64)
    assert np.all(starts >= deadlines) and np.max(starts - deadlines) < 5e-6   # the step still at its deadline
    assert exe.stats.misses == 0


def test_without_a_lead_prefetch_is_never_called():
    fake = FakeClock()

    class Body(ScriptedBody):
        def prefetch(self, t):
            raise AssertionError("prefetch without a lead")

    body = Body(fake, array("d", [20e-6]) * 10, 10)
    Executive(body, 1e-3, clock=fake.clock, sleep=fake.sleep, disable_gc=False).run(10)
    assert body.calls == 10
