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
