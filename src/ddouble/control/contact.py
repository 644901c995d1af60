"""Contact logic: reconcile the planned contact schedule with what the feet feel.

* **Early touchdown** — a swinging foot that feels the ground in the second part of its
  swing (a step up, a bump) is put in stance for the rest of its planned swing.
* **Late touchdown** — a foot due in stance that has not felt the ground yet (a step down,
  a hole, soft ground) keeps swinging downwards for the first part of the planned stance;
  after that it is put in stance regardless (it may be on ground too soft to feel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddouble.control.gait import LegPhase
from ddouble.robot.a1_constants import N_LEGS


@dataclass
class ContactConfig:
    """Contact-logic settings.

    Attributes:
        use_sensors: False follows the planned schedule exactly.
        early_after_progress: swing progress after which a felt contact ends the swing.
        late_window: fraction of the planned stance a late foot may keep searching.
        debounce_ticks: consecutive ticks a contact must be felt before it counts.
    """

    use_sensors: bool = True
    early_after_progress: float = 0.5
    late_window: float = 0.3
    debounce_ticks: int = 2


@dataclass
class ContactDecision:
    """Contact state for this tick (arrays of shape (4,)).

    Attributes:
        stance: feet treated as supporting.
        early: feet in stance before their planned touchdown.
        late: feet still searching for the ground after their planned touchdown.
        late_s: how long each late foot has been searching, s.
    """

    stance: np.ndarray
    early: np.ndarray
    late: np.ndarray
    late_s: np.ndarray


class ContactLogic:
    """Stateful early/late touchdown handling."""

    def __init__(self, config: ContactConfig | None = None) -> None:
        self.config = config or ContactConfig()
        self.reset()

    def reset(self) -> None:
        self._early = np.zeros(N_LEGS, dtype=bool)
        self._touched = np.ones(N_LEGS, dtype=bool)
        self._prev_planned = np.ones(N_LEGS, dtype=bool)
        self._felt_ticks = np.zeros(N_LEGS, dtype=int)

    def update(self, phase: LegPhase, sensed: np.ndarray, stance_s: float) -> ContactDecision:
        """Decide the contact state from the planned phase and the sensed contacts."""
        planned = phase.stance
        cfg = self.config
        # A contact counts once felt for a few consecutive ticks (force sensors are noisy).
        self._felt_ticks = np.where(sensed, self._felt_ticks + 1, 0)
        sensed = self._felt_ticks >= cfg.debounce_ticks
        if not cfg.use_sensors:
            zeros = np.zeros(N_LEGS, dtype=bool)
            return ContactDecision(planned.copy(), zeros, zeros.copy(), np.zeros(N_LEGS))
        # A new planned swing clears the touchdown memory of that leg.
        lifted = self._prev_planned & ~planned
        self._touched[lifted] = False
        self._early[planned] = False
        self._early |= ~planned & (phase.progress >= cfg.early_after_progress) & sensed
        self._touched |= (planned | self._early) & sensed
        searching = planned & ~self._touched & (phase.progress < cfg.late_window)
        self._touched |= planned & (phase.progress >= cfg.late_window)
        self._prev_planned = planned.copy()
        stance = (planned & ~searching) | self._early
        late_s = np.where(searching, phase.progress * stance_s, 0.0)
        return ContactDecision(stance, self._early.copy(), searching, late_s)
