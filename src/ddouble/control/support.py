"""Support-loss reflex: catch the robot when a foot finds nothing under it.

The velocity reflex (:mod:`ddouble.control.command_mux`) reverses the walking command when
the estimator sees soft ground; it leaves the legs on their trot schedule.  Over a hidden
pit that is not enough: the foot due in stance finds no ground, the diagonal pair that
just lifted off leaves a single foot under the robot, and the MPC plans forces on a foot
that has nothing under it.  This layer, inside the controller and below the velocity
reflex, reacts within the control tick in which the evidence is complete:

* **Evidence** (:class:`SupportMonitor`), per foot, from the controller's own inputs — no
  simulator: a foot planned in stance that has felt nothing for ``lost_after_s`` since
  its planned touchdown (its ground is missing), or a stance foot whose estimated
  collapsibility Ĉ (an input from the estimator, optional) reaches
  ``lost_collapsibility`` (its ground is giving way).
* **Reflex** (:class:`SupportReflex`), in phases:

  1. ``catch`` — the lost foot leaves the contact schedule at once (the MPC and the WBC
     re-plan on the remaining support); the feet that are in the air are brought back
     down to where they last lifted off (ground they stood on a moment ago), so the robot
     stands on three legs; the lost foot is lifted clear of the edge and put back at its
     own last lift-off point; the body is held still over the remaining support.
  2. ``settle`` — four feet on known ground, standing, for ``settle_s``.
  3. ``back_out`` — trot away from the lost support (opposite to the velocity it had when
     the support was lost) at ``back_out_speed_m_s`` for ``back_out_s``.
  4. ``hold`` — stand until the operator releases the command (a zero command), so that a
     stick still held forward does not walk the robot straight back into the hole.

Positions are in the controller's world frame (the state estimator's), m; times in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ddouble.control.swing import min_jerk
from ddouble.io.config import (
    check,
    freeze_tuple,
    non_negative,
    non_negative_seq,
    positive,
    within,
)
from ddouble.robot.types import Command

#: A moved foot not felt at the end of its move keeps descending at this speed, m/s, ...
SEARCH_SPEED_M_S = 0.3
#: ... down to this far below its target, m, ...
SEARCH_DEPTH_M = 0.03
#: ... for at most this long, s (then it counts as down).
SEARCH_S = 0.1

#: Phases of the reflex, in order (``idle`` when it is not engaged).
PHASES = ("idle", "catch", "settle", "back_out", "hold")


@dataclass(frozen=True, kw_only=True)
class SupportConfig:
    """Support-loss detection and reflex settings.

    Attributes:
        enabled: False turns the layer off (the controller then behaves as without it).
        lost_after_s: a foot planned in stance that has felt nothing this long after its
            planned touchdown has lost its support, s.
        lost_collapsibility: Ĉ of a stance foot at or above which its ground is giving way
            (collapsible, not merely soft: the velocity reflex handles that at 0.2).
        catch_swing_s: time for a foot in the air to get back to its lift-off point, s.
        retreat_swing_s: time for the lost foot to lift, move back to its own last
            lift-off point and set down, s.
        retreat_clearance_m: height above its lift-off point the lost foot is lifted to.
        settle_s: standing time on four feet before backing out, s.
        back_out_speed_m_s: speed of the back-out walk.
        back_out_s: duration of the back-out walk, s.
        release_speed_m_s: an operator command below this speed (and turning rate below
            ``release_speed_m_s`` rad/s) releases the final hold.
        catch_mpc_weights: (12,) the MPC's state weights while the reflex holds the body
            (rpy, p, ω, v): position and velocity count for more than in a trot, so that
            the body stops over the support.
    """

    enabled: bool = False
    lost_after_s: float = 0.1
    lost_collapsibility: float = 0.6
    catch_swing_s: float = 0.03
    retreat_swing_s: float = 0.15
    retreat_clearance_m: float = 0.08
    settle_s: float = 0.3
    back_out_speed_m_s: float = 0.3
    back_out_s: float = 1.0
    release_speed_m_s: float = 0.05
    catch_mpc_weights: tuple[float, ...] = (
        2.0,
        2.0,
        10.0,
        50.0,
        50.0,
        50.0,
        0.1,
        0.1,
        0.3,
        5.0,
        5.0,
        0.2,
    )

    def __post_init__(self) -> None:
        check(isinstance(self.enabled, bool), self, "enabled", "a bool", self.enabled)
        for name in ("lost_after_s", "catch_swing_s", "retreat_swing_s"):
            positive(self, name)
        for name in (
            "retreat_clearance_m",
            "settle_s",
            "back_out_speed_m_s",
            "back_out_s",
            "release_speed_m_s",
        ):
            non_negative(self, name)
        within(self, "lost_collapsibility", 0.0, 1.0)
        freeze_tuple(self, "catch_mpc_weights")
        non_negative_seq(self, "catch_mpc_weights", 12)


class SupportMonitor:
    """Per-foot support evidence from the planned phase and the sensed contacts."""

    def __init__(self, n_legs: int, config: SupportConfig) -> None:
        self.config = config
        self._n = n_legs
        self.reset()

    def reset(self) -> None:
        self._felt = [True] * self._n
        self._prev_planned = [True] * self._n
        self._touchdown_s = [-math.inf] * self._n

    def update(
        self,
        t_s: float,
        planned: np.ndarray,
        sensed: np.ndarray,
        stance: np.ndarray,
        collapsibility: np.ndarray | None,
        ignore: frozenset[int] | set[int] = frozenset(),
    ) -> list[tuple[int, str]]:
        """The feet that have lost their support at ``t_s``, with the evidence.

        Args:
            t_s: controller time, s.
            planned: (n_legs,) feet the gait plans in stance.
            sensed: (n_legs,) contact flags from the foot sensors.
            stance: (n_legs,) feet the contact logic treats as supporting.
            collapsibility: (n_legs,) Ĉ per foot, or None when no estimate is available.
            ignore: legs not to judge (the ones the reflex is moving).
        """
        cfg = self.config
        felt, prev, touchdown = self._felt, self._prev_planned, self._touchdown_s
        lost: list[tuple[int, str]] = []
        planned_l = np.asarray(planned).tolist()
        touch = np.asarray(sensed).tolist()
        supporting = np.asarray(stance).tolist()
        for i in range(self._n):
            down = planned_l[i]
            if down and not prev[i]:
                felt[i], touchdown[i] = False, t_s  # a new planned stance: nothing felt yet
            if touch[i]:
                felt[i] = True
            prev[i] = down
            if i in ignore:
                continue
            waited = t_s - touchdown[i]
            if down and not felt[i] and waited >= cfg.lost_after_s:
                lost.append((i, f"nothing felt {waited * 1e3:.0f} ms after its touchdown"))
            elif collapsibility is not None and supporting[i]:
                c = float(collapsibility[i])
                if c >= cfg.lost_collapsibility:
                    lost.append((i, f"its ground gives way (C_hat {c:.2f})"))
        return lost

    def felt(self) -> list[bool]:
        """Per leg, whether the foot has been felt since its planned touchdown (a foot in
        the air is "felt" from its last stance)."""
        return list(self._felt)


@dataclass
class FootMove:
    """A foot moved by the reflex: from ``start`` to ``end`` (world, m) in ``duration_s``
    from ``t0_s``, rising to ``apex_z_m`` on the way when ``lift`` (the lost foot)."""

    start: np.ndarray
    end: np.ndarray
    t0_s: float
    duration_s: float
    apex_z_m: float
    lift: bool
    landed: bool = False

    def at(self, t_s: float) -> tuple[list[float], list[float], list[float]]:
        """Target position, velocity and acceleration (3 floats each) at ``t_s``; past the
        end the target keeps descending at :data:`SEARCH_SPEED_M_S` (down to
        :data:`SEARCH_DEPTH_M`) until the foot is felt."""
        T = self.duration_s
        late = t_s - self.t0_s - T
        if late > 0.0:
            ex, ey, ez = self.end.tolist()
            depth = min(SEARCH_SPEED_M_S * late, SEARCH_DEPTH_M)
            vz = -SEARCH_SPEED_M_S if depth < SEARCH_DEPTH_M else 0.0
            return [ex, ey, ez - depth], [0.0, 0.0, vz], [0.0, 0.0, 0.0]
        s = min(max((t_s - self.t0_s) / T, 0.0), 1.0)
        sx, sy, sz = self.start.tolist()
        ex, ey, ez = self.end.tolist()
        if not self.lift:
            b, db, ddb = min_jerk(s)
            return (
                [sx + (ex - sx) * b, sy + (ey - sy) * b, sz + (ez - sz) * b],
                [(ex - sx) * db / T, (ey - sy) * db / T, (ez - sz) * db / T],
                [(ex - sx) * ddb / T**2, (ey - sy) * ddb / T**2, (ez - sz) * ddb / T**2],
            )
        # Lifted: straight up over the first 30 %, across at the apex over the next 40 %,
        # straight down over the last 30 % (clear of the edge it went over).
        apex = self.apex_z_m
        if s < 0.3:
            h, dh, ddh = min_jerk(s / 0.3)
            d = 0.3 * T
            return (
                [sx, sy, sz + (apex - sz) * h],
                [0.0, 0.0, (apex - sz) * dh / d],
                [0.0, 0.0, (apex - sz) * ddh / d**2],
            )
        if s < 0.7:
            b, db, ddb = min_jerk((s - 0.3) / 0.4)
            d = 0.4 * T
            return (
                [sx + (ex - sx) * b, sy + (ey - sy) * b, apex],
                [(ex - sx) * db / d, (ey - sy) * db / d, 0.0],
                [(ex - sx) * ddb / d**2, (ey - sy) * ddb / d**2, 0.0],
            )
        h, dh, ddh = min_jerk((s - 0.7) / 0.3)
        d = 0.3 * T
        return (
            [ex, ey, apex + (ez - apex) * h],
            [0.0, 0.0, (ez - apex) * dh / d],
            [0.0, 0.0, (ez - apex) * ddh / d**2],
        )

    def done(self, t_s: float) -> bool:
        """True once the move and its search for the ground are over."""
        return t_s - self.t0_s >= self.duration_s + SEARCH_S


class SupportReflex:
    """The reflex's state machine (see the module docstring).

    The controller calls :meth:`engage` when the monitor reports a lost foot,
    :meth:`command` to replace the operator's command while the reflex runs, and reads
    the feet it moves (:attr:`moves`) and :meth:`landing_time` to
    build the contact schedule.
    """

    def __init__(self, n_legs: int, config: SupportConfig) -> None:
        self.config = config
        self._n = n_legs
        self.reset()

    def reset(self) -> None:
        self.phase = "idle"
        self.since_s = 0.0
        self.moves: dict[int, FootMove] = {}
        self.lost: list[int] = []
        self.reason = ""
        self.events = 0
        self._back_dir = (0.0, 0.0)

    @property
    def active(self) -> bool:
        """True while the reflex (not the gait) decides where the feet go."""
        return self.phase in ("catch", "settle")

    def engage(
        self,
        t_s: float,
        lost: list[tuple[int, str]],
        feet_world_m: np.ndarray,
        last_support_world_m: np.ndarray,
        supporting: np.ndarray,
        vel_heading_m_s: tuple[float, float],
        lost_dir_heading: tuple[float, float],
    ) -> None:
        """Start (or extend) the catch.

        Args:
            t_s: now.
            lost: (leg, evidence) pairs from the monitor.
            feet_world_m: (n_legs, 3) feet now.
            last_support_world_m: (n_legs, 3) where each foot was last felt on the ground.
            supporting: (n_legs,) feet on the ground now.
            vel_heading_m_s: base velocity in the heading frame (backs out against it).
            lost_dir_heading: heading-frame direction from the base to the lost foot (the
                back-out direction's fallback when the robot is not moving).
        """
        cfg = self.config
        first = self.phase not in ("catch", "settle")
        new = [leg for leg, _ in lost if leg not in self.lost]
        if not new:
            return
        self.events += 1
        self.reason = "; ".join(f"leg {leg}: {why}" for leg, why in lost if leg in new)
        self.lost.extend(new)
        if first:
            vx, vy = vel_heading_m_s
            speed = math.hypot(vx, vy)
            if speed > 0.05:
                self._back_dir = (-vx / speed, -vy / speed)
            else:
                lx, ly = lost_dir_heading
                norm = math.hypot(lx, ly) or 1.0
                self._back_dir = (-lx / norm, -ly / norm)
        self.phase, self.since_s = "catch", t_s
        on_ground = np.asarray(supporting).tolist()
        for leg in range(self._n):
            if leg in self.moves and leg not in new:
                continue
            if leg in new:
                end = last_support_world_m[leg].copy()
                apex = max(float(end[2]), float(feet_world_m[leg][2])) + cfg.retreat_clearance_m
                self.moves[leg] = FootMove(
                    feet_world_m[leg].copy(), end, t_s, cfg.retreat_swing_s, apex, True
                )
            elif not on_ground[leg]:
                self.moves[leg] = FootMove(
                    feet_world_m[leg].copy(),
                    last_support_world_m[leg].copy(),
                    t_s,
                    cfg.catch_swing_s,
                    0.0,
                    False,
                )

    def update_landings(self, t_s: float, sensed: np.ndarray) -> None:
        """Mark moved feet as landed (felt in the last part of their move, or at its end)
        and advance the phases."""
        touch = np.asarray(sensed).tolist()
        for leg, move in self.moves.items():
            if move.landed:
                continue
            elapsed = (t_s - move.t0_s) / move.duration_s
            if move.done(t_s) or (elapsed >= 0.8 and touch[leg]):
                move.landed = True
        cfg = self.config
        if self.phase == "catch" and all(m.landed for m in self.moves.values()):
            self.phase, self.since_s = "settle", t_s
        elif self.phase == "settle" and t_s - self.since_s >= cfg.settle_s:
            self.phase, self.since_s = "back_out", t_s
            self.moves, self.lost = {}, []
        elif self.phase == "back_out" and t_s - self.since_s >= cfg.back_out_s:
            self.phase, self.since_s = "hold", t_s

    def command(self, operator: Command) -> Command:
        """The command the controller tracks while the reflex runs (``operator`` when idle)."""
        if self.phase == "idle":
            return operator
        height = operator.body_height_m
        if self.phase == "back_out":
            s = self.config.back_out_speed_m_s
            bx, by = self._back_dir
            return Command(vx_m_s=bx * s, vy_m_s=by * s, body_height_m=height)
        if self.phase == "hold":
            released = (
                math.hypot(operator.vx_m_s, operator.vy_m_s) < self.config.release_speed_m_s
                and abs(operator.yaw_rate_rad_s) < self.config.release_speed_m_s
            )
            if released:
                self.phase = "idle"
                return operator
        return Command(body_height_m=height)

    def landing_time(self, leg: int) -> float:
        """When a moved foot is due down, s (−inf for feet the reflex does not move)."""
        move = self.moves.get(leg)
        if move is None or move.landed:
            return -math.inf
        return move.t0_s + move.duration_s
