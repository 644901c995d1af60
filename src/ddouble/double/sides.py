"""One side (real or double) as a robot + the shared controller, one control step at a time.

Both the networked runtime and the in-process lockstep use these, so that they produce
identical frames.  At step n a side measures its state X_n, computes the command for the
velocity set-point in force, and advances its robot to step n + 1; the frame of step n
carries X_n.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ddouble import backends
from ddouble.backends import RobotSetup
from ddouble.control.controller import Controller, ControllerConfig
from ddouble.double.discrepancy import state_vector
from ddouble.robot.interface import (
    GroundTruthSource,
    Movable,
    RobotInterface,
    TerrainSource,
    TrueBaseSource,
)
from ddouble.robot.robots.a1 import A1
from ddouble.robot.spec import RobotSpec
from ddouble.robot.types import Command, JointCommand, RobotState
from ddouble.sim.scenario import Scenario
from ddouble.sync import protocol as P


def double_extras(robot: RobotSpec = A1) -> tuple[str, ...]:
    """Extra values every side reports: true and estimated base, joint torques, planned
    stance (column names for ``robot``'s joints and legs)."""
    return (
        "true_x_m",
        "true_y_m",
        "true_z_m",
        "true_vx_m_s",
        "true_vy_m_s",
        "true_vz_m_s",
        "est_x_m",
        "est_y_m",
        "est_z_m",
        "est_vx_m_s",
        "est_vy_m_s",
        "est_vz_m_s",
        *robot.joint_columns("tau_{joint}_nm"),
        *robot.leg_columns("stance_{leg}"),
    )


def _ground_truth_extras(robot: RobotSpec) -> tuple[str, ...]:
    return (
        *robot.leg_columns("c_gt_{leg}"),
        *robot.leg_columns("sinking_{leg}_m"),
        *robot.leg_columns("k_gt_{leg}_n_m"),
        *robot.leg_columns("gt_contact_{leg}"),
    )


def real_extras(robot: RobotSpec = A1) -> tuple[str, ...]:
    """The real side's extras: :func:`double_extras` after the ground truth where known."""
    return (*_ground_truth_extras(robot), *double_extras(robot))


def source_names(robot: RobotSpec = A1) -> tuple[str, ...]:
    """Where :meth:`Side._extras` writes each value before picking the requested ones."""
    return (
        *_ground_truth_extras(robot),
        *(f"true_{axis}_m" for axis in "xyz"),
        *(f"true_v{axis}_m_s" for axis in "xyz"),
        *(f"est_{axis}_m" for axis in "xyz"),
        *(f"est_v{axis}_m_s" for axis in "xyz"),
        *robot.leg_columns("stance_{leg}"),
        *robot.joint_columns("tau_{joint}_nm"),
    )


#: The A1's extras (:func:`double_extras`, :func:`real_extras`).
_BASE_EXTRAS: tuple[str, ...] = double_extras(A1)
REAL_EXTRAS: tuple[str, ...] = real_extras(A1)
DOUBLE_EXTRAS: tuple[str, ...] = _BASE_EXTRAS
_SOURCE_NAMES: tuple[str, ...] = source_names(A1)


@dataclass(frozen=True, kw_only=True)
class SideSpec:
    """What a side runs.

    Attributes:
        scenario: the scenario (true terrain for the real side, derived ideal world for
            the double).
        backend: a backend name of :mod:`ddouble.backends` (``sim``, ``mujoco``,
            ``double``, ``a1``, …).
        imperfect: give the robot the real robot's imperfections (real side only).
        seed: seed of the imperfections.
        control_rate_hz: control rate.
        options: the backend's own options (e.g. the A1's ``address`` and ``confirm``).
        robot: the robot (default: the A1).
        imperfection_overrides: fields of the real robot's imperfections replaced.
        gui: show a simulated robot in its engine's viewer (paced to the wall clock).
    """

    scenario: Scenario
    backend: str = "sim"
    imperfect: bool = True
    seed: int = 0
    control_rate_hz: float = 500.0
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    options: Mapping[str, Any] = field(default_factory=dict)
    robot: RobotSpec = A1
    imperfection_overrides: Mapping[str, float] = field(default_factory=dict)
    gui: bool = False


def make_robot(spec: SideSpec) -> RobotInterface:
    """Build the robot of a side (a ``RobotInterface`` with ground truth where known).

    Raises:
        BackendError: an unknown backend or bad options (a ``ValueError``).
    """
    return backends.get(spec.backend).make_robot(
        RobotSetup(
            scenario=spec.scenario,
            imperfect=spec.imperfect,
            seed=spec.seed,
            control_rate_hz=spec.control_rate_hz,
            options=spec.options,
            robot=spec.robot,
            imperfection_overrides=spec.imperfection_overrides,
            gui=spec.gui,
        )
    )


class Side:
    """A robot driven by the shared controller, stepped by the caller."""

    def __init__(
        self,
        robot: RobotInterface,
        extras: tuple[str, ...],
        controller: Controller | None = None,
        control_rate_hz: float = 500.0,
        *,
        spec: RobotSpec | None = None,
    ) -> None:
        """``spec``: the robot's spec (default: the controller's, else the A1)."""
        if spec is None:
            spec = controller.robot if controller is not None else A1
        self.spec = spec
        self.robot = robot
        self.extras_names = extras
        self.controller = controller or Controller(
            ControllerConfig.for_robot(spec, control_rate_hz=control_rate_hz), robot=spec
        )
        self.dt_s = 1.0 / control_rate_hz
        names = _SOURCE_NAMES if spec is A1 else source_names(spec)
        # The layout of the source vector (:func:`source_names`), as slices.
        n_l, n_j = spec.n_legs, spec.n_joints
        b = 4 * n_l
        self._gt_slices = tuple(slice(k * n_l, (k + 1) * n_l) for k in range(4))
        self._true_slices = (slice(b, b + 3), slice(b + 3, b + 6))
        self._est_slices = (slice(b + 6, b + 9), slice(b + 9, b + 12))
        self._stance_slice = slice(b + 12, b + 12 + n_l)
        self._tau_slice = slice(b + 12 + n_l, b + 12 + n_l + n_j)
        index = {name: i for i, name in enumerate(names)}
        # Unknown names read the last slot, which stays 0.
        self._take = np.array([index.get(n, len(names)) for n in extras], dtype=np.intp)
        self._source = np.zeros(len(names) + 1)
        self._wants_gt = f"c_gt_{spec.legs[0]}" in extras
        # What the robot can tell beyond its measured state (a simulator's truth), once.
        self._true_base = robot.true_base_state if isinstance(robot, TrueBaseSource) else None
        self._ground_truth = robot.ground_truth if isinstance(robot, GroundTruthSource) else None
        self._terrain = robot.terrain if isinstance(robot, TerrainSource) else None
        self.state: RobotState | None = None
        self._prev_wall: float | None = None
        # Fell: the trunk came within 0.15 m of the ground, or tilted past 1 rad.  Under the
        # damping command the robot sits down by design: low, it has sat down, not fallen.
        self.fell = False
        self.sat_down = False

    def reset(self) -> RobotState:
        self.state = self.robot.reset()
        self.controller.reset()
        return self.state

    def shift_world(self, offset_world_m: np.ndarray) -> None:
        """Move the robot rigidly by ``offset_world_m`` (3,), m, and tell the controller
        (re-anchoring, :mod:`ddouble.double.anchor`).

        Raises:
            TypeError: the robot cannot be moved (only a simulated one can).
        """
        if not isinstance(self.robot, Movable):
            raise TypeError(
                f"{type(self.robot).__name__} cannot be moved: only a simulated "
                "double can be re-anchored"
            )
        self.robot.shift_world(offset_world_m)
        self.controller.shift_world(offset_world_m)

    def step(
        self,
        n: int,
        command: Command,
        damping: str = "",
        collapsibility: np.ndarray | None = None,
    ) -> P.State:
        """Run control step n with ``command``; return the frame of step n (state X_n).

        ``damping``: a reason to send the robot the damping command instead of the
        controller's (the safe stop with nobody left in charge).  ``collapsibility``: (4,)
        the newest Ĉ per foot, for the controller's support-loss reflex (None: none)."""
        assert self.state is not None, "reset() first"
        wall = time.monotonic()
        measured = self.state
        if damping:
            joint_cmd = JointCommand.damping_command(measured.q_rad, reason=damping)
        else:
            joint_cmd = self.controller.step(
                measured, command, n * self.dt_s, collapsibility=collapsibility
            )
        true = self._true_base() if self._true_base is not None else None
        extras = self._extras(measured, true)
        self.state = self.robot.step(joint_cmd)
        end = time.monotonic()
        loop_dt = wall - self._prev_wall if self._prev_wall is not None else 0.0
        self._prev_wall = wall
        if true is not None:
            pos = true.position_world_m
            tilt = max(abs(self.state.base_rpy_rad[0]), abs(self.state.base_rpy_rad[1]))
            terrain = self._terrain
            ground = terrain.nominal_height(*pos[:2]) if terrain is not None else 0.0
            low = pos[2] - ground < 0.15
            self.fell = self.fell or (low and not damping) or tilt > 1.0
            self.sat_down = self.sat_down or (low and bool(damping))
        return P.State(
            step=n,
            time_s=n * self.dt_s,
            wall_time_s=wall,
            loop_dt_s=loop_dt,
            compute_s=end - wall,
            vector=state_vector(measured),
            contact=measured.foot_contact.copy(),
            extras=extras,
        )

    def _extras(self, measured: RobotState, true) -> np.ndarray:
        """The extra values named in ``self.extras_names`` (0 where a value is unknown):
        one gather from a fixed-layout source vector (see :func:`source_names`)."""
        src = self._source
        src.fill(0.0)
        gt = self._ground_truth
        if gt is not None and self._wants_gt:
            g = gt()
            s0, s1, s2, s3 = self._gt_slices
            src[s0], src[s1], src[s2], src[s3] = (
                g.c_gt,
                g.sinking_m,
                g.k_gt_n_m,
                g.in_contact,
            )
        if true is not None:
            s0, s1 = self._true_slices
            src[s0], src[s1] = true.position_world_m, true.lin_vel_world_m_s
        tel = self.controller.telemetry
        if tel is not None:
            s0, s1 = self._est_slices
            src[s0], src[s1] = tel.estimate.position_world_m, tel.estimate.lin_vel_world_m_s
            src[self._stance_slice] = tel.phase.stance
        src[self._tau_slice] = measured.tau_measured_nm
        return src[self._take]

    def close(self) -> None:
        self.robot.close()


def command_message(step: int, command: Command, source: P.CommandSource) -> P.CommandMsg:
    return P.CommandMsg(
        step, command.vx_m_s, command.vy_m_s, command.yaw_rate_rad_s, command.body_height_m, source
    )


def command_from_message(msg: P.CommandMsg) -> Command:
    return Command(msg.vx_m_s, msg.vy_m_s, msg.yaw_rate_rad_s, msg.body_height_m)
