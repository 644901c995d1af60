"""Watching a simulated robot live (``--gui``): the engine's own viewer, paced to the clock.

:class:`~ddouble.sim.simulated_a1.SimConfig` ``gui=True`` opens PyBullet's GUI window
(the world is built in it) or MuJoCo's passive viewer.  The camera follows the trunk; the
simulation is held back to the wall clock, so that a second of simulated time takes a
second to watch.  Physics is the same as headless: only the drawing and the pacing differ
(PyBullet's window shows a copy of the headless world, see
:class:`~ddouble.sim.pybullet_world.PyBulletA1`).

A viewer needs a display: :func:`require_display` says so in one line before anything
starts (headless, render a video after the run instead: ``--video FILE.gif``).  In
MuJoCo's viewer a user can also push the robot with the mouse (its own perturbation tool):
that changes the run, as a push on a real robot would.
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
    if os.environ.get("WAYLAND_DISPLAY"):
        return
    display = os.environ.get("DISPLAY")
    if not display:
        raise ViewerUnavailable(
            "--gui needs a display and DISPLAY is not set: run it on a desktop or over ssh "
            "-X (headless, render the run afterwards with --video FILE.gif)"
        )
    if not _x_display_opens():
        raise ViewerUnavailable(
            f"--gui cannot open the display {display!r} (is the X server running, and may "
            "you use it?); headless, render the run afterwards with --video FILE.gif"
        )


def _x_display_opens() -> bool:
    """Whether Xlib can open ``DISPLAY`` (True when Xlib itself is missing: the viewer then
    says what is wrong)."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("X11")
    if name is None:
        return True
    try:
        xlib = ctypes.CDLL(name)
    except OSError:
        return True
    xlib.XOpenDisplay.restype = ctypes.c_void_p
    xlib.XOpenDisplay.argtypes = [ctypes.c_char_p]
    xlib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    handle = xlib.XOpenDisplay(None)
    if not handle:
        return False
    xlib.XCloseDisplay(handle)
    return True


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
