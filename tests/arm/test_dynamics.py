"""The arm's rigid-body model (pinocchio from the generated URDF) against physics and hand formulas."""
import math

import numpy as np
import pytest

from maglev.hil.arm import ArmModel, ArmParams, ArmPlant, disturbance, friction, lumped_uncertainty

P = ArmParams()


@pytest.fixture(scope="module")
def arm():
    return ArmModel(P)


def poses(n, seed):
    rng = np.random.Generator(np.random.PCG64(seed))
    return rng.uniform(-math.pi, math.pi, (n, 3)), rng.uniform(-2.0, 2.0, (n, 3))


def test_mass_matrix_symmetric_positive_definite(arm):
    for q, _ in zip(*poses(50, 1)):
        m = arm.mass_matrix(q)
        assert np.array_equal(m, m.T)
        assert np.min(np.linalg.eigvalsh(m)) > 0.1  # kg m^2; the smallest link inertia is 0.04


def test_mass_matrix_matches_hand_formula_for_yaw_and_elbow(arm):
    # M33 = I3yy + m3 lc3^2 (pitch about the link's y axis through the elbow), independent of pose
    m3, lc3 = P.masses[2], P.coms[2][0]
    for q, _ in zip(*poses(5, 2)):
        assert arm.mass_matrix(q)[2, 2] == pytest.approx(P.inertias[2][1] + m3 * lc3 ** 2, rel=1e-12)


def test_mdot_minus_2c_is_skew_symmetric(arm):
    h = 1e-6
    for q, qd in zip(*poses(20, 3)):
        mdot = (arm.mass_matrix(q + h * qd) - arm.mass_matrix(q - h * qd)) / (2 * h)
        n = mdot - 2.0 * arm.coriolis(q, qd)
        assert np.max(np.abs(n + n.T)) < 1e-6 * max(1.0, np.max(np.abs(mdot)))
        # and the Coriolis matrix is not trivially zero, so the check has teeth
        assert np.max(np.abs(arm.coriolis(q, qd))) > 1e-2


def hand_gravity(q):
    # positive pitch raises the link, so holding it against gravity takes positive torque
    g, (_, m2, m3) = P.gravity, P.masses
    lc2, lc3, l2 = P.coms[1][0], P.coms[2][0], P.l2
    c2, c23 = math.cos(q[1]), math.cos(q[1] + q[2])
    return np.array([0.0, g * (m2 * lc2 * c2 + m3 * (l2 * c2 + lc3 * c23)), g * m3 * lc3 * c23])


@pytest.mark.parametrize("q", [(0.3, 0.0, 0.0),  # arm horizontal, stretched
                               (1.0, math.pi / 2, 0.0),  # arm vertical: no gravity torque
                               (-0.5, math.pi / 2, -math.pi / 2),  # upper arm up, forearm horizontal
                               (0.2, 0.7, -1.9)])
def test_gravity_torque_matches_hand_calculation(arm, q):
    np.testing.assert_allclose(arm.gravity(np.array(q)), hand_gravity(q), rtol=1e-12, atol=1e-9)


def test_horizontal_gravity_numbers(arm):
    # 9.81 (34.129 * 0.3477 + 15.612 * (0.7 + 0.3142)) and 9.81 * 15.612 * 0.3142
    np.testing.assert_allclose(arm.gravity(np.zeros(3)), [0.0, 271.7403717, 48.1208988], atol=1e-6)


def test_energy_conserved_without_friction_torque_or_disturbance(arm):
    plant = ArmPlant(P, dt=1e-3, q0=(0.2, 1.0, -1.2), qd0=(1.0, -0.8, 1.5),
                     with_friction=False, with_disturbance=False, model=arm)
    e0 = arm.energy(plant.q, plant.qd)
    swing = 0.0
    for _ in range(2000):  # 2 s
        plant.step((0.0, 0.0, 0.0))
        e = arm.energy(plant.q, plant.qd)
        swing = max(swing, abs(e - e0))
    assert swing / abs(e0) < 1e-8
    # the motion is not trivial: the arm has fallen and swung
    assert np.max(np.abs(plant.q - np.array([0.2, 1.0, -1.2]))) > 0.5


def test_friction_dissipates_energy(arm):
    plant = ArmPlant(P, dt=1e-3, q0=(0.2, 1.0, -1.2), qd0=(1.0, -0.8, 1.5), with_disturbance=False,
                     model=arm)
    e0 = arm.energy(plant.q, plant.qd)
    for _ in range(500):
        plant.step((0.0, 0.0, 0.0))
    assert arm.energy(plant.q, plant.qd) < e0 - 1.0


def test_plant_acceleration_is_eq32_with_signs(arm):
    # M qdd + C qd + G + Fr = tau - tau_d  (eq 32): tau_d opposes the torque, Fr opposes motion
    q, qd, tau, t = np.array([0.4, 0.9, -1.3]), np.array([0.5, -0.7, 0.3]), np.array([3.0, 250.0, 40.0]), 1.1
    qdd = ArmPlant(P, q0=q, qd0=qd, model=arm)._accel(t, q, qd, tau)
    rhs = tau - np.array(disturbance(P, t)) - np.array(friction(P, qd))
    lhs_without_m = arm.coriolis(q, qd) @ qd + arm.gravity(q)
    np.testing.assert_allclose(arm.mass_matrix(q) @ qdd, rhs - lhs_without_m, rtol=1e-10, atol=1e-9)
    assert disturbance(P, math.pi / 2) == [4.0, 5.0, 6.0]
    assert friction(P, [1.0, -1.0, 0.0]) == [2.1, -2.1, 0.0]


def test_lumped_uncertainty_matches_paper_expression(arm):
    # eq (34): Delta = -M_hat^-1 (Fr + dM qdd + dC qd + dG + tau_d), dX = 0.2 X
    q, qd, tau = np.array([0.1, 1.1, -1.4]), np.array([0.2, 0.4, -0.6]), np.array([-2.0, 230.0, 35.0])
    plant = ArmPlant(P, q0=q, qd0=qd, model=arm)
    m_hat, minv_hat, b_n = plant.nominal()
    m, c, g = arm.mass_matrix(q), arm.coriolis(q, qd), arm.gravity(q)
    np.testing.assert_allclose(m_hat, 0.8 * m, rtol=1e-12)
    np.testing.assert_allclose(minv_hat @ m_hat, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(b_n, -np.linalg.solve(0.8 * m, 0.8 * (c @ qd + g)), rtol=1e-10)
    # step() returns the acceleration at the sample instant t = 0 (where sin t = 0); t = 0.7 adds tau_d
    for t, qdd in ((0.0, plant.step(tau)), (0.7, plant._accel(0.7, q, qd, tau))):
        paper = -np.linalg.solve(0.8 * m, np.array(friction(P, qd)) + 0.2 * m @ qdd + 0.2 * c @ qd
                                 + 0.2 * g + np.array(disturbance(P, t)))
        np.testing.assert_allclose(lumped_uncertainty(qdd, tau, minv_hat, b_n), paper, rtol=1e-9, atol=1e-9)


def test_substeps_converge_to_same_trajectory(arm):
    # smooth dynamics (Coulomb friction off: its sign switch limits RK4 to first order)
    def run(substeps):
        plant = ArmPlant(P, dt=2e-3, substeps=substeps, q0=(0.2, 1.0, -1.2), with_friction=False,
                         model=arm)
        for _ in range(250):
            plant.step((1.0, 250.0, 40.0))
        return plant.q
    q1, q4, q8 = run(1), run(4), run(8)
    assert 0.0 < np.max(np.abs(q4 - q8)) < np.max(np.abs(q1 - q8)) < 1e-7


def test_plant_time_is_an_exact_multiple_of_dt(arm):
    plant = ArmPlant(P, dt=1e-3, substeps=3, model=arm)
    for _ in range(1000):
        plant.step((0.0, 0.0, 0.0))
    assert plant.t == 1.0


@pytest.mark.parametrize("kw", [{"dt": 0.0}, {"dt": float("nan")}, {"substeps": 0}, {"q0": (0.0, 0.0)}])
def test_bad_plant_arguments_are_named(kw):
    with pytest.raises(ValueError, match="arm plant"):
        ArmPlant(P, **kw)
