"""Headless PyBullet world with the A1 driven by joint torques.

The A1 is loaded with its URDF inertia (``URDF_USE_INERTIA_FROM_FILE``), its default joint
motors disabled, and torque control.  Joint commands (feed-forward torque + PD) are
evaluated at the physics rate, as the A1's motor drivers do, and clipped to ±33.5 N·m.
PyBullet reports the base pose at the trunk's centre of mass; this module converts to and
from the URDF trunk origin, which is the base frame of the rest of the code base.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pybullet as pb

from ddouble.robot.spec import GRAVITY_M_S2
from ddouble.robot.types import JointCommand, RobotState
from ddouble.sim.ground_truth import FootGroundTruth, GroundTruthTracker
from ddouble.sim.readings import TrueBaseState
from ddouble.sim.simulated_a1 import SimConfig, SimulatedA1
from ddouble.sim.terrain import BuiltTerrain, build_terrain

__all__ = ["PyBulletA1", "SimConfig", "TrueBaseState"]


def _command_rows(command: JointCommand) -> list[tuple[float, float, float, float, float]]:
    """Per joint ``(tau_ff, kp, q_des, kd, dq_des)`` of ``command`` as Python floats."""
    return list(
        zip(
            np.asarray(command.tau_ff_nm).tolist(),
            np.asarray(command.kp_nm_per_rad).tolist(),
            np.asarray(command.q_des_rad).tolist(),
            np.asarray(command.kd_nm_s_per_rad).tolist(),
            np.asarray(command.dq_des_rad_s).tolist(),
            strict=True,
        )
    )


class PyBulletA1(SimulatedA1):
    """The A1 in a headless PyBullet world; implements ``RobotInterface``."""

    def _init_engine(self) -> None:
        self.built_terrain: BuiltTerrain | None = None
        self._client: int | None = None
        self._mirror: _GuiMirror | None = None  # config.gui: the window

    # -- setup ---------------------------------------------------------------------------
    @property
    def client(self) -> int:
        """The PyBullet client id (after :meth:`reset`)."""
        self._require()
        return self._client

    def _connect(self) -> None:
        if self._client is not None:
            pb.disconnect(self._client)
        self._client = pb.connect(pb.DIRECT)
        c = self._client
        pb.setGravity(0, 0, -GRAVITY_M_S2, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / self.config.physics_rate_hz,
            numSolverIterations=self.config.solver_iterations,
            physicsClientId=c,
        )

    def build_ground(self) -> None:
        """Create the terrain (a rigid plane unless elements are given)."""
        self.built_terrain = build_terrain(self.terrain, self.client)

    def _load_robot(self) -> None:
        c = self.client
        flags = pb.URDF_USE_INERTIA_FROM_FILE
        self.robot_id = pb.loadURDF(
            str(self.robot.urdf_path()),
            [0, 0, 0.5],
            flags=flags,
            useFixedBase=False,
            physicsClientId=c,
        )
        name_to_index = {}
        link_to_index = {}
        for j in range(pb.getNumJoints(self.robot_id, physicsClientId=c)):
            info = pb.getJointInfo(self.robot_id, j, physicsClientId=c)
            name_to_index[info[1].decode()] = j
            link_to_index[info[12].decode()] = j  # (a link's index is its parent joint's)
        self.joint_ids = [name_to_index[n] for n in self.robot.joint_names]
        self.foot_link_ids = [link_to_index[f] for f in self.robot.foot_frames]
        self._foot_index = {link: i for i, link in enumerate(self.foot_link_ids)}
        # Default velocity motors would fight the torque commands.
        pb.setJointMotorControlArray(
            self.robot_id,
            self.joint_ids,
            pb.VELOCITY_CONTROL,
            forces=[0.0] * self.robot.n_joints,
            physicsClientId=c,
        )
        # PyBullet damps every link's velocity by default (0.04): the A1 would not be the
        # rigid body the controller models.
        for link in range(-1, pb.getNumJoints(self.robot_id, physicsClientId=c)):
            pb.changeDynamics(
                self.robot_id, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=c
            )
        imp = self.imperfections
        compliant = {}
        if imp.foot_contact_stiffness_n_m > 0:
            compliant = {
                "contactStiffness": imp.foot_contact_stiffness_n_m,
                "contactDamping": imp.foot_contact_damping_n_s_m,
            }
        for link in self.foot_link_ids:
            pb.changeDynamics(
                self.robot_id,
                link,
                lateralFriction=imp.foot_friction,
                physicsClientId=c,
                **compliant,
            )
        if self.imperfections.payload_kg:
            trunk_mass = pb.getDynamicsInfo(self.robot_id, -1, physicsClientId=c)[0]
            pb.changeDynamics(
                self.robot_id,
                -1,
                mass=trunk_mass + self.imperfections.payload_kg,
                physicsClientId=c,
            )
        # PyBullet reports the base pose of the trunk's *principal inertial frame*: shifted to
        # the centre of mass and rotated to diagonalise the URDF inertia tensor.
        info = pb.getDynamicsInfo(self.robot_id, -1, physicsClientId=c)
        self._inertial_pos_base, self._inertial_quat_base = info[3], info[4]
        self._inv_inertial = pb.invertTransform(info[3], info[4])

    def _require(self) -> None:
        if self._client is None:
            raise RuntimeError("simulation not started: call reset() first")

    def _yaw_quat_xyzw(self, yaw_rad: float) -> np.ndarray:
        return np.array(pb.getQuaternionFromEuler([0.0, 0.0, yaw_rad]))

    def reset(self) -> RobotState:
        """(Re)build the world, place the A1 standing, return the first state."""
        self._connect()
        self.build_ground()
        self._load_robot()
        pos, quat = self.start_base_pose()
        self.set_base_pose(pos, quat)
        q0 = self.start_joint_angles()
        for j, qj in zip(self.joint_ids, q0, strict=True):
            pb.resetJointState(self.robot_id, j, qj, 0.0, physicsClientId=self.client)
        self._start_run()
        self._active_rows = _command_rows(self._active_cmd)
        self._tracker = GroundTruthTracker(self.built_terrain, robot=self.robot)
        return self.read_state()

    def set_base_pose(self, position_world_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        """Place the trunk origin at ``position_world_m`` with orientation ``quat_xyzw``."""
        com, com_quat = pb.multiplyTransforms(
            list(position_world_m),
            list(quat_xyzw),
            self._inertial_pos_base,
            self._inertial_quat_base,
        )
        pb.resetBasePositionAndOrientation(
            self.robot_id, com, com_quat, physicsClientId=self.client
        )
        pb.resetBaseVelocity(self.robot_id, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def set_joint_angles(self, q_rad: np.ndarray) -> None:
        """Put the joints at ``q_rad`` (n_joints,), at rest (posing the robot for a picture)."""
        for joint_id, q in zip(self.joint_ids, np.asarray(q_rad, dtype=float), strict=True):
            pb.resetJointState(self.robot_id, joint_id, float(q), 0.0, physicsClientId=self.client)

    def shift_world(self, offset_world_m: np.ndarray) -> None:
        """Move the robot rigidly by ``offset_world_m`` (3,), m, world axes, keeping its
        orientation, base velocity and joint states (re-anchoring the double)."""
        c = self.client
        d = [float(x) for x in np.asarray(offset_world_m, dtype=float).reshape(3)]
        com, com_quat = pb.getBasePositionAndOrientation(self.robot_id, physicsClientId=c)
        v_com, w = pb.getBaseVelocity(self.robot_id, physicsClientId=c)
        moved = [com[0] + d[0], com[1] + d[1], com[2] + d[2]]
        pb.resetBasePositionAndOrientation(self.robot_id, moved, com_quat, physicsClientId=c)
        pb.resetBaseVelocity(self.robot_id, v_com, w, physicsClientId=c)

    # -- stepping ------------------------------------------------------------------------
    def _joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        states = pb.getJointStates(self.robot_id, self.joint_ids, physicsClientId=self.client)
        q = np.array([s[0] for s in states])
        dq = np.array([s[1] for s in states])
        return q, dq

    def _motor_torques(self, command: JointCommand, limit_nm: float) -> list[float]:
        """The motor drivers' torques (12,) for ``command`` at the current joint state.

        The values of ``command.torque(q, dq, limit_nm)`` (the same operations per joint,
        in the same order), computed on PyBullet's tuples: at the physics rate numpy's
        per-call overhead on 12-element arrays cost more than the arithmetic.
        """
        return self._torques_from_rows(_command_rows(command), limit_nm)

    def _torques_from_rows(
        self, rows: list[tuple[float, float, float, float, float]], limit_nm: float
    ) -> list[float]:
        """:meth:`_motor_torques` of a command already converted by :func:`_command_rows`.

        The clip is written as conditionals: the values of ``min(max(τ, lo), hi)`` (NaN
        propagates alike, an equal bound returns τ) without two builtin calls per joint.
        """
        states = pb.getJointStates(self.robot_id, self.joint_ids, physicsClientId=self.client)
        lo, hi = -limit_nm, limit_nm
        taus = [
            ff + kp * (q_des - s[0]) + kd * (dq_des - s[1])
            for (ff, kp, q_des, kd, dq_des), s in zip(rows, states, strict=True)
        ]
        return [lo if tau < lo else hi if tau > hi else tau for tau in taus]

    def _on_new_command(self) -> None:
        # Converted once when it takes effect (the drivers latch it then), not at every
        # physics step.
        self._active_rows = _command_rows(self._active_cmd)

    def _after_physics_steps(self) -> None:
        pass  # PyBullet's readings are of the integrated state already

    def _show(self) -> None:
        if self._mirror is None:
            self._mirror = _GuiMirror(self)
        self._mirror.update(self)

    def _physics_step_once(self) -> list[float]:
        c = self.client
        tau = self._torques_from_rows(self._active_rows, self.imperfections.torque_limit_nm)
        pb.setJointMotorControlArray(
            self.robot_id,
            self.joint_ids,
            pb.TORQUE_CONTROL,
            forces=tau,
            physicsClientId=c,
        )
        self.before_physics_step()
        pb.stepSimulation(physicsClientId=c)
        return tau

    def before_physics_step(self) -> None:
        """Apply the soft tiles' spring-damper forces for the coming physics step."""
        if self.built_terrain is not None and self.built_terrain.tiles:
            self.built_terrain.apply_springs(self.client)

    # -- sensing -------------------------------------------------------------------------
    def true_base_state(self) -> TrueBaseState:
        """Ground-truth base pose and velocity (trunk origin)."""
        c = self.client
        com, com_quat = pb.getBasePositionAndOrientation(self.robot_id, physicsClientId=c)
        v_com, w = pb.getBaseVelocity(self.robot_id, physicsClientId=c)
        pos, quat = pb.multiplyTransforms(com, com_quat, *self._inv_inertial)
        if quat[3] < 0:
            quat = [-x for x in quat]
        # Trunk-origin velocity v_com − ω × r, r = com − origin: scalar arithmetic on the
        # tuples PyBullet returns (the same operations as the 3-vector form).
        wx, wy, wz = w
        rx, ry, rz = com[0] - pos[0], com[1] - pos[1], com[2] - pos[2]
        return TrueBaseState(
            position_world_m=np.array(pos),
            quat_xyzw=np.array(quat),
            lin_vel_world_m_s=np.array(
                [
                    v_com[0] - (wy * rz - wz * ry),
                    v_com[1] - (wz * rx - wx * rz),
                    v_com[2] - (wx * ry - wy * rx),
                ]
            ),
            ang_vel_world_rad_s=np.array(w),
        )

    def foot_contact_forces(self) -> np.ndarray:
        """(4,) normal force on each foot, summed over its contact points, N."""
        # Summed on Python floats (the same additions, in the same order, as into a float64
        # array, without numpy's per-element access).
        forces = [0.0] * self.robot.n_legs
        index = self._foot_index
        for p in pb.getContactPoints(bodyA=self.robot_id, physicsClientId=self.client):
            leg = index.get(p[3])
            if leg is not None:
                forces[leg] += p[9]
        return np.array(forces)

    def ground_truth(self) -> FootGroundTruth:
        """Per-foot ground truth now (see :mod:`ddouble.sim.ground_truth`)."""
        return self._tracker.update(
            self.client, self.robot_id, self.foot_link_ids, self.foot_positions_world()
        )

    def foot_positions_world(self) -> np.ndarray:
        """(4, 3) true foot-centre positions."""
        states = pb.getLinkStates(
            self.robot_id,
            self.foot_link_ids,
            computeForwardKinematics=1,
            physicsClientId=self.client,
        )
        return np.array([s[4] for s in states])

    def close(self) -> None:
        """Disconnect from the physics server (and close the window, if any)."""
        try:
            if self._client is not None:
                pb.disconnect(self._client)
                self._client = None
        finally:
            if self._mirror is not None:
                self._mirror.close()
                self._mirror = None


class _GuiMirror:
    """PyBullet's GUI window showing a copy of a headless world (``SimConfig.gui``).

    The physics stays in its own DIRECT client, exactly as headless: stepping a GUI client
    costs about ten times more (every call goes through the window's thread).  The window
    holds the same robot and terrain; :meth:`update` copies the trunk pose, the joint angles
    and the soft tiles' sinking into it and points the camera at the trunk.
    """

    def __init__(self, sim: PyBulletA1) -> None:
        from ddouble.sim.viewer import ViewerUnavailable, require_display

        require_display()
        # The GUI chatters on standard output (OpenGL details, its threads) while it is
        # open: that goes to standard error, so that --json stays JSON.
        _flush_stdout()
        self._saved_stdout_fd = os.dup(1)
        os.dup2(2, 1)
        self.client = -1
        try:
            self.client = pb.connect(pb.GUI)
            if self.client < 0:
                raise ViewerUnavailable(
                    "PyBullet could not open its window (one GUI per process, and a display)"
                )
            self._build(sim)
        except (pb.error, ViewerUnavailable) as exc:
            self.close()
            raise ViewerUnavailable(f"--gui: {exc}") from None

    def _build(self, sim: PyBulletA1) -> None:
        c = self.client
        for flag in (pb.COV_ENABLE_GUI, pb.COV_ENABLE_SHADOWS):  # shadows: slow in software GL
            pb.configureDebugVisualizer(flag, 0, physicsClientId=c)
        built = build_terrain(sim.terrain, c)
        physics_tiles = list(sim.built_terrain.tiles) if sim.built_terrain else []
        self._tiles = list(zip(physics_tiles, built.tiles, strict=True))
        self.robot_id = pb.loadURDF(
            str(sim.robot.urdf_path()), flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c
        )
        names = {
            pb.getJointInfo(self.robot_id, j, physicsClientId=c)[1].decode(): j
            for j in range(pb.getNumJoints(self.robot_id, physicsClientId=c))
        }
        self._joints = [names[n] for n in sim.robot.joint_names]

    def update(self, sim: PyBulletA1) -> None:
        src, c = sim.client, self.client
        pos, orn = pb.getBasePositionAndOrientation(sim.robot_id, physicsClientId=src)
        pb.resetBasePositionAndOrientation(self.robot_id, pos, orn, physicsClientId=c)
        states = pb.getJointStates(sim.robot_id, sim.joint_ids, physicsClientId=src)
        for j, state in zip(self._joints, states, strict=True):
            pb.resetJointState(self.robot_id, j, state[0], physicsClientId=c)
        for body, shown in self._tiles:
            sink = pb.getJointState(body, 0, physicsClientId=src)[0]
            pb.resetJointState(shown, 0, sink, physicsClientId=c)
        pb.resetDebugVisualizerCamera(1.2, 50.0, -25.0, list(pos), physicsClientId=c)

    def close(self) -> None:
        try:
            if self.client >= 0:
                pb.disconnect(self.client)
        finally:
            _flush_stdout()
            os.dup2(self._saved_stdout_fd, 1)
            os.close(self._saved_stdout_fd)


def _flush_stdout() -> None:
    """Flush Python's and C's standard output buffers (PyBullet prints with printf)."""
    sys.stdout.flush()
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass
