"""``ddouble bench perception``: time per collapsibility estimate of each model, and training
throughput.

One estimate is what the online estimator does every 20 ms: normalise the latest raw window,
run the forward pass and clamp, for all four feet (4 per-foot windows in one batch for the
paper's models, one whole-robot window for ours), on one CPU thread.  Latency does not depend
on the weights, so models without a checkpoint are timed freshly initialised; checkpoints
given with ``--model`` are timed as they are.  The paper's figures: CNN 2.51 ms, GRU 20.1,
RNN 7.18 (their hardware); the project's target is ≤ 0.25 ms median.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ddouble.perception.models import DEFAULT_WINDOWS, MODELS, build_model
from ddouble.perception.train import Estimator, deterministic, load_model
from ddouble.perception.windows import Normalizer, WindowSpec

PAPER_MS = {"cnn": 2.51, "gru": 20.1, "rnn": 7.18}


@dataclass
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
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for _ in range(max(50, repeats // 10)):
            est.estimate(window)
        ts = np.empty(repeats)
        for k in range(repeats):
            t0 = time.perf_counter()
            est.estimate(window)
            ts[k] = time.perf_counter() - t0
    finally:
        torch.set_num_threads(prev)
    return {"median_ms": float(np.median(ts) * 1e3), "p99_ms": float(np.percentile(ts, 99) * 1e3)}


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
    summary: dict[str, Any] = {"threads": 1, "repeats": cfg.repeats, "torch": torch.__version__}
    for est in estimators:
        key = est.label if cfg.models else est.name
        lat = estimate_latency_ms(est, cfg.repeats)
        summary[f"{key}_median_ms"] = lat["median_ms"]
        summary[f"{key}_p99_ms"] = lat["p99_ms"]
        if est.name in PAPER_MS:
            summary[f"{key}_paper_ms"] = PAPER_MS[est.name]
        if cfg.train_steps:
            summary[f"{key}_train_windows_per_s"] = training_throughput(
                est, cfg.train_steps, cfg.batch_size
            )
    return summary
