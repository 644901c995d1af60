"""Pinocchio model of a robot spec (default: the A1) with a free-flyer root.

Conventions (pinocchio's): configuration ``q = [p_base (3), quat_xyzw (4), joints (12)]``,
velocity ``v = [v_base (3, base frame), ω_base (3, base frame), dq (12)]``.  The base
position does not change the Jacobians, the mass matrix or the nonlinear effects, so
:meth:`A1Model.update` evaluates everything with the base at the world origin and reports
foot positions *relative to the base origin*, expressed in world axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ddouble.robot.fastmath import clamp, wrap_angle
from ddouble.robot.robots.a1 import A1
from ddouble.robot.spec import RobotSpec
from ddouble.robot.types import quat_to_matrix

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class KinematicsSnapshot:
    """Kinematics and dynamics at one instant (base at the origin, world-aligned axes).

    Attributes:
        rotation_world_base: (3, 3) R, world←base.
        foot_offset_world_m: (4, 3) foot centre minus base origin, world axes.
        foot_velocity_world_m_s: (4, 3) foot centre velocity (base motion included).
        foot_contact_velocity_world_m_s: (4, 3) velocity of the point of the foot sphere
            touching the ground (zero for a foot rolling without slipping).
        foot_jacobian_world: (4, 3, 18) d(foot velocity, world)/d(v).
        foot_drift_world_m_s2: (4, 3) foot classical acceleration at zero generalized
            acceleration (the J̇v term).
        mass_matrix: (18, 18) M(q).
        nonlinear_effects: (18,) h(q, v) = C(q, v) v + g(q).
        v: (18,) the generalized velocity used.
        com_offset_world_m: (3,) centre of mass minus base origin, world axes.
    """

    rotation_world_base: np.ndarray
    foot_offset_world_m: np.ndarray
    foot_velocity_world_m_s: np.ndarray
    foot_contact_velocity_world_m_s: np.ndarray
    foot_jacobian_world: np.ndarray
    foot_drift_world_m_s2: np.ndarray
    mass_matrix: np.ndarray
    nonlinear_effects: np.ndarray
    v: np.ndarray
    com_offset_world_m: np.ndarray


class RobotModel:
    """Kinematics and rigid-body dynamics of a robot (pinocchio, free-flyer root).

    Args:
        urdf: the URDF to load (default: the spec's).
        robot: the robot (joint order, foot frames, foot radius).
    """

    def __init__(self, urdf: str | Path | None = None, *, robot: RobotSpec = A1) -> None:
        self.robot = robot
        path = Path(urdf) if urdf is not None else robot.urdf_path()
        if not path.is_file():
            raise FileNotFoundError(f"URDF not found: {path}")
        self.model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
        self.data = self.model.createData()
        names = [self.model.names[i] for i in range(2, self.model.njoints)]
        if tuple(names) != robot.joint_names:
            raise ValueError(f"unexpected joint order in {path}: {names}")
        self.foot_frame_ids = [self.model.getFrameId(f) for f in robot.foot_frames]
        self._foot_radius_m = robot.foot_radius_m
        self.mass_kg = float(pin.computeTotalMass(self.model))
        self._q = pin.neutral(self.model)
        self._zero_a = np.zeros(self.model.nv)

    @property
    def nv(self) -> int:
        """Number of generalized velocities (18)."""
        return self.model.nv

    def configuration(
        self, base_pos_world_m: np.ndarray, quat_xyzw: np.ndarray, q_rad: np.ndarray
    ) -> np.ndarray:
        """Pinocchio configuration (19,) from a base pose and 12 joint angles."""
        return np.concatenate([base_pos_world_m, quat_xyzw, q_rad])

    def generalized_velocity(
        self,
        rotation_world_base: np.ndarray,
        base_lin_vel_world_m_s: np.ndarray,
        gyro_rad_s: np.ndarray,
        dq_rad_s: np.ndarray,
    ) -> np.ndarray:
        """Pinocchio velocity (18,): base linear velocity converted to the base frame."""
        return np.concatenate(
            [rotation_world_base.T @ base_lin_vel_world_m_s, gyro_rad_s, dq_rad_s]
        )

    def update(
        self,
        quat_xyzw: np.ndarray,
        q_rad: np.ndarray,
        base_lin_vel_world_m_s: np.ndarray,
        gyro_rad_s: np.ndarray,
        dq_rad_s: np.ndarray,
    ) -> KinematicsSnapshot:
        """Evaluate kinematics and dynamics with the base at the world origin.

        Args:
            quat_xyzw: (4,) base orientation world←base.
            q_rad: (12,) joint positions.
            base_lin_vel_world_m_s: (3,) base linear velocity, world frame.
            gyro_rad_s: (3,) base angular velocity, base frame.
            dq_rad_s: (12,) joint velocities.
        """
        model, data = self.model, self.data
        q = self._q  # (its base position, q[:3], stays at pin.neutral's zeros)
        # The normalisation on Python floats (the same divisions as the array form), used
        # both for pinocchio and for the rotation matrix.
        qx, qy, qz, qw = np.asarray(quat_xyzw, float).tolist()
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        unit = [qx / norm, qy / norm, qz / norm, qw / norm]
        q[3:7] = unit
        q[7:] = q_rad
        rot = quat_to_matrix(unit)
        v = self.generalized_velocity(rot, base_lin_vel_world_m_s, gyro_rad_s, dq_rad_s)
        # computeAllTerms also runs second-order kinematics with zero acceleration (its
        # RNEA pass stores data.a = the J̇v bias accelerations, bit for bit what
        # ``forwardKinematics(q, v, 0)`` writes), which give the feet's drift terms.
        pin.computeAllTerms(model, data, q, v)
        offsets_l, jac6_l, drifts_l = [], [], []
        placement, jacobian, acceleration = (
            pin.updateFramePlacement,
            pin.getFrameJacobian,
            pin.getFrameClassicalAcceleration,
        )
        for fid in self.foot_frame_ids:
            # Only the feet's placements are needed: ``updateFramePlacement`` computes the
            # one frame (oMi · placement, as ``updateFramePlacements`` does for all of
            # them).  The frame Jacobians and accelerations compute their placements
            # themselves.  (``.translation`` copies the same doubles as
            # ``.homogeneous[:3, 3]``, more cheaply.)  Collected in lists and stacked
            # once: cheaper than a row assignment per result.
            offsets_l.append(placement(model, data, fid).translation)
            jac6_l.append(jacobian(model, data, fid, _LWA))
            drifts_l.append(acceleration(model, data, fid, _LWA).linear)
        offsets = np.array(offsets_l)  # (4, 3)
        jac6 = np.array(jac6_l)  # (4, 6, nv)
        drifts = np.array(drifts_l)  # (4, 3)
        twists = jac6 @ v  # (4, 6): linear and angular velocity of each foot frame
        vels = twists[:, :3]
        # Point of the sphere touching the ground: v + ω × (0, 0, −r) = v + r (−ω_y, ω_x, 0),
        # per foot on Python floats (the operations of the column updates
        # ``c[:, 0] -= r ω_y``, ``c[:, 1] += r ω_x``, without their array temporaries).
        r = self._foot_radius_m
        contact_vels = np.array([[t[0] - r * t[4], t[1] + r * t[3], t[2]] for t in twists.tolist()])
        jacs = jac6[:, :3]
        return KinematicsSnapshot(
            rotation_world_base=rot,
            foot_offset_world_m=offsets,
            foot_velocity_world_m_s=vels,
            foot_contact_velocity_world_m_s=contact_vels,
            foot_jacobian_world=jacs,
            foot_drift_world_m_s2=drifts,
            mass_matrix=data.M.copy(),
            nonlinear_effects=data.nle.copy(),
            v=v,
            com_offset_world_m=data.com[0].copy(),
        )

    def centroidal_inertia_base(self, q_rad: np.ndarray) -> np.ndarray:
        """(3, 3) rotational inertia of the whole robot about its CoM, base frame, at ``q``."""
        q = self.configuration(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), q_rad)
        pin.ccrba(self.model, self.data, q, np.zeros(self.model.nv))
        return np.array(self.data.Ig.inertia)

    def foot_positions_world(
        self, base_pos_world_m: np.ndarray, quat_xyzw: np.ndarray, q_rad: np.ndarray
    ) -> np.ndarray:
        """(4, 3) foot-centre positions in the world for a given base pose and joints."""
        quat = np.asarray(quat_xyzw, float)
        q = self.configuration(base_pos_world_m, quat / np.linalg.norm(quat), q_rad)
        pin.framesForwardKinematics(self.model, self.data, q)
        return np.array([self.data.oMf[f].translation for f in self.foot_frame_ids])


#: The A1's pinocchio model (the name of the class before robot specs).
A1Model = RobotModel


class LegKinematics:
    """Closed-form kinematics of one robot's legs (abduction, hip, knee; sphere feet).

    The leg constants are kept as Python floats for the scalar IK (numpy scalars would make
    every operation a slower numpy-scalar one; the values are the same).
    """

    def __init__(self, robot: RobotSpec = A1) -> None:
        self.robot = robot
        self._side_sign = [float(x) for x in robot.leg_side_sign]
        self._hip_offsets = [tuple(map(float, row)) for row in robot.hip_offsets_in_base_m]
        self._lengths = (robot.thigh_offset_m, robot.thigh_length_m, robot.calf_length_m)

    def forward(self, leg: int, q_leg_rad: np.ndarray) -> np.ndarray:
        """Foot centre (3,) in the base frame from one leg's (abduction, hip, knee) angles."""
        robot = self.robot
        q1, q2, q3 = q_leg_rad
        s = robot.leg_side_sign[leg]
        l1, l2, l3 = self._lengths
        x = -l2 * np.sin(q2) - l3 * np.sin(q2 + q3)
        z = -l2 * np.cos(q2) - l3 * np.cos(q2 + q3)
        y = s * l1
        c1, s1 = np.cos(q1), np.sin(q1)
        return robot.hip_offsets_in_base_m[leg] + np.array([x, y * c1 - z * s1, y * s1 + z * c1])

    def inverse(self, leg: int, foot_in_base_m: np.ndarray) -> np.ndarray:
        """Joint angles (3,) placing one leg's foot centre at ``foot_in_base_m`` (base frame).

        Targets out of reach are projected onto the reachable shell, so the result is always
        finite; the knee is kept bent backwards (negative angle), as on the A1.
        """
        s = self._side_sign[leg]
        l1, l2, l3 = self._lengths
        hx, hy, hz = self._hip_offsets[leg]
        if isinstance(foot_in_base_m, np.ndarray):
            fx, fy, fz = foot_in_base_m.tolist()  # (much cheaper than map(float, ·))
        else:
            fx, fy, fz = map(float, foot_in_base_m)
        px, py, pz = fx - hx, fy - hy, fz - hz
        r_yz2 = max(py * py + pz * pz, l1 * l1 + 1e-6)
        z_leg = -math.sqrt(r_yz2 - l1 * l1)
        q1 = wrap_angle(math.atan2(pz, py) - math.atan2(z_leg, s * l1))
        length = clamp(math.hypot(px, z_leg), 0.05, l2 + l3 - 1e-4)
        cos_knee = clamp((length * length - l2 * l2 - l3 * l3) / (2 * l2 * l3), -1.0, 1.0)
        q3 = -math.acos(cos_knee)
        q2 = math.atan2(-px, -z_leg) - math.atan2(l3 * math.sin(q3), l2 + l3 * math.cos(q3))
        return np.array([q1, q2, q3])


_A1_LEGS = LegKinematics(A1)


def leg_kinematics(robot: RobotSpec = A1) -> LegKinematics:
    """The leg kinematics of ``robot`` (the A1's is built once)."""
    return _A1_LEGS if robot is A1 else LegKinematics(robot)


def leg_forward_kinematics(leg: int, q_leg_rad: np.ndarray, robot: RobotSpec = A1) -> np.ndarray:
    """Foot centre (3,) in the base frame from one leg's (abduction, hip, knee) angles
    (:meth:`LegKinematics.forward` of ``robot``)."""
    return leg_kinematics(robot).forward(leg, q_leg_rad)


def leg_inverse_kinematics(
    leg: int, foot_in_base_m: np.ndarray, robot: RobotSpec = A1
) -> np.ndarray:
    """Joint angles (3,) placing one leg's foot centre at ``foot_in_base_m`` (base frame)
    (:meth:`LegKinematics.inverse` of ``robot``; see there)."""
    return leg_kinematics(robot).inverse(leg, foot_in_base_m)
