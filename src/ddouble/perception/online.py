"""Online collapsibility: an observer of the synchronizer's step-aligned pairs.

:class:`OnlineEstimator` keeps the last window of 50 Hz samples (discrepancy s_n, the real
robot's contacts and foot forces) and gives Ĉ for each foot at every sample, exactly as
the offline evaluation does on the same samples (:meth:`Estimator.estimate_trial`): the
window ending at the newest sample, causal.  A gap in the stream (pairs lost while the
double was away) empties the window: an estimate never mixes samples from both sides of
a gap.

:func:`run_estimator` is the observer process (``ddouble estimator``): it subscribes to
PAIRs, estimates, and sends ESTIMATE frames back through the synchronizer to the real
side (whose command multiplexer runs the reflex) and to the other observers (the log,
the live view).  Latency is measured from the real state's wall time to the estimate's
(one clock: both sides on one machine; across machines it includes their clock offset).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ddouble.double.discrepancy import STATE_NAMES, discrepancy
from ddouble.perception.streaming import (
    StreamingMean,
    StreamingPaperCNN,
    foot_sample_features,
    streaming_evaluator,
)
from ddouble.perception.windows import Trial, features, foot_feature_index
from ddouble.robot import a1_constants as a1
from ddouble.sync import protocol as P

log = logging.getLogger(__name__)

_FORCE = slice(STATE_NAMES.index("foot_force_FL_n"), STATE_NAMES.index("foot_force_RR_n") + 1)
_DQ = slice(STATE_NAMES.index("dq_FL_hip_rad_s"), STATE_NAMES.index("dq_RR_lower_rad_s") + 1)
#: Mean joint speed above which the robot is taken as moving (not standing), rad/s.
STANDING_JOINT_SPEED_RAD_S = 1.0

#: Where ``make model`` puts the shipped model (relative to the project root).
DEFAULT_MODEL_NAME = "default.safetensors"


def default_model_path() -> Path:
    """The shipped model: ``$DDOUBLE_MODEL`` if set, else ``models/default.safetensors``
    of the source tree (searched upwards from this package and from the working folder)."""
    import os

    env = os.environ.get("DDOUBLE_MODEL")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for root in [Path.cwd(), *here.parents]:
        candidate = root / "models" / DEFAULT_MODEL_NAME
        if candidate.is_file():
            return candidate
    return Path("models") / DEFAULT_MODEL_NAME


class OnlineEstimator:
    """Ĉ per foot from a stream of paired samples (one call per 50 Hz sample).

    For the paper's CNN on its foot layout (the shipped model; with or without the foot
    layout's extra channels) the estimate is computed
    incrementally by :class:`~ddouble.perception.streaming.StreamingPaperCNN` from the new
    sample only (same numbers to float32 rounding), and for a mean ensemble of such CNNs by
    :class:`~ddouble.perception.streaming.StreamingMean`; any other model runs on the
    buffered window (the batch path).

    A model with a standing calibration (``spec.calibration_s``) holds the session's first
    samples until the span has passed, subtracts their mean over the span from every sample
    from then on (a gap keeps it: it belongs to the session), and goes on as above; the span
    ends by the first window's end, so no estimate comes later than without it.  A stream
    that starts after the span (an estimator joined late) is calibrated on its first
    samples instead, with a warning: the robot may not be standing then.

    Args:
        estimator: a trained :class:`ddouble.perception.estimator.Estimator`.
        streaming: use the streaming path when it applies (False: always the batch path).
    """

    def __init__(self, estimator: Any, streaming: bool = True) -> None:
        self.estimator = estimator
        spec = estimator.spec
        self.length = spec.length
        #: Samples needed before the first estimate (the offline first window end + 1).
        self.min_samples = max(spec.first_index + 1, 1)
        #: The incremental evaluator, or None (batch path).
        self.streaming: StreamingPaperCNN | StreamingMean | None = (
            streaming_evaluator(estimator) if streaming else None
        )
        self._feat_index = foot_feature_index(spec.extras)
        self._with_contact = "contact" in spec.extras
        #: The batch path's spec: its samples are calibrated as they come.
        self._feature_spec = replace(spec, calibration_s=None)
        self.calibration_s = spec.calibration_s
        #: The standing calibration's offset (31,), once known (None: none yet, or none).
        self.offset: np.ndarray | None = None
        self._held: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]] = []
        self._held_times: list[float] = []
        self._held_moving: list[bool | None] = []
        self._samples_seen = 0
        self._disc: deque[np.ndarray] = deque(maxlen=self.length)
        self._contact: deque[np.ndarray] = deque(maxlen=self.length)
        self._force: deque[np.ndarray] = deque(maxlen=self.length)
        self._count = 0
        self.resets = 0

    def reset(self) -> None:
        """Forget the window (after a gap)."""
        self._disc.clear()
        self._contact.clear()
        self._force.clear()
        self._count = 0
        if self.streaming is not None:
            self.streaming.reset()
        self.resets += 1

    def push(
        self,
        disc: np.ndarray,
        contact: np.ndarray,
        real_force_n: np.ndarray,
        gap_before: bool = False,
        time_s: float | None = None,
        moving: bool | None = None,
    ) -> np.ndarray | None:
        """Add one sample; return Ĉ (4,) in code leg order, or None while the window fills.

        Args:
            disc: (31,) discrepancy s_n = X_real − X_double.
            contact: (4,) the real robot's contact flags.
            real_force_n: (4,) the real robot's foot forces, N.
            gap_before: samples are missing before this one (the window restarts).
            time_s: the sample's control time, s (for the standing calibration; None: the
                sample count at the spec's rate).
            moving: the real robot's joints were moving (a calibration taken while most of
                its samples were moving is warned about; None: not known).

        A sample with a non-finite number is skipped (None) and empties the window, so
        that no later estimate is computed from it.
        """
        disc = np.asarray(disc, float)
        if not (np.isfinite(disc).all() and np.isfinite(real_force_n).all()):
            log.warning("non-finite discrepancy sample skipped; window restarted")
            self.reset()
            return None
        if self.calibration_s is not None and self.offset is None:
            return self._calibrate(disc, contact, real_force_n, gap_before, time_s, moving)
        if self.offset is not None:
            disc = disc - self.offset
        return self._estimate(disc, contact, real_force_n, gap_before)

    def _calibrate(
        self, disc, contact, real_force_n, gap_before, time_s, moving
    ) -> np.ndarray | None:
        """Hold samples until the calibration span has passed; then the offset, and the
        held samples' estimates (the last one's Ĉ is returned)."""
        t0, t1 = self.calibration_s
        rate = self.estimator.spec.rate_hz
        t = self._samples_seen / rate if time_s is None else float(time_s)
        self._samples_seen += 1
        self._held.append((disc, np.asarray(contact, float), np.asarray(real_force_n), gap_before))
        self._held_times.append(t)
        self._held_moving.append(moving)
        times = np.asarray(self._held_times)
        inside = (times >= t0 - 1e-9) & (times < t1 - 1e-9)
        needed = max(1, round((t1 - t0) * rate))
        if t < t1 - 1e-9:
            return None
        if not inside.any():  # joined after the span: the first samples stand in for it
            if len(self._held) < needed:
                return None
            log.warning(
                "the stream started at %.2f s, after the calibration span %g–%g s: calibrated "
                "on its first %d samples",
                self._held_times[0],
                t0,
                t1,
                needed,
            )
            inside = np.zeros(len(times), bool)
            inside[:needed] = True
        elif inside.sum() < needed / 2:  # joined inside the span
            log.warning(
                "only %d samples in the calibration span %g–%g s (the stream started at %.2f "
                "s): a rough calibration",
                int(inside.sum()),
                t0,
                t1,
                self._held_times[0],
            )
        held = np.stack([h[0] for h in self._held])
        self.offset = held[inside].mean(axis=0)
        flags = [m for m, i in zip(self._held_moving, inside, strict=True) if i and m is not None]
        if flags and np.mean(flags) > 0.5:
            log.warning(
                "the robot was moving during the calibration span %g–%g s (joint speeds above "
                "%g rad/s): Ĉ may be off; start a session standing",
                t0,
                t1,
                STANDING_JOINT_SPEED_RAD_S,
            )
        c_hat = None
        for d, c, f, g in self._held:
            c_hat = self._estimate(d - self.offset, c, f, g)
        self._held.clear()
        self._held_times.clear()
        self._held_moving.clear()
        return c_hat

    def _estimate(self, disc, contact, real_force_n, gap_before) -> np.ndarray | None:
        if gap_before and self._count:
            self.reset()
        if self.streaming is not None:
            self._count += 1
            # The newest sample's (4, C) foot features, as features() gives them.
            feats = foot_sample_features(disc, contact, self._feat_index, self._with_contact)
            c_hat = self.streaming.push(feats)
            if self._count < self.min_samples or c_hat is None:
                return None
            return c_hat.astype(float)
        self._disc.append(disc)
        self._contact.append(np.asarray(contact, float))
        self._force.append(np.asarray(real_force_n, float))
        self._count += 1
        if self._count < self.min_samples:
            return None
        n = len(self._disc)
        trial = Trial(
            trial_id="online",
            kind="",
            lead="",
            family="",
            time_s=np.zeros(n),
            disc=np.stack(self._disc),
            c_gt=np.zeros((n, a1.N_LEGS)),
            contact=np.stack(self._contact),
            real_force=np.stack(self._force),
        )
        feats = features(trial, self._feature_spec)
        window = self.estimator.latest_window(feats, n - 1)
        return np.clip(np.asarray(self.estimator.estimate(window), float).reshape(-1), 0.0, 1.0)

    def push_pair(self, pair: P.Pair, gap_before: bool = False) -> np.ndarray | None:
        """:meth:`push` from a synchronizer PAIR."""
        real = pair.real.vector
        return self.push(
            discrepancy(real, pair.double.vector),
            pair.real.contact.astype(float),
            real[_FORCE],
            gap_before,
            pair.real.time_s,
            float(np.abs(real[_DQ]).mean()) > STANDING_JOINT_SPEED_RAD_S,
        )


@dataclass
class EstimatorStats:
    """What the estimator observer did.

    Attributes:
        pairs: pairs received.
        estimates: estimates sent.
        latency_s: per estimate, real state's wall time → estimate sent.
        compute_s: per estimate, time spent estimating.
        resets: window restarts (gaps, non-finite samples).
        link_lost: why the synchronizer link ended without its goodbye ("" when it ended
            normally: a BYE, or ``max_pairs``).
    """

    pairs: int = 0
    estimates: int = 0
    latency_s: list[float] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    resets: int = 0
    link_lost: str = ""

    def summary(self) -> dict[str, Any]:
        lat = np.asarray(self.latency_s) * 1e3
        comp = np.asarray(self.compute_s) * 1e3
        return {
            "pairs": self.pairs,
            "estimates": self.estimates,
            "window_resets": self.resets,
            "latency_median_ms": float(np.median(lat)) if lat.size else None,
            "latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else None,
            "compute_median_ms": float(np.median(comp)) if comp.size else None,
            "compute_p99_ms": float(np.percentile(comp, 99)) if comp.size else None,
            "link_lost": self.link_lost,
        }


def run_estimator(
    host: str,
    port: int,
    model: str | Path | Any,
    token: str = "",
    pair_every: int = 10,
    max_pairs: int | None = None,
    on_connected: Callable[[], None] | None = None,
) -> EstimatorStats:
    """Observe a synchronizer until it goes away; send an ESTIMATE for every pair.

    Args:
        host, port, token: the synchronizer.
        model: path of a trained model (see :func:`ddouble.perception.checkpoint.load_model`),
            or an already loaded ``Estimator``.
        pair_every: the synchronizer's pair spacing in control steps (gap detection).
        max_pairs: stop after this many pairs (None: until the synchronizer closes).
        on_connected: called once subscribed (the model is loaded by then).
    """
    from ddouble.perception.checkpoint import load_model
    from ddouble.sync.client import ObserverLink

    online = OnlineEstimator(load_model(model) if isinstance(model, str | Path) else model)
    link = ObserverLink(host, port, token, role=P.Role.ESTIMATOR)
    if on_connected is not None:
        on_connected()
    stats = EstimatorStats()
    last_step: int | None = None
    try:
        while max_pairs is None or stats.pairs < max_pairs:
            try:
                msg = link.recv(1.0)
            except ConnectionError as exc:
                stats.link_lost = f"synchronizer link lost: {exc or 'closed'}"
                break
            if isinstance(msg, P.Bye):
                break
            if not isinstance(msg, P.Pair):
                continue
            stats.pairs += 1
            gap = last_step is not None and msg.step - last_step > 1.5 * pair_every
            last_step = msg.step
            t0 = time.monotonic()
            c_hat = online.push_pair(msg, gap)
            if c_hat is None:
                continue
            now = time.monotonic()
            latency = now - msg.real.wall_time_s
            try:
                link.send_estimate(P.Estimate(msg.step, c_hat, latency))
            except OSError as exc:
                stats.link_lost = f"synchronizer link lost while sending: {exc or 'closed'}"
                break
            stats.estimates += 1
            stats.latency_s.append(latency)
            stats.compute_s.append(now - t0)
    finally:
        stats.resets = online.resets
        link.close()
    return stats
