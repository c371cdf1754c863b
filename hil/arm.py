"""The paper's uncertain 3-DOF manipulator (Section IV.A): rigid-body model, plant and reference.

Geometry (the paper gives link data, not a drawing, so this is the reading used everywhere here):

* joint 1 yaws about the world z axis; its frame sits on that axis at the base height l1 = 0.25 m, so
  link 1's centre of mass (z = -74.61 mm in its frame) lies inside the base column;
* joint 2 (shoulder) and joint 3 (elbow) pitch about the link's -y axis, so a positive angle raises
  the link; at q = 0 both links point along +x (horizontal) and each link's own x axis runs along it
  (that is why I_xx is the small inertia of links 2 and 3);
* the end effector is the tip of link 3, l3 = 0.6 m from the elbow.

Forward kinematics: rho = l2 cos q2 + l3 cos(q2+q3), x = rho cos q1, y = rho sin q1,
z = l1 + l2 sin q2 + l3 sin(q2+q3).

M, C and G come from pinocchio (a URDF generated from the link data), never from hand-derived
matrices; the hand formulas live only in the tests that check pinocchio against them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class ArmParams:
    """Link data of Section IV.A plus the friction (35), disturbance (36) and model error (33)."""

    masses: tuple = (33.429, 34.129, 15.612)  # kg
    l1: float = 0.25  # m, base height (joint 1 frame to shoulder axis)
    l2: float = 0.7  # m, shoulder to elbow
    l3: float = 0.6  # m, elbow to tip
    # centre of mass of each link in its own frame, m
    coms: tuple = ((0.0, 0.0, -74.610e-3), (0.3477, 0.0, 0.0), (0.3142, 0.0, 0.0))
    # principal inertias about each link's centre of mass (Ixx, Iyy, Izz), kg m^2
    inertias: tuple = ((0.7486, 0.5518, 0.5570), (0.3080, 2.4655, 2.3938), (0.0446, 0.7092, 0.7207))
    gravity: float = 9.81  # m/s^2
    coulomb: float = 0.1  # N m, eq (35)
    viscous: float = 2.0  # N m s/rad, eq (35)
    disturbance_amp: tuple = (4.0, 5.0, 6.0)  # N m, eq (36): tau_d = amp * sin(t)
    model_error: float = 0.2  # dM = 0.2 M, dC = 0.2 C, dG = 0.2 G (the nominal model keeps 0.8)


def urdf(p: ArmParams = ArmParams()) -> str:
    """URDF text of the arm: three revolute joints and a fixed 'tip' frame at the end of link 3."""
    lim = '<limit lower="-1e3" upper="1e3" effort="1e6" velocity="1e3"/>'

    def inertial(i):
        (cx, cy, cz), (ixx, iyy, izz) = p.coms[i], p.inertias[i]
        return (f'<inertial><origin xyz="{cx!r} {cy!r} {cz!r}" rpy="0 0 0"/>'
                f'<mass value="{p.masses[i]!r}"/>'
                f'<inertia ixx="{ixx!r}" iyy="{iyy!r}" izz="{izz!r}" ixy="0" ixz="0" iyz="0"/></inertial>')

    return f"""<?xml version="1.0"?>
<robot name="arm3dof">
  <link name="base"/>
  <joint name="base_yaw" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 {p.l1!r}" rpy="0 0 0"/><axis xyz="0 0 1"/>{lim}</joint>
  <link name="link1">{inertial(0)}</link>
  <joint name="shoulder_pitch" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>{lim}</joint>
  <link name="link2">{inertial(1)}</link>
  <joint name="elbow_pitch" type="revolute"><parent link="link2"/><child link="link3"/>
    <origin xyz="{p.l2!r} 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>{lim}</joint>
  <link name="link3">{inertial(2)}</link>
  <joint name="tip_fixed" type="fixed"><parent link="link3"/><child link="tip"/>
    <origin xyz="{p.l3!r} 0 0" rpy="0 0 0"/></joint>
  <link name="tip"/>
</robot>
"""


class ArmModel:
    """Pinocchio model of the true arm: M, C, G, forward dynamics, kinematics, energy."""

    def __init__(self, params: ArmParams = ArmParams()):
        self.params = params
        try:
            self.model = pin.buildModelFromXML(urdf(params))
        except Exception as exc:  # pinocchio raises its own types on a malformed URDF
            raise ValueError(f"arm URDF from {params!r} is not a valid model") from exc
        self.model.gravity.linear = np.array([0.0, 0.0, -params.gravity])
        self.data = self.model.createData()
        self.tip = self.model.getFrameId("tip")

    def mass_matrix(self, q) -> np.ndarray:
        m = pin.crba(self.model, self.data, np.asarray(q, dtype=float))
        # crba's C++ contract fills the upper triangle only (the Python binding mirrors it today);
        # averaging keeps M exactly symmetric either way, and costs 1 us where np.triu costs 13
        return 0.5 * (m + m.T)

    def coriolis(self, q, qd) -> np.ndarray:
        return pin.computeCoriolisMatrix(self.model, self.data, np.asarray(q, float), np.asarray(qd, float)).copy()

    def gravity(self, q) -> np.ndarray:
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)).copy()

    def forward_dynamics(self, q, qd, tau_eff) -> np.ndarray:
        """qdd = M^-1 (tau_eff - C qd - G), by the articulated-body algorithm (one call)."""
        return pin.aba(self.model, self.data, q, qd, tau_eff)

    def tip_position(self, q) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.data.oMf[self.tip].translation.copy()

    def jacobian(self, q) -> np.ndarray:
        """3x3 linear Jacobian of the tip in world axes: xd = J(q) qd."""
        j = pin.computeFrameJacobian(self.model, self.data, np.asarray(q, float), self.tip,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return j[:3, :].copy()

    def tip_acceleration(self, q, qd, qdd) -> np.ndarray:
        """Classical (not spatial) linear acceleration of the tip in world axes."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float), np.asarray(qd, float),
                              np.asarray(qdd, float))
        pin.updateFramePlacements(self.model, self.data)
        a = pin.getFrameClassicalAcceleration(self.model, self.data, self.tip,
                                             pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return a.linear.copy()

    def energy(self, q, qd) -> float:
        """Kinetic + potential energy, J (potential zero at z = 0)."""
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        return float(pin.computeKineticEnergy(self.model, self.data, q, qd)
                     + pin.computePotentialEnergy(self.model, self.data, q))


_ZERO3 = (0.0, 0.0, 0.0)


def friction(p: ArmParams, qd) -> list:
    """Eq (35): Fr_i = 0.1 sgn(qd_i) + 2 qd_i, N m (sgn(0) = 0)."""
    c, v = p.coulomb, p.viscous
    return [(c if w > 0.0 else -c if w < 0.0 else 0.0) + v * w for w in qd]


def disturbance(p: ArmParams, t: float) -> list:
    """Eq (36): tau_d = (4, 5, 6) sin(t), N m; it enters (32) as tau - tau_d."""
    s = math.sin(t)
    return [a * s for a in p.disturbance_amp]


class ArmPlant:
    """Eq (32) M qdd + C qd + G + Fr(qd) = tau - tau_d(t), fixed-step RK4, torque held over dt.

    The controller's nominal model (33) is M_hat = (1 - e) M, C_hat = (1 - e) C, G_hat = (1 - e) G with
    e = params.model_error; `nominal()` hands it out at the current state.
    """

    def __init__(self, params: ArmParams = ArmParams(), dt: float = 1e-3, substeps: int = 1,
                 q0=(0.0, 0.0, 0.0), qd0=(0.0, 0.0, 0.0), with_friction: bool = True,
                 with_disturbance: bool = True, model: ArmModel | None = None):
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"arm plant dt must be a positive finite number of seconds, got {dt!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"arm plant substeps must be an integer >= 1, got {substeps!r}")
        if not 0.0 <= params.model_error < 1.0:
            raise ValueError(f"arm model_error must be in [0, 1), got {params.model_error!r}")
        self.params = params
        self.arm = model or ArmModel(params)
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.h = self.dt / self.substeps
        self.with_friction = with_friction
        self.with_disturbance = with_disturbance
        self._keep = 1.0 - params.model_error
        self._q0 = np.array(q0, dtype=float)
        self._qd0 = np.array(qd0, dtype=float)
        if self._q0.shape != (3,) or self._qd0.shape != (3,):
            raise ValueError("arm plant q0 and qd0 must each have 3 entries")
        self.reset()

    def reset(self) -> None:
        self.t = 0.0
        self._k = 0  # periods taken; t = k dt exactly, never a running sum of substeps
        self.q = self._q0.copy()
        self.qd = self._qd0.copy()

    def nominal(self):
        """(M_hat, Minv_hat, b_n) at the current state; b_n = -M_hat^-1 (C_hat qd + G_hat), eq (34)."""
        m, d, q, qd = self.arm.model, self.arm.data, self.q, self.qd
        m_true = pin.crba(m, d, q)
        minv = pin.computeMinverse(m, d, q)
        minv_hat = (0.5 / self._keep) * (minv + minv.T)
        # C_hat qd + G_hat = (1-e)(C qd + G): one recursive Newton-Euler call instead of C and G apart
        b_n = -(minv_hat @ (self._keep * pin.nonLinearEffects(m, d, q, qd)))
        return (0.5 * self._keep) * (m_true + m_true.T), minv_hat, b_n

    def _accel(self, t, q, qd, tau) -> np.ndarray:
        # (32) solved for qdd: M qdd = (tau - tau_d - Fr) - C qd - G
        d = disturbance(self.params, t) if self.with_disturbance else _ZERO3
        f = friction(self.params, qd) if self.with_friction else _ZERO3
        eff = np.array((tau[0] - d[0] - f[0], tau[1] - d[1] - f[1], tau[2] - d[2] - f[2]))
        return self.arm.forward_dynamics(q, qd, eff)

    def step(self, tau) -> np.ndarray:
        """Hold tau (3 N m) for dt; return the true joint acceleration at the start of the period.

        The returned qdd is the plant's acceleration at the sample instant t_k under the applied
        torque, from which the true lumped uncertainty (34) of that sample is formed.
        """
        tau = [float(tau[0]), float(tau[1]), float(tau[2])]
        h = self.h
        q, qd, t = self.q, self.qd, self.t
        qdd0 = None
        for _ in range(self.substeps):
            k1v = self._accel(t, q, qd, tau)
            if qdd0 is None:
                qdd0 = k1v
            k1q = qd
            k2q = qd + 0.5 * h * k1v
            k2v = self._accel(t + 0.5 * h, q + 0.5 * h * k1q, k2q, tau)
            k3q = qd + 0.5 * h * k2v
            k3v = self._accel(t + 0.5 * h, q + 0.5 * h * k2q, k3q, tau)
            k4q = qd + h * k3v
            k4v = self._accel(t + h, q + h * k3q, k4q, tau)
            q = q + (h / 6.0) * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
            qd = qd + (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
            t = t + h
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise RuntimeError(f"arm plant state became non-finite at t = {self.t:.4f} s (torque {tau})")
        self.q, self.qd = q, qd
        self._k += 1
        self.t = self._k * self.dt
        return qdd0


def lumped_uncertainty(qdd_true, tau, minv_hat, b_n) -> np.ndarray:
    """Eq (34): Delta = qdd_true - (a(x) tau + b(x)), a = M_hat^-1; rad/s^2 per joint."""
    return qdd_true - (minv_hat @ np.asarray(tau, float) + b_n)


# ---------------------------------------------------------------- reference (37) and inverse kinematics

def reference_path(t):
    """Eq (37) and its first two time derivatives: arrays (N, 3) of m, m/s, m/s^2."""
    t = np.asarray(t, dtype=float)
    s, c = np.sin(0.5 * t), np.cos(0.5 * t)
    z0 = np.zeros_like(t)
    p = np.stack([0.85 - 0.01 * t, 0.2 + 0.2 * s, 0.7 + 0.2 * c], axis=-1)
    pd = np.stack([z0 - 0.01, 0.1 * c, -0.1 * s], axis=-1)
    pdd = np.stack([z0, -0.05 * s, -0.05 * c], axis=-1)
    return p, pd, pdd


ELBOW_BRANCHES = ("up", "down")


def inverse_kinematics(p, pd, pdd, params: ArmParams = ArmParams(), elbow: str = "up"):
    """Joint position, velocity and acceleration that put the tip at p with pd and pdd (arrays (N, 3)).

    Analytic: q1 from the azimuth, (q2, q3) from the planar two-link problem in the vertical plane
    through the yaw axis; velocities and accelerations by differentiating those relations exactly
    (planar Jacobian J2 and its centripetal terms), not by finite differences.
    elbow "up": the elbow above the shoulder-tip line (q3 < 0 with this file's axes); "down": q3 > 0.
    Raises ValueError where the path leaves the workspace or comes within 1e-3 of a singularity
    (stretched/folded arm, sin q3 = 0; tip on the yaw axis, rho = 0).
    """
    if elbow not in ELBOW_BRANCHES:
        raise ValueError(f"elbow branch must be one of {ELBOW_BRANCHES}, got {elbow!r}")
    l1, l2, l3 = params.l1, params.l2, params.l3
    p, pd, pdd = (np.atleast_2d(np.asarray(a, float)) for a in (p, pd, pdd))
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    xd, yd, zd = pd[:, 0], pd[:, 1], pd[:, 2]
    xdd, ydd, zdd = pdd[:, 0], pdd[:, 1], pdd[:, 2]
    rho2 = x * x + y * y
    rho = np.sqrt(rho2)
    if np.min(rho) < 1e-3:
        raise ValueError(f"reference passes within {np.min(rho):.2e} m of the yaw axis (singular)")
    q1 = np.arctan2(y, x)
    num = x * yd - y * xd
    q1d = num / rho2
    q1dd = (x * ydd - y * xdd) / rho2 - num * 2.0 * (x * xd + y * yd) / (rho2 * rho2)
    r, rd = rho, (x * xd + y * yd) / rho
    rdd = (xd * xd + yd * yd + x * xdd + y * ydd) / rho - (x * xd + y * yd) ** 2 / rho ** 3
    h, hd, hdd = z - l1, zd, zdd
    cos3 = (r * r + h * h - l2 * l2 - l3 * l3) / (2.0 * l2 * l3)
    if np.max(np.abs(cos3)) > 1.0:
        raise ValueError(f"reference leaves the workspace (|cos q3| up to {np.max(np.abs(cos3)):.4f} > 1)")
    sin3 = np.sqrt(1.0 - cos3 * cos3) * (-1.0 if elbow == "up" else 1.0)
    if np.min(np.abs(sin3)) < 1e-3:
        raise ValueError(f"reference comes within |sin q3| = {np.min(np.abs(sin3)):.2e} of the "
                         "stretched/folded singularity")
    q3 = np.arctan2(sin3, cos3)
    q2 = np.arctan2(h, r) - np.arctan2(l3 * sin3, l2 + l3 * cos3)
    s2, c2 = np.sin(q2), np.cos(q2)
    s23, c23 = np.sin(q2 + q3), np.cos(q2 + q3)
    # planar Jacobian d(r, h)/d(q2, q3); det = l2 l3 sin q3
    j11, j12 = -l2 * s2 - l3 * s23, -l3 * s23
    j21, j22 = l2 * c2 + l3 * c23, l3 * c23
    det = j11 * j22 - j12 * j21

    def solve(a, b):
        return (j22 * a - j12 * b) / det, (-j21 * a + j11 * b) / det

    q2d, q3d = solve(rd, hd)
    w23 = q2d + q3d
    # (r, h)'' = J2 (q2, q3)'' + centripetal terms
    cr = -l2 * c2 * q2d * q2d - l3 * c23 * w23 * w23
    ch = -l2 * s2 * q2d * q2d - l3 * s23 * w23 * w23
    q2dd, q3dd = solve(rdd - cr, hdd - ch)
    q = np.stack([q1, q2, q3], axis=-1)
    qd = np.stack([q1d, q2d, q3d], axis=-1)
    qdd = np.stack([q1dd, q2dd, q3dd], axis=-1)
    return q, qd, qdd
