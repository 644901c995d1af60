"""The one boundary between a controller loop and a robot (simulated, emulated or real)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from ddouble.robot.types import JointCommand, RobotState


@runtime_checkable
class RobotInterface(Protocol):
    """A robot driven at a fixed control rate.

    ``reset`` returns the first state; each ``step`` applies a joint command for one
    control period and returns the state measured at the next control tick.
    """

    control_rate_hz: float

    def reset(self) -> RobotState:
        """Bring the robot to its start condition and return the first measured state."""
        ...

    def step(self, command: JointCommand) -> RobotState:
        """Apply ``command`` for one control period; return the next measured state."""
        ...

    def close(self) -> None:
        """Release the robot (disconnect, stop threads)."""
        ...


# --- Capabilities a robot may have beyond the interface (checked with ``isinstance``) -----


@runtime_checkable
class TrueBaseSource(Protocol):
    """A robot whose true base state is known (a simulator's; a real robot has none)."""

    def true_base_state(self):
        """The true base pose and velocity (``position_world_m`` (3,),
        ``lin_vel_world_m_s`` (3,), …) at the current step."""
        ...


@runtime_checkable
class GroundTruthSource(Protocol):
    """A robot that knows each foot's true ground: collapsibility, sinking, stiffness."""

    def ground_truth(self):
        """Per-foot ground truth at the current step (``c_gt``, ``sinking_m``,
        ``k_gt_n_m``, ``in_contact``: (4,) each, leg order FL, FR, RL, RR)."""
        ...


@runtime_checkable
class TerrainSource(Protocol):
    """A robot standing on a known terrain (``terrain.nominal_height(x_m, y_m)``, m)."""

    terrain: object


@runtime_checkable
class FootPositionSource(Protocol):
    """A robot whose true foot positions are known (a simulator's)."""

    def foot_positions_world(self):
        """True foot positions, (4, 3) m, world frame, leg order FL, FR, RL, RR."""
        ...


@runtime_checkable
class FaultSource(Protocol):
    """A robot whose link can latch a safety fault (a hardware link's damping)."""

    @property
    def fault(self) -> str:
        """Why the robot was put in damping ("" while it was not)."""
        ...


@runtime_checkable
class OperatorInput(Protocol):
    """A robot that carries its own operator input (the A1's wireless remote)."""

    def operator_command(self):
        """The operator's velocity command now (a ``Command``), or None when the operator
        asks for nothing (the multiplexer's other sources keep the robot)."""
        ...


@runtime_checkable
class Movable(Protocol):
    """A robot that can be moved rigidly (a simulated double being re-anchored)."""

    def shift_world(self, offset_world_m) -> None:
        """Move base and feet by ``offset_world_m`` (3,), m, keeping orientation,
        velocities and joints."""
        ...
