"""Reference path (37) through the analytic inverse kinematics, checked with pinocchio's kinematics."""
import numpy as np
import pytest

from maglev.hil.arm import ArmModel, ArmParams, inverse_kinematics, reference_path

P = ArmParams()
T = np.arange(0.0, 20.0 + 1e-9, 0.05)


@pytest.fixture(scope="module")
def arm():
    return ArmModel(P)


@pytest.mark.parametrize("elbow", ["up", "down"])
def test_ik_round_trips_through_fk_along_the_path(arm, elbow):
    p, pd, pdd = reference_path(T)
    q, qd, qdd = inverse_kinematics(p, pd, pdd, P, elbow=elbow)
    for k in range(len(T)):
        np.testing.assert_allclose(arm.tip_position(q[k]), p[k], atol=1e-12)
        np.testing.assert_allclose(arm.jacobian(q[k]) @ qd[k], pd[k], atol=1e-12)
        np.testing.assert_allclose(arm.tip_acceleration(q[k], qd[k], qdd[k]), pdd[k], atol=1e-12)


def test_elbow_up_branch_and_distance_from_singularities():
    p, pd, pdd = reference_path(np.arange(0.0, 20.0 + 1e-9, 1e-3))
    q, _, _ = inverse_kinematics(p, pd, pdd, P, elbow="up")
    assert np.all(q[:, 2] < 0.0)  # elbow up with this model's axes
    assert np.min(np.abs(np.sin(q[:, 2]))) > 0.9  # far from the stretched/folded arm
    assert np.min(np.hypot(p[:, 0], p[:, 1])) > 0.6  # far from the yaw axis
    # the elbow sits above the shoulder-tip line
    elbow_z = P.l1 + P.l2 * np.sin(q[:, 1])
    line_z = P.l1 + (p[:, 2] - P.l1) * P.l2 * np.cos(q[:, 1]) / np.hypot(p[:, 0], p[:, 1])
    assert np.all(elbow_z > line_z)


def test_reference_derivatives_match_finite_differences():
    h = 1e-5
    t = np.array([0.3, 7.0, 19.0])
    p, pd, pdd = reference_path(t)
    pp, pdp, _ = reference_path(t + h)
    pm, pdm, _ = reference_path(t - h)
    np.testing.assert_allclose((pp - pm) / (2 * h), pd, atol=1e-9)
    np.testing.assert_allclose((pdp - pdm) / (2 * h), pdd, atol=1e-9)
    np.testing.assert_allclose(p[0], [0.85 - 0.003, 0.2 + 0.2 * np.sin(0.15), 0.7 + 0.2 * np.cos(0.15)])


def test_unreachable_and_singular_points_are_refused():
    z = np.zeros((1, 3))
    with pytest.raises(ValueError, match="workspace"):
        inverse_kinematics(np.array([[1.5, 0.0, 0.25]]), z, z, P)
    with pytest.raises(ValueError, match="yaw axis"):
        inverse_kinematics(np.array([[0.0, 0.0, 0.9]]), z, z, P)
    with pytest.raises(ValueError, match="singularity"):
        inverse_kinematics(np.array([[1.2999999, 0.0, 0.25]]), z, z, P)
    with pytest.raises(ValueError, match="elbow"):
        inverse_kinematics(np.array([[0.8, 0.0, 0.5]]), z, z, P, elbow="sideways")
