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
from maglev.hil.maglev import MaglevPlant, MaglevRig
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


def test_previous_voltage_is_held_until_the_actuation_instant():
    rig = JitteredRig(case=1, seed=0, dt=DT, sample_us=200.0, delay_us=600.0, jitter_seed=4)
    ref = MaglevPlant(rig.plant_params, case=1)
    u_prev = 0.0
    volts = [3.9, 4.2, 3.0, 3.6, 4.4, 2.0] * 50
    for k, u in enumerate(volts):
        s = rig.t
        d0 = s - k * DT
        rig.step(u)
        a = rig.last_actuation
        s1 = rig.t
        assert k * DT + d0 <= a < s1 and a - k * DT <= 0.999 * DT + 1e-12
        # The same two sub-intervals by hand: u_prev on [s_k, a_k], u on [a_k, s_k+1].
        if a > s:
            ref.step(u_prev, a - s, s)
        ref.step(u, s1 - a, a)
        assert (rig.plant.h, rig.plant.h_dot) == (ref.h, ref.h_dot)
        u_prev = u
    assert rig.plant.h < 0.026                  # the ball lifted: the check above was not all on the stand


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


def test_actuation_delays_beyond_a_period_act_in_order():
    """Latencies of several periods: every write acts once, in the order written, no earlier than its
    period, and the plant matches a hand integration through the queued actuation instants."""
    from collections import deque
    rig = JitteredRig(case=1, seed=0, dt=DT, sample_us=0.0, delay_us=5000.0, jitter_seed=9)
    ref = MaglevPlant(rig.plant_params, case=1)
    pending, u_now, acts = deque(), 0.0, []
    volts = [3.9, 4.2, 3.0, 3.6, 4.4, 2.0] * 80
    for k, u in enumerate(volts):
        s = rig.t
        rig.step(u)
        a = rig.last_actuation
        acts.append(a)
        assert a >= k * DT
        pending.append((a, u))
        s1 = rig.t
        while pending and pending[0][0] <= s1:
            at, v = pending.popleft()
            if at > s:
                ref.step(u_now, at - s, s)
                s = at
            u_now = v
        ref.step(u_now, s1 - s, s)
        assert (rig.plant.h, rig.plant.h_dot) == (ref.h, ref.h_dot)
    assert all(b >= a for a, b in zip(acts, acts[1:]))            # first in, first out
    lat = np.array(acts) - np.arange(len(acts)) * DT
    assert lat.max() > 2 * DT                                      # really several periods late
    assert lat.max() <= 5000e-6 + 1e-12       # a_k <= max over j <= k of (t_j + tau_j) <= t_k + 5 ms
