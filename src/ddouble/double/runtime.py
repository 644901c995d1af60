"""The networked runtimes: the real side and the double, each in its own process.

* :func:`run_real_side` paces the real robot by the wall clock (its own control period),
  publishes every step's state and every change of the executed command, and never waits
  for the host.  Its velocity command comes from a :class:`CommandMux`: the scenario's
  script, operator COMMANDs from observers, and the collapsibility reflex fed by the
  estimator's ESTIMATEs; the executed command is the one forwarded to the double.  When
  the run expects estimates, the multiplexer's perception watchdog stops the robot (stop
  and stand) once the newest estimate is older than its bound or the synchronizer is gone;
  the figures say when and why (``perception_lost_s``, ``safe_stop_reason``, ``safe_s``).
* :func:`run_double_side` runs the double on the scenario's derived ideal world with the
  same controller; with sync it computes step n only once granted (the real robot has
  reached n) and executes the command the real side executed at n; without sync it paces
  itself by its own wall clock and applies forwarded commands when they arrive.
"""

from __future__ import annotations

import contextlib
import math
import signal
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ddouble.control.command_mux import SAFE, CommandMux, MuxConfig
from ddouble.double.anchor import Anchor, AnchorConfig
from ddouble.double.sides import (
    DOUBLE_EXTRAS,
    REAL_EXTRAS,
    Side,
    SideSpec,
    command_from_message,
    command_message,
    make_robot,
)
from ddouble.io import realtime
from ddouble.io.config import check, positive
from ddouble.robot.interface import FaultSource, OperatorInput
from ddouble.robot.types import Command
from ddouble.sim.snapshot import Camera
from ddouble.sync import protocol as P
from ddouble.sync.client import DoubleLink, ObserverLink, RealLink
from ddouble.sync.grant_wait import BLOCK, GrantWait


@dataclass(frozen=True, kw_only=True)
class RealSideConfig:
    """The real side of a networked run.

    Attributes:
        spec: robot backend and scenario.
        host, port: the synchronizer.
        token: auth token.
        duration_s: simulated time to run.
        loop_period_s: wall-clock period of the control loop (the controller always
            assumes 1 / control_rate: a real robot whose loop runs late keeps stepping by
            the nominal period, as the paper's A1 did at 2.5 ms).
        reflex: act on estimates (False: estimates are only recorded; for runs that
            measure what happens without the reflex).
        mux: multiplexer settings (reflex threshold, gain, hold, clamps, timeouts, the
            perception watchdog's bound and grace period).
        expect_estimates: an estimator is part of the run: True, the watchdog runs from
            the start (an estimator that never speaks is caught after the grace period);
            None, it starts with the first ESTIMATE (a run that does not say); False, no
            watchdog (a run without an estimator).
        support_reflex: turn on the controller's support-loss reflex (experimental,
            :mod:`ddouble.control.support`), fed the newest Ĉ per foot while it is fresh.
        realtime_priority: run the control loop's thread in ``SCHED_FIFO`` at this
            priority (1-99; Linux, root, ``CAP_SYS_NICE`` or ``RLIMIT_RTPRIO``), asked for
            before anything starts; None: the normal class.  On a core shared with other
            work the loop misses ticks without it (:mod:`ddouble.io.realtime`).
    """

    spec: SideSpec
    host: str = "127.0.0.1"
    port: int = 0
    token: str = ""
    duration_s: float = 8.0
    loop_period_s: float | None = None
    reflex: bool = True
    mux: MuxConfig = field(default_factory=MuxConfig)
    camera: Camera = field(default_factory=Camera)
    expect_estimates: bool | None = False
    support_reflex: bool = False
    realtime_priority: int | None = None

    def __post_init__(self) -> None:
        check(0 <= self.port <= 65535, self, "port", "a TCP port (0-65535)", self.port)
        realtime.check_priority_field(self)
        check(
            self.expect_estimates in (True, False, None),
            self,
            "expect_estimates",
            "True, False or None",
            self.expect_estimates,
        )
        positive(self, "duration_s")
        positive(self, "loop_period_s", optional=True)


class _Stop:
    """SIGINT / SIGTERM turn into a clean stop of the loop while it is in use (a ``with``
    block); the previous handlers are back afterwards, however the block ends."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _Stop:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread (tests)
                pass
        return self

    def __exit__(self, *_: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handler(self, *_: Any) -> None:
        self.requested = True


#: Longest wait without looking at a stop request (Ctrl-C, SIGTERM), s.
STOP_CHECK_S = 0.25
#: How long a side waits for the synchronizer's START, s.
START_TIMEOUT_S = 60.0


def wait_for_start(link, stop: _Stop, timeout_s: float = START_TIMEOUT_S):
    """``link.wait_start`` in slices of :data:`STOP_CHECK_S`, so that Ctrl-C or SIGTERM
    ends the wait at once (KeyboardInterrupt); None on timeout."""
    deadline = time.monotonic() + timeout_s
    while not stop.requested and (remaining := deadline - time.monotonic()) > 0:
        started = link.wait_start(min(remaining, STOP_CHECK_S))
        if started is not None and started is not False:
            return started
    if stop.requested:
        raise KeyboardInterrupt
    return None


def sleep_until(deadline: float) -> None:
    """Sleep until ``time.monotonic()`` reaches ``deadline`` (s): one long sleep, then
    short ones, since a sleep may overshoot by a good part of a millisecond."""
    while (remaining := deadline - time.monotonic()) > 0:
        time.sleep(min(remaining, 0.0005) if remaining < 0.001 else remaining - 0.0005)


def run_real_side(cfg: RealSideConfig) -> dict[str, Any]:
    """Run the real side until its duration (or a stop request); return its figures."""
    with _Stop() as stop:
        return _run_real_side(cfg, stop)


def _run_real_side(cfg: RealSideConfig, stop: _Stop) -> dict[str, Any]:
    # A refused real-time class is one line before the robot or the link start.
    realtime.check(cfg.realtime_priority)
    rate = cfg.spec.control_rate_hz
    period = cfg.loop_period_s or 1.0 / rate
    controller = None
    if cfg.support_reflex:
        from ddouble.control.controller import Controller, ControllerConfig
        from ddouble.control.support import SupportConfig

        robot = cfg.spec.robot
        controller = Controller(
            ControllerConfig.for_robot(
                robot, control_rate_hz=rate, support=SupportConfig(enabled=True)
            ),
            robot=robot,
        )
    side = Side(make_robot(cfg.spec), REAL_EXTRAS, controller, control_rate_hz=rate)
    side.reset()
    link = RealLink(cfg.host, cfg.port, REAL_EXTRAS, cfg.token)
    try:
        started = wait_for_start(link, stop)
    except BaseException:
        link.close()
        side.close()
        raise
    if not started:
        link.close()
        side.close()
        raise TimeoutError("no START from the synchronizer within 60 s (is a double connected?)")
    n_steps = round(cfg.duration_s * rate)
    mux = CommandMux(
        cfg.mux
        if cfg.expect_estimates is not False
        else replace(cfg.mux, perception_timeout_s=None)
    )
    if cfg.expect_estimates:
        mux.expect_perception()
    last: tuple[Command, P.CommandSource] | None = None
    overruns = 0
    estimates = 0
    reflexes: list[dict[str, Any]] = []
    c_hat: np.ndarray | None = None  # the newest Ĉ per foot, for the support-loss reflex
    c_hat_t = -math.inf
    # It uses Ĉ while the perception watchdog would (its bound; 0.1 s when it is off).
    fresh_s = cfg.mux.perception_timeout_s or 0.1
    t0 = time.monotonic()
    n = 0
    done = 0  # steps executed (a stop or a lost link ends the loop before step n)
    # The link's threads are running already: only this loop's thread changes class.
    try:
        with realtime.RealtimePriority(cfg.realtime_priority):
            loop_class = realtime.current()  # what the loop runs in (also under chrt)
            for n in range(n_steps):
                if stop.requested:
                    break
                sleep_until(t0 + n * period)
                if time.monotonic() - (t0 + n * period) > period:
                    overruns += 1
                t = n / rate
                mux.submit("script", cfg.spec.scenario.command_at(t), t)
                for msg in link.take_commands():
                    if msg.source == P.CommandSource.OPERATOR:
                        mux.submit("operator", command_from_message(msg), t)
                for est in link.take_estimates():
                    estimates += 1
                    mux.observe_estimate_time(est.step / rate)
                    if est.step / rate >= c_hat_t:
                        c_hat, c_hat_t = np.asarray(est.c_hat, float), est.step / rate
                    if cfg.reflex and mux.observe_collapsibility(est.c_hat, t):
                        reflexes.append(
                            {"step": n, "estimate_step": est.step, "c_hat": est.c_hat.tolist()}
                        )
                if link.double_left_step is not None:
                    mux.piece_lost(f"the double left the session (at step {link.double_left_step})")
                if not link.alive:
                    why = f"synchronizer link lost: {link.error or 'closed'}"
                    mux.perception_lost(why)
                    # The double is out of reach with it: a lost piece, estimator or not.
                    mux.piece_lost(why)
                    # Operator commands come through the synchronizer: nobody can steer now.
                    mux.operator_link_lost(f"the operator's link is gone with it ({why})")
                if isinstance(side.robot, OperatorInput):
                    held = side.robot.operator_command()
                    if held is not None:
                        mux.submit("operator", held, t)
                out = mux.select(t)
                source = _SOURCES.get(out.source, P.CommandSource.SCRIPT)
                if last != (out.command, source):
                    link.publish(command_message(n, out.command, source), n)
                    last = (out.command, source)
                cfg.camera.maybe_take(side.robot, t, 1.0 / rate)
                fresh = c_hat if t - c_hat_t <= fresh_s else None
                why = mux.safe.damping_reason if out.damping else ""
                frame = side.step(n, out.command, why, fresh)
                done = n + 1
                link.publish(frame, n)
    finally:
        link.close()
        with contextlib.suppress(Exception):  # pictures must not turn a run into a failure
            cfg.camera.develop(side.robot)
        side.close()
    return {
        "steps": done,
        "overruns": overruns,
        "dropped_frames": link.stats.dropped,
        "sync_lost_at_step": link.stats.lost_at_step,
        "sync_error": link.error,
        "fell": bool(side.fell),
        "sat_down_damped": bool(side.sat_down),
        # The support-loss reflex (only when on): braces, feet counted lost, handoffs.
        **(side.controller.support_figures() if cfg.support_reflex else {}),
        "estimates_received": estimates,
        "reflexes": reflexes,
        # The perception watchdog: when the safe stop began (s of run time, None: never),
        # why, and how long it lasted.
        "perception_lost_s": mux.safe.lost_at_s,
        "safe_stop_reason": mux.safe.reason,
        "safe_s": mux.safe.safe_s,
        # When the safe stop turned into damping (s of run time; None: it did not).
        "safe_damping_s": mux.safe.damping_since_s,
        # A damping fault of a hardware link ("" for a simulated robot or a healthy link).
        "robot_fault": side.robot.fault if isinstance(side.robot, FaultSource) else "",
        # Asked for (None: not asked) and what the loop's thread ran in.
        "realtime_priority": cfg.realtime_priority,
        "loop_sched_class": loop_class,
    }


_SOURCES = {
    "script": P.CommandSource.SCRIPT,
    "operator": P.CommandSource.OPERATOR,
    "reflex": P.CommandSource.REFLEX,
    SAFE: P.CommandSource.SAFE,
}


@dataclass(frozen=True, kw_only=True)
class DoubleSideConfig:
    """The double of a networked run.

    Attributes:
        spec: scenario (the double runs its derived ideal world).
        host, port, token: the synchronizer.
        sync: wait for grants (False: run free at ``loop_period_s``).
        loop_period_s: wall-clock period when running free.
        max_steps: stop after this many steps (None: until the real side is gone).
        grant_wait: how the double waits for its grants (default ``BLOCK``; ``POLL`` where
            the real robot's loop runs on other CPUs).
        anchor: re-anchor to the real robot's estimate (None: never); the real robot's
            states come from the synchronizer's pairs, over an observer connection.
    """

    spec: SideSpec
    host: str = "127.0.0.1"
    port: int = 0
    token: str = ""
    sync: bool = True
    loop_period_s: float | None = None
    max_steps: int | None = None
    camera: Camera = field(default_factory=lambda: Camera(name="double"))
    grant_wait: GrantWait = BLOCK
    anchor: AnchorConfig | None = None

    def __post_init__(self) -> None:
        check(0 <= self.port <= 65535, self, "port", "a TCP port (0-65535)", self.port)
        positive(self, "loop_period_s", optional=True)
        check(
            self.max_steps is None or self.max_steps >= 1,
            self,
            "max_steps",
            "None or ≥ 1",
            self.max_steps,
        )


def run_double_side(cfg: DoubleSideConfig) -> dict[str, Any]:
    """Run the double until the real side is gone (or ``max_steps``); return its figures."""
    with _Stop() as stop:
        return _run_double_side(cfg, stop)


def _run_double_side(cfg: DoubleSideConfig, stop: _Stop) -> dict[str, Any]:
    rate = cfg.spec.control_rate_hz
    side = Side(
        make_robot(
            SideSpec(
                scenario=cfg.spec.scenario,
                backend="double",
                imperfect=False,
                control_rate_hz=rate,
                robot=cfg.spec.robot,
                gui=cfg.spec.gui,
            )
        ),
        DOUBLE_EXTRAS,
        control_rate_hz=rate,
    )
    side.reset()
    link = DoubleLink(
        cfg.host, cfg.port, DOUBLE_EXTRAS, cfg.token, period_s=1.0 / rate, wait=cfg.grant_wait
    )
    try:
        start = wait_for_start(link, stop)
    except BaseException:
        link.close()
        side.close()
        raise
    if start is None:
        link.close()
        side.close()
        raise TimeoutError("no START from the synchronizer within 60 s")
    shadow: _Shadow | None = None
    n, granted = start, start - 1
    period = cfg.loop_period_s or 1.0 / rate
    t0 = time.monotonic()
    command = cfg.spec.scenario.command_at(0.0)
    frame: P.State | None = None  # the last step's state, when it waits to go with READY
    link_lost = ""
    try:
        if cfg.anchor is not None:
            anchor = Anchor(cfg.anchor, rate, REAL_EXTRAS, DOUBLE_EXTRAS, start_step=start)
            shadow = _Shadow(anchor, cfg)
        while not stop.requested and (cfg.max_steps is None or n < start + cfg.max_steps):
            if cfg.sync:
                if n > granted:
                    got = link.request(n, state=frame)
                    frame = None
                    if got is None:
                        break  # the real side is gone
                    granted = got
                msg = link.command_at(n)
            else:
                sleep_until(t0 + (n - start) * period)
                link.poll()
                msg = link.commands.latest()
            if msg is not None:
                command = command_from_message(msg)
            if shadow is not None:
                shadow.maybe_anchor(side, n)
            cfg.camera.maybe_take(side.robot, n / rate, 1.0 / rate)
            frame = side.step(n, command)
            n += 1
            if not (cfg.sync and n > granted):
                link.send_state(frame)
                frame = None
            # else it goes out with the next READY: one write, one wake-up of the server
        if frame is not None:
            link.send_state(frame)
    except ConnectionError as exc:
        link_lost = f"synchronizer link lost: {exc or 'closed'}"
    finally:
        link.close()
        if shadow is not None:
            shadow.close()
        with contextlib.suppress(Exception):
            cfg.camera.develop(side.robot)
        side.close()
    out = {
        "steps": n - start,
        "wait_s": link.wait_s_total,
        "spin_s": link.spin_s_total,
        "fell": bool(side.fell),
        "link_lost": link_lost,
    }
    if shadow is not None:
        out.update(shadow.anchor.figures())
    return out


class _Shadow:
    """The double's view of the real robot for re-anchoring: the synchronizer's pairs,
    read without waiting at every step (an observer connection of its own)."""

    def __init__(self, anchor: Anchor, cfg: DoubleSideConfig) -> None:
        self.anchor = anchor
        self.link: ObserverLink | None = ObserverLink(cfg.host, cfg.port, cfg.token)
        self.latest: P.Pair | None = None

    def maybe_anchor(self, side: Side, step: int) -> None:
        """Take the pairs that arrived; before control step ``step``, move ``side`` if a
        move is due and a pair since the last one is at hand."""
        if self.link is not None:
            try:
                while (msg := self.link.recv(0.0)) is not None:
                    if isinstance(msg, P.Pair) and self.anchor.usable(msg.real, msg.double):
                        self.latest = msg
            except ConnectionError:  # no more pairs: the double is simply not moved again
                self.close()
        if self.latest is not None and self.anchor.due(step):
            if self.anchor.apply(side, step, self.latest.real, self.latest.double):
                self.latest = None

    def close(self) -> None:
        if self.link is not None:
            self.link.close()
            self.link = None
