"""The 500 Hz locomotion controller shared by the real robot and its double.

``Controller.step(state, command, t) -> JointCommand`` is the one entry point: estimator →
gait → convex MPC (every few ticks, and at every contact change) → swing legs → WBC.
It never imports a simulator and never reads the wall clock: time is passed in, and the
optional ``timer`` (e.g. ``time.perf_counter``) is only used to report where time goes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ddouble.control.contact import ContactConfig, ContactLogic
from ddouble.control.estimator import BaseEstimate, EstimatorConfig, StateEstimator
from ddouble.control.gait import Gait, GaitScheduler, LegPhase, stand, trot
from ddouble.control.mpc import ConvexMPC, MPCConfig, MPCProblem, gravity_state
from ddouble.control.support import (
    SupportConfig,
    SupportMonitor,
    SupportReflex,
    SupportReport,
)
from ddouble.control.swing import (
    SwingConfig,
    nominal_foot_xy,
    raibert_foothold,
    searching_trajectory,
    swing_trajectory_values,
)
from ddouble.control.wbc import WBCConfig, WBCTargets, WholeBodyController
from ddouble.io.config import (
    check,
    freeze_tuple,
    non_negative,
    non_negative_seq,
    positive,
    positive_int,
    within,
)
from ddouble.robot.fastmath import (
    clamp,
    clip,
    clip_float,
    moment_sum,
    solve_small,
    wrap_angle,
)
from ddouble.robot.model import A1Model, KinematicsSnapshot, leg_kinematics
from ddouble.robot.robots.a1 import A1
from ddouble.robot.spec import GRAVITY_M_S2, RobotSpec
from ddouble.robot.types import Command, JointCommand, RobotState, quat_to_matrix

#: Constants of the step, built once.
_GRAVITY_ACC_L = (0.0, 0.0, -GRAVITY_M_S2)


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """Everything that tunes the controller.

    Attributes:
        control_rate_hz: rate at which ``step`` is called.
        gait_period_s: trot cycle duration.
        gait_duty: stance fraction of the trot.
        mpc_every_ticks: MPC re-solve period in control ticks (also at contact changes).
        stand_when_idle: switch to a four-legged stand when no motion is commanded.
        idle_delay_s: how long the command must be zero before standing.
        max_lin_acc_m_s2: rate limit applied to the commanded velocity.
        max_yaw_acc_rad_s2: rate limit applied to the commanded yaw rate.
        max_position_error_m: the integrated desired position stays this close.
        velocity_ki: integral gain on the horizontal velocity error, 1/s.
        velocity_integral_max_m_s: bound of the integral correction.
        max_yaw_error_rad: the integrated desired yaw stays this close.
        swing_kp_nm_per_rad: joint stiffness of swing legs (around the IK targets).
        swing_kd_nm_s_per_rad: joint damping of swing legs.
        stance_kd_nm_s_per_rad: joint damping of stance legs.
        swing_foot_kp: Cartesian stiffness of the swing-foot task, 1/s².
        swing_foot_kd: Cartesian damping of the swing-foot task, 1/s.
        base_kp: (6,) feedback on base position / orientation errors in the WBC, 1/s².
        base_kd: (6,) feedback on base velocity errors in the WBC, 1/s.
    """

    control_rate_hz: float = 500.0
    gait_period_s: float = 0.3
    gait_duty: float = 0.5
    mpc_every_ticks: int = 10
    stand_when_idle: bool = True
    idle_delay_s: float = 0.3
    max_lin_acc_m_s2: float = 2.0
    max_yaw_acc_rad_s2: float = 4.0
    max_position_error_m: float = 0.1
    velocity_ki: float = 1.0
    velocity_integral_max_m_s: float = 0.3
    max_yaw_error_rad: float = 0.3
    swing_kp_nm_per_rad: float = 40.0
    swing_kd_nm_s_per_rad: float = 1.5
    stance_kd_nm_s_per_rad: float = 0.0
    swing_foot_kp: float = 400.0
    swing_foot_kd: float = 40.0
    base_kp: tuple[float, ...] = (0.0, 0.0, 50.0, 50.0, 50.0, 0.0)
    base_kd: tuple[float, ...] = (5.0, 5.0, 10.0, 5.0, 5.0, 5.0)
    mpc: MPCConfig = field(default_factory=MPCConfig)
    wbc: WBCConfig = field(default_factory=WBCConfig)
    swing: SwingConfig = field(default_factory=SwingConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    support: SupportConfig = field(default_factory=SupportConfig)

    def __post_init__(self) -> None:
        freeze_tuple(self, "base_kp", "base_kd")
        positive(self, "control_rate_hz")
        positive(self, "gait_period_s")
        within(self, "gait_duty", 0.0, 1.0)
        positive_int(self, "mpc_every_ticks")
        ok = isinstance(self.stand_when_idle, bool)
        check(ok, self, "stand_when_idle", "a bool", self.stand_when_idle)
        for name in (
            "idle_delay_s",
            "max_lin_acc_m_s2",
            "max_yaw_acc_rad_s2",
            "max_position_error_m",
            "velocity_ki",
            "velocity_integral_max_m_s",
            "max_yaw_error_rad",
            "swing_kp_nm_per_rad",
            "swing_kd_nm_s_per_rad",
            "stance_kd_nm_s_per_rad",
            "swing_foot_kp",
            "swing_foot_kd",
        ):
            non_negative(self, name)
        non_negative_seq(self, "base_kp", 6)
        non_negative_seq(self, "base_kd", 6)
        for name, kind in (
            ("mpc", MPCConfig),
            ("wbc", WBCConfig),
            ("swing", SwingConfig),
            ("estimator", EstimatorConfig),
            ("contact", ContactConfig),
            ("support", SupportConfig),
        ):
            value = getattr(self, name)
            check(isinstance(value, kind), self, name, f"a {kind.__name__}", value)

    @staticmethod
    def for_robot(robot: RobotSpec, **changes: Any) -> ControllerConfig:
        """The default config with ``robot``'s default gains (swing-leg joint gains) and
        torque limit (the WBC's), then ``changes`` (field values)."""
        config = ControllerConfig(
            swing_kp_nm_per_rad=robot.swing_kp_nm_per_rad,
            swing_kd_nm_s_per_rad=robot.swing_kd_nm_s_per_rad,
            wbc=WBCConfig(torque_limit_nm=robot.torque_limit_nm),
        )
        return replace(config, **changes)


@dataclass
class ControllerTelemetry:
    """What the controller computed at its last step (for logs, plots and tests).

    Attributes:
        estimate: base state estimate.
        phase: gait phase of each leg.
        gait: active gait name.
        command: rate-limited velocity command actually tracked.
        desired_position_world_m: (3,) base position target.
        desired_velocity_world_m_s: (3,) base velocity target.
        desired_yaw_rad: yaw target.
        mpc_forces_world_n: (4, 3) MPC forces applied this tick.
        wbc_forces_world_n: (4, 3) WBC contact forces.
        foot_targets_world_m: (4, 3) swing-foot position targets (NaN for stance feet).
        mpc_solved: True if the MPC was solved at this tick.
        wbc_ok: True if the WBC QP met the torque limits.
        timings_s: seconds spent per stage (estimator, mpc, swing, wbc), when timed.
        support_phase: the support-loss reflex's phase (``idle`` when not engaged; see
            :mod:`ddouble.control.support`).
        support_braces: times so far the robot braced for a late foot.
        support_losses: feet so far found without support (the reflex caught the robot).
        support_handoffs: stances so far in which a felt foot's Ĉ reached
            ``lost_collapsibility`` (left to the velocity reflex, not caught).
        support_unloaded: stances so far in which a felt foot lost its load (its force far
            below the MPC's plan; caught only with ``act_on_unloaded``).
    """

    estimate: BaseEstimate
    phase: LegPhase
    gait: str
    command: Command
    desired_position_world_m: np.ndarray
    desired_velocity_world_m_s: np.ndarray
    desired_yaw_rad: float
    mpc_forces_world_n: np.ndarray
    wbc_forces_world_n: np.ndarray
    foot_targets_world_m: np.ndarray
    mpc_solved: bool
    wbc_ok: bool
    timings_s: dict[str, float]
    support_phase: str = "idle"
    support_braces: int = 0
    support_losses: int = 0
    support_handoffs: int = 0
    support_unloaded: int = 0


class Controller:
    """MPC + WBC trotting controller for a robot spec (default: the A1).

    Args:
        config: the tuning (default: :meth:`ControllerConfig.for_robot` of the robot).
        model: the robot's model (default: built from the robot's spec).
        timer: clock used only to report where time goes.
        robot: the robot (default: the model's, else the A1).
    """

    def __init__(
        self,
        config: ControllerConfig | None = None,
        model: A1Model | None = None,
        timer: Callable[[], float] | None = None,
        *,
        robot: RobotSpec | None = None,
    ) -> None:
        if robot is None:
            robot = model.robot if model is not None else A1
        elif model is not None and model.robot is not robot:
            raise ValueError(f"the model is of {model.robot.name}, not of {robot.name}")
        self.robot = robot
        self.config = cfg = config or ControllerConfig.for_robot(robot)
        self.model = model or A1Model(robot=robot)
        self._n_legs = robot.n_legs
        self._foot_radius_m = robot.foot_radius_m
        self._legs = leg_kinematics(robot)
        self._nominal_xy = nominal_foot_xy(robot)
        # Constants of the step, built once (read-only: copied where a step fills them in).
        self._nan_feet = np.full((robot.n_legs, 3), np.nan)
        self._nan_feet.flags.writeable = False
        self._dq_limit = robot.joint_velocity_limit_rad_s
        self._neg_dq_limit = -robot.joint_velocity_limit_rad_s
        self._neg_dq_limit.flags.writeable = False
        self.timer = timer
        self.dt_s = 1.0 / cfg.control_rate_hz
        self.estimator = StateEstimator(self.dt_s, cfg.estimator, foot_radius_m=robot.foot_radius_m)
        self.mpc = ConvexMPC(cfg.mpc)
        #: The MPC while the support-loss reflex holds the body (its own weights).
        self.hold_mpc = (
            ConvexMPC(replace(cfg.mpc, weights=cfg.support.hold_mpc_weights))
            if cfg.support.enabled
            else self.mpc
        )
        self.contact = ContactLogic(cfg.contact)
        self.wbc = WholeBodyController(cfg.wbc)
        self.support_monitor = SupportMonitor(robot.n_legs, cfg.support)
        self.support_reflex = SupportReflex(robot.n_legs, cfg.support)
        self.inertia_base = self.model.centroidal_inertia_base(robot.stand_joint_angles_rad)
        self._inv_inertia_base = np.linalg.inv(self.inertia_base)
        self.trot_gait: Gait = trot(cfg.gait_period_s, cfg.gait_duty)
        self._stand_gait: Gait = stand()  # (frozen: one instance serves every request)
        self._gains_key: tuple[tuple[float, ...], tuple[float, ...]] | None = None
        self._gains: tuple[list[float], list[float]] = ([], [])
        self._gain_patterns: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self.reset()

    def reset(self) -> None:
        """Forget all state; the next step re-initialises from the measurements."""
        self.gait = GaitScheduler(stand(), 0.0)
        self._ticks = 0
        self._cmd = Command()
        self._idle_since: float | None = 0.0
        self._p_des: np.ndarray | None = None
        self._yaw_des: float | None = None
        self._prev_stance = np.ones(self._n_legs, dtype=bool)
        self._liftoff = np.zeros((self._n_legs, 3))
        self._touchdown_target = np.zeros((self._n_legs, 3))
        self._last_support = np.zeros((self._n_legs, 3))
        self.contact.reset()
        self.support_monitor.reset()
        self.support_reflex.reset()
        self._forces = np.zeros((self._n_legs, 3))
        self._ground_z = 0.0
        self._vel_est = np.zeros(3)
        # (Python floats: updated per axis at every step.)
        self._vel_int = [0.0, 0.0, 0.0]
        self.telemetry: ControllerTelemetry | None = None
        self.fault: str = ""

    def support_figures(self) -> dict[str, int]:
        """The support-loss layer's run figures (:data:`~ddouble.control.support.SUPPORT_FIGURES`):
        braces for a late foot, feet caught as lost, stances handed to the velocity reflex
        (a felt foot whose ground gave way under it), stances in which a felt foot lost its
        load (its force far below the MPC's plan)."""
        return {
            "support_braces": self.support_reflex.braces,
            "support_losses": self.support_reflex.losses,
            "support_handoffs": self.support_monitor.handoffs,
            "support_unloaded": self.support_monitor.unloaded_stances,
        }

    # -- helpers -------------------------------------------------------------------------
    def shift_world(self, offset_world_m: np.ndarray) -> None:
        """Translate every world-frame position the controller keeps by ``offset_world_m``
        (3,), m, because the robot was moved rigidly by it (re-anchoring a simulated
        double): the state estimate, the desired position, swing lift-off points and
        touchdown targets, the ground height.  Velocities and the gait are unchanged."""
        d = np.asarray(offset_world_m, dtype=float).reshape(3)
        if self.estimator.initialized:
            self.estimator.shift(d)
        if self._p_des is not None:
            self._p_des = self._p_des + d
        self._liftoff += d
        self._last_support += d
        self._touchdown_target += d
        self._ground_z += float(d[2])

    def _now(self) -> float:
        return self.timer() if self.timer is not None else 0.0

    def _filter_command(self, command: Command) -> Command:
        dt, cfg = self.dt_s, self.config
        lin, yaw = cfg.max_lin_acc_m_s2 * dt, cfg.max_yaw_acc_rad_s2 * dt
        c = self._cmd
        self._cmd = Command(
            vx_m_s=c.vx_m_s + clamp(command.vx_m_s - c.vx_m_s, -lin, lin),
            vy_m_s=c.vy_m_s + clamp(command.vy_m_s - c.vy_m_s, -lin, lin),
            yaw_rate_rad_s=c.yaw_rate_rad_s
            + clamp(command.yaw_rate_rad_s - c.yaw_rate_rad_s, -yaw, yaw),
            body_height_m=c.body_height_m
            + clamp(command.body_height_m - c.body_height_m, -0.1 * dt, 0.1 * dt),
        )
        return self._cmd

    def _select_gait(self, command: Command, t_s: float) -> None:
        moving = not command.is_zero()
        if moving:
            self._idle_since = None
            self.gait.request(self.trot_gait, t_s)
        else:
            if self._idle_since is None:
                self._idle_since = t_s
            if self.config.stand_when_idle and t_s - self._idle_since >= self.config.idle_delay_s:
                self.gait.request(self._stand_gait, t_s)

    def _base_gains(self) -> tuple[list[float], list[float]]:
        """``base_kp`` and ``base_kd`` of the config as lists of Python numbers (the values
        numpy would use), converted again only when the config's tuples are replaced."""
        kp, kd = self.config.base_kp, self.config.base_kd
        cached = self._gains_key
        if cached is None or kp is not cached[0] or kd is not cached[1]:
            self._gains_key = (kp, kd)
            self._gains = (np.asarray(kp).tolist(), np.asarray(kd).tolist())
        return self._gains

    def _damping(self, state: RobotState, reason: str) -> JointCommand:
        self.fault = reason
        return JointCommand.damping_command(state.q_rad, reason=reason)

    # -- the step ------------------------------------------------------------------------
    def step(
        self,
        state: RobotState,
        command: Command,
        t_s: float,
        *,
        collapsibility: np.ndarray | None = None,
    ) -> JointCommand:
        """Compute the joint command for the measured ``state`` at time ``t_s``.

        Args:
            state: latest sensor readings.
            command: operator velocity command (heading frame).
            t_s: controller time, s (monotonic, from the caller's clock).
            collapsibility: (n_legs,) the estimator's newest Ĉ per foot, when there is
                one.  The support-loss layer (:mod:`ddouble.control.support`) engages on a
                foot that finds no ground; a felt foot whose Ĉ is high is only counted
                (``support_handoffs``): the velocity reflex acts on it.

        Returns:
            The joint command; a damping command (``damping=True``, with ``reason``) when
            the state is not finite.  A failed MPC solve falls back to sharing the weight
            among the stance feet, a failed WBC solve to Jᵀf torques (``telemetry``
            reports both).
        """
        if not state.is_finite():
            return self._damping(state, "non-finite robot state (NaN/inf in sensors)")
        cfg = self.config
        timings: dict[str, float] = {}
        t0 = self._now()

        reflex = self.support_reflex
        if reflex.phase != "idle":
            command = reflex.command(command)
        cmd = self._filter_command(command)
        if not reflex.active:
            self._select_gait(cmd, t_s)
        phase = self.gait.update(t_s)
        contact = self.contact.update(phase, state.foot_contact, self.trot_gait.stance_s)
        stance = contact.stance
        reports: list[SupportReport] = []
        if cfg.support.enabled:
            if reflex.phase != "idle":
                reflex.update_landings(t_s, state.foot_contact)
            # The MPC's plan in force now (world z: the normal on the controller's flat
            # ground), against the feet's measured normal forces.
            reports = self.support_monitor.update(
                t_s,
                phase.stance,
                state.foot_contact,
                stance,
                collapsibility,
                set(reflex.moves),
                force_n=state.foot_force_n,
                planned_force_n=self._forces[:, 2],
            )
            held = self.support_monitor.held
            if reflex.active or reports or held:
                # The reflex decides which feet are down: the doubtful ones are not, from
                # this tick on, nor the feet it is still moving; the held ones are.
                down = stance.tolist()
                for leg in held:
                    down[leg] = True
                for leg, move in reflex.moves.items():
                    down[leg] = move.landed
                for r in reports:
                    down[r.leg] = False
                stance = np.array(down, dtype=bool)
        # Early-touchdown feet are trusted little at first, like any fresh stance.
        est_progress = np.where(contact.early, 0.05, phase.progress)
        est_stance = stance
        if cfg.support.enabled:
            # A foot put in stance that has felt nothing yet is no measurement of the base:
            # it may be over a hole.
            est_stance = stance & np.array(self.support_monitor.felt(), dtype=bool)

        quat = state.base_quat_xyzw
        snap = self.model.update(quat, state.q_rad, self._vel_est, state.gyro_rad_s, state.dq_rad_s)
        rot = snap.rotation_world_base
        if not self.estimator.initialized:
            self.estimator.reset(snap.foot_offset_world_m)
        # The foot sphere rolls: its ground contact point, not its centre, is at rest.
        rel_vel = snap.foot_contact_velocity_world_m_s - self._vel_est
        est = self.estimator.update(
            rot, state.accel_m_s2, snap.foot_offset_world_m, rel_vel, est_stance, est_progress
        )
        self._vel_est = est.lin_vel_world_m_s
        p, v = est.position_world_m, est.lin_vel_world_m_s
        feet = p + snap.foot_offset_world_m
        if cfg.support.enabled:
            # Where each foot was last felt on the ground: where the reflex puts it back.
            felt_down = (stance & state.foot_contact).tolist()
            for i in range(self._n_legs):
                if felt_down[i]:
                    self._last_support[i] = feet[i]
            if reports or reflex.active:
                self._support_react(t_s, reports, feet, stance, p, v, state)
        t1 = self._now()
        timings["estimator"] = t1 - t0

        # Desired motion: integrate the command, stay close to where the robot is.
        yaw = float(state.base_rpy_rad[2])
        if self._yaw_des is None or self._p_des is None:
            self._yaw_des, self._p_des = yaw, p.copy()
        # (Scalar clamp: the same value as np.clip, without its ~5 µs of dispatch.)
        self._yaw_des = yaw + clamp(
            wrap_angle(self._yaw_des + cmd.yaw_rate_rad_s * self.dt_s - yaw),
            -cfg.max_yaw_error_rad,
            cfg.max_yaw_error_rad,
        )
        # (np.cos / np.sin as before; the products below on Python floats are the same
        # IEEE operations as on numpy scalars, only cheaper.)
        c, s = float(np.cos(yaw)), float(np.sin(yaw))
        # The 3-vector arithmetic of the desired motion on Python floats: element by
        # element the IEEE operations of the array form, in the same order (numpy's
        # per-call overhead on 3-element arrays cost more than the arithmetic).
        dt = self.dt_s
        px, py, _pz = p.tolist()
        vx, vy, _vz = v.tolist()
        vdx = c * cmd.vx_m_s - s * cmd.vy_m_s
        vdy = s * cmd.vx_m_s + c * cmd.vy_m_s
        v_des = np.array([vdx, vdy, 0.0])
        # Integral action on the velocity error removes the steady-state lag of the
        # single-rigid-body model (swing-leg reactions, foot rolling) at high speed.
        # It is kept in the heading frame so that it turns with the robot.
        vel_int = self._vel_int
        if self.gait.gait.duty < 1.0:
            ex, ey = vdx - vx, vdy - vy
            vel_int[0] += cfg.velocity_ki * (c * ex + s * ey) * dt
            vel_int[1] += cfg.velocity_ki * (-s * ex + c * ey) * dt
            norm = float(np.hypot(vel_int[0], vel_int[1]))
            if norm > cfg.velocity_integral_max_m_s:
                scale = cfg.velocity_integral_max_m_s / norm
                vel_int[:] = [x * scale for x in vel_int]
        else:
            vel_int[:] = [x * 0.99 for x in vel_int]
        ix, iy = vel_int[0], vel_int[1]
        # (v_des + [c ix − s iy, s ix + c iy, 0]; its z is 0.0 + 0.0.)
        vrx, vry = vdx + (c * ix - s * iy), vdy + (s * ix + c * iy)
        v_ref = np.array([vrx, vry, 0.0])
        pdx, pdy, _pdz = self._p_des.tolist()
        lim = cfg.max_position_error_m
        # p_des[:2] = p[:2] + clip(p_des[:2] + v_des[:2] dt − p[:2], −lim, lim).
        pdx = px + clip_float(pdx + vdx * dt - px, -lim, lim)
        pdy = py + clip_float(pdy + vdy * dt - py, -lim, lim)
        # Per-leg flags as Python lists: indexing 4-element numpy arrays one element at a
        # time, or reducing them, costs more than the logic.
        stance_l = stance.tolist()
        prev_l = self._prev_stance.tolist()
        down = [i for i in range(self._n_legs) if stance_l[i] and prev_l[i]]
        if down:
            heights = feet[:, 2].tolist()
            ground = sum(heights[i] for i in down) / len(down) - self._foot_radius_m
            self._ground_z += 0.02 * (ground - self._ground_z)
        moves = reflex.moves if reflex.active else {}
        if moves:
            # Hold the body still over the support the reflex is building: the feet that
            # stay or are put down (not the lost ones).
            support = [
                moves[i].end if i in moves else feet[i]
                for i in range(self._n_legs)
                if i not in reflex.lost and not (i in moves and moves[i].kind == "search")
            ] or [feet[i] for i in range(self._n_legs)]
            cx = sum(float(f[0]) for f in support) / len(support)
            cy = sum(float(f[1]) for f in support) / len(support)
            pdx = px + clip_float(cx - px, -lim, lim)
            pdy = py + clip_float(cy - py, -lim, lim)
            v_des = np.zeros(3)
            v_ref = np.zeros(3)
            vrx = vry = 0.0
        p_des = np.array([pdx, pdy, self._ground_z + cmd.body_height_m])
        self._p_des = p_des

        # Lift-off bookkeeping for swing trajectories (not of the feet the reflex moves:
        # it has its own trajectories for them).
        for i in range(self._n_legs):
            if prev_l[i] and not stance_l[i] and i not in moves:
                self._liftoff[i] = feet[i]
        contact_changed = stance_l != prev_l
        self._prev_stance = stance.copy()
        swinging = [i for i in range(self._n_legs) if not stance_l[i]]
        late_l = contact.late.tolist()

        # Footholds of legs in swing (needed by the MPC's lever arms and the swing legs).
        footholds = feet.copy()
        nominal_xy = self._nominal_xy
        for leg in swinging:
            if leg in moves:
                footholds[leg] = moves[leg].end
                continue
            if late_l[leg]:
                continue
            footholds[leg] = raibert_foothold(
                leg,
                p,
                yaw,
                v,
                v_des,
                cmd.yaw_rate_rad_s,
                float(phase.remaining_s[leg]),
                self.trot_gait.stance_s,
                cmd.body_height_m,
                self._ground_z,
                cfg.swing,
                nominal_xy_m=nominal_xy[leg],
                foot_radius_m=self._foot_radius_m,
            )

        mpc_solved = False
        if contact_changed or self._ticks % cfg.mpc_every_ticks == 0:
            mpc_solved = self._solve_mpc(
                state, snap, p, v, p_des, v_ref, cmd, footholds, feet, t_s, stance
            )
        for leg in swinging:
            self._forces[leg] = 0.0
        t2 = self._now()
        timings["mpc"] = t2 - t1

        # Swing feet: trajectory + Cartesian feedback.
        foot_acc = np.zeros((self._n_legs, 3))
        foot_targets = self._nan_feet.copy()
        swing_s = self.trot_gait.swing_s
        progress_l = phase.progress.tolist()
        swing_pos: dict[int, Sequence[float]] = {}
        swing_vel: dict[int, Sequence[float]] = {}
        if swinging:
            feet_l = feet.tolist()
            foot_vel_l = snap.foot_velocity_world_m_s.tolist()
            kp_foot, kd_foot = cfg.swing_foot_kp, cfg.swing_foot_kd
        for leg in swinging:
            if leg in moves:
                pos, vel, acc = moves[leg].at(t_s)
            elif late_l[leg]:
                pos, vel, acc = (
                    a.tolist()
                    for a in searching_trajectory(
                        self._touchdown_target[leg], float(contact.late_s[leg]), cfg.swing
                    )
                )
            else:
                pos, vel, acc = swing_trajectory_values(
                    self._liftoff[leg],
                    footholds[leg],
                    progress_l[leg],
                    swing_s,
                    cfg.swing,
                )
                self._touchdown_target[leg] = footholds[leg]
            foot_targets[leg] = pos
            swing_pos[leg], swing_vel[leg] = pos, vel
            # acc + kp (pos − foot) + kd (vel − foot velocity), per axis on floats.
            foot_acc[leg] = [
                a + kp_foot * (x - f) + kd_foot * (dx - df)
                for a, x, f, dx, df in zip(acc, pos, feet_l[leg], vel, foot_vel_l[leg], strict=True)
            ]
        t3 = self._now()
        timings["swing"] = t3 - t2

        # Base acceleration implied by the planned forces, plus feedback.
        mass = self.model.mass_kg
        com = snap.com_offset_world_m
        f_sum = np.add.reduce(self._forces, axis=0).tolist()  # (what .sum(axis=0) calls)
        torque = moment_sum(feet - (p + com), self._forces)
        ang_ff = (rot @ (self._inv_inertia_base @ (rot.T @ torque))).tolist()
        kp, kd = self._base_gains()
        omega_l = (rot @ state.gyro_rad_s).tolist()
        rot_err = _rotation_error(rot, self._yaw_des)
        # lin_acc = f_sum / m + g + kp (p_des − p) + kd (v_ref − v), and ang_acc = the
        # forces' angular acceleration + kp rot_err + kd (ω_des − ω): per axis on floats
        # (the operations of the array form, in its order).
        p_l, v_l = (px, py, _pz), (vx, vy, _vz)
        lin_acc = np.array(
            [
                f / mass + g + kp_i * (pd - p_i) + kd_i * (vr - v_i)
                for f, g, kp_i, pd, p_i, kd_i, vr, v_i in zip(
                    f_sum,
                    _GRAVITY_ACC_L,
                    kp[:3],
                    p_des.tolist(),
                    p_l,
                    kd[:3],
                    (vrx, vry, 0.0),
                    v_l,
                    strict=True,
                )
            ]
        )
        ang_acc = np.array(
            [
                a + kp_i * e + kd_i * (w_des - w)
                for a, kp_i, e, kd_i, w_des, w in zip(
                    ang_ff,
                    kp[3:],
                    rot_err,
                    kd[3:],
                    (0.0, 0.0, cmd.yaw_rate_rad_s),
                    omega_l,
                    strict=True,
                )
            ]
        )
        wbc = self.wbc.solve(
            snap,
            WBCTargets(stance, self._forces, lin_acc, ang_acc, foot_acc),
        )
        t4 = self._now()
        timings["wbc"] = t4 - t3

        joint_cmd = self._joint_command(
            state, snap, wbc.tau_nm, swinging, swing_pos, swing_vel, p_l, v_l, rot, omega_l
        )
        self.telemetry = ControllerTelemetry(
            estimate=est,
            phase=phase,
            gait=self.gait.gait.name,
            command=cmd,
            desired_position_world_m=p_des,
            desired_velocity_world_m_s=v_des,
            desired_yaw_rad=self._yaw_des,
            mpc_forces_world_n=self._forces.copy(),
            wbc_forces_world_n=wbc.forces_world_n,
            foot_targets_world_m=foot_targets,
            mpc_solved=mpc_solved,
            wbc_ok=wbc.ok,
            timings_s=timings,
            support_phase=reflex.phase,
            support_braces=reflex.braces,
            support_losses=reflex.losses,
            support_handoffs=self.support_monitor.handoffs,
            support_unloaded=self.support_monitor.unloaded_stances,
        )
        self._ticks += 1
        return joint_cmd

    def _support_react(
        self,
        t_s: float,
        reports: list[SupportReport],
        feet: np.ndarray,
        stance: np.ndarray,
        p: np.ndarray,
        v: np.ndarray,
        state: RobotState,
    ) -> None:
        """Hand the support monitor's ``reports`` to the reflex (see
        :mod:`ddouble.control.support`); when it starts, stop and stand at once."""
        reflex = self.support_reflex
        braces = reflex.braces
        # Where each foot would stop the body: under its hip, ahead by the capture-point
        # offset v·sqrt(h/g), on the ground.
        yaw = float(state.base_rpy_rad[2])
        c, s = np.cos(yaw), np.sin(yaw)
        lead = float(np.sqrt(max(self._cmd.body_height_m, 0.05) / GRAVITY_M_S2))
        capture = np.empty((self._n_legs, 3))
        for i, (ox, oy) in enumerate(self._nominal_xy):
            capture[i] = (
                p[0] + c * ox - s * oy + float(v[0]) * lead,
                p[1] + s * ox + c * oy + float(v[1]) * lead,
                self._ground_z + self._foot_radius_m,
            )
        reflex.react(
            t_s,
            reports,
            feet,
            self._last_support,
            stance,
            (float(v[0]), float(v[1])),
            float(state.base_rpy_rad[2]),
            [self.support_monitor.touchdown_s(i) for i in range(self._n_legs)],
            capture,
        )
        if reflex.braces != braces:
            # No ramp, no integral action left over; all four feet planned down.
            crouch = self.config.support.crouch_m
            self._cmd = Command(body_height_m=self._cmd.body_height_m - crouch)
            self._vel_int[:] = [0.0, 0.0, 0.0]
            self.gait = GaitScheduler(self._stand_gait, t_s)

    def _solve_mpc(
        self, state, snap, p, v, p_des, v_des, cmd, footholds, feet, t_s, stance_now
    ) -> bool:
        mcfg = self.mpc.config
        n, dt = mcfg.horizon, mcfg.dt_s
        com_off = snap.com_offset_world_m
        rpy = state.base_rpy_rad
        yaw = float(rpy[2])
        x0 = np.zeros(13)
        x0[0:3] = rpy
        x0[3:6] = p + com_off
        x0[6:9] = snap.rotation_world_base @ state.gyro_rad_s
        x0[9:12] = v
        x0[12] = gravity_state()
        k = np.arange(1, n + 1)[:, None]
        x_ref = np.zeros((n, 13))
        yaw_ref = yaw + wrap_angle(self._yaw_des - yaw)
        x_ref[:, 2] = yaw_ref + cmd.yaw_rate_rad_s * k[:, 0] * dt
        x_ref[:, 3:6] = p_des + com_off + v_des * (k * dt)
        x_ref[:, 8] = cmd.yaw_rate_rad_s
        x_ref[:, 9:12] = v_des
        x_ref[:, 12] = gravity_state()
        contact = self.gait.contact_schedule(t_s, dt, n)
        reflex = self.support_reflex
        if reflex.active:
            # Feet the reflex moves are planned down only once they are due to land.
            times = t_s + (np.arange(n) + 0.5) * dt
            for leg in reflex.moves:
                contact[:, leg] = times >= reflex.landing_time(leg)
        contact[0] = stance_now
        foot_world = np.where(stance_now[:, None], feet, footholds)
        # Lever arms from the CoM as it is predicted to move (not from the reference,
        # which may lead or lag the robot).
        com_pred = (p + com_off)[None, :] + v_des[None, :] * (k * dt)
        offsets = foot_world[None, :, :] - com_pred[:, None, :]
        mpc = self.hold_mpc if reflex.active else self.mpc
        sol = mpc.solve(
            MPCProblem(x0, x_ref, offsets, contact, self.model.mass_kg, self.inertia_base)
        )
        if sol.ok:
            self._forces = sol.forces_world_n[0].copy()
        else:
            # Keep the robot up: share its weight among the stance feet.
            n_st = max(int(stance_now.sum()), 1)
            self._forces = np.zeros((self._n_legs, 3))
            self._forces[stance_now, 2] = self.model.mass_kg * GRAVITY_M_S2 / n_st
        return sol.ok

    def _joint_gains(self, swinging: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Fresh (kp, kd) joint gains for the swinging legs (built from a cached pattern)."""
        cfg = self.config
        key = (
            tuple(swinging),
            cfg.swing_kp_nm_per_rad,
            cfg.swing_kd_nm_s_per_rad,
            cfg.stance_kd_nm_s_per_rad,
        )
        gains = self._gain_patterns.get(key)
        if gains is None:
            kp = np.zeros(self.robot.n_joints)
            kd = np.full(self.robot.n_joints, cfg.stance_kd_nm_s_per_rad)
            for leg in swinging:
                kp[3 * leg : 3 * leg + 3] = cfg.swing_kp_nm_per_rad
                kd[3 * leg : 3 * leg + 3] = cfg.swing_kd_nm_s_per_rad
            gains = self._gain_patterns[key] = (kp, kd)
        return gains[0].copy(), gains[1].copy()

    def _joint_command(
        self,
        state: RobotState,
        snap: KinematicsSnapshot,
        tau: np.ndarray,
        swinging: list[int],
        swing_pos: dict[int, Sequence[float]],
        swing_vel: dict[int, Sequence[float]],
        p_l: Sequence[float],
        v_l: Sequence[float],
        rot: np.ndarray,
        omega_l: Sequence[float],
    ) -> JointCommand:
        """Joint command: stance legs by torque, swing legs by PD around their IK targets.

        ``swing_pos`` / ``swing_vel`` are the swing feet's targets and ``p_l``, ``v_l``,
        ``omega_l`` the base position, velocity and world angular velocity, as floats.
        """
        q_des = state.q_rad.copy()
        dq_des = state.dq_rad_s.copy()
        kp, kd = self._joint_gains(swinging)
        inverse_kinematics = self._legs.inverse
        rot_t = rot.T
        px, py, pz = p_l
        vx, vy, vz = v_l
        wx, wy, wz = omega_l
        for leg in swinging:
            sl = slice(3 * leg, 3 * leg + 3)
            # lever = target − p; rel = target velocity − v − ω × lever, per axis on
            # floats (the operations of the array form and of fastmath.cross).
            tx, ty, tz = swing_pos[leg]
            lx, ly, lz = tx - px, ty - py, tz - pz
            q_des[sl] = inverse_kinematics(leg, rot_t @ np.array([lx, ly, lz]))
            fx, fy, fz = swing_vel[leg]
            rel_world = np.array(
                [
                    fx - vx - (wy * lz - wz * ly),
                    fy - vy - (wz * lx - wx * lz),
                    fz - vz - (wx * ly - wy * lx),
                ]
            )
            j_leg = rot_t @ snap.foot_jacobian_world[leg][:, 6 + 3 * leg : 9 + 3 * leg]
            try:
                dq_des[sl] = solve_small(j_leg, rot_t @ rel_world)
            except np.linalg.LinAlgError:
                dq_des[sl] = 0.0
        dq_des = clip(dq_des, self._neg_dq_limit, self._dq_limit)
        return JointCommand(
            tau_ff_nm=tau,
            q_des_rad=q_des,
            dq_des_rad_s=dq_des,
            kp_nm_per_rad=kp,
            kd_nm_s_per_rad=kd,
        )


def _rotation_error(rot: np.ndarray, yaw_des: float) -> list[float]:
    """World-frame orientation error (3 floats) towards level attitude at ``yaw_des``
    (small angle)."""
    c, s = np.cos(yaw_des), np.sin(yaw_des)
    # (A flat list reshaped: the same C-ordered matrix, built faster than from nested lists.)
    r_des = np.array([c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]).reshape(3, 3)
    e = (r_des @ rot.T).tolist()  # (element access on lists is much cheaper)
    return [0.5 * (e[2][1] - e[1][2]), 0.5 * (e[0][2] - e[2][0]), 0.5 * (e[1][0] - e[0][1])]


__all__ = ["Controller", "ControllerConfig", "ControllerTelemetry", "quat_to_matrix"]
