"""Jitter injection (maglev.hil.jitter.JitteredRig): reproducible, zero spread == plain lockstep bit for bit,
delays inside the period, the previous voltage held until the actuation instant, and the sweep's
doubling-spread arithmetic."""
import numpy as np
import pytest

from maglev import drivers
from maglev.firmware.differentiator import FilteredDifference
from maglev.firmware.params import make_maglev_controller
from maglev.firmware.period import NCOL, ControlPeriod, LogRing
from maglev.firmware.reference import Reference
from maglev.hil.jitter import JitteredRig
from maglev.hil.plant import MaglevPlant
from maglev.hil.rig import MaglevRig
from maglev.realtime.jitter import doubling_spread, parse_spreads
from maglev.config.rigfile import load_rig

DT = 1e-3
N = 3000   # 3 s: lift-off and tracking, enough to show any difference


def closed_loop(law="proposed", n=N, **daq_kwargs):
    """The experiment's ControlPeriod in lockstep on sim://; returns the log (n, NCOL) and the sample instants."""
    rig = load_rig(None)
    log = LogRing(n)
    ts = np.empty(n)
    with drivers.open_daq("sim://maglev", case=1, seed=3, dt=DT, **daq_kwargs) as daq:
        p = ControlPeriod(daq, make_maglev_controller(law, DT), Reference(1), FilteredDifference(DT, 40.0),
                          rig.calibration, 0, 0, log=log)
        emu = daq.emulator
        for k in range(n):
            ts[k] = emu.t
            p.step(k * DT)
    return np.frombuffer(log.data, dtype=np.float64).reshape(n, NCOL).copy(), ts, type(emu)


def test_zero_spread_is_plain_lockstep_bit_for_bit():
    plain, ts0, cls0 = closed_loop()
    jit, ts1, cls1 = closed_loop(jitter_sample_us=0.0, jitter_delay_us=0.0, jitter_dist="gaussian", jitter_seed=9)
    assert cls0 is MaglevRig and cls1 is JitteredRig
    assert plain.tobytes() == jit.tobytes()
    assert ts0.tobytes() == ts1.tobytes()


@pytest.mark.parametrize("dist", ["uniform", "gaussian"])
def test_same_seed_same_log_other_seed_other_log(dist):
    kw = dict(jitter_sample_us=300.0, jitter_delay_us=300.0, jitter_dist=dist)
    a, ta, _ = closed_loop(n=1500, jitter_seed=1, **kw)
    b, tb, _ = closed_loop(n=1500, jitter_seed=1, **kw)
    c, tc, _ = closed_loop(n=1500, jitter_seed=2, **kw)
    assert a.tobytes() == b.tobytes() and ta.tobytes() == tb.tobytes()
    assert a.tobytes() != c.tobytes()
    plain, _, _ = closed_loop(n=1500)
    assert a.tobytes() != plain.tobytes()
    # Sample instants: delayed, never by more than the clip (0.999 dt), the first one not at all.
    k = np.arange(1500)
    delay = ta - k * DT
    assert delay[0] == 0.0 and delay.min() >= -1e-15 and delay.max() <= 0.999 * DT + 1e-12
    if dist == "uniform":
        assert 250e-6 < delay.max() <= 300e-6 + 1e-12 and abs(delay[1:].mean() - 150e-6) < 15e-6
    else:
        assert delay.max() > 600e-6          # a half-normal of scale 300 us has a tail past 2 sigma


class Given:
    """Delays in seconds handed out in order, in place of a JitteredRig's seeded delay stream, so that
    every sample and actuation instant below is known beforehand."""

    def __init__(self, *seconds):
        self.values = list(seconds)

    def next(self):
        return self.values.pop(0)


def given_rig(sample_delays, actuation_delays):
    rig = JitteredRig(case=1, seed=0, dt=DT, sample_us=1.0, delay_us=1.0)
    rig._sample_delay = Given(*sample_delays)
    rig._act_delay = Given(*actuation_delays)
    return rig


def check_against_hand_integration(rig, volts, expected):
    """expected[k] = (a_k, s_k+1, pieces): the actuation instant and the next sample instant worked out
    by hand from the module docstring's rules, and the (volts, from, to) pieces the plant must be
    integrated over between s_k and s_k+1. The plant state must be bit for bit that integration."""
    ref = MaglevPlant(rig.plant_params, case=1)
    for u, (a, s1, pieces) in zip(volts, expected):
        rig.step(u)
        for v, t0, t1 in pieces:
            ref.step(v, t1 - t0, t0)
        assert (rig.last_actuation, rig.t) == (a, s1)
        assert (rig.plant.h, rig.plant.h_dot) == (ref.h, ref.h_dot)


def test_previous_voltage_is_held_until_the_actuation_instant():
    """a_k = t_k + max(tau_k, delta_k): the older voltage holds the coil until then."""
    u = [4.2, 3.9, 4.4, 3.6]
    rig = given_rig([0.3e-3, 0.1e-3, 0.6e-3, 0.2e-3], [0.2e-3, 0.5e-3, 0.05e-3, 0.9e-3])
    s1, s2, s3, s4 = 1 * DT + 0.3e-3, 2 * DT + 0.1e-3, 3 * DT + 0.6e-3, 4 * DT + 0.2e-3
    a0 = 0 * DT + 0.2e-3            # tau 0.2 ms after t_0 (the first sample is not delayed)
    a1 = 1 * DT + 0.5e-3            # tau 0.5 > delta 0.3
    a2 = s2                         # tau 0.05 < delta 0.1: not before the sample it answers
    a3 = 3 * DT + 0.9e-3            # tau 0.9 > delta 0.6
    check_against_hand_integration(rig, u, [
        (a0, s1, [(0.0, 0.0, a0), (u[0], a0, s1)]),
        (a1, s2, [(u[0], s1, a1), (u[1], a1, s2)]),
        (a2, s3, [(u[2], s2, s3)]),
        (a3, s4, [(u[2], s3, a3), (u[3], a3, s4)]),
    ])
    assert rig.plant.h < 0.026   # the ball lifted: the voltages, and so the instants, mattered


def test_actuation_delays_beyond_a_period_act_in_order():
    """Latencies of several periods: first in, first out, and a later write that reaches the coil at
    the same instant as earlier ones supersedes them."""
    u = [4.2, 3.9, 4.4, 3.6, 4.0]
    rig = given_rig([0.0] * 5, [2.5e-3, 0.2e-3, 0.3e-3, 0.1e-3, 0.1e-3])
    a0 = 0 * DT + 2.5e-3            # 2.5 periods late
    # a_1 = 1.2 ms and a_2 = 2.3 ms would overtake a_0: they wait for it (FIFO), all three at 2.5 ms,
    # where u_2, the last written, is the one left on the coil.
    a3, a4 = 3 * DT + 0.1e-3, 4 * DT + 0.1e-3
    check_against_hand_integration(rig, u, [
        (a0, 1 * DT, [(0.0, 0.0, 1 * DT)]),
        (a0, 2 * DT, [(0.0, 1 * DT, 2 * DT)]),
        (a0, 3 * DT, [(0.0, 2 * DT, a0), (u[2], a0, 3 * DT)]),
        (a3, 4 * DT, [(u[2], 3 * DT, a3), (u[3], a3, 4 * DT)]),
        (a4, 5 * DT, [(u[3], 4 * DT, a4), (u[4], a4, 5 * DT)]),
    ])
    assert rig.plant.h < 0.026


def test_bad_jitter_options_are_refused():
    with pytest.raises(ValueError, match="sample_us"):
        JitteredRig(sample_us=-1.0)
    with pytest.raises(ValueError, match="dist"):
        JitteredRig(dist="cauchy")
    with pytest.raises(drivers.DaqValueError, match="jitter_seed"):
        drivers.open_daq("sim://maglev?jitter_seed=-3")


def test_doubling_spread_interpolates_and_says_never():
    assert doubling_spread([0, 100, 200, 400], [1.0, 1.5, 2.5, 9.0]) == pytest.approx(150.0)
    assert doubling_spread([0, 100, 200], [1.0, 1.2, 1.9]) is None
    assert doubling_spread([0, 50], [1.0, 2.0]) == 50
    assert parse_spreads("400,50") == [0.0, 50.0, 400.0]
