"""How the simulated *real* robot differs from its ideal double.

Every field is configurable and :meth:`Imperfections.none` switches everything off (the
double).  The defaults are estimates of a Unitree A1 from public sources and common sense,
not measurements of a particular robot:

* IMU (the A1's is a consumer MEMS unit read at 500 Hz): gyro white noise 0.005 rad/s and
  a per-run bias up to ±0.003 rad/s per axis; accelerometer noise 0.05 m/s², bias up to
  ±0.05 m/s²; orientation (the IMU's own filter) noise 0.002 rad.
* Encoders (on the motor side, behind a 9.1:1 gear): joint position noise 2e-4 rad;
  velocity (differentiated) noise 0.05 rad/s.
* Foot force sensors (uncalibrated pressure sensors, DESIGN: contact above ~20 counts):
  noise 3 N, a per-foot offset up to ±5 N and gain error up to ±15 %.
* Actuators: torque limit 33.5 N·m (the motor's); the command takes effect after a delay of
  1 physics step (1 ms: the UDP round trip of the low-level link).
* Body: +0.5 kg of unmodelled payload on the trunk; foot friction 0.8 instead of the
  double's 1.0.
* Control loop: with probability 5 % per tick, the new command arrives one physics step
  late (models a 500 Hz loop with about 1 ms of jitter).
* Motor response and ground (1 and 0 by default: off; the dynamics randomization of the
  training collection, :data:`ddouble.data.protocols.DYNAMICS_RANGES`, draws them per
  trial): a motor strength scaling the whole torque, scales of the PD gains, and a
  compliant foot contact (PyBullet's contact stiffness and damping on the feet).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

import numpy as np

from ddouble.io.config import ConfigError, check, non_negative, positive, within
from ddouble.robot.robots.a1 import A1
from ddouble.robot.spec import RobotSpec
from ddouble.robot.types import JointCommand, RobotState, quat_to_rpy
from ddouble.sim.readings import SensorReadings


@dataclass(frozen=True)
class Imperfections:
    """Sensor, actuator, body and timing imperfections (see the module docstring)."""

    gyro_noise_rad_s: float = 0.005
    gyro_bias_rad_s: float = 0.003
    accel_noise_m_s2: float = 0.05
    accel_bias_m_s2: float = 0.05
    orientation_noise_rad: float = 0.002
    joint_position_noise_rad: float = 2e-4
    joint_velocity_noise_rad_s: float = 0.05
    foot_force_noise_n: float = 3.0
    foot_force_offset_n: float = 5.0
    foot_force_gain_error: float = 0.15
    torque_limit_nm: float = A1.torque_limit_nm
    actuator_delay_physics_steps: int = 1
    payload_kg: float = 0.5
    foot_friction: float = 0.8
    late_command_probability: float = 0.05
    motor_strength_scale: float = 1.0
    kp_scale: float = 1.0
    kd_scale: float = 1.0
    foot_contact_stiffness_n_m: float = 0.0
    foot_contact_damping_n_s_m: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            number = isinstance(value, int | float | np.integer | np.floating) and not isinstance(
                value, bool
            )
            check(number and math.isfinite(value), self, f.name, "a finite number", value)
        for name in ("motor_strength_scale", "kp_scale", "kd_scale"):
            positive(self, name)
        for name in ("foot_contact_stiffness_n_m", "foot_contact_damping_n_s_m"):
            non_negative(self, name)
        within(self, "late_command_probability", 0.0, 1.0)
        check(
            isinstance(self.actuator_delay_physics_steps, int)
            and self.actuator_delay_physics_steps >= 0,
            self,
            "actuator_delay_physics_steps",
            "an integer ≥ 0",
            self.actuator_delay_physics_steps,
        )

    def with_overrides(self, overrides: Mapping[str, float]) -> Imperfections:
        """A copy with some fields replaced (a trial's randomized dynamics).

        Raises:
            ConfigError: an unknown field (the valid ones are listed) or a bad value.
        """
        known = {f.name for f in fields(self)} - {"seed"}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ConfigError(
                f"Imperfections: unknown field(s) {', '.join(unknown)} "
                f"(valid: {', '.join(sorted(known))})"
            )
        values = dict(overrides)
        if "actuator_delay_physics_steps" in values:
            values["actuator_delay_physics_steps"] = int(values["actuator_delay_physics_steps"])
        return replace(self, **values)

    @property
    def scales_motor_command(self) -> bool:
        """Whether the motor response differs from the commanded (a strength or gain scale)."""
        return (self.motor_strength_scale, self.kp_scale, self.kd_scale) != (1.0, 1.0, 1.0)

    def motor_command(self, command: JointCommand) -> JointCommand:
        """The command the motors execute: ``command`` with the torque scaled by the motor
        strength and the gains by their scales (``command`` itself when nothing scales)."""
        if not self.scales_motor_command:
            return command
        s = self.motor_strength_scale
        return replace(
            command,
            tau_ff_nm=np.asarray(command.tau_ff_nm) * s,
            kp_nm_per_rad=np.asarray(command.kp_nm_per_rad) * (s * self.kp_scale),
            kd_nm_s_per_rad=np.asarray(command.kd_nm_s_per_rad) * (s * self.kd_scale),
        )

    @staticmethod
    def of(robot: RobotSpec = A1, *, seed: int = 0) -> Imperfections:
        """The default imperfections of ``robot`` (its motors' torque limit), seeded."""
        return Imperfections(torque_limit_nm=robot.torque_limit_nm, seed=seed)

    @staticmethod
    def none(robot: RobotSpec = A1) -> Imperfections:
        """The ideal robot (the double): no noise, no bias, no delay, no mismatch; the
        torque limit is ``robot``'s (default: the A1's)."""
        zeros = {f.name: 0 for f in fields(Imperfections) if f.name != "seed"}
        zeros.update(
            torque_limit_nm=robot.torque_limit_nm,
            foot_friction=1.0,
            motor_strength_scale=1.0,
            kp_scale=1.0,
            kd_scale=1.0,
        )
        return Imperfections(**zeros)

    def is_ideal(self, robot: RobotSpec = A1) -> bool:
        """Is this :meth:`none` of ``robot`` (any seed)?"""
        return self == replace(Imperfections.none(robot), seed=self.seed)


class SensorModel:
    """Applies noise and biases to measured states (reproducible for a seed).

    Args:
        imp: the imperfections.
        robot: the robot (its numbers of legs and joints; default: the A1).
    """

    def __init__(self, imp: Imperfections, robot: RobotSpec = A1) -> None:
        self.imp = imp
        nj, nl = robot.n_joints, robot.n_legs
        self.rng = np.random.default_rng(imp.seed)
        r = self.rng
        self.gyro_bias = r.uniform(-1, 1, 3) * imp.gyro_bias_rad_s
        self.accel_bias = r.uniform(-1, 1, 3) * imp.accel_bias_m_s2
        self.force_offset = r.uniform(-1, 1, nl) * imp.foot_force_offset_n
        self.force_gain = 1.0 + r.uniform(-1, 1, nl) * imp.foot_force_gain_error

        # Unit normal draws for 3 + 3 + 3 + 12 + 12 + 4 = 37 channels (the A1's: gyro,
        # accelerometer, orientation, joint positions, velocities, foot forces), a block at
        # a time
        # (one generator call per block instead of six per step).
        n_channels = 9 + 2 * nj + nl
        self._q_noise = slice(9, 9 + nj)
        self._dq_noise = slice(9 + nj, 9 + 2 * nj)
        self._force_noise = slice(9 + 2 * nj, n_channels)
        self._noise = np.zeros((0, n_channels))
        self._row = 0
        self._scale = np.concatenate(
            [
                np.full(3, imp.gyro_noise_rad_s),
                np.full(3, imp.accel_noise_m_s2),
                np.full(3, imp.orientation_noise_rad),
                np.full(nj, imp.joint_position_noise_rad),
                np.full(nj, imp.joint_velocity_noise_rad_s),
                np.full(nl, imp.foot_force_noise_n),
            ]
        )

    def _draw(self) -> np.ndarray:
        if self._row >= self._noise.shape[0]:
            self._noise = self.rng.standard_normal((512, self._noise.shape[1])) * self._scale
            self._row = 0
        row = self._noise[self._row]
        self._row += 1
        return row

    def apply(self, state: RobotState, contact_threshold_n: float) -> RobotState:
        """A noisy copy of ``state``."""
        s = state.copy()
        readings = SensorReadings(
            time_s=s.time_s,
            step=s.step,
            quat_xyzw=s.base_quat_xyzw,
            rpy_rad=s.base_rpy_rad,
            gyro_rad_s=s.gyro_rad_s,
            accel_m_s2=s.accel_m_s2,
            q_rad=s.q_rad,
            dq_rad_s=s.dq_rad_s,
            tau_measured_nm=s.tau_measured_nm,
            tau_commanded_nm=s.tau_commanded_nm,
            foot_force_n=s.foot_force_n,
        )
        return self.noisy_state(readings, contact_threshold_n=contact_threshold_n)

    def noisy_state(self, readings: SensorReadings, *, contact_threshold_n: float) -> RobotState:
        """The noisy reading of noiseless sensor values, as a new state.

        The arrays of ``readings`` are never written to; those without noise (the torques,
        and the orientation when it has none) are used as they are, so pass arrays the new
        state may own.  ``readings.rpy_rad`` may be None: it is then computed when needed
        (with orientation noise it is always recomputed).  This is :meth:`apply` without
        building and copying an intermediate state, for the simulators' 500 Hz sensing.

        Args:
            readings: the noiseless readings.
            contact_threshold_n: foot force above which the contact flag is set, N.
        """
        imp = self.imp
        n = self._draw()
        quat_xyzw, rpy_rad = readings.quat_xyzw, readings.rpy_rad
        if imp.orientation_noise_rad > 0:
            quat_xyzw = _perturb_quat(quat_xyzw, n[6:9])
            rpy_rad = quat_to_rpy(quat_xyzw.tolist())
        elif rpy_rad is None:
            rpy_rad = quat_to_rpy(quat_xyzw.tolist())
        force = np.maximum(
            readings.foot_force_n * self.force_gain + self.force_offset + n[self._force_noise], 0.0
        )
        return RobotState(
            time_s=readings.time_s,
            step=readings.step,
            base_quat_xyzw=quat_xyzw,
            base_rpy_rad=rpy_rad,
            gyro_rad_s=readings.gyro_rad_s + self.gyro_bias + n[0:3],
            accel_m_s2=readings.accel_m_s2 + self.accel_bias + n[3:6],
            q_rad=readings.q_rad + n[self._q_noise],
            dq_rad_s=readings.dq_rad_s + n[self._dq_noise],
            tau_measured_nm=readings.tau_measured_nm,
            tau_commanded_nm=readings.tau_commanded_nm,
            foot_force_n=force,
            foot_contact=force > contact_threshold_n,
        )


def _perturb_quat(quat_xyzw: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    angle = math.sqrt(float(rotvec @ rotvec))
    if angle < 1e-12:
        return quat_xyzw
    # The quaternion product on Python floats: the same IEEE operations, one by one, as
    # on numpy scalars (np.sin / np.cos are kept: math's may differ in the last bit).
    sin_half = float(np.sin(angle / 2))
    x1, y1, z1 = (r / angle * sin_half for r in rotvec.tolist())
    w1 = float(np.cos(angle / 2))
    x2, y2, z2, w2 = np.asarray(quat_xyzw, float).tolist()
    out = np.array(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ]
    )
    return out / math.sqrt(float(out @ out))
