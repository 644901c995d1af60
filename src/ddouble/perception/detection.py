"""Detection latency: from an onset to the first upward crossing of the threshold after it.

One definition for ``ddouble evaluate`` (:func:`ddouble.perception.evaluate.score_model`)
and the online run's summary (:func:`ddouble.runs.perceive.perception_summary`):

* an estimate that is *already* at or above the threshold at the onset (above at the onset
  sample and at the sample before it, or at the first sample of the record) is an
  **early alarm**: it is counted as such, never as a 0 ms detection, and has no latency;
* otherwise the detection is the first upward crossing at or after the onset: the first
  sample from the onset on at which the estimate is at or above the threshold while the
  sample before it is below (a crossing exactly at the onset sample is a 0 ms detection);
  none is a missed detection.
"""

from __future__ import annotations

import numpy as np

#: The collapsibility of a soft event: a foot's C_gt at or above it is ground that should
#: trigger the reflex, and Ĉ at or above it is a detection (or, where C_gt = 0, a false
#: alarm).  The specification's 0.2; every figure of perception uses it.
EVENT_THRESHOLD = 0.2


def first_upward_crossing(above: np.ndarray, onset: int) -> tuple[int | None, bool]:
    """(index of the detection after ``onset`` or None, whether it is an early alarm).

    Args:
        above: per sample, whether the estimate is at or above the threshold.
        onset: index of the onset sample.
    Returns:
        ``(None, True)`` if the estimate is already above at the onset (an early alarm);
        else ``(k, False)`` with ``k`` the index of the first upward crossing from ``onset``
        on, or ``(None, False)`` if there is none (missed).
    """
    above = np.asarray(above, bool)
    if above[onset] and (onset == 0 or above[onset - 1]):
        return None, True
    # Below just before the onset (or at it): the first sample above is an upward crossing.
    hit = np.flatnonzero(above[onset:])
    return (onset + int(hit[0]) if hit.size else None), False
