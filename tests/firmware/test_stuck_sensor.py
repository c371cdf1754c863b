"""The firmware's own stuck-sensor check (maglev.firmware.period.ControlPeriod): a reading frozen while the
coil works ends the run at 0 V with a named error; a live, noisy sensor never trips it."""
from __future__ import annotations

import pytest

from maglev import drivers
from maglev.firmware.differentiator import make_estimator
from maglev.firmware.params import make_maglev_controller
from maglev.firmware.period import STUCK_S, ControlPeriod, SafetyTrip, SensorStuck, stuck_periods
from maglev.firmware.reference import Reference
from maglev.config.rigfile import load_rig

DT = 1e-3


class FrozenAfter:
    """sim:// whose sensor reading freezes at period k_freeze (the AI line stuck, the plant alive)."""

    def __init__(self, daq, k_freeze):
        self.daq, self.k, self.k_freeze, self.held = daq, 0, k_freeze, None
        self.writes = []

    def read_ai(self, ch):
        v = self.daq.read_ai(ch)
        self.k += 1
        if self.k >= self.k_freeze:
            self.held = v if self.held is None else self.held
            return self.held
        return v

    def write_ao(self, ch, volts):
        self.writes.append(volts)
        self.daq.write_ao(ch, volts)

    def truth(self):
        return self.daq.truth()


def _period(daq, rig, n_stuck):
    return ControlPeriod(daq, make_maglev_controller("proposed", DT), Reference(1), make_estimator("svf:30", DT),
                         rig.calibration, 0, 0, truth=False, h_window=(rig.safety.h_min_m, rig.safety.h_max_m),
                         stuck_periods=n_stuck)


def test_a_frozen_reading_trips_within_the_window_with_the_coil_at_zero():
    rig = load_rig(None)
    n = stuck_periods(DT)
    assert n == round(STUCK_S / DT) == 250
    with drivers.open_daq("sim://maglev?case=1&seed=0") as sim:
        daq = FrozenAfter(sim, k_freeze=2000)
        period = _period(daq, rig, n)
        with pytest.raises(SensorStuck, match=r"unchanged for \d+ periods while the coil command moved") as exc:
            for k in range(10_000):
                period.step(k * DT)
        assert isinstance(exc.value, SafetyTrip)
        tripped_at = k
        assert 2000 + n - 1 <= tripped_at < 2000 + 4 * n        # once u has moved 0.1 V over the window
        assert daq.writes[-1] == 0.0


def test_a_live_noisy_sensor_never_trips_it_over_a_60_s_run():
    rig = load_rig(None)
    with drivers.open_daq("sim://maglev?case=1&seed=3") as sim:
        period = _period(sim, rig, stuck_periods(DT))
        for k in range(60_000):
            period.step(k * DT)
        assert period._same < 20            # the longest run of identical readings stays short


def test_an_identical_reading_with_a_quiet_coil_is_not_a_stuck_sensor():
    class Still:
        k = 0

        def read_ai(self, ch):
            self.k += 1
            return 0.4 if self.k > 3 else 0.3 + 0.01 * self.k   # settles, then stays put

        def write_ao(self, ch, v):
            pass

    class ConstantController:
        u_d = delta_hat = delta_star = s = 0.0

        def step(self, *a):
            return 1.5

    rig = load_rig(None)
    period = ControlPeriod(Still(), ConstantController(), Reference(1), make_estimator("svf:30", DT),
                           rig.calibration, 0, 0, truth=False, stuck_periods=10)
    for k in range(1000):
        period.step(k * DT)          # calm reading, calm coil: nothing to say the loop is open
