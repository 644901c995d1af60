"""Support-loss reflex: catch the robot when a foot finds nothing under it.

The velocity reflex (:mod:`ddouble.control.command_mux`) reverses the walking command when
the estimator sees soft ground; it leaves the legs on their trot schedule.  Over a hidden
pit that is not enough: the foot due in stance finds no ground, the diagonal pair that
just lifted off leaves a single foot under the robot, and the MPC plans forces on a foot
that has nothing under it.  This layer, inside the controller and below the velocity
reflex, reacts within the control tick in which the evidence is complete.

**Evidence** (:class:`SupportMonitor`), per foot, from the controller's own inputs (no
simulator):

* *late* — a foot planned in stance that has felt nothing ``brace_after_s`` after its
  planned touchdown (a step down, or a hole);
* *unloaded* — a felt stance foot, ``unloaded_after_s`` past its planned touchdown, whose
  measured normal force has stayed below ``unloaded_fraction`` of the force the MPC plans
  on it (the plan at least ``unloaded_min_plan_n``) for ``unloaded_for_s``: the ground
  under it gave way after it was felt (a foot on a pit's lip sliding in, grass that bore it
  for an instant).  It is always counted (:attr:`SupportMonitor.unloaded_stances`,
  ``support_unloaded``); with ``act_on_unloaded`` it is reported like a late foot (the
  robot braces and the foot searches downwards), off by default until it is measured to
  help (``docs/withstand.md``);
* *soft but bearing* — a felt stance foot whose estimated collapsibility Ĉ (an optional
  input from the estimator) reaches ``lost_collapsibility`` (a collapsible tile, mud) is
  not this layer's: it stays in stance, and this layer only records it
  (:attr:`SupportMonitor.handed`, counted in ``handoffs``).  The velocity reflex, in the
  command multiplexer, acts on the same Ĉ (at 0.2) and backs the robot out while it keeps
  trotting.  Measured (``docs/withstand.md``, "Fourth round"): catching such a foot
  put the feet down behind the tile's edge, where the body's momentum tipped the robot
  over its front feet; on a 400 N/m tile the full reflex went from 3 of 3 runs down to 0
  of 3 in each engine when the catch was dropped.  Whether a late foot's ground is there
  at all is left to its search (a step down is found within ``reach_m``).

**Reflex** (:class:`SupportReflex`), in phases:

1. ``brace`` (a late foot) — the robot stops and stands on the feet it has: the feet in the
   air land at once where they would stop the body (under their hips, ahead by the
   capture-point offset), but no further in the direction of travel than the ground the
   feet have stood on, less ``edge_margin_m``; the body is held over that support, and the
   late foot keeps searching downwards, out of the contact schedule and out of the state
   estimate.
   If it finds the ground within ``reach_m`` below where it was due, it was a step down:
   the robot walks on (back to ``idle``).
2. ``catch`` — a foot lost (not found within reach, nor within ``lost_after_s``): it is lifted
   straight up, carried back to where it was last felt on the ground and set down; the
   body is held still over the remaining support.
3. ``settle`` — four feet on known ground, standing, for ``settle_s``.
4. ``back_out`` — trot away from the lost support (opposite to the velocity it had when the
   reflex started) at ``back_out_speed_m_s`` for ``back_out_s``.
5. ``hold`` — stand until the operator releases the command (a zero command), so that a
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

#: Run figures of the support-loss layer (see :meth:`Controller.support_figures`): braces
#: for a late foot, feet caught as lost, stances handed to the velocity reflex, and stances
#: in which a felt foot lost its load.
SUPPORT_FIGURES = ("support_braces", "support_losses", "support_handoffs", "support_unloaded")
#: Phases of the reflex, in order (``idle`` when it is not engaged).
PHASES = ("idle", "brace", "catch", "settle", "back_out", "hold")
#: A returned or retreated foot not felt at the end of its move keeps descending at this
#: speed, m/s, down to :data:`LANDING_SEARCH_DEPTH_M` below its target, for at most
#: :data:`LANDING_SEARCH_S` (then it counts as down).
LANDING_SEARCH_SPEED_M_S = 0.3
LANDING_SEARCH_DEPTH_M = 0.03
LANDING_SEARCH_S = 0.1


@dataclass(frozen=True, kw_only=True)
class SupportConfig:
    """Support-loss detection and reflex settings.

    Attributes:
        enabled: False turns the layer off (the controller then behaves as without it).
        brace_after_s: a foot planned in stance that has felt nothing this long after its
            planned touchdown makes the robot brace, s.
        search_speed_m_s: downward speed of the late foot while the robot braces.
        reach_m: how far below where it was due the late foot searches before its
            support counts as lost, m.
        lost_after_s: a late foot not felt this long after its planned touchdown has lost
            its support, whatever its depth, s.
        lost_collapsibility: Ĉ of a felt stance foot at or above which its ground counts as
            giving way under it: recorded as a handoff (the velocity reflex's case), not
            caught.
        catch_swing_s: time for a foot in the air to land when the robot braces, s.
        retreat_swing_s: time for a lost foot to lift, move back to its last support and
            set down, s.
        retreat_clearance_m: height above its last support the lost foot is lifted to.
        edge_margin_m: feet put back down land this far behind their last support (against
            the direction of travel), away from an edge they may have stood on, m.
        hold_liftoff_s: experimental, 0 (off) by default.  A foot due to lift off stays
            on the ground, for at most this long after its planned lift-off, while a foot
            due down has felt nothing yet (the robot never stands on one foot over a
            hole), s, at most 0.3.  It engages at every touchdown of the trot, since the
            foot due down is not felt yet on the switch tick, and is released when it is.
            Measured in ``docs/withstand.md``: it does not save the robot yet.
        midline_fraction: experimental, 0 (off) by default.  Any foot in the air whose
            nearest neighbour is in doubt (late or lost; front or hind) lands this fraction
            of the way from its own capture point towards that neighbour's (0.5: under the
            body's midline), so that the support holds the body on that side.
        crouch_m: experimental, 0 (off) by default, at most 0.15.  The body is lowered by
            this much, in one step (not ramped), while the reflex holds it (brace, catch,
            settle), m.
        unloaded_fraction: a felt stance foot whose measured normal force stays below this
            fraction of the MPC's planned normal force counts as unloaded (0: never).
        unloaded_min_plan_n: only while the plan puts at least this much on it, N.
        unloaded_after_s: only this long after its planned touchdown (the foot takes
            its load over the first tens of ms of a stance), s.
        unloaded_for_s: for this long without a break, s.
        act_on_unloaded: report an unloaded foot to the reflex like a late one (False:
            count it only).
        settle_s: standing time on four feet before backing out, s.
        back_out_speed_m_s: speed of the back-out walk.
        back_out_s: duration of the back-out walk, s.
        release_speed_m_s: an operator command below this speed (and turning rate below
            ``release_speed_m_s`` rad/s) releases the final hold.
        hold_mpc_weights: (12,) the MPC's state weights while the reflex holds the body
            (rpy, p, ω, v): position and velocity count for more than in a trot, so that
            the body stops over the support.
    """

    enabled: bool = False
    brace_after_s: float = 0.04
    hold_liftoff_s: float = 0.0
    search_speed_m_s: float = 0.5
    reach_m: float = 0.12
    lost_after_s: float = 0.4
    lost_collapsibility: float = 0.6
    catch_swing_s: float = 0.03
    retreat_swing_s: float = 0.15
    retreat_clearance_m: float = 0.08
    edge_margin_m: float = 0.04
    midline_fraction: float = 0.0
    crouch_m: float = 0.0
    unloaded_fraction: float = 0.2
    unloaded_min_plan_n: float = 40.0
    unloaded_after_s: float = 0.06
    unloaded_for_s: float = 0.02
    act_on_unloaded: bool = False
    settle_s: float = 0.3
    back_out_speed_m_s: float = 0.3
    back_out_s: float = 1.0
    release_speed_m_s: float = 0.05
    hold_mpc_weights: tuple[float, ...] = (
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
        ok = isinstance(self.act_on_unloaded, bool)
        check(ok, self, "act_on_unloaded", "a bool", self.act_on_unloaded)
        for name in (
            "brace_after_s",
            "search_speed_m_s",
            "lost_after_s",
            "catch_swing_s",
            "retreat_swing_s",
        ):
            positive(self, name)
        for name in (
            "reach_m",
            "retreat_clearance_m",
            "edge_margin_m",
            "hold_liftoff_s",
            "crouch_m",
            "settle_s",
            "back_out_speed_m_s",
            "back_out_s",
            "release_speed_m_s",
            "unloaded_min_plan_n",
            "unloaded_after_s",
            "unloaded_for_s",
        ):
            non_negative(self, name)
        within(self, "lost_collapsibility", 0.0, 1.0)
        within(self, "unloaded_fraction", 0.0, 1.0)
        within(self, "midline_fraction", 0.0, 1.0)
        # A crouch deeper than 0.15 m would drive the A1's 0.28 m body towards the ground; a
        # lift-off held for more than 0.3 s (a trot's half cycle) stops the gait itself.
        within(self, "crouch_m", 0.0, 0.15)
        within(self, "hold_liftoff_s", 0.0, 0.3)
        ok = self.lost_after_s > self.brace_after_s
        check(ok, self, "lost_after_s", "longer than brace_after_s", self.lost_after_s)
        freeze_tuple(self, "hold_mpc_weights")
        non_negative_seq(self, "hold_mpc_weights", 12)


@dataclass(frozen=True)
class SupportReport:
    """One foot's support evidence: ``kind`` is ``late`` (planned down, nothing felt) or
    ``unloaded`` (felt, then its load went; see :class:`SupportConfig`)."""

    leg: int
    kind: str
    why: str


class SupportMonitor:
    """Per-foot support evidence from the planned phase, the sensed contacts, the
    estimated collapsibility and the feet's measured and planned normal forces."""

    def __init__(self, n_legs: int, config: SupportConfig) -> None:
        self.config = config
        self._n = n_legs
        self.reset()

    def reset(self) -> None:
        self._felt = [True] * self._n
        self._prev_planned = [True] * self._n
        self._touchdown_s = [-math.inf] * self._n
        self._liftoff_s = [-math.inf] * self._n
        #: Feet kept on the ground past their planned lift-off this tick (see :meth:`update`).
        self.held: list[int] = []
        #: Felt stance feet whose Ĉ reached ``lost_collapsibility`` this tick: soft ground
        #: that still bears them, the velocity reflex's case (this layer leaves them be).
        self.handed: list[int] = []
        #: Stances in which a foot was handed to the velocity reflex, so far.
        self.handoffs = 0
        self._handed_this_stance = [False] * self._n
        #: Felt stance feet that lost their load this tick (see :class:`SupportConfig`).
        self.unloaded: list[int] = []
        #: Stances in which a felt foot lost its load, so far.
        self.unloaded_stances = 0
        self._unloaded_since_s = [math.inf] * self._n
        self._unloaded_this_stance = [False] * self._n

    def update(
        self,
        t_s: float,
        planned: np.ndarray,
        sensed: np.ndarray,
        stance: np.ndarray,
        collapsibility: np.ndarray | None,
        ignore: frozenset[int] | set[int] = frozenset(),
        force_n: np.ndarray | None = None,
        planned_force_n: np.ndarray | None = None,
    ) -> list[SupportReport]:
        """The feet whose support is in doubt at ``t_s``, with the evidence.

        Args:
            t_s: controller time, s.
            planned: (n_legs,) feet the gait plans in stance.
            sensed: (n_legs,) contact flags from the foot sensors.
            stance: (n_legs,) feet the contact logic treats as supporting.
            collapsibility: (n_legs,) Ĉ per foot, or None when no estimate is available.
            ignore: legs not to judge (the ones the reflex is already moving).
            force_n: (n_legs,) measured normal force per foot, N, or None (no unloaded
                evidence).
            planned_force_n: (n_legs,) normal force the MPC plans on each foot now, N.

        Felt stance feet on ground that gives way are in :attr:`handed`, not reported;
        unloaded feet are in :attr:`unloaded`, and reported only with ``act_on_unloaded``.
        """
        cfg = self.config
        felt, prev, touchdown = self._felt, self._prev_planned, self._touchdown_s
        out: list[SupportReport] = []
        planned_l = np.asarray(planned).tolist()
        touch = np.asarray(sensed).tolist()
        supporting = np.asarray(stance).tolist()
        self.handed = []
        self.unloaded = []
        weak = self._weak(force_n, planned_force_n)
        for i in range(self._n):
            down = planned_l[i]
            if down and not prev[i]:
                felt[i], touchdown[i] = False, t_s  # a new planned stance: nothing felt yet
                self._handed_this_stance[i] = False
                self._unloaded_this_stance[i] = False
            elif prev[i] and not down:
                self._liftoff_s[i] = t_s
            if touch[i]:
                felt[i] = True
            prev[i] = down
            if i in ignore:
                self._unloaded_since_s[i] = math.inf
                continue
            waited = t_s - touchdown[i]
            # Unloaded: felt, planned down and loaded by the plan, past the load-up, and
            # its measured force far below the plan without a break.
            if down and felt[i] and waited >= cfg.unloaded_after_s and weak[i]:
                self._unloaded_since_s[i] = min(self._unloaded_since_s[i], t_s)
            else:
                self._unloaded_since_s[i] = math.inf
            if down and not felt[i] and waited >= cfg.brace_after_s:
                why = f"nothing felt {waited * 1e3:.0f} ms after touchdown"
                out.append(SupportReport(i, "late", why))
                continue
            # (A felt foot: the late branch above never holds with the ones below.)
            if t_s - self._unloaded_since_s[i] >= cfg.unloaded_for_s:
                self.unloaded.append(i)
                if not self._unloaded_this_stance[i]:
                    self._unloaded_this_stance[i] = True
                    self.unloaded_stances += 1
                if cfg.act_on_unloaded:
                    # Reported, so caught like a late foot: not also handed over.
                    why = (
                        f"load {float(force_n[i]):.0f} N of {float(planned_force_n[i]):.0f} N "
                        f"planned, {waited * 1e3:.0f} ms after touchdown"
                    )
                    out.append(SupportReport(i, "unloaded", why))
                    continue
            if (
                collapsibility is not None
                and supporting[i]
                and felt[i]
                and float(collapsibility[i]) >= cfg.lost_collapsibility
            ):
                self.handed.append(i)
                if not self._handed_this_stance[i]:
                    self._handed_this_stance[i] = True
                    self.handoffs += 1
        # Feet due to lift off stay down while a foot due down has felt nothing yet (up to
        # ``hold_liftoff_s``): the robot never stands on a single foot over a hole.
        self.held = []
        if cfg.hold_liftoff_s > 0.0:
            waiting = any(planned_l[i] and not felt[i] and i not in ignore for i in range(self._n))
            if waiting:
                self.held = [
                    i
                    for i in range(self._n)
                    if not planned_l[i] and t_s - self._liftoff_s[i] < cfg.hold_liftoff_s
                ]
        return out

    def _weak(self, force_n: np.ndarray | None, planned_force_n: np.ndarray | None) -> list[bool]:
        """Per leg, whether its measured force is far below a substantial plan this tick."""
        cfg = self.config
        if force_n is None or planned_force_n is None or cfg.unloaded_fraction <= 0.0:
            return [False] * self._n
        return [
            plan >= cfg.unloaded_min_plan_n and f < cfg.unloaded_fraction * plan
            for f, plan in zip(
                np.asarray(force_n, float).tolist(),
                np.asarray(planned_force_n, float).tolist(),
                strict=True,
            )
        ]

    def felt(self) -> list[bool]:
        """Per leg, whether the foot has been felt since its planned touchdown (a foot in
        the air is "felt" from its last stance)."""
        return list(self._felt)

    def touchdown_s(self, leg: int) -> float:
        """When ``leg`` was last planned down, s."""
        return self._touchdown_s[leg]


@dataclass
class FootMove:
    """A foot moved by the reflex, from ``start`` (world, m) at ``t0_s``.

    ``kind``: ``return`` (a foot in the air put back down at ``end`` in ``duration_s``),
    ``lift`` (a lost foot lifted to ``apex_z_m``, carried to ``end`` and set down in
    ``duration_s``) or ``search`` (a late foot descending at ``speed_m_s`` to ``end``'s
    height, ``end`` being its deepest point).
    """

    kind: str
    start: np.ndarray
    end: np.ndarray
    t0_s: float
    duration_s: float = 0.0
    apex_z_m: float = 0.0
    speed_m_s: float = 0.0
    landed: bool = False

    def at(self, t_s: float) -> tuple[list[float], list[float], list[float]]:
        """Target position, velocity and acceleration (3 floats each) at ``t_s``."""
        sx, sy, sz = self.start.tolist()
        ex, ey, ez = self.end.tolist()
        if self.kind == "search":
            z = sz - self.speed_m_s * max(t_s - self.t0_s, 0.0)
            if z <= ez:
                return [sx, sy, ez], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
            return [sx, sy, z], [0.0, 0.0, -self.speed_m_s], [0.0, 0.0, 0.0]
        T = self.duration_s
        late = t_s - self.t0_s - T
        if late > 0.0:
            # Not felt at the end of the move: keep descending a little.
            depth = min(LANDING_SEARCH_SPEED_M_S * late, LANDING_SEARCH_DEPTH_M)
            vz = -LANDING_SEARCH_SPEED_M_S if depth < LANDING_SEARCH_DEPTH_M else 0.0
            return [ex, ey, ez - depth], [0.0, 0.0, vz], [0.0, 0.0, 0.0]
        s = min(max((t_s - self.t0_s) / T, 0.0), 1.0)
        if self.kind == "return":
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

    def due_s(self) -> float:
        """When the foot is due down, s (a search: when it reaches its deepest point)."""
        if self.kind == "search":
            return self.t0_s + float(self.start[2] - self.end[2]) / self.speed_m_s
        return self.t0_s + self.duration_s

    def over(self, t_s: float) -> bool:
        """True once a return or a lift and its search for the ground are over (a search
        move is never over by itself: it is resolved by the reflex)."""
        if self.kind == "search":
            return False
        return t_s - self.t0_s >= self.duration_s + LANDING_SEARCH_S


class SupportReflex:
    """The reflex's state machine (see the module docstring).

    The controller calls :meth:`update_landings` before its state estimate,
    :meth:`react` after it (with the monitor's reports), :meth:`command` to replace the
    operator's command while the reflex runs, and reads the feet it moves
    (:attr:`moves`) and :meth:`landing_time` to build the contact schedule.

    Attributes:
        phase: one of :data:`PHASES`.
        braces: how many times the robot braced for a late foot.
        losses: how many feet were found without support (catches).
        reason: the evidence of the newest engagement.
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
        self.braces = 0
        self.losses = 0
        self._back_dir = (0.0, 0.0)
        self._travel_world = (0.0, 0.0)
        self._due_s: dict[int, float] = {}

    #: The phases in which the reflex, not the gait, decides where the feet go.
    PHASES_ACTIVE = ("brace", "catch", "settle")

    @property
    def active(self) -> bool:
        """True while the reflex (not the gait) decides where the feet go."""
        return self.phase in self.PHASES_ACTIVE

    def react(
        self,
        t_s: float,
        reports: list[SupportReport],
        feet_world_m: np.ndarray,
        last_support_world_m: np.ndarray,
        supporting: np.ndarray,
        vel_world_m_s: tuple[float, float],
        yaw_rad: float,
        touchdown_s: list[float],
        capture_world_m: np.ndarray,
    ) -> None:
        """Take the monitor's ``reports`` and the feet now into account.

        Args:
            t_s: now.
            reports: the monitor's reports this tick.
            feet_world_m: (n_legs, 3) feet now.
            last_support_world_m: (n_legs, 3) where each foot was last felt on the ground.
            supporting: (n_legs,) feet on the ground now.
            vel_world_m_s: base velocity (x, y), world axes (backs out against it).
            yaw_rad: heading (to express the back-out direction in the heading frame).
            touchdown_s: per leg, when it was last planned down.
            capture_world_m: (n_legs, 3) where each foot would stop the body: under its
                hip, ahead by the body's capture-point offset.  A foot in the air lands
                there, but no further in the direction of travel than the ground the feet
                have stood on (the frontmost last support, less ``edge_margin_m``).
        """
        cfg = self.config
        if self.phase not in self.PHASES_ACTIVE:
            self._start(t_s, vel_world_m_s, yaw_rad, feet_world_m, reports)
        new_lost: list[int] = []
        for r in reports:
            if r.leg in self.moves and self.moves[r.leg].kind != "search":
                continue
            if r.leg not in self.moves:
                # Late: search downwards, at most ``reach_m`` below where it was due.
                start = feet_world_m[r.leg].copy()
                end = start.copy()
                end[2] = float(last_support_world_m[r.leg][2]) - cfg.reach_m
                end[2] = min(end[2], float(start[2]))
                self.moves[r.leg] = FootMove(
                    "search", start, end, t_s, speed_m_s=cfg.search_speed_m_s
                )
                self._due_s[r.leg] = touchdown_s[r.leg]
                self.reason = f"leg {r.leg}: {r.why}"
        # A search that reached its reach, or lasted too long, without ground: lost.
        for leg, move in self.moves.items():
            if move.kind != "search" or move.landed or leg in new_lost:
                continue
            reached = float(feet_world_m[leg][2]) <= float(move.end[2]) + 0.01
            waited = t_s - self._due_s.get(leg, move.t0_s)
            if reached or waited >= cfg.lost_after_s:
                new_lost.append(leg)
                why = f"no ground within {cfg.reach_m * 100:.0f} cm" if reached else ""
                self.reason = f"leg {leg}: " + (why or f"nothing felt after {waited * 1e3:.0f} ms")
        on_ground = np.asarray(supporting).tolist()
        doubtful = set(new_lost) | {leg for leg, m in self.moves.items() if m.kind == "search"}
        frontier = self._frontier(last_support_world_m, doubtful)
        for leg in range(self._n):
            if leg in self.moves or leg in new_lost or on_ground[leg]:
                continue
            target = np.asarray(capture_world_m[leg], dtype=float)
            partner = self._partner(leg, capture_world_m)
            if partner in doubtful:
                # Its neighbour at the same end has nothing under it: land towards the
                # body's midline, so that the support holds the body on that side.
                target = target + cfg.midline_fraction * (capture_world_m[partner] - target)
            self.moves[leg] = FootMove(
                "return",
                feet_world_m[leg].copy(),
                self._within(target, frontier),
                t_s,
                cfg.catch_swing_s,
            )
        for leg in new_lost:
            end = self._within(last_support_world_m[leg], frontier)
            apex = max(float(end[2]), float(feet_world_m[leg][2])) + cfg.retreat_clearance_m
            self.moves[leg] = FootMove(
                "lift", feet_world_m[leg].copy(), end, t_s, cfg.retreat_swing_s, apex
            )
            if leg not in self.lost:
                self.lost.append(leg)
                self.losses += 1
        if new_lost:
            self.phase, self.since_s = "catch", t_s

    def _start(self, t_s, vel_world_m_s, yaw_rad, feet_world_m, reports) -> None:
        vx, vy = vel_world_m_s
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        speed = math.hypot(vx, vy)
        if speed > 0.05:
            tx, ty = vx / speed, vy / speed
        else:
            # Not moving: away from the first doubtful foot (its offset from the feet's centre).
            centre = feet_world_m.mean(axis=0)
            d = feet_world_m[reports[0].leg] - centre if reports else np.zeros(3)
            norm = math.hypot(float(d[0]), float(d[1])) or 1.0
            tx, ty = float(d[0]) / norm, float(d[1]) / norm
        self._travel_world = (tx, ty)
        # Backing out: against the travel, in the heading frame.
        self._back_dir = (-(c * tx + s * ty), -(-s * tx + c * ty))
        self.phase, self.since_s = "brace", t_s
        self.braces += 1
        self.moves, self.lost, self._due_s = {}, [], {}

    def _partner(self, leg: int, capture_world_m: np.ndarray) -> int:
        """The leg at the same end of the body as ``leg`` (the nearest capture point)."""
        p = np.asarray(capture_world_m, dtype=float)
        d = np.hypot(p[:, 0] - p[leg, 0], p[:, 1] - p[leg, 1])
        d[leg] = math.inf
        return int(np.argmin(d))

    def _frontier(self, last_support_world_m: np.ndarray, doubtful: set[int]) -> float:
        """How far along the travel the known ground reaches, less the margin, m: the
        frontmost last support of the feet not in doubt."""
        tx, ty = self._travel_world
        reach = [
            tx * float(last_support_world_m[i][0]) + ty * float(last_support_world_m[i][1])
            for i in range(self._n)
            if i not in doubtful
        ]
        return (max(reach) if reach else math.inf) - self.config.edge_margin_m

    def _within(self, point: np.ndarray, frontier: float) -> np.ndarray:
        """``point`` moved back along the travel to lie behind ``frontier``."""
        tx, ty = self._travel_world
        out = np.asarray(point, dtype=float).copy()
        ahead = tx * float(out[0]) + ty * float(out[1]) - frontier
        if ahead > 0.0:
            out[0] -= ahead * tx
            out[1] -= ahead * ty
        return out

    def update_landings(self, t_s: float, sensed: np.ndarray) -> None:
        """Mark moved feet as landed (felt — a return or a lift only in the last part of
        its move — or at the end of its move) and advance the phases."""
        touch = np.asarray(sensed).tolist()
        for leg, move in self.moves.items():
            if move.landed:
                continue
            if move.kind == "search":
                move.landed = touch[leg]
                continue
            elapsed = (t_s - move.t0_s) / move.duration_s
            if move.over(t_s) or (elapsed >= 0.8 and touch[leg]):
                move.landed = True
        cfg = self.config
        down = all(m.landed for m in self.moves.values())
        if self.phase == "brace" and down:
            # Every late foot found the ground within reach: a step down; walk on.
            self.phase, self.since_s = "idle", t_s
            self.moves = {}
        elif self.phase == "catch" and down:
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
        if self.active:
            height -= self.config.crouch_m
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
        """When a moved foot is due down, s (−inf for feet the reflex does not move or
        that are down; +inf for a lost foot still searching)."""
        move = self.moves.get(leg)
        if move is None or move.landed:
            return -math.inf
        if move.kind == "search":
            return math.inf
        return move.due_s()
