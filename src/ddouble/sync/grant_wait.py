"""How the double waits for a grant: block, or poll the socket around the time it is due.

A grant reaches the double when the real robot's STATE of that step reaches the
synchronizer, so grants come at the real robot's pace.  Blocking until one arrives lets the
double's CPU go idle, and on a virtual machine waking an idle vCPU is the dearest part of the
round trip (tens of µs per wake-up on the 2-vCPU development VM, whose guest does not poll
before halting).  Polling the whole wait would burn the half of a core that the double
spends waiting at 500 Hz.  So the double predicts when the next grant is due
(:class:`GrantClock`), sleeps until shortly before, and polls only through a short window
around it (:class:`GrantWait`); a grant outside the window is received by blocking as before.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass


@dataclass(frozen=True)
class GrantWait:
    """The polling window around a grant's predicted arrival.

    Attributes:
        spin_before_s: start polling this long (s) before the grant is due; with
            ``spin_after_s`` 0 as well, never poll (always block).
        spin_after_s: keep polling this long (s) past the due time before blocking.
    """

    spin_before_s: float = 0.0002
    spin_after_s: float = 0.0003

    def __post_init__(self) -> None:
        for name in ("spin_before_s", "spin_after_s"):
            value = getattr(self, name)
            if not 0.0 <= value <= 0.1:  # longer polling is a busy loop, not a window
                raise ValueError(f"GrantWait.{name} must be within [0, 0.1] s, got {value!r}")

    @property
    def spins(self) -> bool:
        """Whether this wait polls at all (else it always blocks)."""
        return self.spin_before_s > 0.0 or self.spin_after_s > 0.0


#: Never poll: the double blocks until its grant arrives.
BLOCK = GrantWait(0.0, 0.0)
#: Poll through the default window.  Right where the double's CPUs are its own (a host
#: whose real robot runs elsewhere); on a machine that also runs the real robot's loop
#: the polling competes with it (measured on 2 vCPUs: more real-side overruns).
POLL = GrantWait()


class GrantClock:
    """Predicts when the grant of a step is due from when earlier grants were received.

    The real robot runs on a fixed schedule, so grant k arrives near ``a + k·T`` and only
    ever later than that (a late real step, a slow wake-up).  The prediction is the lower
    envelope of the last ``history`` receipts, each carried forward at the period ``T``.
    ``T`` starts at the nominal period and is then the median, over recent receipts, of
    the per-step interval back to the receipt ``history`` receipts earlier (a long
    baseline, so one late receipt barely moves it); a real robot paced at another rate is
    followed too.  Late receipts, including grants the double read only after it had
    finished a slow step, never pull the prediction later while an on-time one is in the
    history.

    Args:
        period_s: nominal control period (s) until receipts say otherwise.
        history: receipts kept for the envelope, and the period's baseline in receipts.
    """

    def __init__(self, period_s: float, history: int = 8) -> None:
        if not period_s > 0.0:
            raise ValueError(f"period_s must be positive, got {period_s!r}")
        if history < 1:
            raise ValueError(f"history must be at least 1, got {history!r}")
        self.period_s = period_s
        self._receipts: collections.deque[tuple[int, float]] = collections.deque(maxlen=history + 1)
        self._history = history
        self._intervals: collections.deque[float] = collections.deque(maxlen=4 * history - 1)

    def observe(self, step: int, t_s: float) -> None:
        """Grant ``step`` was received at ``t_s`` (s, any monotonic clock)."""
        receipts = self._receipts
        if receipts and step <= receipts[-1][0]:
            return  # a repeated or stale grant says nothing new
        receipts.append((step, t_s))
        if len(receipts) > 1:
            first_step, first_t = receipts[0]
            self._intervals.append((t_s - first_t) / (step - first_step))
            ordered = sorted(self._intervals)
            self.period_s = ordered[len(ordered) // 2]

    def due(self, step: int) -> float | None:
        """Earliest expected receipt time (s) of grant ``step``; None before any receipt."""
        receipts = self._receipts
        if not receipts:
            return None
        period = self.period_s
        recent = list(receipts)[-self._history :]
        return min(t + (step - k) * period for k, t in recent)


#: The named ways to wait (``--grant-wait``): poll around the due time, or block.
GRANT_WAITS = {"poll": POLL, "block": BLOCK}


def grant_wait_named(name: str) -> GrantWait:
    """The :data:`GRANT_WAITS` entry ``name``; ValueError naming the choices otherwise."""
    try:
        return GRANT_WAITS[name]
    except KeyError:
        raise ValueError(
            f"unknown grant wait {name!r} (choose from {', '.join(GRANT_WAITS)})"
        ) from None
