"""Plant physics of maglev.hil.plant: eq (40), stops, saturation, coil lag, RK4, disturbances, params."""
import dataclasses
import math

import numpy as np
import pytest

from maglev.hil.disturbance import disturbance
from maglev.hil.params import PlantParams, SensorParams
from maglev.hil.plant import MaglevPlant
from maglev.hil.rig import MaglevRig

G = 9.81
GAMMA = 1.34557e-3
GAMMA_HAT = 1.36884e-3


def u_eq(h, gamma=GAMMA, g=G):
    return h * math.sqrt(g / gamma)  # g = Gamma*u^2/h^2 (eq 40 with h'' = 0, d = 0)


def run(plant, volts, periods, dt=1e-3, t0=0.0):
    t = t0
    for _ in range(periods):
        plant.step(volts, dt, t)
        t += dt
    return t


# ------------------------------------------------------------------------------------ free flight

def test_free_fall_at_zero_volts_accelerates_at_g():
    plant = MaglevPlant(PlantParams(h0=0.010), case=0)
    hs, vs = [plant.h], [plant.h_dot]
    for k in range(20):  # 20 ms: the ball falls ~2 mm, far from the stand
        plant.step(0.0, 1e-3, k * 1e-3)
        hs.append(plant.h)
        vs.append(plant.h_dot)
    t = 0.020
    assert hs[-1] == pytest.approx(0.010 + 0.5 * G * t * t, rel=0, abs=1e-12)
    assert vs[-1] == pytest.approx(G * t, rel=1e-12)
    # Second difference of position = h'' = g at every sample.
    for k in range(1, 20):
        acc = (hs[k + 1] - 2 * hs[k] + hs[k - 1]) / 1e-6
        assert acc == pytest.approx(G, rel=1e-6)


def test_equilibrium_voltage_holds_the_ball():
    h = 0.015
    u = u_eq(h)
    plant = MaglevPlant(PlantParams(h0=h), case=0)
    assert abs(plant.acceleration(0.0, h, 0.0, u)) < 1e-12
    assert plant.update(0.0, [h, 0.0], [u]) == pytest.approx([0.0, 0.0], abs=1e-12)
    plant.step(u, 1e-3, 0.0)
    assert abs(plant.h - h) < 1e-9
    assert abs(plant.h_dot) < 1e-9
    # Unstable (time constant sqrt(h/2g) ~ 28 ms): rounding alone must not move it visibly in 0.5 s.
    run(plant, u, 499, t0=1e-3)
    assert abs(plant.h - h) < 1e-6
    # ... while 1 % less voltage drops it by millimetres in the same time: the test can fail.
    other = MaglevPlant(PlantParams(h0=h), case=0)
    run(other, 0.99 * u, 500)
    assert other.h - h > 1e-3


def test_stand_holds_at_zero_volts_and_below_liftoff():
    rig = MaglevRig(case=0, seed=1)
    lift = u_eq(0.026)
    for volts in (0.0, 0.95 * lift):
        for _ in range(500):
            rig.step(volts)
            tr = rig.truth
            assert tr.h == 0.026 and tr.h_dot == 0.0
    # Just above lift-off voltage the ball leaves the stand upwards.
    rig.step(1.05 * lift)
    rig.step(1.05 * lift)
    assert rig.truth.h < 0.026 and rig.truth.h_dot < 0.0


def test_magnet_face_holds_at_full_voltage():
    p = PlantParams(h0=0.004)
    plant = MaglevPlant(p, case=0)
    t = 0.0
    hit = None
    for k in range(200):
        plant.step(4.5, 1e-3, t)
        t += 1e-3
        assert plant.h >= p.h_min
        if hit is None and plant.h == p.h_min:
            hit = k
    assert hit is not None and hit < 50
    assert plant.h == p.h_min and plant.h_dot == 0.0
    # Switching off releases it: it falls away from the face.
    plant.step(0.0, 1e-3, t)
    assert plant.h > p.h_min and plant.h_dot > 0.0


@pytest.mark.parametrize("h0, v0", [(0.003, -6.0), (0.004, -8.0), (0.0021, -4.2)])
def test_fast_approach_to_the_face_stops_there(h0, v0):
    # One RK4 stage point lands at h = 0 (or past it): the force there is the one at the face.
    p = PlantParams(h0=h0, v0=v0, substeps=1)
    plant = MaglevPlant(p, case=0)
    plant.step(4.5, 1e-3, 0.0)
    assert plant.h == p.h_min and plant.h_dot == 0.0


def test_stop_zeroes_velocity_into_it_on_impact():
    plant = MaglevPlant(PlantParams(h0=0.020, v0=0.5), case=0)
    run(plant, 0.0, 40)
    assert plant.h == 0.026 and plant.h_dot == 0.0


@pytest.mark.parametrize("commanded, applied", [(10.0, 4.5), (4.5, 4.5), (4.6, 4.5), (-3.0, 0.0),
                                                (float("nan"), 0.0), (2.0, 2.0)])
def test_actuator_saturates_in_the_plant(commanded, applied):
    rig = MaglevRig(case=0)
    rig.step(commanded)
    assert rig.truth.u_applied == applied
    assert rig.plant.u_applied == applied


def test_ten_volt_code_is_applied_as_four_and_a_half():
    rig = MaglevRig(case=0)
    rig.write_ao_code(0, 4095, 1)  # full scale on the 0..10 V range
    assert rig.ao_out_volts[0] == 10.0
    assert rig.truth.u_applied == 4.5
    assert rig.t == pytest.approx(1e-3)


# --------------------------------------------------------------------------------------- coil lag

def test_coil_lag_is_first_order_and_exact():
    tau = 5e-3
    plant = MaglevPlant(PlantParams(coil_tau=tau), case=0)
    assert plant.state_names == ("h", "h_dot", "u_coil")
    run(plant, 4.0, 5)  # 5 ms = tau, holding the ball on the stand (4 V lifts it, but it lags)
    assert plant.u_coil == pytest.approx(4.0 * (1.0 - math.exp(-1.0)), rel=1e-12)
    dx = plant.update(0.0, [0.015, 0.0, 1.0], [3.0])
    assert dx[2] == pytest.approx((3.0 - 1.0) / tau)
    assert dx[1] == pytest.approx(G - GAMMA * 1.0 / 0.015 ** 2)
    assert MaglevPlant(PlantParams(), case=0).state_names == ("h", "h_dot")


def test_coil_lag_delays_liftoff():
    # Lift-off from the stand needs 2.22 V at the coil; with tau = 20 ms, 4.5 V applied gets there
    # only after 14 ms, while the lag-free ball has been rising for 10 ms by then.
    fast = MaglevPlant(PlantParams(), case=0)
    slow = MaglevPlant(PlantParams(coil_tau=20e-3), case=0)
    run(fast, 4.5, 10)
    run(slow, 4.5, 10)
    assert fast.h < 0.0250 and slow.h == 0.026 and slow.h_dot == 0.0
    run(slow, 4.5, 10, t0=0.010)
    assert slow.h < 0.026


# ------------------------------------------------------------------------------------------- RK4

def _free_flight(substeps, coil_tau=0.0, periods=60):
    # Near equilibrium, unstable and time-varying (disturbance on from t=0): a real test of RK4.
    plant = MaglevPlant(PlantParams(h0=0.015, substeps=substeps, coil_tau=coil_tau), case=2, t_switch=0.0)
    run(plant, 1.01 * u_eq(0.015), periods)
    assert 0.002 < plant.h < 0.026  # never touched a stop
    return plant.h, plant.h_dot


@pytest.mark.parametrize("coil_tau", [0.0, 2e-3])
def test_rk4_converges_at_fourth_order(coil_tau):
    ref = _free_flight(256, coil_tau)
    errs = []
    for n in (1, 2, 4):
        h, v = _free_flight(n, coil_tau)
        errs.append(abs(h - ref[0]))
    assert errs[-1] < 1e-8  # the default 4 substeps: < 10 nm after 60 ms (an ADC LSB is 12 um)
    for coarse, fine in zip(errs, errs[1:]):
        assert 10.0 < coarse / fine < 24.0  # 2^4 = 16
    # Halving the default substep changes the state by less than 10 nm.
    h4, v4 = _free_flight(4, coil_tau)
    h8, v8 = _free_flight(8, coil_tau)
    assert abs(h4 - h8) < 1e-8 and abs(v4 - v8) < 1e-6


def test_update_is_the_vector_field_the_step_integrates():
    p = PlantParams(h0=0.012)
    plant = MaglevPlant(p, case=1, t_switch=0.0)
    t, h, v, u = 1.3, 0.012, 0.01, 1.5
    dx = plant.update(t, [h, v], [u])
    assert dx[0] == v
    assert dx[1] == pytest.approx(G - GAMMA * u * u / h ** 2 + 2.0 * math.sin(math.pi * t / 5.0), rel=1e-14)
    assert plant.update(t, [h, v], u) == dx  # scalar input accepted
    assert plant.update(t, [h, v], [99.0]) == plant.update(t, [h, v], [4.5])  # saturated
    # On the stand with the net force down nothing moves; params may override a field per call.
    assert plant.update(0.0, [0.026, 0.0], [0.0]) == [0.0, 0.0]
    assert plant.update(t, [h, v], [u], {"gamma": GAMMA_HAT})[1] == pytest.approx(
        G - GAMMA_HAT * u * u / h ** 2 + 2.0 * math.sin(math.pi * t / 5.0), rel=1e-14)


# ----------------------------------------------------------------------------------- disturbance

@pytest.mark.parametrize("t", [0.0, 5.0, 19.999])
def test_disturbance_is_zero_in_stage_one(t):
    assert disturbance(1, t) == 0.0
    assert disturbance(2, t) == 0.0


def test_disturbance_values():
    assert disturbance(0, 25.0) == 0.0
    assert disturbance(1, 20.0) == pytest.approx(0.0, abs=1e-12)      # 2 sin(4 pi)
    assert disturbance(1, 22.5) == pytest.approx(2.0)                  # 2 sin(4.5 pi)
    assert disturbance(1, 27.5) == pytest.approx(-2.0)
    assert disturbance(2, 25.0) == pytest.approx(math.sin(2.5 * math.pi) + 0.8 * math.sin(5 * math.pi)
                                                 + 0.8 * math.sin(10 * math.pi))
    assert disturbance(2, 25.0) == pytest.approx(1.0)
    assert disturbance(2, 21.25) == pytest.approx(math.sin(2.125 * math.pi) + 0.8 * math.sin(4.25 * math.pi)
                                                  + 0.8 * math.sin(8.5 * math.pi))
    assert disturbance(1, 3.0, t_switch=0.0) == pytest.approx(2.0 * math.sin(0.6 * math.pi))
    with pytest.raises(ValueError, match="case"):
        disturbance(3, 25.0)


@pytest.mark.parametrize("scale", [1.0, 0.35, 2.5])
@pytest.mark.parametrize("case", [1, 2])
def test_plant_integrates_the_same_disturbance(case, scale):
    # The step's fast disturbance evaluation (harmonic rotation for case 2) against disturbance().
    dt = 1e-3
    params = PlantParams(h0=0.015, disturbance_scale=scale)
    a = MaglevPlant(params, case=case, t_switch=0.0)
    run(a, u_eq(0.015), 20, t0=21.0)
    b = MaglevPlant(params, case=case, t_switch=0.0)
    for k in range(20):
        t = 21.0 + k * dt
        # Reference: one substep-stage at a time via update() with RK4 by hand.
        n = 4
        hs = dt / n
        for i in range(n):
            ts = t + i * hs
            x = [b.h, b.h_dot]
            k1 = b.update(ts, x, u_eq(0.015))
            k2 = b.update(ts + hs / 2, [x[0] + hs / 2 * k1[0], x[1] + hs / 2 * k1[1]], u_eq(0.015))
            k3 = b.update(ts + hs / 2, [x[0] + hs / 2 * k2[0], x[1] + hs / 2 * k2[1]], u_eq(0.015))
            k4 = b.update(ts + hs, [x[0] + hs * k3[0], x[1] + hs * k3[1]], u_eq(0.015))
            b.h = x[0] + hs / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            b.h_dot = x[1] + hs / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    assert a.h == pytest.approx(b.h, rel=0, abs=1e-14)
    assert a.h_dot == pytest.approx(b.h_dot, rel=0, abs=1e-11)
    assert abs(a.h - 0.015) > 1e-6  # the disturbance really moved it


@pytest.mark.parametrize("case", [1, 2])
def test_disturbance_scale_multiplies_the_amplitude(case):
    for t in (21.3, 24.9, 37.05):
        assert disturbance(case, t, scale=0.5) == pytest.approx(0.5 * disturbance(case, t), rel=1e-15)
        assert disturbance(case, t, scale=0.0) == 0.0
    rig = MaglevRig(PlantParams(disturbance_scale=3.0), case=case)
    rig.t = 23.0
    assert rig.truth.d == pytest.approx(3.0 * disturbance(case, 23.0), rel=1e-15)
    with pytest.raises(ValueError, match="disturbance_scale"):
        PlantParams(disturbance_scale=-1.0)


def test_disturbance_switches_on_mid_period():
    # A period straddling t_switch sees d only from t_switch on.
    on = MaglevPlant(PlantParams(h0=0.015), case=1, t_switch=0.0)
    off = MaglevPlant(PlantParams(h0=0.015), case=1, t_switch=100.0)
    half = MaglevPlant(PlantParams(h0=0.015), case=1, t_switch=2.5 + 0.5e-3)
    for p in (on, off, half):
        p.step(u_eq(0.015), 1e-3, 2.5)  # d = 2 sin(pi/2) = 2 m/s^2 around t = 2.5 s
    assert off.h < half.h < on.h


# ---------------------------------------------------------------------------------- delta_true

@pytest.mark.parametrize("h, v, u, t", [(0.015, 0.0, 1.2, 25.0), (0.010, -0.02, 3.0, 22.4),
                                        (0.020, 0.05, 0.5, 5.0), (0.0125, 0.0, 4.5, 33.3)])
@pytest.mark.parametrize("case", [0, 1, 2])
def test_delta_true_is_gamma_mismatch_plus_disturbance(h, v, u, t, case):
    rig = MaglevRig(case=case)
    pl = rig.plant
    pl.h, pl.h_dot, pl.u_applied, pl.u_coil = h, v, u, u
    rig.t = t
    tr = rig.truth
    d = disturbance(case, t)
    assert tr.d == d
    assert tr.delta_true == pytest.approx((GAMMA_HAT - GAMMA) * u * u / (h * h) + d, rel=1e-9, abs=1e-12)


def test_delta_true_after_a_real_step_uses_the_applied_voltage():
    rig = MaglevRig(PlantParams(h0=0.015), case=1, t_switch=0.0)
    rig.step(7.0)  # saturated to 4.5 V
    tr = rig.truth
    assert tr.u_applied == 4.5
    assert tr.delta_true == pytest.approx(
        (GAMMA_HAT - GAMMA) * 4.5 ** 2 / tr.h ** 2 + 2.0 * math.sin(math.pi * 1e-3 / 5.0), rel=1e-9)


def test_delta_true_on_the_stand_excludes_the_contact_force():
    """Resting on the stand the true h'' is 0 (contact), but Delta_true is the free-flight uncertainty,
    the same definition as in flight: no -g at t = 0."""
    rig = MaglevRig(case=0)
    assert rig.truth.delta_true == 0.0                          # 0 V, no disturbance: nothing uncertain
    rig.step(1.0)
    assert rig.plant.h == 0.026 and rig.plant.h_dot == 0.0      # still resting: 1 V does not lift it
    assert rig.truth.delta_true == pytest.approx((GAMMA_HAT - GAMMA) * 1.0 / 0.026 ** 2, rel=1e-12)


def test_delta_true_with_coil_lag_uses_the_effective_voltage():
    rig = MaglevRig(PlantParams(h0=0.015, coil_tau=0.01), case=0)
    rig.step(3.0)
    pl = rig.plant
    assert 0.0 < pl.u_coil < 3.0
    assert rig.truth.delta_true == pytest.approx((GAMMA_HAT * 9.0 - GAMMA * pl.u_coil ** 2) / pl.h ** 2, rel=1e-12)


def test_delta_true_is_continuous_through_lift_off_in_a_closed_loop_run():
    """The proposed controller lifts the ball off the stand within the first 0.2 s; the logged
    Delta_true never jumps by anything like g from one period to the next."""
    from maglev.firmware.period import LOG_COLUMNS
    from maglev.experiment.core import run_controller
    log = run_controller("proposed", case=1, duration=0.5, seed=0)
    h, dt = log[:, LOG_COLUMNS.index("h_true")], log[:, LOG_COLUMNS.index("Delta_true")]
    assert h[0] == 0.026 and h[-1] < 0.02                        # it did lift off
    assert np.abs(dt[0]) < 0.1 and np.max(np.abs(np.diff(dt))) < 1.0


# ---------------------------------------------------------------------------------- parameters

def test_defaults_are_the_rig_defaults():
    p = PlantParams()
    assert (p.g, p.gamma, p.gamma_nominal, p.mass, p.k_amp) == (9.81, 1.34557e-3, 1.36884e-3, 0.02, 1.05)
    assert (p.h_stand, p.h_min, p.h0, p.v0, p.u_max, p.coil_tau, p.substeps) == (
        0.026, 0.002, 0.026, 0.0, 4.5, 0.0, 4)
    s = SensorParams()
    assert (s.gain_v_per_m, s.offset_v, s.noise_v, s.ai_bits) == (200.0, -2.6, 2e-3, 12)


@pytest.mark.parametrize("kwargs, name", [
    ({"mass": 0.0}, "mass"), ({"gamma": -1e-3}, "gamma"), ({"g": float("nan")}, "g"),
    ({"k_amp": "1.05"}, "k_amp"), ({"h_min": 0.0}, "h_min"), ({"h_min": 0.03}, "h_min"),
    ({"h0": 0.001}, "h0"), ({"h0": 0.03}, "h0"), ({"u_max": 0}, "u_max"), ({"coil_tau": -1e-3}, "coil_tau"),
    ({"substeps": 0}, "substeps"), ({"substeps": 2.5}, "substeps"), ({"substeps": True}, "substeps"),
    ({"v0": float("inf")}, "v0"), ({"gamma_nominal": None}, "gamma_nominal"), ({"h_stand": -0.026}, "h_stand"),
])
def test_plant_params_errors_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=rf"PlantParams\.{name}\b"):
        PlantParams(**kwargs)
    with pytest.raises(ValueError, match=rf"PlantParams\.{name}\b"):
        PlantParams.from_dict(kwargs)


def test_plant_params_hold_the_physical_limits_of_the_card_and_the_integrator():
    # The widest PCI-1711 AO range is 0..10 V; more than 1000 RK4 steps a period buys nothing.
    assert PlantParams(u_max=10).u_max == 10.0 and PlantParams(substeps=1000).substeps == 1000
    for kwargs, bound in (({"u_max": 10.001}, r"0 < u_max <= 10 V"), ({"u_max": 1000}, r"0 < u_max <= 10 V"),
                          ({"substeps": 1001}, r"1 <= substeps <= 1000"),
                          ({"substeps": 3_000_000}, r"1 <= substeps <= 1000")):
        with pytest.raises(ValueError, match=rf"{bound}.*, got {list(kwargs.values())[0]}$"):
            PlantParams.from_dict(kwargs)


@pytest.mark.parametrize("kwargs, name", [
    ({"gain_v_per_m": 0.0}, "gain_v_per_m"), ({"noise_v": -1e-3}, "noise_v"), ({"offset_v": "x"}, "offset_v"),
    ({"ai_bits": 0}, "ai_bits"), ({"ai_bits": 12.0}, "ai_bits"), ({"ai_bits": 25}, "ai_bits"),
])
def test_sensor_params_errors_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=rf"SensorParams\.{name}\b"):
        SensorParams.from_dict(kwargs)


def test_from_dict_accepts_toml_values_and_refuses_unknown_keys():
    p = PlantParams.from_dict({"h0": 0.02, "v0": 0, "substeps": 8})
    assert p.h0 == 0.02 and p.v0 == 0.0 and isinstance(p.v0, float) and p.substeps == 8
    assert SensorParams.from_dict({}) == SensorParams()
    with pytest.raises(ValueError, match=r"unknown key 'hmin'.*h_min.*substeps"):
        PlantParams.from_dict({"hmin": 0.003})
    with pytest.raises(ValueError, match=r"unknown key 'gain'.*gain_v_per_m.*ai_bits"):
        SensorParams.from_dict({"gain": 200.0})
    with pytest.raises(ValueError, match="table"):
        PlantParams.from_dict([("h0", 0.02)])
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.h0 = 0.01


@pytest.mark.parametrize("kwargs, what", [({"case": 3}, "case"), ({"dt": 0.0}, "dt"), ({"seed": -1}, "seed"),
                                          ({"ai_channel": 16}, "AI channel"), ({"ao_channel": 2}, "AO channel"),
                                          ({"plant": {"h0": 0.02}}, "PlantParams"),
                                          ({"sensor": 3}, "SensorParams")])
def test_rig_arguments_are_validated(kwargs, what):
    with pytest.raises(ValueError, match=what):
        MaglevRig(**kwargs)
