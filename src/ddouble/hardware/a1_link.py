"""``A1Robot``: the Unitree A1's low-level UDP link as a ``RobotInterface``, safety on.

One ``step(command)`` sends one LowCmd and returns the LowState that answers it (500 Hz).
Safety is on by default:

* **Confirmation.** No packet that can produce torque goes to a non-loopback address unless
  ``confirm_hardware=True`` (``--a1-confirm``); ``reset`` refuses before sending anything.
  Loopback (the emulator) needs no confirmation.
* **Start-up.** ``reset`` reads the state with torque-free packets, checks that every joint
  is finite, inside its limits (with a margin) and still, optionally zeroes the foot
  sensors, ramps the joints smoothly into the stand with a PD hold, and then *holds* the
  stand from a guard thread until the first ``step`` (e.g. while the synchronizer waits for
  the double).
* **Limits.** Every command is clipped: position targets to the joint limits, velocity
  targets to the velocity limits, feed-forward torque to ±``torque_limit_nm``, gains to
  [0, max].  A measured joint outside its limits (+ margin) or faster than its velocity
  limit trips the watchdog.
* **Watchdog → damping** (latched until the next ``reset``): no valid state for
  ``state_timeout_s`` (20 ms) after a command was sent (a LowState whose tick does not
  advance — replayed or stale — is refused and counts as silence), a burst of ``corrupt_burst``
  consecutive refused packets (short, CRC), any NaN/inf in a state or command, a
  controller that has not called ``step`` for ``controller_timeout_s``, a damping command
  from the controller, Ctrl-C (SIGINT) or :meth:`A1Robot.estop`.  Damping is Kp = 0,
  Kd = ``damping_kd``, τ = 0; the guard thread keeps sending it at the control rate, and
  ``close`` leaves the robot in it.

The A1-free parts live below it: :mod:`ddouble.hardware.udp_transport` (socket, datagram
I/O, loopback check) and :mod:`ddouble.hardware.safety_guard` (clamps, limit checks, reply
watchdog, damping latch); this module adds the A1's packets, limits, start-up and modes.

Everything is logged on the ``ddouble.hardware.a1_link`` logger.  Time is injected:
``clock`` (s, monotonic) decides every timeout, ``sleep`` paces the start-up ramp; socket
waits use short real timeouts.  Tests drive :meth:`A1Robot.poll_guard` by hand with a fake
clock (``guard_thread=False``).
"""

from __future__ import annotations

import logging
import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ddouble.hardware import a1_packets as W
from ddouble.hardware.safety_guard import (
    CommandLimits,
    DampingLatch,
    JointLimits,
    ReplyWatchdog,
    clamp_command,
    command_is_finite,
    controller_timeout_reason,
    measured_limit_violation,
    smoothstep,
    start_state_problem,
)
from ddouble.hardware.udp_transport import UdpTransport, check_port, is_loopback
from ddouble.io.config import check, non_negative, positive
from ddouble.robot.robots.a1 import A1
from ddouble.robot.spec import RobotSpec
from ddouble.robot.types import JointCommand, RobotState

log = logging.getLogger(__name__)

#: The robot's address and the host port of the vendor examples (A1_LINK.md).
ROBOT_HOST = "192.168.123.10"
ROBOT_PORT = 8007
HOST_LOCAL_PORT = 8080


def joint_limits(robot: RobotSpec = A1) -> JointLimits:
    """A robot's joint limits (URDF), as the safety guard takes them."""
    return JointLimits(
        lower_rad=robot.joint_lower_rad,
        upper_rad=robot.joint_upper_rad,
        velocity_rad_s=robot.joint_velocity_limit_rad_s,
        names=tuple(robot.joint_names),
    )


#: The A1's joint limits (URDF), as the safety guard takes them.
A1_JOINT_LIMITS = joint_limits(A1)


class A1SafetyError(ValueError):
    """The link refused to command the robot (no confirmation, insane start state, …)."""


class A1LinkError(ConnectionError):
    """The robot did not answer, or a fault aborted the start-up."""


def parse_a1_address(text: str) -> tuple[str, int]:
    """``"HOST:PORT"`` (or ``"HOST"`` for port 8007) → (host, port), with a clear error."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, str(ROBOT_PORT)
    if not host or not port.isascii() or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected an A1 address HOST:PORT (e.g. {ROBOT_HOST}:8007), got {text!r}")
    return host, int(port)


@dataclass(frozen=True, kw_only=True)
class A1LinkConfig:
    """Settings of the link (SI units; see the module docstring for the safety logic).

    Attributes:
        host, port: the robot (or emulator).
        local_port: UDP port to bind (None: 8080 for the robot, any port on loopback).
        confirm_hardware: allow torque to a non-loopback address.
        control_rate_hz: loop rate; the guard thread's period is its inverse.
        state_timeout_s: longest time without a valid state before damping.
        reply_timeout_s: how long ``step`` waits for the reply to its command.
        corrupt_burst: consecutive refused packets that trip damping.
        controller_timeout_s: longest gap between ``step`` calls before damping.
        damping_kd: joint damping of the damping mode, N·m·s/rad.
        torque_limit_nm: feed-forward torque limit.
        kp_max_nm_per_rad, kd_max_nm_s_per_rad: gain limits.
        joint_limit_margin_rad: tolerance on the URDF joint limits for measured angles.
        startup_reads: valid states read (torque-free) before the ramp.
        startup_timeout_s: time allowed for them.
        startup_max_joint_speed_rad_s: the robot must be still at start.
        stand_joint_angles_rad: (12,) target of the ramp (our order).
        ramp_duration_s: duration of the smooth ramp into the stand.
        stand_kp_nm_per_rad, stand_kd_nm_s_per_rad: PD gains of the ramp and hold.
        contact_threshold_n: foot force above which the contact flag is set.
        foot_calibration: counts → N (``a1_packets.FootForceCalibration``).
        zero_feet_at_start: zero the foot sensors on the start-up reads (feet unloaded!).
        guard_thread: run the hold / controller-timeout / damping keep-alive thread.
        handle_sigint: turn Ctrl-C into damping (chained to the previous handler).
        close_damping_packets: damping packets sent by ``close``.
        use_remote: read the handheld remote's sticks from every LowState as the
            operator's command (:mod:`ddouble.hardware.a1_remote`; its layout is unverified
            on a physical A1: off by default).
    """

    host: str = ROBOT_HOST
    port: int = ROBOT_PORT
    local_port: int | None = None
    confirm_hardware: bool = False
    control_rate_hz: float = 500.0
    state_timeout_s: float = 0.02
    reply_timeout_s: float = 0.002
    corrupt_burst: int = 5
    controller_timeout_s: float = 0.05
    damping_kd: float = A1.damping_kd_nm_s_per_rad
    torque_limit_nm: float = A1.torque_limit_nm
    kp_max_nm_per_rad: float = A1.kp_max_nm_per_rad
    kd_max_nm_s_per_rad: float = A1.kd_max_nm_s_per_rad
    joint_limit_margin_rad: float = 0.1
    startup_reads: int = 10
    startup_timeout_s: float = 3.0
    startup_max_joint_speed_rad_s: float = 1.0
    stand_joint_angles_rad: np.ndarray = field(
        default_factory=lambda: A1.stand_joint_angles_rad.copy()
    )
    ramp_duration_s: float = 2.0
    stand_kp_nm_per_rad: float = A1.stand_kp_nm_per_rad
    stand_kd_nm_s_per_rad: float = A1.stand_kd_nm_s_per_rad
    contact_threshold_n: float = 15.0
    foot_calibration: W.FootForceCalibration = field(default_factory=W.FootForceCalibration)
    zero_feet_at_start: bool = False
    guard_thread: bool = True
    handle_sigint: bool = True
    close_damping_packets: int = 5
    use_remote: bool = False

    def __post_init__(self) -> None:
        self.validate()
        check(isinstance(self.host, str) and bool(self.host), self, "host", "an address", self.host)
        for name in (
            "kp_max_nm_per_rad",
            "kd_max_nm_s_per_rad",
            "joint_limit_margin_rad",
            "stand_kp_nm_per_rad",
            "stand_kd_nm_s_per_rad",
            "contact_threshold_n",
        ):
            non_negative(self, name)
        positive(self, "startup_max_joint_speed_rad_s")
        n = self.close_damping_packets
        ok = isinstance(n, int) and not isinstance(n, bool) and n >= 0
        check(ok, self, "close_damping_packets", "an integer ≥ 0", n)

    @staticmethod
    def for_robot(robot: RobotSpec, **kwargs: Any) -> A1LinkConfig:
        """A config with ``robot``'s limits, stand pose and gains, other fields from
        ``kwargs``."""
        defaults: dict[str, Any] = {
            "damping_kd": robot.damping_kd_nm_s_per_rad,
            "torque_limit_nm": robot.torque_limit_nm,
            "kp_max_nm_per_rad": robot.kp_max_nm_per_rad,
            "kd_max_nm_s_per_rad": robot.kd_max_nm_s_per_rad,
            "stand_joint_angles_rad": robot.stand_joint_angles_rad.copy(),
            "stand_kp_nm_per_rad": robot.stand_kp_nm_per_rad,
            "stand_kd_nm_s_per_rad": robot.stand_kd_nm_s_per_rad,
        }
        return A1LinkConfig(**{**defaults, **kwargs})

    @staticmethod
    def from_address(address: str, **kwargs: Any) -> A1LinkConfig:
        """A config for ``"HOST:PORT"`` with other fields from ``kwargs``."""
        host, port = parse_a1_address(address)
        return A1LinkConfig(host=host, port=port, **kwargs)

    def validate(self) -> None:
        """Raise ValueError on inconsistent settings."""
        check_port("port", self.port, allow_any=False)
        if self.local_port is not None:
            check_port("local_port", self.local_port)
        positive = {
            "control_rate_hz": self.control_rate_hz,
            "state_timeout_s": self.state_timeout_s,
            "controller_timeout_s": self.controller_timeout_s,
            "torque_limit_nm": self.torque_limit_nm,
            "startup_timeout_s": self.startup_timeout_s,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")
        if self.reply_timeout_s < 0 or self.ramp_duration_s < 0 or self.damping_kd < 0:
            raise ValueError("reply_timeout_s, ramp_duration_s and damping_kd must be ≥ 0")
        if self.corrupt_burst < 1 or self.startup_reads < 1:
            raise ValueError("corrupt_burst and startup_reads must be ≥ 1")
        if np.shape(self.stand_joint_angles_rad) != (A1.n_joints,):
            raise ValueError("stand_joint_angles_rad must have 12 values")

    def command_limits(self) -> CommandLimits:
        """The torque and gain limits every command is clipped to."""
        return CommandLimits(
            torque_nm=self.torque_limit_nm,
            kp_max_nm_per_rad=self.kp_max_nm_per_rad,
            kd_max_nm_s_per_rad=self.kd_max_nm_s_per_rad,
        )


class A1Robot:
    """The real A1 over UDP; implements ``RobotInterface`` (see the module docstring).

    Attributes:
        mode: ``idle`` → ``startup`` → ``hold`` → ``running``; ``damping`` once tripped;
            ``closed``.
        latch: the damping latch (:attr:`fault` and :attr:`trips` are its).
        stats: packet counters (refused packets per reason).
        limit_events: commands that had to be clipped.
    """

    def __init__(
        self,
        config: A1LinkConfig,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        *,
        robot: RobotSpec = A1,
    ) -> None:
        config.validate()
        if np.shape(config.stand_joint_angles_rad) != (robot.n_joints,):
            raise ValueError(f"stand_joint_angles_rad must have {robot.n_joints} values")
        #: The robot's spec (joint limits, joint count).
        self.spec = robot
        self._joint_limits = A1_JOINT_LIMITS if robot is A1 else joint_limits(robot)
        self.config = config
        self.clock = clock
        self.sleep = sleep
        self.control_rate_hz = config.control_rate_hz
        self.period_s = 1.0 / config.control_rate_hz
        self.loopback = is_loopback(config.host)
        self.stats = W.PacketStats()
        self.limit_events = 0
        self.mode = "idle"
        self.latch = DampingLatch()
        self.calibration = config.foot_calibration
        self._command_limits = config.command_limits()
        self._link = UdpTransport()
        self._lock = threading.RLock()
        self._halt = threading.Event()
        self._guard: threading.Thread | None = None
        self._prev_sigint: Any = None
        self._sigint_installed = False
        self._unlogged_trip = False
        self._reset_runtime_state()

    def _reset_runtime_state(self) -> None:
        self._step = 0
        self._consecutive_bad = 0
        self._last_low: W.LowState | None = None
        self._last_valid_s = self.clock()
        self._watchdog = ReplyWatchdog(self.config.state_timeout_s)
        self._last_step_call_s = self.clock()
        self._last_send_s = -math.inf
        self._tick_prev: int | None = None
        self._tick_total_us = 0
        self._last_tau_cmd = np.zeros(self.spec.n_joints)
        self._hold_q = np.asarray(self.config.stand_joint_angles_rad, float).copy()

    # -- public ----------------------------------------------------------------------------
    def operator_command(self):
        """The handheld remote's command from the newest LowState (``use_remote``), or None:
        remote off, no state yet, sticks centred, or a refused frame (counted as
        ``remote_refused`` in :attr:`stats`)."""
        if not self.config.use_remote or self._last_low is None:
            return None
        from ddouble.hardware.a1_remote import RemoteError, decode_remote, remote_command

        try:
            state = decode_remote(bytes(self._last_low.wireless_remote))
        except RemoteError:
            self.stats.refuse("remote_refused")
            return None
        return remote_command(state)

    @property
    def fault(self) -> str:
        """Why the link went to damping ("" while healthy)."""
        return self.latch.fault

    @property
    def trips(self) -> list[tuple[float, str]]:
        """(clock time, reason) of each trip."""
        return self.latch.trips

    @property
    def foreign_packets(self) -> int:
        """Datagrams dropped because they came from another address than the robot's."""
        return self._link.foreign_datagrams

    def figures(self) -> dict[str, Any]:
        """The link's figures for a run's summary: the damping fault ("" if none), its
        trips, the packet counts."""
        return {
            "robot_fault": self.fault,
            "robot_trips": [{"t_s": t, "reason": r} for t, r in self.trips],
            "robot_packets": {
                "sent": self.stats.sent,
                "received": self.stats.received,
                "accepted": self.stats.accepted,
                "refused": dict(self.stats.refused),
                "foreign": self.foreign_packets,
            },
        }

    @property
    def in_damping(self) -> bool:
        """True once the watchdog (or an e-stop) has put the robot in damping mode."""
        return bool(self.fault)

    def reset(self) -> RobotState:
        """Start-up sequence; returns the state with the robot standing (then held).

        Raises:
            A1SafetyError: non-loopback address without ``confirm_hardware``, or the start
                state is not sane (joints outside limits, moving, NaN).
            A1LinkError: no valid state in ``startup_timeout_s``, or a fault during the ramp.
        """
        cfg = self.config
        if not self.loopback and not cfg.confirm_hardware:
            log.error("refusing to command %s:%d without confirmation", cfg.host, cfg.port)
            raise A1SafetyError(
                f"{cfg.host} is not a loopback address: commanding the real A1 needs an "
                "explicit confirmation (--a1-confirm / confirm_hardware=True)"
            )
        self._stop_guard()
        with self._lock:
            self._open_socket()
            self.mode = "startup"
            self.latch.clear()
            self._reset_runtime_state()
            self._install_sigint()
            log.info("A1 link to %s:%d: start-up (reading state)", cfg.host, cfg.port)
            samples = self._startup_reads()
            self._check_start_state(samples[-1])
            if cfg.zero_feet_at_start:
                counts = np.array([s.foot_force_counts[W.WIRE_LEG_OF_OURS] for s in samples])
                self.calibration = self.calibration.zeroed(counts)
                log.info("foot sensors zeroed at %s counts", np.round(counts.mean(0), 1))
            self._ramp_to_stand()
            self.mode = "hold"
            self._last_step_call_s = self.clock()
            log.info("A1 standing; holding the stand until the first step")
        if cfg.guard_thread:
            self._halt.clear()
            self._guard = threading.Thread(target=self._guard_loop, name="a1-guard", daemon=True)
            self._guard.start()
        return self._robot_state()

    def step(self, command: JointCommand) -> RobotState:
        """Send ``command`` (limited; damping once tripped) and return the answering state.

        Returns the last valid state if no reply arrives within ``reply_timeout_s``; the
        watchdog trips when that state is older than ``state_timeout_s``.
        """
        with self._lock:
            if self.mode in ("idle", "closed", "startup"):
                raise RuntimeError(f"A1 link is {self.mode}: call reset() first")
            self._log_pending_trip()
            now = self.clock()
            if self.mode == "hold":
                self.mode = "running"
                log.info("controller took over from the stand hold")
            self._last_step_call_s = now
            self._check_state_age(now)
            if self.fault:
                out = self._damping()
            elif command.damping:
                self._trip(f"controller requested damping: {command.reason or 'no reason'}")
                out = self._damping()
            else:
                out = self._limited(command)
            self._receive(0.0)  # absorb late replies to earlier commands
            self._send(out)
            self._receive(self.config.reply_timeout_s)
            self._check_state_age(self.clock())
            self._step += 1
            return self._robot_state()

    def estop(self, reason: str = "e-stop") -> None:
        """Go to damping now (callable from any thread or a signal handler)."""
        self._trip(reason, log_now=False)

    def poll_guard(self) -> None:
        """One pass of the guard: hold the stand, check timeouts, keep damping alive.

        Called by the guard thread every control period; tests call it with a fake clock.
        Does nothing while a ``step`` is in progress.
        """
        if not self._lock.acquire(blocking=False):
            return
        try:
            if not self._link.is_open:
                return
            self._log_pending_trip()
            cfg = self.config
            now = self.clock()
            if self.mode == "hold":
                if now - self._last_send_s >= self.period_s:
                    self._receive(0.0)
                    self._send(self._pd_hold(self._hold_q))
                    self._receive(cfg.reply_timeout_s)
                self._check_state_age(self.clock())
            elif self.mode == "running":
                gone = controller_timeout_reason(
                    now, self._last_step_call_s, cfg.controller_timeout_s
                )
                if gone:
                    self._trip(gone)
                else:
                    self._check_state_age(now)
            if self.mode == "damping" and now - self._last_send_s >= self.period_s:
                self._receive(0.0)
                self._send(self._damping())
                self._receive(0.0)
        finally:
            self._lock.release()

    def read_state(self) -> RobotState:
        """The last valid state (no packet exchanged)."""
        with self._lock:
            return self._robot_state()

    def close(self) -> None:
        """Leave the robot in damping, stop the guard, close the socket, log the figures."""
        self._stop_guard()
        with self._lock:
            if self._link.is_open:
                if self.mode not in ("idle", "closed"):
                    for k in range(self.config.close_damping_packets):
                        if k:
                            self.sleep(self.period_s)
                        self._send_quiet(self._damping())
                self._link.close()
                log.info(
                    "A1 link closed: sent %d, received %d, accepted %d, refused %s, "
                    "foreign %d, clipped commands %d, fault %r",
                    self.stats.sent,
                    self.stats.received,
                    self.stats.accepted,
                    self.stats.refused,
                    self.foreign_packets,
                    self.limit_events,
                    self.fault,
                )
            self._restore_sigint()
            self.mode = "closed"

    def __enter__(self) -> A1Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- start-up --------------------------------------------------------------------------
    def _startup_reads(self) -> list[W.LowState]:
        cfg = self.config
        samples: list[W.LowState] = []
        deadline = self.clock() + cfg.startup_timeout_s
        wait = max(cfg.reply_timeout_s, self.period_s)
        while len(samples) < cfg.startup_reads:
            if self.fault:
                raise A1LinkError(f"start-up aborted: {self.fault}")
            if self.clock() > deadline:
                self._trip("no valid state during start-up")
                raise A1LinkError(
                    f"no valid LowState from {cfg.host}:{cfg.port} within "
                    f"{cfg.startup_timeout_s:g} s ({len(samples)}/{cfg.startup_reads} read; "
                    f"refused {self.stats.refused}); is the robot in low-level mode?"
                )
            self._send(W.passive_low_cmd())
            state = self._receive(wait)
            if state is not None:
                samples.append(state)
        return samples

    def _check_start_state(self, low: W.LowState) -> None:
        cfg = self.config
        state = self._robot_state(low)
        q = state.q_rad
        problem = start_state_problem(
            q,
            state.dq_rad_s,
            self._joint_limits,
            cfg.joint_limit_margin_rad,
            cfg.startup_max_joint_speed_rad_s,
        )
        if problem:
            self._trip(problem)
            raise A1SafetyError(problem)
        log.info("start state sane: q = %s", np.round(q, 3))

    def _ramp_to_stand(self) -> None:
        cfg = self.config
        q0 = self._robot_state().q_rad
        target = np.clip(
            cfg.stand_joint_angles_rad, self.spec.joint_lower_rad, self.spec.joint_upper_rad
        )
        n = max(1, round(cfg.ramp_duration_s * cfg.control_rate_hz))
        log.info("ramping into the stand over %.2f s", cfg.ramp_duration_s)
        t0 = self.clock()
        for k in range(1, n + 1):
            delay = t0 + k * self.period_s - self.clock()
            if delay > 0:
                self.sleep(delay)
            q_des = q0 + smoothstep(k / n) * (target - q0)
            self._receive(0.0)
            self._send(self._pd_hold(q_des))
            self._receive(cfg.reply_timeout_s)
            self._check_state_age(self.clock(), during_startup=True)
            if self.fault:
                raise A1LinkError(f"start-up ramp aborted: {self.fault}")
        self._hold_q = target

    # -- commands --------------------------------------------------------------------------
    def _pd_hold(self, q_des: np.ndarray) -> JointCommand:
        cfg = self.config
        return JointCommand(
            q_des_rad=np.asarray(q_des, float).copy(),
            kp_nm_per_rad=np.full(self.spec.n_joints, cfg.stand_kp_nm_per_rad),
            kd_nm_s_per_rad=np.full(self.spec.n_joints, cfg.stand_kd_nm_s_per_rad),
        )

    def _damping(self) -> JointCommand:
        q = None if self._last_low is None else self._robot_state().q_rad
        return JointCommand.damping_command(q, kd=self.config.damping_kd, reason=self.fault)

    def _limited(self, cmd: JointCommand) -> JointCommand:
        if not command_is_finite(cmd):
            self._trip("non-finite joint command (NaN/inf)")
            return self._damping()
        out, clipped = clamp_command(cmd, self._joint_limits, self._command_limits)
        if clipped:
            self.limit_events += 1
            if self.limit_events == 1 or self.limit_events % 500 == 0:
                log.warning("command clipped to the limits (%d so far)", self.limit_events)
        return out

    # -- watchdog --------------------------------------------------------------------------
    def _trip(self, reason: str, log_now: bool = True) -> None:
        """Latch damping mode with ``reason`` and send a damping packet at once."""
        if self.fault:
            return
        self.latch.trip(reason, self.clock())
        self.mode = "damping"
        if log_now:
            log.error("A1 link → damping: %s", reason)
        else:
            self._unlogged_trip = True
        self._send_quiet(self._damping())

    def _log_pending_trip(self) -> None:
        if self._unlogged_trip:
            self._unlogged_trip = False
            log.error("A1 link → damping: %s", self.fault)

    def _check_state_age(self, now: float, during_startup: bool = False) -> None:
        """Trip when the robot has not answered for ``state_timeout_s`` (see
        :class:`~ddouble.hardware.safety_guard.ReplyWatchdog`)."""
        if self.fault or (self.mode not in ("hold", "running") and not during_startup):
            return
        silent = self._watchdog.overdue_reason(now)
        if silent:
            self._trip(silent)

    def _check_measured(self, state: RobotState) -> None:
        margin = self.config.joint_limit_margin_rad
        broken = measured_limit_violation(state.q_rad, state.dq_rad_s, self._joint_limits, margin)
        if broken:
            self._trip(broken)

    # -- socket ----------------------------------------------------------------------------
    def _open_socket(self) -> None:
        cfg = self.config
        local = cfg.local_port
        if local is None:
            local = 0 if self.loopback else HOST_LOCAL_PORT
        self._link.open(cfg.host, cfg.port, local_port=local, bind_loopback=self.loopback)

    def _send(self, cmd: JointCommand | W.LowCmd) -> None:
        low = cmd if isinstance(cmd, W.LowCmd) else W.joint_command_to_low_cmd(cmd)
        if not self.loopback and not self.config.confirm_hardware and W.low_cmd_applies_torque(low):
            raise A1SafetyError("torque to a non-loopback A1 needs confirm_hardware=True")
        data = W.encode_low_cmd(low)  # raises on NaN: never on the wire
        self._link.send(data)
        self.stats.sent += 1
        self._last_send_s = self.clock()
        self._watchdog.sent(self._last_send_s)
        if isinstance(cmd, JointCommand):
            self._last_tau_cmd = np.asarray(cmd.tau_ff_nm, float).copy()

    def _send_quiet(self, cmd: JointCommand) -> None:
        """Best-effort send (damping from a trip or ``close``): errors are logged only."""
        if not self._link.is_open:
            return
        try:
            self._send(cmd)
        except (OSError, ValueError) as exc:
            log.warning("could not send the damping command: %s", exc)

    def _receive(self, timeout_s: float) -> W.LowState | None:
        """Process the packets that arrive within ``timeout_s``; the newest valid state.

        Waits until one valid state has arrived (or the timeout), then drains whatever is
        queued without waiting.
        """
        return self._link.receive(timeout_s, self._accept)

    def _accept(self, data: bytes) -> W.LowState | None:
        """Decode a datagram from the robot; the LowState, or None for a refused one."""
        self.stats.received += 1
        try:
            low = W.decode_low_state(data)
        except W.PacketError as exc:
            self.stats.refuse(exc.reason)
            self._consecutive_bad += 1
            if self.stats.refused_total in (1, 10, 100, 1000):
                log.warning("refused LowState (%s); refused so far %s", exc, self.stats.refused)
            if exc.reason == "nonfinite":
                self._trip("non-finite LowState (NaN/inf in the IMU or joints)")
            elif self._consecutive_bad >= self.config.corrupt_burst:
                self._trip(f"burst of {self._consecutive_bad} corrupt packets ({exc.reason})")
            return None
        advance = None if self._tick_prev is None else (low.tick_us - self._tick_prev) & 0xFFFFFFFF
        if advance is not None and not 0 < advance < 1 << 31:
            # Not newer than the last accepted state (a replay, or stale): refused, and it
            # does not answer the watchdog, so a replay ends in damping like silence.
            self.stats.refuse("stale")
            n = self.stats.refused["stale"]
            if math.log10(n).is_integer():
                log.warning(
                    "refused LowState: tick %d does not advance past %d (%d stale so far)",
                    low.tick_us,
                    self._tick_prev,
                    n,
                )
            return None
        self.stats.accepted += 1
        self._consecutive_bad = 0
        self._last_valid_s = self.clock()
        self._watchdog.answered()
        if advance is not None:
            self._tick_total_us += advance
        self._tick_prev = low.tick_us
        self._last_low = low
        if self.mode in ("hold", "running"):
            self._check_measured(self._robot_state(low))
        return low

    def _robot_state(self, low: W.LowState | None = None) -> RobotState:
        low = low or self._last_low
        if low is None:
            raise A1LinkError("no valid state received yet")
        return W.low_state_to_robot_state(
            low,
            self.calibration,
            time_s=self._tick_total_us * 1e-6,
            step=self._step,
            tau_commanded_nm=self._last_tau_cmd,
            contact_threshold_n=self.config.contact_threshold_n,
        )

    # -- guard thread and signals ----------------------------------------------------------
    def _guard_loop(self) -> None:
        while not self._halt.wait(self.period_s):
            try:
                self.poll_guard()
            except Exception:  # the guard must never die silently
                log.exception("A1 guard thread error; tripping damping")
                self._trip("guard thread error")

    def _stop_guard(self) -> None:
        self._halt.set()
        if self._guard is not None and self._guard is not threading.current_thread():
            self._guard.join(timeout=1.0)
        self._guard = None

    def _install_sigint(self) -> None:
        if not self.config.handle_sigint or self._sigint_installed:
            return
        try:
            self._prev_sigint = signal.signal(signal.SIGINT, self._on_sigint)
            self._sigint_installed = True
        except ValueError:  # not the main thread
            log.debug("SIGINT handler not installed (not the main thread)")

    def _restore_sigint(self) -> None:
        if self._sigint_installed:
            try:
                signal.signal(signal.SIGINT, self._prev_sigint)
            except (ValueError, TypeError):
                pass
            self._sigint_installed = False

    def _on_sigint(self, signum: int, frame: Any) -> None:
        self._trip("Ctrl-C (SIGINT)", log_now=False)
        prev = self._prev_sigint
        if callable(prev):
            prev(signum, frame)
        elif prev == signal.SIG_DFL:
            raise KeyboardInterrupt
