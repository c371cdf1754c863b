"""The executive's period-error slots (what the live scope shows): each slot's lateness is stored at
errors[k % len], late and skipped slots as they happened (that storing them allocates nothing: test_alloc.py)."""
from array import array

import numpy as np
import pytest
from fakes import FakeClock, ScriptedBody

from maglev.firmware.executive import Executive

P = 1e-3


def test_each_slot_stores_the_period_error_the_statistics_count():
    n, slots = 300, 64
    rng = np.random.Generator(np.random.PCG64(7))
    compute = rng.uniform(50e-6, 400e-6, n + 8)
    compute[100] = 2.5e-3          # an overrun: slot 101 is skipped, 102 starts half a period late
    fake = FakeClock(tick=0.0, wake_late=25e-6)
    body = ScriptedBody(fake, array("d", compute.tolist()), n + 8)
    errors = array("d", [-1.0]) * slots
    exe = Executive(body, P, clock=fake.clock, sleep=fake.sleep, disable_gc=False, errors=errors)
    exe.start()
    t0 = exe.t0
    exe.run_slots(n)
    ran = body.calls
    k = np.rint(np.frombuffer(body.ts, dtype=np.float64)[:ran] / P).astype(int)
    late = np.frombuffer(body.starts, dtype=np.float64)[:ran] - (t0 + k * P)
    assert exe.stats.skipped == 1 and ran == n - 1 and 101 not in k and late.max() > 0.5e-3
    # The newest value of each slot is the lateness of the last slot k that ran there.
    want = {}
    for kk, e in zip(k, late):
        want[kk % slots] = e
    got = {i: errors[i] for i in range(slots) if errors[i] != -1.0}
    assert got.keys() == want.keys()
    assert all(abs(got[i] - want[i]) < 1e-12 for i in want)
    assert abs(sum(late) - exe.stats.period_error.sum) < 1e-9


def test_errors_need_a_slot():
    with pytest.raises(ValueError, match="errors"):
        Executive(ScriptedBody(FakeClock(), array("d", [0.0]), 1), P, errors=array("d"))

