"""Gait scheduling: which feet are in stance, now and over the MPC horizon."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ddouble.robot.a1_constants import N_LEGS

_ALL_DOWN = np.ones(N_LEGS, dtype=bool)
_HALF = np.full(N_LEGS, 0.5)
_NEVER = np.full(N_LEGS, np.inf)


@dataclass(frozen=True)
class Gait:
    """A periodic gait.

    Attributes:
        name: gait name.
        period_s: duration of one gait cycle.
        duty: stance fraction of the cycle for each leg (1.0: always in stance).
        offsets: (4,) phase at which each leg's stance starts, in cycles [0, 1).
    """

    name: str
    period_s: float
    duty: float
    offsets: tuple[float, float, float, float]

    @property
    def stance_s(self) -> float:
        return self.period_s * self.duty

    @property
    def swing_s(self) -> float:
        return self.period_s * (1.0 - self.duty)


def trot(period_s: float = 0.3, duty: float = 0.5) -> Gait:
    """Diagonal pairs FL+RR and FR+RL alternate."""
    return Gait("trot", period_s, duty, (0.0, 0.5, 0.5, 0.0))


def stand() -> Gait:
    """All four feet on the ground."""
    return Gait("stand", 1.0, 1.0, (0.0, 0.0, 0.0, 0.0))


@dataclass
class LegPhase:
    """Where each leg is in its cycle at one instant (arrays of shape (4,)).

    Attributes:
        stance: True for legs that should be on the ground.
        progress: fraction [0, 1) of the current stance or swing elapsed.
        remaining_s: time left in the current stance or swing.
    """

    stance: np.ndarray
    progress: np.ndarray
    remaining_s: np.ndarray


@dataclass
class GaitScheduler:
    """Runs a gait and switches gaits only when it is safe (all four feet down).

    Attributes:
        gait: active gait.
        start_time_s: time the active gait started (phase 0).
    """

    gait: Gait = field(default_factory=stand)
    start_time_s: float = 0.0
    _pending: Gait | None = None
    _prev_stance: np.ndarray = field(default_factory=lambda: np.ones(N_LEGS, dtype=bool))
    _prev_time_s: float = -np.inf

    def request(self, gait: Gait, t_s: float) -> None:
        """Ask for ``gait``; a walking gait starts at once, stopping waits for a touchdown."""
        if gait.name == self.gait.name:
            self._pending = None
            return
        if self.gait.duty >= 1.0:
            self.gait, self.start_time_s, self._pending = gait, t_s, None
        else:
            self._pending = gait

    def _cycle_phase(self, t_s: float) -> np.ndarray:
        cycles = (t_s - self.start_time_s) / self.gait.period_s
        return (cycles + np.asarray(self.gait.offsets)) % 1.0

    def update(self, t_s: float) -> LegPhase:
        """Advance to time ``t_s`` (applying a pending switch at a touchdown) and report."""
        if self._pending is not None:
            # Switch when every leg is down or about to be: each swinging leg is within 3 % of
            # its touchdown, or lifted only since the previous call (at a low update rate
            # the touchdown instant falls between two calls).  For a trot this is the end
            # of each half cycle, when one pair lands as the other lifts.
            now = self.phase_at(t_s)
            recent = t_s - self._prev_time_s <= 0.1 * self.gait.swing_s
            fresh = ~now.stance & self._prev_stance & recent
            if np.all(now.stance | (now.progress > 0.97) | fresh):
                self.gait, self.start_time_s, self._pending = self._pending, t_s, None
        phase = self.phase_at(t_s)
        self._prev_stance, self._prev_time_s = phase.stance, t_s
        return phase

    def phase_at(self, t_s: float) -> LegPhase:
        """Leg phases of the active gait at ``t_s`` (no switching)."""
        g = self.gait
        if g.duty >= 1.0:
            # A stand is "mid-stance" forever: fully trusted contacts, no lift-off ahead.
            return LegPhase(_ALL_DOWN.copy(), _HALF.copy(), _NEVER.copy())
        # Scalar arithmetic per leg (this runs at 500 Hz; numpy's per-call overhead on
        # 4-element arrays dominated).  The operations are those of `_cycle_phase` and of the
        # array form, element by element, so the results are bit-identical.
        cycles = (t_s - self.start_time_s) / g.period_s
        duty, period = g.duty, g.period_s
        stance, progress, remaining = [], [], []
        for offset in g.offsets:
            phi = (cycles + offset) % 1.0
            down = phi < duty
            stance.append(down)
            progress.append(phi / duty if down else (phi - duty) / (1.0 - duty))
            remaining.append(((duty - phi) if down else (1.0 - phi)) * period)
        return LegPhase(
            np.array(stance, dtype=bool),
            np.array(progress, dtype=float),
            np.array(remaining, dtype=float),
        )

    def contact_schedule(self, t_s: float, dt_s: float, steps: int) -> np.ndarray:
        """(steps, 4) predicted stance flags at ``t_s + k·dt_s`` (mid-interval sampling)."""
        g = self.gait
        if g.duty >= 1.0:
            return np.ones((steps, N_LEGS), dtype=bool)
        times = t_s + (np.arange(steps) + 0.5) * dt_s
        cycles = (times[:, None] - self.start_time_s) / g.period_s + np.asarray(g.offsets)
        sched = (cycles % 1.0) < g.duty
        sched[0] = self.phase_at(t_s).stance
        return sched
