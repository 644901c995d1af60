"""Operator input: drive the real robot from the keyboard, as the multiplexer's ``operator``.

``ddouble teleop --connect HOST:PORT`` joins a running session's synchronizer as an
OPERATOR (it needs the session token, like every role that steers) and sends the operator
command 20 times a second.  The real side's multiplexer ranks it below the reflex and the
safe stop and above the scenario's script, and drops it 0.5 s after the last one
(``MuxConfig.timeouts_s["operator"]``): a teleop that dies or loses its link stops the
robot instead of leaving it walking.  Every commanded field is clamped again on the real
side.

Keys (:data:`KEYMAP`): ``w``/``s`` forward/back, ``a``/``d`` left/right, ``q``/``e`` turn
left/right, ``r``/``f`` body up/down, space: stop (zero velocity), ``x`` or Ctrl-C: quit
(a stop is sent first).  The screen shows the key map, the command being sent, the command
the real robot executes (and which source won: a reflex overrides the operator), and Ĉ per
foot from the estimator.

Input comes from an :class:`InputSource`: :class:`TerminalKeys` reads a terminal in raw
mode; :class:`ddouble.runs.gamepad.EvdevGamepad` reads a gamepad (``--gamepad``); tests feed
:class:`ScriptedKeys` or a fake pad.  A source yields key presses (``str``) and gamepad
readings (:class:`PadReading`), which :meth:`TeleopState.apply` turns into the command.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ddouble.io.config import check, positive
from ddouble.robot.types import Command
from ddouble.sync import protocol as P
from ddouble.sync.client import ObserverLink

#: Key → (field, step) of the operator command; ``None`` fields: stop / quit.
KEYMAP: dict[str, tuple[str, float]] = {
    "w": ("vx_m_s", +0.1),
    "s": ("vx_m_s", -0.1),
    "a": ("vy_m_s", +0.1),
    "d": ("vy_m_s", -0.1),
    "q": ("yaw_rate_rad_s", +0.2),
    "e": ("yaw_rate_rad_s", -0.2),
    "r": ("body_height_m", +0.01),
    "f": ("body_height_m", -0.01),
}
STOP_KEYS = (" ",)
QUIT_KEYS = ("x", "\x03", "\x1b")  # x, Ctrl-C, Esc
KEY_HELP = "w/s forward/back · a/d left/right · q/e turn · r/f body up/down · space stop · x quit"


@dataclass(frozen=True, kw_only=True)
class TeleopConfig:
    """Teleoperation settings.

    Attributes:
        max_vx_m_s, max_vy_m_s, max_yaw_rate_rad_s: the operator's own limits (the real
            side clamps again, to its own).
        min_body_height_m, max_body_height_m: body height range, m.
        nominal_body_height_m: the starting body height, m.
        rate_hz: how often the command is sent (the real side drops it 0.5 s after the
            last one).
    """

    max_vx_m_s: float = 1.0
    max_vy_m_s: float = 0.5
    max_yaw_rate_rad_s: float = 1.0
    min_body_height_m: float = 0.2
    max_body_height_m: float = 0.32
    nominal_body_height_m: float = 0.28
    rate_hz: float = 20.0

    def __post_init__(self) -> None:
        for name in ("max_vx_m_s", "max_vy_m_s", "max_yaw_rate_rad_s", "rate_hz"):
            positive(self, name)
        ok = 0 < self.min_body_height_m <= self.nominal_body_height_m <= self.max_body_height_m
        check(ok, self, "nominal_body_height_m", "within the body height range", ok)


@dataclass(frozen=True)
class PadReading:
    """Where a gamepad's controls are (see :mod:`ddouble.runs.gamepad` for the map).

    Attributes:
        vx, vy, yaw: stick deflections in [-1, 1] (forward, left, counter-clockwise
            positive), dead zone already applied.
        enabled: the enable (dead-man) button is held; without it the command is a stop.
        height_steps: body height steps asked since the last reading (+ up, − down).
        stop: the stop button was pressed.
        quit: the quit button was pressed.
    """

    vx: float = 0.0
    vy: float = 0.0
    yaw: float = 0.0
    enabled: bool = False
    height_steps: int = 0
    stop: bool = False
    quit: bool = False


@dataclass(frozen=True)
class VelocityTarget:
    """An absolute velocity command (a ROS ``/cmd_vel`` Twist, :mod:`ddouble.runs.cmd_vel`).

    Attributes:
        vx_m_s: forward, m/s.
        vy_m_s: left, m/s.
        yaw_rate_rad_s: counter-clockwise, rad/s.
    """

    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0


#: Body height change per gamepad step (the d-pad), m.
PAD_HEIGHT_STEP_M = 0.01


@dataclass
class TeleopState:
    """The operator command the keys have set, and what the session reports back."""

    config: TeleopConfig = field(default_factory=TeleopConfig)
    command: Command = field(default_factory=Command)
    quit: bool = False
    executed: P.CommandMsg | None = None
    c_hat: np.ndarray | None = None
    sent: int = 0
    pad: bool = False  # driven by a gamepad (what the live view's help line shows)

    def __post_init__(self) -> None:
        self.command = replace(self.command, body_height_m=self.config.nominal_body_height_m)

    def press(self, key: str) -> None:
        """Apply one key (unknown keys are ignored)."""
        cfg = self.config
        if key in QUIT_KEYS:
            self.quit = True
            self.command = replace(self.command, vx_m_s=0.0, vy_m_s=0.0, yaw_rate_rad_s=0.0)
            return
        if key in STOP_KEYS:
            self.command = replace(self.command, vx_m_s=0.0, vy_m_s=0.0, yaw_rate_rad_s=0.0)
            return
        if key not in KEYMAP:
            return
        name, step = KEYMAP[key]
        limits = {
            "vx_m_s": (-cfg.max_vx_m_s, cfg.max_vx_m_s),
            "vy_m_s": (-cfg.max_vy_m_s, cfg.max_vy_m_s),
            "yaw_rate_rad_s": (-cfg.max_yaw_rate_rad_s, cfg.max_yaw_rate_rad_s),
            "body_height_m": (cfg.min_body_height_m, cfg.max_body_height_m),
        }
        lo, hi = limits[name]
        value = round(min(max(getattr(self.command, name) + step, lo), hi), 4)
        self.command = replace(self.command, **{name: value})

    def apply(self, item: str | PadReading | VelocityTarget) -> None:
        """Apply one input: a key press (:meth:`press`), a gamepad reading — the sticks
        set the velocity as a fraction of the operator's limits while the enable button
        is held (a stop otherwise), the d-pad steps the body height — or a velocity
        target, clamped to the operator's limits (the body height is kept)."""
        if isinstance(item, str):
            self.press(item)
            return
        cfg = self.config
        if isinstance(item, VelocityTarget):

            def limited(value: float, limit: float) -> float:
                if math.isnan(value):
                    return 0.0  # a stop
                return round(min(max(value, -limit), limit), 4)

            self.command = replace(
                self.command,
                vx_m_s=limited(item.vx_m_s, cfg.max_vx_m_s),
                vy_m_s=limited(item.vy_m_s, cfg.max_vy_m_s),
                yaw_rate_rad_s=limited(item.yaw_rate_rad_s, cfg.max_yaw_rate_rad_s),
            )
            return
        if item.quit:
            self.press("x")
            return
        height = self.command.body_height_m + item.height_steps * PAD_HEIGHT_STEP_M
        height = round(min(max(height, cfg.min_body_height_m), cfg.max_body_height_m), 4)
        live = item.enabled and not item.stop

        def scaled(frac: float, limit: float) -> float:
            return round(min(max(frac, -1.0), 1.0) * limit, 4) if live else 0.0

        self.command = replace(
            self.command,
            vx_m_s=scaled(item.vx, cfg.max_vx_m_s),
            vy_m_s=scaled(item.vy, cfg.max_vy_m_s),
            yaw_rate_rad_s=scaled(item.yaw, cfg.max_yaw_rate_rad_s),
            body_height_m=height,
        )

    def message(self) -> P.CommandMsg:
        c = self.command
        return P.CommandMsg(
            0, c.vx_m_s, c.vy_m_s, c.yaw_rate_rad_s, c.body_height_m, P.CommandSource.OPERATOR
        )

    def absorb(self, msg: P.Message) -> None:
        """Take in what the session sends observers (executed commands, estimates)."""
        if isinstance(msg, P.CommandMsg):
            self.executed = msg
        elif isinstance(msg, P.Estimate):
            self.c_hat = np.asarray(msg.c_hat, float)


class InputSource(ABC):
    """Where the operator's input comes from (a keyboard, a gamepad, a script).

    ``is_pad``: a gamepad (the live view shows the pad's map, not the keys')."""

    is_pad: bool = False

    @abstractmethod
    def read(self, timeout_s: float) -> list[str | PadReading | VelocityTarget]:
        """The inputs since the last call (key presses, gamepad readings, velocity
        targets), waiting at most ``timeout_s`` for one."""

    def close(self) -> None:  # noqa: B027 (optional)
        """Give the device back."""


class ScriptedKeys(InputSource):
    """Keys from a list, one batch per call (tests; ``None`` entries: nothing pressed)."""

    def __init__(self, batches: Iterable[str | None]) -> None:
        self._batches = list(batches)

    def read(self, timeout_s: float) -> list[str | PadReading]:
        time.sleep(min(timeout_s, 0.005))
        if not self._batches:
            return ["x"]
        batch = self._batches.pop(0)
        return list(batch) if batch else []


class TerminalKeys(InputSource):
    """The controlling terminal in raw mode (no echo, no line buffering), read with select.

    Raises:
        OSError: standard input is not a terminal.
    """

    def __init__(self) -> None:
        import sys
        import termios
        import tty

        if not sys.stdin.isatty():
            raise OSError("ddouble teleop needs a terminal (standard input is not one)")
        self._fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)

    def read(self, timeout_s: float) -> list[str | PadReading]:
        import os
        import select

        ready, _, _ = select.select([self._fd], [], [], timeout_s)
        if not ready:
            return []
        return list(os.read(self._fd, 64).decode(errors="ignore"))

    def close(self) -> None:
        import termios

        termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)


#: The shortest time between two operator commands, s (a fast stick or ``/cmd_vel`` is
#: passed on at most at 100 Hz).
MIN_SEND_GAP_S = 0.01


def run_teleop(
    link: ObserverLink,
    keys: InputSource,
    config: TeleopConfig | None = None,
    on_update: Callable[[TeleopState], None] | None = None,
    max_s: float = math.inf,
) -> dict[str, Any]:
    """Send the inputs' operator command at ``config.rate_hz``, and as soon as an input
    changes it (but at most every :data:`MIN_SEND_GAP_S`), until quit (or ``max_s``); a
    stop is the last command sent.  Returns figures (commands sent, how it ended).

    Raises:
        ConnectionError: the synchronizer link was lost (the real side stops by itself
            0.5 s after the last operator command).
    """
    state = TeleopState(config or TeleopConfig(), pad=keys.is_pad)
    period = 1.0 / state.config.rate_hz
    t0 = time.monotonic()
    next_send = t0
    last_send = -math.inf
    sent_command = None
    try:
        while not state.quit and time.monotonic() - t0 < max_s:
            for item in keys.read(max(0.0, min(period, next_send - time.monotonic()))):
                state.apply(item)
            while (msg := link.recv(0.0)) is not None:
                state.absorb(msg)
            now = time.monotonic()
            if state.command != sent_command:  # a change goes out soon, not at the next tick
                next_send = min(next_send, last_send + MIN_SEND_GAP_S)
            if now >= next_send or state.quit:
                link.send_command(state.message())
                state.sent += 1
                # (the gap counts from when the send finished: a preempted send stays apart)
                sent_command, last_send = state.command, time.monotonic()
                next_send = now + period
                if on_update is not None:
                    on_update(state)
    except KeyboardInterrupt:
        state.press("x")
    finally:
        try:
            state.command = replace(state.command, vx_m_s=0.0, vy_m_s=0.0, yaw_rate_rad_s=0.0)
            link.send_command(state.message())
            state.sent += 1
        except OSError:
            pass
        keys.close()
        link.close()
    return {
        "commands_sent": state.sent,
        "duration_s": time.monotonic() - t0,
        "quit_by_key": state.quit,
        "last_executed_source": state.executed.source.name.lower() if state.executed else "",
    }
