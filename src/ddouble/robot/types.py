"""Typed state and command containers exchanged across the robot boundary.

Arrays follow the code base's leg order (``a1_constants.LEGS``): joint vectors are (12,),
per-foot vectors are (4,).  Base quantities: quaternion ``(x, y, z, w)`` world←base,
angular velocity and specific force in the *base* frame (what an IMU measures).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ddouble.robot.a1_constants import N_JOINTS, N_LEGS


def _zeros(n: int) -> np.ndarray:
    return np.zeros(n)


def quat_to_rpy(quat_xyzw: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad, ZYX convention) of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = map(float, quat_xyzw)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def quat_to_matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) world←base of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = map(float, quat_xyzw)
    # A flat list reshaped: the same C-ordered matrix, built faster than from nested lists.
    return np.array(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - z * w),
            2 * (x * z + y * w),
            2 * (x * y + z * w),
            1 - 2 * (x * x + z * z),
            2 * (y * z - x * w),
            2 * (x * z - y * w),
            2 * (y * z + x * w),
            1 - 2 * (x * x + y * y),
        ]
    ).reshape(3, 3)


@dataclass
class RobotState:
    """What the robot's sensors report at one control step.

    Attributes:
        time_s: time of the measurement on the robot's clock, s.
        step: control step count since start.
        base_quat_xyzw: (4,) IMU orientation, world←base.
        base_rpy_rad: (3,) roll, pitch, yaw of the same orientation.
        gyro_rad_s: (3,) base angular velocity in the base frame.
        accel_m_s2: (3,) specific force (acceleration minus gravity) in the base frame.
        q_rad: (12,) joint positions.
        dq_rad_s: (12,) joint velocities.
        tau_measured_nm: (12,) joint torques as measured (or as applied, in simulation).
        tau_commanded_nm: (12,) feed-forward torques last commanded.
        foot_force_n: (4,) normal contact force per foot.
        foot_contact: (4,) contact flags from the foot sensors.
    """

    time_s: float = 0.0
    step: int = 0
    base_quat_xyzw: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    base_rpy_rad: np.ndarray = field(default_factory=lambda: _zeros(3))
    gyro_rad_s: np.ndarray = field(default_factory=lambda: _zeros(3))
    accel_m_s2: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 9.81]))
    q_rad: np.ndarray = field(default_factory=lambda: _zeros(N_JOINTS))
    dq_rad_s: np.ndarray = field(default_factory=lambda: _zeros(N_JOINTS))
    tau_measured_nm: np.ndarray = field(default_factory=lambda: _zeros(N_JOINTS))
    tau_commanded_nm: np.ndarray = field(default_factory=lambda: _zeros(N_JOINTS))
    foot_force_n: np.ndarray = field(default_factory=lambda: _zeros(N_LEGS))
    foot_contact: np.ndarray = field(default_factory=lambda: np.zeros(N_LEGS, dtype=bool))

    def is_finite(self) -> bool:
        """True when every numeric field is finite (no NaN / inf from a sensor)."""
        # A sum is NaN/inf iff an element is (or the values are absurdly large): one
        # reduction per array is much cheaper than elementwise checks at 500 Hz.
        total = np.add.reduce(  # (what ndarray.sum calls, without its Python wrapper)
            np.concatenate(
                (
                    self.base_quat_xyzw,
                    self.base_rpy_rad,
                    self.gyro_rad_s,
                    self.accel_m_s2,
                    self.q_rad,
                    self.dq_rad_s,
                    self.foot_force_n,
                )
            )
        )
        return math.isfinite(float(total)) and math.isfinite(self.time_s)

    def copy(self) -> RobotState:
        """Deep copy (arrays are copied)."""
        return replace(
            self,
            **{
                k: np.array(v, copy=True)
                for k, v in vars(self).items()
                if isinstance(v, np.ndarray)
            },
        )


@dataclass
class Command:
    """Operator velocity command in the robot's heading frame.

    Attributes:
        vx_m_s: forward velocity.
        vy_m_s: lateral velocity (left positive).
        yaw_rate_rad_s: turning rate (counter-clockwise positive).
        body_height_m: trunk height above the ground under the stance feet.
    """

    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    body_height_m: float = 0.28

    def as_array(self) -> np.ndarray:
        """``[vx, vy, yaw_rate, body_height]`` as a (4,) array."""
        return np.array([self.vx_m_s, self.vy_m_s, self.yaw_rate_rad_s, self.body_height_m])

    def is_zero(self, tol: float = 1e-3) -> bool:
        """True when no motion is asked for."""
        return max(abs(self.vx_m_s), abs(self.vy_m_s), abs(self.yaw_rate_rad_s)) < tol


@dataclass
class JointCommand:
    """Per-joint command executed by the motor drivers at their own (physics) rate.

    τ = tau_ff + kp (q_des − q) + kd (dq_des − dq), clipped to the torque limit.

    Attributes:
        tau_ff_nm: (12,) feed-forward torque.
        q_des_rad: (12,) joint position targets.
        dq_des_rad_s: (12,) joint velocity targets.
        kp_nm_per_rad: (12,) position gains.
        kd_nm_s_per_rad: (12,) velocity gains.
        damping: True when this is the safe damping command (a fault was detected).
        reason: why a damping command was issued ("" otherwise).
    """

    tau_ff_nm: np.ndarray = field(default_factory=lambda: _zeros(N_JOINTS))
    q_des_rad: np.ndarray = field(default_factory=lambda: _zeros(N_JOINTS))
    dq_des_rad_s: np.ndarray = field(default_factory=lambda: _zeros(N_JOINTS))
    kp_nm_per_rad: np.ndarray = field(default_factory=lambda: _zeros(N_JOINTS))
    kd_nm_s_per_rad: np.ndarray = field(default_factory=lambda: _zeros(N_JOINTS))
    damping: bool = False
    reason: str = ""

    @staticmethod
    def damping_command(
        q_rad: np.ndarray | None = None, kd: float = 2.0, reason: str = ""
    ) -> JointCommand:
        """Safe command: no stiffness, moderate joint damping (the A1's damping mode)."""
        q = np.zeros(N_JOINTS) if q_rad is None else np.nan_to_num(np.asarray(q_rad, float))
        return JointCommand(
            q_des_rad=q,
            kd_nm_s_per_rad=np.full(N_JOINTS, kd),
            damping=True,
            reason=reason,
        )

    def torque(self, q_rad: np.ndarray, dq_rad_s: np.ndarray, limit_nm: float) -> np.ndarray:
        """Motor torque (12,) this command produces at joint state (q, dq), clipped."""
        tau = (
            self.tau_ff_nm
            + self.kp_nm_per_rad * (self.q_des_rad - q_rad)
            + self.kd_nm_s_per_rad * (self.dq_des_rad_s - dq_rad_s)
        )
        # np.clip's values (its definition), without its Python-level overhead: this runs
        # at the physics rate.
        return np.minimum(np.maximum(tau, -limit_nm), limit_nm)
