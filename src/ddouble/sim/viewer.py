"""Watching a simulated robot live (``--gui``): the engine's own viewer, paced to the clock.

:class:`~ddouble.sim.simulated_a1.SimConfig` ``gui=True`` opens PyBullet's GUI window
(the world is built in it) or MuJoCo's passive viewer.  The camera follows the trunk; the
simulation is held back to the wall clock, so that a second of simulated time takes a
second to watch.  Physics is the same as headless: only the drawing and the pacing differ.

A viewer needs a display: :func:`require_display` says so in one line before anything
starts (headless, render a video after the run instead: ``--video FILE.gif``).
"""

from __future__ import annotations

import os
import sys
import time


class ViewerUnavailable(RuntimeError):
    """No display to open a viewer on (the message says what to do instead)."""


def require_display() -> None:
    """Raise :class:`ViewerUnavailable` unless a window can be opened (Linux: ``DISPLAY``
    or ``WAYLAND_DISPLAY`` set; other systems are assumed to have a desktop)."""
    if not sys.platform.startswith("linux"):
        return
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return
    raise ViewerUnavailable(
        "--gui needs a display and DISPLAY is not set: run it on a desktop or over ssh -X "
        "(headless, render the run afterwards with --video FILE.gif)"
    )


#: How often the viewer is redrawn, Hz of simulated (= wall) time.
VIEWER_RATE_HZ = 30.0


class ClockPacer:
    """Holds a simulation back to the wall clock: :meth:`wait` sleeps until ``sim_time_s``
    of simulated time have passed in wall time since the first call (never ahead)."""

    def __init__(self) -> None:
        self._start: float | None = None

    def wait(self, sim_time_s: float) -> None:
        now = time.monotonic()
        if self._start is None:
            self._start = now - sim_time_s
            return
        ahead = self._start + sim_time_s - now
        if ahead > 0:
            time.sleep(ahead)
