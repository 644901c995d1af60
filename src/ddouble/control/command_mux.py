"""Velocity command multiplexer: prioritised sources, timeouts, safety clamps, the reflex.

Sources by priority: ``safe`` > ``reflex`` > ``operator`` (joystick) > ``script``.  A source's
command counts only while fresh (its timeout); the highest-priority fresh source wins; the result is
clamped to safe limits (every field: speeds, yaw rate, body height).  The reflex fires
when the estimated collapsibility of any foot reaches the threshold: it commands the
velocity opposite to the current motion, scaled (1× by default; the paper's 2–3× is a
setting), for a hold time, then hands control back.  With a confirmation time
(``reflex_confirm_s``, :class:`ReflexTrigger`) it fires only once one foot's estimate has
stayed at or above the threshold that long.

The perception watchdog: once a run expects estimates (:meth:`CommandMux.expect_perception`,
or the first estimate seen), every :meth:`CommandMux.select` checks the age of the newest
estimate (the time of the select minus the time of the step it estimates); past
``perception_timeout_s`` (after ``perception_grace_s`` from the start, while the
estimator's first window fills), or when told the perception is gone
(:meth:`CommandMux.perception_lost`), the ``safe`` source takes over: zero velocity at
the nominal body height (stop and stand).  It stays latched to the end of the run
(``safe_latched``, the default; False: it lets go once a fresh estimate arrives).  There is
no "walk on" setting.  When, in addition, the link to the operator is gone
(:meth:`CommandMux.operator_link_lost`: nobody can steer the robot any more) and no
operator command is fresh, the stand turns into damping after ``safe_damping_after_s``
(:attr:`MuxOutput.damping`): the robot is let down gently rather than left standing with
no one in charge.  The executed command (what :meth:`CommandMux.select` returns) is the
one the real robot runs and forwards to its double.
Time is passed in.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from ddouble.io.config import check, non_negative, positive, within
from ddouble.robot.spec import RobotSpec
from ddouble.robot.types import Command

log = logging.getLogger(__name__)

#: Safe body height range as fractions of a robot's nominal height (A1: 0.28 m → 0.18 to
#: 0.34 m: below, the trunk nears the ground and the knees their limits; above, the legs
#: near full stretch and lose their authority).
BODY_HEIGHT_RANGE = (0.18 / 0.28, 0.34 / 0.28)

PRIORITY = ("reflex", "operator", "script")

#: The watchdog's source: above every entry of :data:`PRIORITY`, never submitted.
SAFE = "safe"


@dataclass(frozen=True, kw_only=True)
class MuxConfig:
    """Multiplexer settings.

    Attributes:
        timeouts_s: how long each source's last command stays valid.
        max_vx_m_s, max_vy_m_s, max_yaw_rate_rad_s: safety clamps (symmetric).
        min_body_height_m, max_body_height_m: safety clamp of the body height (the A1's
            0.18–0.34 m around its nominal 0.28 m; :meth:`for_robot` scales it).  Every
            field of every executed command is clamped, whichever source sent it.
        reflex_threshold: Ĉ at which the reflex fires.
        reflex_confirm_s: how long one foot's Ĉ must have stayed at or above the threshold
            (s, by the estimates' times; 0: the first estimate at or above it fires).
        reflex_gain: reflex speed as a multiple of the current motion's.
        reflex_min_speed_m_s: reflex speed when the robot was (almost) still.
        reflex_hold_s: no second reflex fires within this long of one.  The reflex's
            command itself is executed for at most ``timeouts_s["reflex"]`` (1.0 s by
            default), after which the next source (operator, script) drives again.
        reflex_cooldown_s: minimum time between two reflexes.
        perception_timeout_s: the oldest the newest estimate may be (s, by the steps'
            times) before the safe stop; None: no watchdog (a run without an estimator).
        perception_grace_s: no estimate is expected before this time (s; the estimator's
            first window, ~0.5 s of pairs).
        safe_latched: the safe stop lasts to the end of the run (False: until a fresh
            estimate arrives).
        nominal_body_height_m: the body height of the safe stop (:meth:`for_robot`: the
            robot's).
        safe_damping_after_s: how long the safe stop stands before it damps, once the
            operator's link is gone too (s; None: it stands to the end of the run).
    """

    timeouts_s: dict[str, float] = field(
        default_factory=lambda: {"reflex": 1.0, "operator": 0.5, "script": math.inf}
    )
    max_vx_m_s: float = 1.6
    max_vy_m_s: float = 0.8
    max_yaw_rate_rad_s: float = 1.5
    min_body_height_m: float = 0.18
    max_body_height_m: float = 0.34
    reflex_threshold: float = 0.2
    reflex_confirm_s: float = 0.04  # chosen with the shipped model on the selection sets
    # 1.0 (the paper's 2-3x is --reflex-gain 2.5): chosen with a perfect estimate on
    # seeds no check uses, the paper's suite unchanged by it (docs/withstand.md).
    reflex_gain: float = 1.0
    reflex_min_speed_m_s: float = 0.3
    reflex_hold_s: float = 1.2
    reflex_cooldown_s: float = 0.5
    perception_timeout_s: float | None = 0.1
    perception_grace_s: float = 0.6
    safe_latched: bool = True
    nominal_body_height_m: float = 0.28
    safe_damping_after_s: float | None = 1.0

    def __post_init__(self) -> None:
        if not 0 < self.min_body_height_m <= self.max_body_height_m:
            raise ValueError("need 0 < min_body_height_m ≤ max_body_height_m")
        if min(self.max_vx_m_s, self.max_vy_m_s, self.max_yaw_rate_rad_s) < 0:
            raise ValueError("velocity clamps must be ≥ 0")
        timeouts = self.timeouts_s
        ok = isinstance(timeouts, dict) and all(
            isinstance(k, str) and isinstance(v, int | float) and v > 0 for k, v in timeouts.items()
        )
        check(ok, self, "timeouts_s", "a dict of source names to durations > 0", timeouts)
        for name in ("max_vx_m_s", "max_vy_m_s", "max_yaw_rate_rad_s"):
            non_negative(self, name)
        within(self, "reflex_threshold", 0.0, 1.0)
        for name in (
            "reflex_confirm_s",
            "reflex_gain",
            "reflex_min_speed_m_s",
            "reflex_hold_s",
            "reflex_cooldown_s",
        ):
            non_negative(self, name)
        positive(self, "perception_timeout_s", optional=True)
        non_negative(self, "perception_grace_s")
        check(
            isinstance(self.safe_latched, bool), self, "safe_latched", "a bool", self.safe_latched
        )
        positive(self, "nominal_body_height_m")
        v = self.safe_damping_after_s
        ok = v is None or (isinstance(v, int | float) and math.isfinite(v) and v >= 0)
        check(ok, self, "safe_damping_after_s", "None or a duration ≥ 0", v)

    @staticmethod
    def for_robot(robot: RobotSpec, **kwargs) -> MuxConfig:
        """Settings whose body height range is :data:`BODY_HEIGHT_RANGE` × the robot's
        nominal height (other fields from ``kwargs``)."""
        h = robot.nominal_body_height_m
        lo, hi = BODY_HEIGHT_RANGE
        heights = {
            "min_body_height_m": lo * h,
            "max_body_height_m": hi * h,
            "nominal_body_height_m": h,
        }
        return MuxConfig(**{**heights, **kwargs})


class ReflexTrigger:
    """Whether the estimates call for the reflex: some foot's Ĉ has stayed at or above the
    threshold for the confirmation time (temporal confirmation; 0 s: at once).

    One definition for the multiplexer and the offline benchmark
    (:func:`ddouble.runs.perception_benchmark.reflex_times`).  A foot's run of estimates at
    or above the threshold starts at its first such estimate and ends at one below it (a
    NaN estimate is below).

    Args:
        threshold: Ĉ at or above which a foot calls for the reflex.
        confirm_s: how long a run must have lasted, s.
    """

    #: Slack on the confirmation time (the estimates' times are sums of 20 ms steps).
    EPS_S = 1e-6

    def __init__(self, threshold: float, confirm_s: float = 0.0) -> None:
        self.threshold = float(threshold)
        self.confirm_s = float(confirm_s)
        self._since: np.ndarray | None = None

    def update(self, c_hat: np.ndarray, t_s: float) -> bool:
        """Feed one estimate (n_feet,) at ``t_s``; True when some foot's run is confirmed."""
        above = np.asarray(c_hat, float) >= self.threshold
        since = self._since
        if since is None or since.shape != above.shape:
            since = np.full(above.shape, np.nan)
        since = np.where(above, np.where(np.isnan(since), t_s, since), np.nan)
        self._since = since
        if not above.any():
            return False
        return bool(np.any(t_s - since[above] >= self.confirm_s - self.EPS_S))


@dataclass
class MuxOutput:
    """The executed command and where it came from."""

    command: Command
    source: str
    reflex_active: bool
    damping: bool = False


@dataclass
class SafeState:
    """The perception watchdog's record: when and why the safe stop began, how long it
    lasted (``safe_s`` up to the last :meth:`CommandMux.select`)."""

    lost_at_s: float | None = None
    reason: str = ""
    safe_s: float = 0.0
    active_since_s: float | None = None
    #: When the stand turned into damping (None: it did not), and why.
    damping_since_s: float | None = None
    damping_reason: str = ""


class CommandMux:
    """Prioritised velocity multiplexer with the collapsibility reflex and the perception
    watchdog."""

    def __init__(self, config: MuxConfig | None = None) -> None:
        self.config = config or MuxConfig()
        self._watching = False
        self._newest_estimate_t: float | None = None
        self._lost_reason = ""  # told from outside (the link): lasts
        self._operator_lost = ""  # the same, for the operator's link
        self._piece_reason = ""  # a lost piece: stops even a run without an estimator
        self.safe = SafeState()
        self._last_select_t: float | None = None
        self._latest: dict[str, tuple[float, Command]] = {}
        self._reflex_until = -math.inf
        self._trigger = ReflexTrigger(self.config.reflex_threshold, self.config.reflex_confirm_s)
        self._reflex_cmd: Command | None = None
        self._last_reflex = -math.inf
        self.reflex_count = 0
        self.last_output = MuxOutput(Command(), "script", False)

    def submit(self, source: str, command: Command, t_s: float) -> None:
        """A source offers a command at time ``t_s``."""
        if source not in PRIORITY:
            raise ValueError(f"unknown command source {source!r} (one of {PRIORITY})")
        self._latest[source] = (t_s, command)

    def expect_perception(self) -> None:
        """Estimates are part of this run: the watchdog runs from the start (its grace
        period first).  Without this call it starts with the first estimate seen."""
        self._watching = self.config.perception_timeout_s is not None

    def observe_estimate_time(self, estimated_t_s: float) -> None:
        """An estimate arrived for the step at ``estimated_t_s`` (step n: n·dt)."""
        if self.config.perception_timeout_s is None:
            return
        self._watching = True
        if self._newest_estimate_t is None or estimated_t_s > self._newest_estimate_t:
            self._newest_estimate_t = estimated_t_s

    def perception_lost(self, reason: str) -> None:
        """The perception is gone whatever the estimates' age (e.g. the synchronizer link
        is lost): the next :meth:`select` stops safely, and stays so (if watching)."""
        if not self._lost_reason:
            self._lost_reason = reason

    def piece_lost(self, reason: str) -> None:
        """A piece the run needs is gone (e.g. the double): the next :meth:`select` stops
        safely and stays so, whether or not the run has an estimator to watch."""
        if not self._piece_reason:
            self._piece_reason = reason

    def operator_link_lost(self, reason: str) -> None:
        """Nobody can reach the robot any more to steer it (the operator's link is gone):
        a safe stop in force then turns into damping (``safe_damping_after_s``)."""
        if not self._operator_lost:
            self._operator_lost = reason

    def _damping(self, t_s: float) -> bool:
        """Whether the safe stop in force at ``t_s`` should damp."""
        cfg, st = self.config, self.safe
        if cfg.safe_damping_after_s is None or not self._operator_lost:
            return False
        if st.damping_since_s is not None:
            return True
        entry = self._latest.get("operator")
        timeout = cfg.timeouts_s.get("operator", math.inf)
        if entry is not None and t_s - entry[0] <= timeout:
            return False  # a local operator (e.g. the robot's own remote) is still there
        assert st.active_since_s is not None
        if t_s - st.active_since_s < cfg.safe_damping_after_s:
            return False
        st.damping_since_s = t_s
        st.damping_reason = f"{st.reason}; {self._operator_lost}"
        log.warning("safe stop at %.3f s turns to damping: %s", t_s, st.damping_reason)
        return True

    def estimate_age_s(self, t_s: float) -> float | None:
        """How old the newest estimate is at ``t_s`` (None: none yet)."""
        if self._newest_estimate_t is None:
            return None
        return t_s - self._newest_estimate_t

    def _perception_fault(self, t_s: float) -> str:
        """Why the perception counts as lost at ``t_s`` ("" when alive or not watched)."""
        cfg = self.config
        if self._piece_reason:
            return self._piece_reason
        if not self._watching or cfg.perception_timeout_s is None:
            return ""
        if self._lost_reason:
            return self._lost_reason
        if t_s < cfg.perception_grace_s:
            return ""
        age = self.estimate_age_s(t_s)
        if age is None:
            return f"no estimate by {cfg.perception_grace_s:g} s"
        deadline = max(cfg.perception_grace_s, self._newest_estimate_t + cfg.perception_timeout_s)
        if t_s > deadline:
            bound_ms = cfg.perception_timeout_s * 1e3
            return f"newest estimate {age * 1e3:.0f} ms old (bound {bound_ms:g} ms)"
        return ""

    def _update_safe(self, t_s: float) -> bool:
        """Advance the watchdog to ``t_s``; whether the safe stop is in force."""
        st = self.safe
        if st.active_since_s is not None and self._last_select_t is not None:
            st.safe_s += max(t_s - self._last_select_t, 0.0)
        self._last_select_t = t_s
        if st.active_since_s is not None and self.config.safe_latched:
            return True
        reason = self._perception_fault(t_s)
        if reason and st.active_since_s is None:
            st.active_since_s = t_s
            if st.lost_at_s is None:
                st.lost_at_s, st.reason = t_s, reason
            log.warning("perception lost at %.3f s: %s; safe stop", t_s, reason)
        elif not reason and st.active_since_s is not None:
            log.warning("perception back at %.3f s; safe stop released", t_s)
            st.active_since_s = None
        return st.active_since_s is not None

    def observe_collapsibility(
        self, c_hat: np.ndarray, t_s: float, current: Command | None = None
    ) -> bool:
        """Feed per-foot estimates; fire the reflex if a foot's has stayed at or above the
        threshold for the confirmation time (:class:`ReflexTrigger`).

        Args:
            c_hat: (4,) estimated collapsibility.
            t_s: time of the estimate.
            current: the motion to reverse (default: the last executed command).

        Returns:
            True if the reflex fired now.
        """
        cfg = self.config
        if not self._trigger.update(c_hat, t_s):
            return False
        if t_s < self._reflex_until or t_s - self._last_reflex < cfg.reflex_cooldown_s:
            return False
        motion = current or self.last_output.command
        vx, vy = motion.vx_m_s, motion.vy_m_s
        speed = math.hypot(vx, vy)
        if speed < 1e-3:
            # Still: back off along the body's x axis.
            vx, vy, speed = 1.0, 0.0, 1.0
            scale = cfg.reflex_min_speed_m_s
        else:
            scale = max(cfg.reflex_gain * speed, cfg.reflex_min_speed_m_s)
        self._reflex_cmd = Command(
            -vx / speed * scale, -vy / speed * scale, 0.0, motion.body_height_m
        )
        self._reflex_until = t_s + cfg.reflex_hold_s
        self._last_reflex = t_s
        self.reflex_count += 1
        self.submit("reflex", self._reflex_cmd, t_s)
        return True

    def select(self, t_s: float) -> MuxOutput:
        """The executed command at ``t_s`` (highest-priority fresh source, clamped)."""
        cfg = self.config
        chosen, source = Command(), "none"
        damping = False
        if self._update_safe(t_s):
            chosen = Command(0.0, 0.0, 0.0, cfg.nominal_body_height_m)
            source = SAFE
            damping = self._damping(t_s)
        for name in PRIORITY if source != SAFE else ():
            if name == "reflex" and t_s >= self._reflex_until:
                continue
            entry = self._latest.get(name)
            if entry is None:
                continue
            t_cmd, cmd = entry
            if t_s - t_cmd <= cfg.timeouts_s.get(name, math.inf):
                chosen, source = cmd, name
                break
        clamped = Command(
            vx_m_s=float(np.clip(chosen.vx_m_s, -cfg.max_vx_m_s, cfg.max_vx_m_s)),
            vy_m_s=float(np.clip(chosen.vy_m_s, -cfg.max_vy_m_s, cfg.max_vy_m_s)),
            yaw_rate_rad_s=float(
                np.clip(chosen.yaw_rate_rad_s, -cfg.max_yaw_rate_rad_s, cfg.max_yaw_rate_rad_s)
            ),
            body_height_m=float(
                np.clip(chosen.body_height_m, cfg.min_body_height_m, cfg.max_body_height_m)
            ),
        )
        if not all(math.isfinite(v) for v in clamped.as_array()):
            clamped, source = Command(), "safety"
        self.last_output = MuxOutput(clamped, source, source == "reflex", damping)
        return self.last_output
