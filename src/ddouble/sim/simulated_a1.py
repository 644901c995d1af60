"""What the simulated A1 is in every physics engine: its settings, the bookkeeping of a run
(step counters, the delayed command queue, sensor noise), the sensing, and the hooks an
engine implements (:class:`SimulatedA1`)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ddouble.io.config import check, finite, freeze_tuple, non_negative, positive_int
from ddouble.robot.model import leg_kinematics
from ddouble.robot.robots.a1 import A1
from ddouble.robot.spec import RobotSpec
from ddouble.robot.types import JointCommand, RobotState
from ddouble.sim.ground_truth import FootGroundTruth
from ddouble.sim.imperfections import Imperfections, SensorModel
from ddouble.sim.readings import RobotTruth, TrueBaseState
from ddouble.sim.sensing import measure_state
from ddouble.sim.terrain import Terrain


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Settings of the simulated world.

    Attributes:
        physics_rate_hz: physics integration rate.
        control_rate_hz: rate at which :meth:`SimulatedA1.step` is called.
        solver_iterations: PyBullet constraint-solver iterations per step.
        start_xy_m: initial base position on the ground plane.
        start_yaw_rad: initial heading.
        start_joint_angles_rad: (n_joints,) initial joints (None: the robot's stand pose);
            the base is placed so feet touch down.
        contact_threshold_n: foot force above which the contact flag is set (15 N: above
            the foot sensors' noise and offsets, below a landing foot's load).
        gui: show the world in the engine's viewer, paced to the wall clock (needs a
            display; see :mod:`ddouble.sim.viewer`).
    """

    physics_rate_hz: float = 1000.0
    control_rate_hz: float = 500.0
    solver_iterations: int = 30
    start_xy_m: tuple[float, float] = (0.0, 0.0)
    start_yaw_rad: float = 0.0
    start_joint_angles_rad: np.ndarray | None = None
    contact_threshold_n: float = 15.0
    gui: bool = False

    def __post_init__(self) -> None:
        if self.physics_rate_hz <= 0 or self.control_rate_hz <= 0:
            raise ValueError("physics_rate_hz and control_rate_hz must be positive")
        ratio = self.physics_rate_hz / self.control_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"physics_rate_hz ({self.physics_rate_hz}) must be an integer multiple of "
                f"control_rate_hz ({self.control_rate_hz})"
            )
        positive_int(self, "solver_iterations")
        freeze_tuple(self, "start_xy_m")
        xy = self.start_xy_m
        ok = isinstance(xy, tuple) and len(xy) == 2 and all(np.isfinite(v) for v in xy)
        check(ok, self, "start_xy_m", "two finite numbers", xy)
        finite(self, "start_yaw_rad")
        non_negative(self, "contact_threshold_n")
        check(isinstance(self.gui, bool), self, "gui", "True or False", self.gui)
        q = self.start_joint_angles_rad
        ok = q is None or (np.ndim(q) == 1 and bool(np.all(np.isfinite(q))))
        check(ok, self, "start_joint_angles_rad", "None or a vector of finite angles", q)

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.physics_rate_hz / self.control_rate_hz)


class SimulatedA1(ABC):
    """The A1 in a headless physics engine; implements ``RobotInterface``.

    The base class keeps a run's bookkeeping (control and physics step counters, the
    commands waiting out the actuator delay, the last torques), reads the sensors and steps
    the control period; an engine implements the hooks: its attributes
    (:meth:`_init_engine`), building the world
    (:meth:`reset`), the physics step (:meth:`_physics_step_once`) and the readings of its
    state (:meth:`true_base_state`, :meth:`_joint_states`, :meth:`foot_contact_forces`,
    :meth:`foot_positions_world`, :meth:`ground_truth`).
    """

    def __init__(
        self,
        config: SimConfig | None = None,
        terrain: Terrain | None = None,
        imperfections: Imperfections | None = None,
        *,
        robot: RobotSpec = A1,
    ) -> None:
        #: The robot simulated (its URDF, names, stand pose, foot radius).
        self.robot = robot
        self.config = config or SimConfig()
        self.terrain = terrain or Terrain()
        self.imperfections = imperfections or Imperfections.none()
        self.control_rate_hz = self.config.control_rate_hz
        self._sensors: SensorModel | None = None
        self._start_run()
        self._init_engine()

    # -- bookkeeping ---------------------------------------------------------------------
    def _start_run(self) -> None:
        """Zero the counters and the command queue; draw this run's sensor biases and
        timing jitter afresh (from the imperfections' seed)."""
        self._step = 0
        self._physics_step = 0
        self._last_tau = np.zeros(self.robot.n_joints)
        self._last_cmd = JointCommand()
        self._active_cmd = JointCommand()
        self._incoming: list[tuple[int, JointCommand]] = []
        self._prev_vel_world: np.ndarray | None = None
        self.time_s = 0.0
        imp = self.imperfections
        self._sensors = None if imp.is_ideal(self.robot) else SensorModel(imp, self.robot)
        self._timing_rng = np.random.default_rng(imp.seed + 1)
        self._late_draws: list[float] = []
        self._late_row = 0
        self._pacer = None  # (config.gui: holds the run to the wall clock, from its start)

    def _late_command(self) -> bool:
        """Does this tick's command arrive one physics step late (a 5 % jitter draw)?

        The uniform draws come from a block of the generator's output consumed in order:
        the same values as one ``random()`` call per tick, without its per-call cost.
        """
        if self._late_row >= len(self._late_draws):
            self._late_draws = self._timing_rng.random(512).tolist()
            self._late_row = 0
        u = self._late_draws[self._late_row]
        self._late_row += 1
        return u < self.imperfections.late_command_probability

    def _take_due_commands(self) -> bool:
        """Make the commands whose delay is over active (the latest wins); True if any."""
        if not (self._incoming and self._incoming[0][0] <= self._physics_step):
            return False
        while self._incoming and self._incoming[0][0] <= self._physics_step:
            self._active_cmd = self._incoming.pop(0)[1]
        return True

    # -- placing -------------------------------------------------------------------------
    def ground_height_at(self, x_m: float, y_m: float) -> float:
        """Nominal height of the ground surface at (x, y), m."""
        return self.terrain.nominal_height(x_m, y_m)

    def start_joint_angles(self) -> np.ndarray:
        """(n_joints,) joint angles at reset: the config's, else the robot's stand pose."""
        q = self.config.start_joint_angles_rad
        return np.asarray(self.robot.stand_joint_angles_rad if q is None else q, float)

    def start_base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Trunk origin (3,) and quaternion (x, y, z, w) at reset: feet just touching the
        ground below."""
        q = self.start_joint_angles()
        forward = leg_kinematics(self.robot).forward
        lowest = min(forward(i, q[3 * i : 3 * i + 3])[2] for i in range(self.robot.n_legs))
        z = (
            -lowest
            + self.robot.foot_radius_m
            + self.ground_height_at(*self.config.start_xy_m)
            + 1e-3
        )
        quat = self._yaw_quat_xyzw(self.config.start_yaw_rad)
        return np.array([*self.config.start_xy_m, z]), quat

    # -- stepping ------------------------------------------------------------------------
    def step(self, command: JointCommand) -> RobotState:
        """Apply ``command`` for one control period (PD evaluated every physics step)."""
        self._require()
        imp = self.imperfections
        self._last_cmd = command
        delay = imp.actuator_delay_physics_steps
        if imp.late_command_probability and self._late_command():
            delay += 1
        self._incoming.append((self._physics_step + delay, imp.motor_command(command)))
        tau: np.ndarray | list[float] = []
        for _ in range(self.config.substeps):
            if self._take_due_commands():
                self._on_new_command()
            tau = self._physics_step_once()
            self._physics_step += 1
        self._after_physics_steps()
        # Only the last physics step's torques are reported (as measured torques).
        self._last_tau = np.array(tau, dtype=float)
        self._step += 1
        self.time_s = self._step / self.config.control_rate_hz
        if self.config.gui:
            self._show_and_pace()
        return self.read_state()

    def _show_and_pace(self) -> None:
        from ddouble.sim.viewer import VIEWER_RATE_HZ, ClockPacer

        if self._pacer is None:
            self._pacer = ClockPacer()
        if self._step % max(1, round(self.config.control_rate_hz / VIEWER_RATE_HZ)) == 0:
            self._show()
            self._pacer.wait(self.time_s)

    def _show(self) -> None:  # noqa: B027 (an engine without a viewer draws nothing)
        """Redraw the viewer (``config.gui``), the camera on the trunk."""

    # -- sensing -------------------------------------------------------------------------
    def read_state(self) -> RobotState:
        """Sensor readings: IMU, encoders, foot forces (with the imperfections' noise)."""
        true = self.true_base_state()
        q, dq = self._joint_states()
        truth = RobotTruth(
            time_s=self.time_s,
            step=self._step,
            base=true,
            prev_lin_vel_world_m_s=self._prev_vel_world,
            dt_s=1.0 / self.config.control_rate_hz,
            q_rad=q,
            dq_rad_s=dq,
            foot_force_n=self.foot_contact_forces(),
            tau_applied_nm=self._last_tau,
            tau_commanded_nm=self._last_cmd.tau_ff_nm,
        )
        state = measure_state(
            truth, contact_threshold_n=self.config.contact_threshold_n, sensors=self._sensors
        )
        self._prev_vel_world = true.lin_vel_world_m_s
        return state

    # -- engine hooks --------------------------------------------------------------------
    @abstractmethod
    def _init_engine(self) -> None:
        """Set the engine's attributes, before any world exists (end of ``__init__``)."""

    @abstractmethod
    def reset(self) -> RobotState:
        """(Re)build the world, place the A1 standing, call :meth:`_start_run`, return the
        first state."""

    @abstractmethod
    def build_ground(self) -> None:
        """Create the terrain in the engine."""

    @abstractmethod
    def close(self) -> None:
        """Release the engine."""

    @abstractmethod
    def _require(self) -> None:
        """Raise RuntimeError if the world is not built (before :meth:`reset`)."""

    @abstractmethod
    def _yaw_quat_xyzw(self, yaw_rad: float) -> np.ndarray:
        """(4,) quaternion (x, y, z, w) of a rotation by ``yaw_rad`` about z."""

    @abstractmethod
    def set_base_pose(self, position_world_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        """Place the trunk origin at ``position_world_m`` (3,) with orientation
        ``quat_xyzw`` (4,), at rest."""

    @abstractmethod
    def _physics_step_once(self) -> np.ndarray | list[float]:
        """Apply ``self._active_cmd``'s clipped torques and the terrain's forces, integrate
        one physics step; return the (12,) torques applied, N·m."""

    @abstractmethod
    def _on_new_command(self) -> None:
        """``self._active_cmd`` has just changed (its delay is over)."""

    @abstractmethod
    def _after_physics_steps(self) -> None:
        """The control period's physics steps are done."""

    @abstractmethod
    def _joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """(12,) joint positions, rad, and (12,) velocities, rad/s."""

    @abstractmethod
    def true_base_state(self) -> TrueBaseState:
        """Ground-truth base pose and velocity (trunk origin, world frame)."""

    @abstractmethod
    def foot_contact_forces(self) -> np.ndarray:
        """(4,) normal force on each foot, summed over its contact points, N."""

    @abstractmethod
    def foot_positions_world(self) -> np.ndarray:
        """(4, 3) true foot-centre positions, m."""

    @abstractmethod
    def ground_truth(self) -> FootGroundTruth:
        """Per-foot ground truth now (see :mod:`ddouble.sim.ground_truth`)."""
