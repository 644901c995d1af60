"""``ddouble bench perception``: time per collapsibility estimate of each model, and training
throughput.

One estimate is what the online estimator does every 20 ms: normalise the latest raw window,
run the forward pass and clamp, for all four feet (4 per-foot windows in one batch for the
paper's models, one whole-robot window for ours), on one CPU thread.  Latency does not depend
on the weights, so models without a checkpoint are timed freshly initialised; checkpoints
given with ``--model`` are timed as they are.  The paper's figures: CNN 2.51 ms, GRU 20.1,
RNN 7.18 (their hardware); the project's target is ≤ 0.25 ms median.

For the paper's CNN the online estimator streams (:mod:`ddouble.perception.streaming`): each
new sample adds one conv1 column, one pooled element and one conv2 column, and the folded
linear layers combine the cached columns.  ``<model>_streaming_estimate_*`` time that per-
sample update (normalise the new sample, incremental forward, clamp; numpy float32 on one
BLAS thread) in the steady state; ``<model>_online_push_*`` time the whole
:meth:`OnlineEstimator.push` (feature extraction included), streaming and batch path.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ddouble.double.discrepancy import STATE_NAMES
from ddouble.io.config import check, positive_int
from ddouble.perception.checkpoint import load_model
from ddouble.perception.estimator import Estimator
from ddouble.perception.evaluate import estimate_times_s
from ddouble.perception.models import DEFAULT_WINDOWS, MODELS, build_model
from ddouble.perception.online import OnlineEstimator
from ddouble.perception.streaming import streaming_applicable, streaming_evaluator
from ddouble.perception.train import deterministic
from ddouble.perception.windows import Normalizer, WindowSpec

PAPER_MS = {"cnn": 2.51, "gru": 20.1, "rnn": 7.18}
#: The project's target for one four-foot estimate, median, ms.
TARGET_MS = 0.25


@dataclass(frozen=True, kw_only=True)
class PerceptionBenchConfig:
    """Benchmark settings.

    Attributes:
        models: checkpoint paths to time (empty: every registered model, untrained).
        repeats: timed estimates per model.
        train_steps: timed training steps (batch ``batch_size``) per model (0: skip).
        batch_size: windows per training step.
    """

    models: list[str] = field(default_factory=list)
    repeats: int = 3000
    train_steps: int = 30
    batch_size: int = 64

    def __post_init__(self) -> None:
        positive_int(self, "repeats")
        positive_int(self, "batch_size")
        check(self.train_steps >= 0, self, "train_steps", "≥ 0", self.train_steps)


def fresh_estimator(name: str) -> Estimator:
    """An untrained estimator of a registered model with its default window spec."""
    spec = WindowSpec(**DEFAULT_WINDOWS.get(name, {}))
    with deterministic(0, 1):
        model = build_model(name, spec.n_channels, spec.length, spec.n_outputs)
    norm = Normalizer(np.zeros(spec.n_channels, np.float32), np.ones(spec.n_channels, np.float32))
    return Estimator(name, model, spec, norm, {"label": name})


def estimate_latency_ms(est: Estimator, repeats: int = 3000, seed: int = 0) -> dict[str, float]:
    """Median and p99 wall time (ms) of one four-foot :meth:`Estimator.estimate`, 1 thread.

    The window is random (shape (4, C, L) for the foot layout, (C, L) for the robot one).
    """
    rng = np.random.default_rng(seed)
    spec = est.spec
    shape = (
        (4, spec.n_channels, spec.length)
        if spec.layout == "foot"
        else (spec.n_channels, spec.length)
    )
    window = rng.standard_normal(shape).astype(np.float32)
    return _stats_ms(estimate_times_s(est, window, repeats, max(50, repeats // 10)))


def _stats_ms(ts: np.ndarray) -> dict[str, float]:
    return {"median_ms": float(np.median(ts) * 1e3), "p99_ms": float(np.percentile(ts, 99) * 1e3)}


def streaming_latency_ms(est: Estimator, repeats: int = 3000, seed: int = 0) -> dict[str, float]:
    """Median and p99 wall time (ms) of one streaming push (:func:`streaming_evaluator`:
    a paper CNN's or a mean ensemble's), window full.

    Each push gets a fresh random (4, C) raw sample; the stream is primed with a full
    window first, so every timed push returns an estimate.
    """
    rng = np.random.default_rng(seed)
    stream = streaming_evaluator(est)
    n_warm = max(50, repeats // 10, est.spec.length)
    samples = rng.standard_normal((n_warm + repeats, 4, est.spec.n_channels)).astype(np.float32)
    with _one_thread():
        for k in range(n_warm):
            stream.push(samples[k])
        ts = np.empty(repeats)
        for k in range(repeats):
            x = samples[n_warm + k]
            t0 = time.perf_counter()
            c = stream.push(x)
            ts[k] = time.perf_counter() - t0
    assert c is not None
    return _stats_ms(ts)


def online_push_latency_ms(
    est: Estimator, streaming: bool, repeats: int = 3000, seed: int = 0
) -> dict[str, float]:
    """Median and p99 wall time (ms) of one :meth:`OnlineEstimator.push` (window full)."""
    rng = np.random.default_rng(seed)
    online = OnlineEstimator(est, streaming=streaming)
    n_warm = max(50, repeats // 10, online.min_samples)
    disc = rng.normal(0, 0.05, (n_warm + repeats, len(STATE_NAMES)))
    contact = np.ones(4)
    force = np.full(4, 30.0)
    with _one_thread():
        for k in range(n_warm):
            online.push(disc[k], contact, force)
        ts = np.empty(repeats)
        for k in range(repeats):
            d = disc[n_warm + k]
            t0 = time.perf_counter()
            c = online.push(d, contact, force)
            ts[k] = time.perf_counter() - t0
    assert c is not None
    return _stats_ms(ts)


class _one_thread:
    """torch on one thread for the duration.

    numpy's OpenBLAS pool is left alone: the streaming figure is the same with
    ``OPENBLAS_NUM_THREADS=1`` (its products are small, (4 × 840) · (840 × 120) at most).
    """

    def __enter__(self) -> None:
        self._prev = torch.get_num_threads()
        torch.set_num_threads(1)

    def __exit__(self, *exc: object) -> None:
        torch.set_num_threads(self._prev)


def training_throughput(est: Estimator, steps: int = 30, batch_size: int = 64) -> float:
    """Training windows per second (Adam step, MSE, one thread) of a copy of the model."""
    spec = est.spec
    with deterministic(0, 1):
        model = build_model(est.name, spec.n_channels, spec.length, spec.n_outputs)
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        x = torch.randn(batch_size, spec.n_channels, spec.length)
        y = torch.rand(batch_size, spec.n_outputs)
        for k in range(steps + 3):
            if k == 3:
                t0 = time.perf_counter()
            opt.zero_grad()
            torch.nn.functional.mse_loss(model(x), y).backward()
            opt.step()
        elapsed = time.perf_counter() - t0
    return steps * batch_size / elapsed


def run_perception_bench(cfg: PerceptionBenchConfig | None = None) -> dict[str, Any]:
    """Time every model; return a flat summary (``<model>_median_ms`` and so on)."""
    cfg = cfg or PerceptionBenchConfig()
    if cfg.models:
        estimators = [load_model(p) for p in cfg.models]
    else:
        estimators = [fresh_estimator(name) for name in MODELS]
    summary: dict[str, Any] = {
        "threads": 1,
        "repeats": cfg.repeats,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "target_median_ms": TARGET_MS,
    }
    for est in estimators:
        key = est.label if cfg.models else est.name
        lat = estimate_latency_ms(est, cfg.repeats)
        summary[f"{key}_median_ms"] = lat["median_ms"]
        summary[f"{key}_p99_ms"] = lat["p99_ms"]
        if est.name in PAPER_MS:
            summary[f"{key}_paper_ms"] = PAPER_MS[est.name]
        if streaming_applicable(est):
            stream = streaming_latency_ms(est, cfg.repeats)
            med = stream["median_ms"]
            summary[f"{key}_streaming_estimate_median_ms"] = med
            summary[f"{key}_streaming_estimate_p99_ms"] = stream["p99_ms"]
            summary[f"{key}_streaming_speedup_vs_batch"] = lat["median_ms"] / med
            summary[f"{key}_streaming_median_over_target"] = med / TARGET_MS
            for path, flag in (("streaming", True), ("batch", False)):
                push = online_push_latency_ms(est, flag, cfg.repeats)
                summary[f"{key}_online_push_{path}_median_ms"] = push["median_ms"]
                summary[f"{key}_online_push_{path}_p99_ms"] = push["p99_ms"]
        # (A combined model is never trained as a whole: its members' figure is theirs.)
        if cfg.train_steps and est.name in MODELS:
            summary[f"{key}_train_windows_per_s"] = training_throughput(
                est, cfg.train_steps, cfg.batch_size
            )
    return summary
