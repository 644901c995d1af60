"""The model card: the JSON dict that describes a trained model (``model.json``).

It names the model and its arguments, the window spec, the normalisation statistics, the
datasets (manifest checksums and trial split), the training config and command, metrics
and history, and the library versions; :func:`model_card` builds it at the end of
:func:`~ddouble.perception.train.train`.  The checkpoint
(:mod:`ddouble.perception.checkpoint`) adds the weights' file name, SHA-256 and tensor
shapes when it writes the card, and copies its essentials into the weights file's metadata.
The Markdown rendering for a person is :func:`ddouble.report.markdown.model_card_markdown`.
"""

from __future__ import annotations

import hashlib
import json
import platform
import time
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from ddouble import numerics
from ddouble.perception.models import MODELS
from ddouble.perception.windows import Normalizer, WindowSpec

if TYPE_CHECKING:
    from ddouble.perception.train import TrainConfig

#: ``format`` and ``version`` of every card; :func:`~ddouble.perception.checkpoint.load_model`
#: refuses any other.
CARD_FORMAT = "ddouble-collapsibility-model"
CARD_VERSION = 1
#: The card entries that make up its ``config``: what a loader needs to rebuild the model
#: and feed it.
CONFIG_KEYS = ("model_class", "model_args", "window", "normalization", "training")


def train_command(cfg: TrainConfig) -> str:
    """The ``ddouble train`` command line that reproduces a training run (for the card).

    Settings the CLI does not expose (window and model overrides, split fractions and
    seed, weight decay) are appended as a note when they differ from the defaults."""
    parts = ["ddouble", "train", "--model", cfg.model, "--data", *cfg.data_dirs]
    parts += ["--epochs", str(cfg.epochs), "--lr", f"{cfg.lr:g}", "--seed", str(cfg.seed)]
    parts += ["--batch-size", str(cfg.batch_size), "--patience", str(cfg.patience)]
    parts += ["--val-fraction", f"{cfg.val_fraction:g}", "--threads", str(cfg.threads)]
    parts += ["--loss", cfg.loss]
    window = dict(cfg.window)
    calibration = window.pop("calibration_s", None)
    if calibration is not None:
        parts += ["--calibrate", *(f"{float(t):g}" for t in calibration)]
    # An empty extras tuple has no command-line spelling: it stays an API setting.
    if window.get("extras"):
        parts += ["--extras", *window.pop("extras")]
    parts += ["--out", str(cfg.out)]
    default = type(cfg)()
    extra = {
        k: getattr(cfg, k)
        for k in ("test_fraction", "split_seed", "weight_decay", "model_kwargs")
        if getattr(cfg, k) != getattr(default, k)
    }
    if window:
        extra["window"] = window
    command = " ".join(parts)
    return command + (f"  # plus API settings {json.dumps(extra)}" if extra else "")


def data_checksum(datasets: list[dict[str, Any]]) -> str:
    """One SHA-256 (hex) over the training data: the datasets' manifest checksums
    (:func:`ddouble.data.datasets.manifest_checksum`: trial hashes and content checksums,
    no wall-clock column, so a re-collection gives the same), one per line, in training
    order."""
    joined = "\n".join(str(d["checksum"]) for d in datasets)
    return hashlib.sha256(joined.encode()).hexdigest()


def model_card(
    cfg: TrainConfig,
    *,
    spec: WindowSpec,
    normalizer: Normalizer,
    parameters: int,
    datasets: list[dict[str, Any]],
    metrics: dict[str, Any],
    history: list[dict[str, float]],
    trial_hashes: dict[str, list[str]] | None = None,
) -> dict[str, Any]:
    """The card of a model trained with ``cfg``.

    Args:
        cfg: the training config (a :class:`~ddouble.perception.train.TrainConfig`).
        spec: the model's window spec.
        normalizer: the training-split normalisation statistics (per channel).
        parameters: trainable parameter count.
        datasets: one entry per dataset (root, manifest checksum, protocol, trial split).
        metrics: final figures of the run (losses, window-level MAE %, counts, times in s).
        history: per-epoch training loss and validation MAE % (never a test figure).
        trial_hashes: trial hashes (:func:`ddouble.data.datasets.trial_hash`) of the
            ``train``, ``val`` and ``test`` trials; the card keeps the first two as
            ``seen_trial_hashes`` (what evaluation refuses) and the last as
            ``test_trial_hashes``.
    Returns:
        the card (JSON-ready dict), ending with ``config`` (:data:`CONFIG_KEYS`) and
        ``data_checksum`` (:func:`data_checksum`).
    """
    card: dict[str, Any] = {
        "format": CARD_FORMAT,
        "version": CARD_VERSION,
        "model": cfg.model,
        "label": cfg.model,
        "model_class": MODELS[cfg.model].__name__,
        "model_args": {
            "in_channels": spec.n_channels,
            "length": spec.length,
            "n_outputs": spec.n_outputs,
            **cfg.model_kwargs,
        },
        "parameters": parameters,
        "output": "raw model output clamped to [0, 1] at inference (Ĉ)",
        "window": spec.to_dict(),
        "normalization": normalizer.to_dict(),
        "datasets": datasets,
        "training": {
            **asdict(cfg),
            "data": cfg.data_dirs,
            "optimizer": "Adam",
            "device": "cpu",
        },
        "metrics": metrics,
        "command": train_command(cfg),
        "history": history,
        "versions": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "numpy": np.__version__,
            "numerics": numerics.fingerprint(),  # the kernels' settings (ddouble.numerics)
        },
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if trial_hashes is not None:
        card["seen_trial_hashes"] = {
            "train": list(trial_hashes.get("train", [])),
            "val": list(trial_hashes.get("val", [])),
        }
        card["test_trial_hashes"] = list(trial_hashes.get("test", []))
    card["config"] = {k: card[k] for k in CONFIG_KEYS}
    card["data_checksum"] = data_checksum(datasets)
    return card
