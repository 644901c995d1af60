"""ROS 2 ``/cmd_vel`` as the operator's input (``ddouble ros2-bridge --cmd-vel``).

A :class:`CmdVelInput` turns the ``geometry_msgs/Twist`` messages a ROS 2 node publishes
on ``/cmd_vel`` into :class:`~ddouble.runs.teleop.VelocityTarget` inputs of
:func:`~ddouble.runs.teleop.run_teleop`, which sends them to the synchronizer as the
operator (authenticated by the session token, clamped to the operator's limits, and again
on the real side).  ROS's ``/cmd_vel`` has no stop message: a publisher that goes quiet
for ``timeout_s`` (default 0.5 s, as ROS base drivers commonly do) is taken as a stop, sent
once.  A Twist with a NaN or infinite field is a stop too, and counted.
"""

from __future__ import annotations

import time
from typing import Any

from ddouble.runs.teleop import InputSource, VelocityTarget

#: How long ``/cmd_vel`` may stay quiet before it counts as a stop, s.
CMD_VEL_TIMEOUT_S = 0.5
#: The longest quiet time allowed: the teleop loop re-sends the last command, so the real
#: side's own operator timeout never fires while the bridge lives.
MAX_CMD_VEL_TIMEOUT_S = 1.0


class CmdVelInput(InputSource):
    """``/cmd_vel`` Twists as operator inputs.

    Args:
        reader: a :class:`ddouble.report.ros2.CmdVelReader` (or anything with ``take()``
            returning (vx, vy, yaw rate) tuples and ``received`` / ``rejected`` counts).
        timeout_s: quiet time after which a stop is sent, s.
        poll_s: how often the reader is polled while waiting, s.

    Attributes:
        stale_stops: stops sent because ``/cmd_vel`` went quiet.
    """

    def __init__(
        self, reader: Any, timeout_s: float = CMD_VEL_TIMEOUT_S, poll_s: float = 0.002
    ) -> None:
        if not 0 < timeout_s <= MAX_CMD_VEL_TIMEOUT_S:
            raise ValueError(
                f"the /cmd_vel timeout must be in (0, {MAX_CMD_VEL_TIMEOUT_S:g}] s, got {timeout_s}"
            )
        self.reader = reader
        self.timeout_s = timeout_s
        self.poll_s = poll_s
        self._last_s: float | None = None
        self._stopped = True  # nothing to stop before the first message
        self.stale_stops = 0

    def read(self, timeout_s: float) -> list[VelocityTarget]:
        deadline = time.monotonic() + timeout_s
        while True:
            got = self.reader.take()
            now = time.monotonic()
            if got:
                self._last_s, self._stopped = now, False
                return [VelocityTarget(*v) for v in got]
            if not self._stopped and self._last_s is not None:
                if now - self._last_s >= self.timeout_s:
                    self._stopped = True
                    self.stale_stops += 1
                    return [VelocityTarget()]
            if now >= deadline:
                return []
            time.sleep(min(self.poll_s, max(0.0, deadline - now)))
