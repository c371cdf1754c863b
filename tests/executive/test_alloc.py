"""No allocation in the timed period: the executive's loop with its statistics and I/O timing, and
the whole real-time period (executive + ControlPeriod + sim:// DAQ + log ring), on a fake clock."""
import gc
import tracemalloc
from array import array

import pytest
from fakes import FakeClock, ScriptedBody

from maglev import drivers
from maglev.firmware.differentiator import FilteredDifference
from maglev.firmware.executive import Executive
from maglev.firmware.params import make_maglev_controller
from maglev.firmware.period import ControlPeriod, LogRing
from maglev.firmware.reference import Reference
from maglev.config.rigfile import load_rig

P = 1e-3


def growth(exe, n):
    """(gc generation-0 count growth, traced memory growth in bytes) over n more slots, gc disabled,
    minus the same over 10 slots (the fixed cost of a run_slots call and of the measurement)."""
    fixed = _growth(exe, 10)
    per = _growth(exe, n)
    return per[0] - fixed[0], per[1] - fixed[1]


def _growth(exe, n):
    gc.collect()
    gc.disable()
    tracemalloc.start()
    try:
        c0 = gc.get_count()[0]
        m0 = tracemalloc.get_traced_memory()[0]
        exe.run_slots(n)
        c1 = gc.get_count()[0]
        m1 = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
        gc.enable()
    return c1 - c0, m1 - m0


@pytest.mark.parametrize("errors", [False, True], ids=["no-error-slots", "error-slots"])
@pytest.mark.parametrize("wait", ["sleep", "spin"])
def test_executive_loop_allocates_nothing(wait, errors):
    """With errors, each slot's period error is also stored (in shared memory, as the scope's tap maps it)."""
    fake = FakeClock(tick=2e-6)
    n = 3000
    body = ScriptedBody(fake, array("d", [100e-6]) * (n + 600), n + 600, io=5e-6)
    slots = memoryview(bytearray(8 * 1000)).cast("d") if errors else None
    exe = Executive(body, P, clock=fake.clock, sleep=fake.sleep, wait=wait, disable_gc=False,
                    slack=lambda k: None, errors=slots)
    exe.start()
    exe.run_slots(500)
    dc, dm = growth(exe, n)
    assert dc <= 0, f"{dc} container objects left behind by {n} slots"
    assert dm < 512, f"traced memory grew by {dm} bytes over {n} slots"
    assert exe.stats.periods == n + 510


def test_the_whole_realtime_period_allocates_nothing():
    rig = load_rig(None)
    fake = FakeClock(tick=2e-6)
    n = 3000
    log = LogRing(n + 510)
    with drivers.open_daq("sim://maglev", dt=P) as daq:
        period = ControlPeriod(daq, make_maglev_controller("proposed", P), Reference(1), FilteredDifference(P, 40.0),
                               rig.calibration, 0, 0, log=log, h_window=(rig.safety.h_min_m, rig.safety.h_max_m))
        exe = Executive(period, P, clock=fake.clock, sleep=fake.sleep, wait="spin", disable_gc=False)
        exe.start()
        exe.run_slots(500)
        dc, dm = growth(exe, n)
    assert dc <= 0, f"{dc} container objects left behind by {n} periods"
    assert dm < 1024, f"traced memory grew by {dm} bytes over {n} periods"
    assert log.written == n + 510 and exe.stats.misses == 0
