"""The emulated rig of maglev.hil.rig: sensor, ADC/DAC conversions, sample-and-hold, lockstep, determinism."""
import math
import statistics

import pytest

from maglev.hil.card import AI_RANGES, AO_RANGES, ai_code, ai_volts, ao_code, ao_volts
from maglev.hil.params import SensorParams
from maglev.hil.rig import MaglevRig
from maglev.hil.truth import Truth

H_REF = 0.015
U0 = H_REF * math.sqrt(9.81 / 1.34557e-3)


def pd_loop(rig, periods, reads_per_period=1, other_channels=()):
    """A PD levitation loop through codes only, as a controller would see the rig. Returns the codes."""
    codes = []
    h_prev = None
    for _ in range(periods):
        for ch in other_channels:
            rig.read_ai_code(ch, 1)
        for _ in range(reads_per_period):
            code = rig.read_ai_code(0, 1)
        codes.append(code)
        volts = ai_volts(code, 1)
        h = (volts + 2.6) / 200.0
        v = 0.0 if h_prev is None else (h - h_prev) / rig.dt
        h_prev = h
        # Linearised eq (40) at 15 mm: h'' = 2g/h0*dh - 2g/u0*du; these gains put the poles near 40 rad/s.
        u = U0 + 190.0 * (h - H_REF) + 3.7 * v
        rig.write_ao_code(0, ao_code(u, 0), 0)
    return codes


# --------------------------------------------------------------------------------------- the card

@pytest.mark.parametrize("r", range(5))
def test_ai_round_trip_within_half_lsb(r):
    lo, hi = AI_RANGES[r]
    lsb = (hi - lo) / 4095
    n = 2000
    for i in range(n + 1):
        v = lo + (hi - lo) * i / n
        code = ai_code(v, r)
        assert 0 <= code <= 4095
        assert abs(ai_volts(code, r) - v) <= 0.5 * lsb * (1 + 1e-9)
    for code in (0, 1, 2047, 2048, 4094, 4095):
        assert ai_code(ai_volts(code, r), r) == code


def test_ai_saturates_at_the_range_ends():
    assert ai_code(5.0, 1) == 4095 and ai_code(7.3, 1) == 4095 and ai_code(1e9, 1) == 4095
    assert ai_code(-5.0, 1) == 0 and ai_code(-7.3, 1) == 0 and ai_code(float("nan"), 1) == 0
    assert ai_code(float("inf"), 1) == 4095 and ai_code(float("-inf"), 1) == 0
    assert ai_code(2.6, 4) == 4095 and ai_code(-2.6, 4) == 0
    lsb = 10.0 / 4095
    assert ai_code(-5.0 + 0.49 * lsb, 1) == 0 and ai_code(-5.0 + 0.51 * lsb, 1) == 1
    assert ai_code(5.0 - 0.49 * lsb, 1) == 4095 and ai_code(5.0 - 0.51 * lsb, 1) == 4094


@pytest.mark.parametrize("r", range(2))
def test_ao_code_volts_like_the_card(r):
    lo, hi = AO_RANGES[r]
    assert ao_volts(0, r) == lo and ao_volts(4095, r) == hi
    for code in range(0, 4096, 37):
        assert ao_code(ao_volts(code, r), r) == code
    assert ao_code(-1.0, r) == 0 and ao_code(hi + 1.0, r) == 4095
    assert abs(ao_volts(ao_code(1.2345, r), r) - 1.2345) <= 0.5 * (hi - lo) / 4095


@pytest.mark.parametrize("call, what", [
    (lambda: ai_code(0.0, 5), "AI range"), (lambda: ai_code(0.0, -1), "AI range"),
    (lambda: ai_volts(4096, 1), "AI code"), (lambda: ao_volts(12, 2), "AO range"),
    (lambda: ao_volts(-1, 0), "AO code"), (lambda: ao_volts(1.5, 0), "AO code"),
])
def test_conversion_errors_name_the_thing(call, what):
    with pytest.raises(ValueError, match=what):
        call()


def test_rig_adc_matches_the_reference_conversion_on_every_range():
    rig = MaglevRig(case=0, seed=3, sensor=SensorParams(noise_v=0.5))  # wide noise: codes all over
    for _ in range(300):
        for r in range(5):
            assert rig.read_ai_code(0, r) == ai_code(rig.sensor_volts, r)
        rig.step(0.0)


def test_rig_sensor_reads_the_stand_like_the_card():
    rig = MaglevRig(case=0, sensor=SensorParams(noise_v=0.0))
    assert rig.sensor_volts == pytest.approx(2.6, abs=1e-12)  # -2.6 V + 200 V/m * 26 mm
    code = rig.read_ai_code(0, 1)
    assert abs(ai_volts(code, 1) - 2.6) <= 0.5 * 10.0 / 4095
    assert abs((ai_volts(code, 1) + 2.6) / 200.0 - 0.026) <= 0.5 * 10.0 / 4095 / 200.0  # 6.1 um
    assert rig.read_ai_code(0, 4) == 4095  # +-0.625 V range: out of range high


def test_sensor_clips_in_the_adc_not_before():
    # -6.8 V: out of range low on +-5 V, a normal reading on +-10 V.
    rig = MaglevRig(case=0, sensor=SensorParams(noise_v=0.0, offset_v=-12.0))
    assert rig.sensor_volts == pytest.approx(-6.8)
    assert rig.read_ai_code(0, 1) == 0
    assert rig.read_ai_code(0, 0) == ai_code(-6.8, 0) == 655


def test_ai_bits_sets_maxdata():
    rig = MaglevRig(case=0, sensor=SensorParams(noise_v=0.0, ai_bits=16))
    assert rig.ai_maxdata == 65535
    assert rig.read_ai_code(0, 1) == math.floor((2.6 + 5.0) / 10.0 * 65535 + 0.5)
    assert rig.read_ai_code(0, 4) == 65535


def test_rig_read_and_write_refuse_bad_arguments():
    rig = MaglevRig(case=0)
    for bad in (5, -1, 1.0, None):
        with pytest.raises(ValueError, match="AI range"):
            rig.read_ai_code(0, bad)
    for bad in (16, -1, 0.5):
        with pytest.raises(ValueError, match="AI channel"):
            rig.read_ai_code(bad, 1)
    for bad in (2, -1, "0"):
        with pytest.raises(ValueError, match="AO range"):
            rig.write_ao_code(0, 0, bad)
    for bad in (4096, -1, 12.0, True):
        with pytest.raises(ValueError, match="AO code"):
            rig.write_ao_code(0, bad, 0)
    with pytest.raises(ValueError, match="AO channel"):
        rig.write_ao_code(2, 0, 0)
    assert rig.t == 0.0  # nothing advanced


# ------------------------------------------------------------------------------------ the sensor

def test_noise_statistics_match_the_configured_sigma():
    sigma = 2e-3
    rig = MaglevRig(case=0, seed=11, sensor=SensorParams(noise_v=sigma))
    n = 20000
    xs = []
    for _ in range(n):
        xs.append(rig.sensor_volts - 2.6)
        rig.step(0.0)  # ball stays on the stand, so all variation is noise
    mean = statistics.fmean(xs)
    std = statistics.pstdev(xs)
    assert abs(mean) < 4 * sigma / math.sqrt(n)
    assert abs(std / sigma - 1.0) < 0.03
    # Successive samples are independent (lag-1 correlation ~ 0).
    r1 = sum(a * b for a, b in zip(xs, xs[1:])) / (n * std * std)
    assert abs(r1) < 0.05


def test_other_channels_read_zero_volts_plus_noise():
    rig = MaglevRig(case=0, seed=5, sensor=SensorParams(noise_v=2e-3))
    codes = []
    for _ in range(500):
        c = rig.read_ai_code(7, 1)
        assert rig.read_ai_code(7, 1) == c  # held within the period
        codes.append(c)
        rig.step(0.0)
    # 0 V on +-5 V is code 2047.5: the noise (0.8 LSB) spreads reads over a few codes around it.
    assert set(codes) <= {2045, 2046, 2047, 2048, 2049, 2050} and len(set(codes)) >= 2
    assert abs(statistics.fmean(ai_volts(c, 1) for c in codes)) < 0.5e-3


def test_held_sample_does_not_change_within_a_period():
    rig = MaglevRig(case=0, seed=2, sensor=SensorParams(noise_v=0.05))
    seen = set()
    for _ in range(50):
        first = rig.read_ai_code(0, 1)
        v = rig.sensor_volts
        t = rig.t
        for _ in range(10):
            assert rig.read_ai_code(0, 1) == first
            assert rig.sensor_volts == v and rig.t == t
        seen.add(first)
        rig.step(0.0)
    assert len(seen) > 10  # with 50 mV noise each period really gives a new sample


def test_number_of_reads_never_changes_the_noise_sequence():
    a = MaglevRig(case=1, seed=9)
    b = MaglevRig(case=1, seed=9)
    ca = pd_loop(a, 1500)
    cb = pd_loop(b, 1500, reads_per_period=4, other_channels=(1, 5, 15))
    assert ca == cb
    assert a.truth == b.truth


# ------------------------------------------------------------------------------- lockstep, truth

def test_rig_dac_matches_the_reference_conversion():
    rig = MaglevRig(case=0)
    for r in range(2):
        for code in range(0, 4096, 13):
            rig.write_ao_code(1, code, r)  # not the coil channel: no period advanced
            assert rig.ao_out_volts[1] == ao_volts(code, r)
    assert rig.t == 0.0


def test_lockstep_one_write_one_period():
    rig = MaglevRig(case=0, dt=2e-3)
    assert rig.t == 0.0 and rig.truth.t == 0.0
    rig.write_ao_code(0, 1000, 0)
    assert rig.t == 2e-3 and rig.truth.u_applied == pytest.approx(1000 * 5.0 / 4095)
    rig.write_ao_code(1, 4095, 0)  # not the coil: recorded, no period advanced
    assert rig.t == 2e-3 and rig.ao_out_volts[1] == 5.0 and rig.truth.u_applied == pytest.approx(1000 * 5.0 / 4095)
    for _ in range(999):
        rig.step(0.0)
    assert rig.t == 2.0  # t = k*dt, no accumulated rounding


def test_coil_on_another_channel():
    rig = MaglevRig(case=0, ao_channel=1, ai_channel=3, sensor=SensorParams(noise_v=0.0))
    rig.write_ao_code(0, 4095, 0)
    assert rig.t == 0.0
    rig.write_ao_code(1, 819, 1)  # 2 V: below lift-off, the ball stays on the stand
    assert rig.t == 1e-3 and rig.truth.u_applied == pytest.approx(819 * 10.0 / 4095)
    assert rig.read_ai_code(3, 1) == ai_code(2.6, 1)
    assert rig.read_ai_code(0, 1) == ai_code(0.0, 1)


def test_truth_fields():
    rig = MaglevRig(case=1)
    tr = rig.truth
    assert isinstance(tr, Truth)
    assert tr._fields == ("t", "h", "h_dot", "delta_true", "u_applied", "d")
    assert all(isinstance(x, float) for x in tr)
    assert (tr.t, tr.h, tr.h_dot, tr.u_applied, tr.d) == (0.0, 0.026, 0.0, 0.0, 0.0)


def test_closed_loop_levitates_through_codes_only():
    rig = MaglevRig(case=1, seed=0)
    pd_loop(rig, 1000)
    tr = rig.truth
    assert abs(tr.h - H_REF) < 0.5e-3 and abs(tr.h_dot) < 0.05
    assert 0.0 < tr.u_applied < 4.5


# ---------------------------------------------------------------------------------- determinism

def test_same_seed_same_codes_and_truth_different_seed_differs():
    a, b, c = MaglevRig(case=2, seed=4), MaglevRig(case=2, seed=4), MaglevRig(case=2, seed=5)
    ca = pd_loop(a, 800)
    cb = pd_loop(b, 800)
    cc = pd_loop(c, 800)
    assert ca == cb and a.truth == b.truth and a.sensor_volts == b.sensor_volts
    assert ca != cc and a.truth != c.truth


def test_reset_replays_and_reseeds():
    rig = MaglevRig(case=1, seed=4)
    first = pd_loop(rig, 300)
    t1 = rig.truth
    rig.reset()
    assert rig.t == 0.0 and rig.truth == Truth(0.0, 0.026, 0.0, rig.truth.delta_true, 0.0, 0.0)
    assert pd_loop(rig, 300) == first and rig.truth == t1
    rig.reset(seed=5)
    assert rig.seed == 5
    assert pd_loop(rig, 300) == pd_loop(MaglevRig(case=1, seed=5), 300)
    with pytest.raises(ValueError, match="seed"):
        rig.reset(seed=-3)


def test_noise_refill_boundary_is_seamless():
    # Blocks of 4096 draws: the sequence across the refill equals one long draw of the same stream.
    import numpy as np
    rig = MaglevRig(case=0, seed=8, sensor=SensorParams(noise_v=1.0, offset_v=0.0, gain_v_per_m=1.0))
    got = [rig.sensor_volts - 0.026]
    for _ in range(5000):
        rig.step(0.0)
        got.append(rig.sensor_volts - 0.026)
    want = np.random.Generator(np.random.PCG64(8)).standard_normal(5001)
    assert max(abs(g - w) for g, w in zip(got, want)) < 1e-12
