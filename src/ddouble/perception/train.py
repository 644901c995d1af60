"""Training (``ddouble train``): the config, the deterministic loop, the progress bar.

Training is CPU-only and deterministic for a seed: ``torch.manual_seed``, deterministic
algorithms, a fixed thread count (default 1) and seeded batch order; the trial split has
its own seed (``split_seed``, default 0) so that models trained with different seeds share
the same test trials.  Several datasets can be combined (e.g. randomized + paper): each is
split by trial on its own (stratified by trial kind), the training trials of all of them are
pooled.  Adam at a constant learning rate minimises the loss (MSE by default) between the
raw output and ``C_gt``.  Optional early stopping (``patience`` > 0) holds out a validation
share of each dataset's *training* trials (``val_fraction``, by trial), watches the
window-level validation MAE and keeps the best epoch's weights; the test trials are never
used to select anything, and training computes, prints and records no test figure: the card
names the test trials (ids and trial hashes) so that ``ddouble evaluate`` can score them.
The card also keeps the trial hashes of every training and validation trial
(``seen_trial_hashes``), so that evaluation can refuse trials a model saw.

:func:`train` writes the weights and the JSON model card
(:mod:`ddouble.perception.checkpoint`, :mod:`ddouble.perception.card`); the Markdown card
is the report layer's (:func:`ddouble.report.markdown.write_model_card_markdown`).
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ddouble.io.config import did_you_mean
from ddouble.io.progress import count_progress
from ddouble.perception.card import model_card
from ddouble.perception.checkpoint import save_checkpoint
from ddouble.perception.estimator import Estimator
from ddouble.perception.models import (
    DEFAULT_WINDOWS,
    MODELS,
    build_model,
    count_parameters,
    to_collapsibility,
)
from ddouble.perception.windows import (
    Normalizer,
    Trial,
    WindowSpec,
    build_windows,
    fit_normalizer,
    load_trials,
    split_trials,
)


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Training settings.

    Attributes:
        model: registered model name (:data:`ddouble.perception.models.MODELS`).
        data: dataset folders (``ddouble collect --out``); one string is one folder.
        out: checkpoint folder (or ``STEM.safetensors``).
        epochs: maximum epochs.
        lr: constant learning rate (Adam).
        seed: seed of initialisation and batch order.
        batch_size: windows per batch.
        patience: early-stopping patience in epochs on the validation MAE (0: off).
        test_fraction: share of trials (per kind) in the test split.
        val_fraction: share of each dataset's training trials (per kind) held out for early
            stopping (only when ``patience`` > 0).
        split_seed: seed of the trial split.
        threads: torch CPU threads.
        loss: ``mse``, ``l1`` or ``huber``.
        weight_decay: Adam weight decay.
        window: overrides of the model's default :class:`WindowSpec` fields.
        model_kwargs: extra keyword arguments of the model class.
    """

    model: str = "cnn"
    data: list[str] | str = field(default_factory=lambda: ["data/paper"])
    out: str = "models/cnn"
    epochs: int = 100
    lr: float = 1e-4
    seed: int = 0
    batch_size: int = 64
    patience: int = 0
    test_fraction: float = 0.2
    val_fraction: float = 0.15
    split_seed: int = 0
    threads: int = 1
    loss: str = "mse"
    weight_decay: float = 0.0
    window: dict[str, Any] = field(default_factory=dict)
    model_kwargs: dict[str, Any] = field(default_factory=dict)

    @property
    def data_dirs(self) -> list[str]:
        """The dataset folders as a list."""
        return [self.data] if isinstance(self.data, str | Path) else [str(d) for d in self.data]

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Refuse settings training cannot honour (ValueError naming the field)."""
        if not self.data_dirs:
            raise ValueError("no dataset given")
        if len(set(self.data_dirs)) != len(self.data_dirs):
            raise ValueError(f"a dataset is given twice: {self.data_dirs}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.model not in MODELS:
            hint = did_you_mean(self.model, MODELS)
            raise ValueError(
                f"unknown model {self.model!r}{hint} (choose from {', '.join(MODELS)})"
            )
        if self.epochs < 1 or self.batch_size < 1 or self.threads < 1 or self.patience < 0:
            raise ValueError("epochs, batch size and threads must be ≥ 1 and patience ≥ 0")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"learning rate must be positive, got {self.lr}")
        if self.loss not in _LOSSES:
            raise ValueError(f"loss must be one of {', '.join(_LOSSES)}, got {self.loss!r}")

    def window_spec(self) -> WindowSpec:
        return WindowSpec(**{**DEFAULT_WINDOWS.get(self.model, {}), **self.window})


_LOSSES: dict[str, Callable[[], torch.nn.Module]] = {
    "mse": torch.nn.MSELoss,
    "l1": torch.nn.L1Loss,
    "huber": lambda: torch.nn.HuberLoss(delta=0.1),
}


@contextlib.contextmanager
def deterministic(seed: int, threads: int = 1) -> Iterator[None]:
    """Seed torch, force deterministic algorithms and a thread count; restore afterwards."""
    prev_threads = torch.get_num_threads()
    prev_det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(seed)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(prev_det)
        torch.set_num_threads(prev_threads)


# -- training --------------------------------------------------------------------------------
@dataclass
class EpochInfo:
    """Progress of one finished epoch (losses are means over windows; MAE in %)."""

    epoch: int
    epochs: int
    train_loss: float
    val_mae_pct: float
    best_epoch: int
    elapsed_s: float


def _fell_on_rigid(entry: dict[str, Any]) -> bool:
    """Whether a manifest entry is a rigid trial in which the real robot fell."""
    return bool(entry.get("real_fell")) and (entry.get("spec") or {}).get("kind") == "rigid"


def split_dataset(
    entries: list[dict[str, Any]], test_fraction: float, val_fraction: float, seed: int
) -> tuple[list[str], list[str], list[str]]:
    """(train, validation, test) trial ids of one dataset, by trial.

    The test split is :func:`~ddouble.perception.windows.split_trials` with ``seed`` (so it
    does not depend on ``val_fraction``); the validation trials come out of the remaining
    training trials the same way (seed + 1).
    """
    train_ids, test_ids = split_trials(entries, test_fraction, seed)
    if val_fraction <= 0:
        return train_ids, [], test_ids
    rest = [e for e in entries if e["trial_id"] in set(train_ids)]
    train_ids, val_ids = split_trials(rest, val_fraction, seed + 1)
    return train_ids, val_ids, test_ids


def _split_tensors(
    trials: list[Trial], spec: WindowSpec, norm: Normalizer, x_like, y_like
) -> tuple[torch.Tensor, torch.Tensor]:
    if not trials:
        return torch.zeros((0, *x_like.shape[1:])), torch.zeros((0, y_like.shape[1]))
    w = build_windows(trials, spec)
    return _tensor(norm.apply(w.x)), _tensor(w.y)


def _tensor(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


def _evaluate_windows(model, x: torch.Tensor, y: torch.Tensor, loss_fn) -> tuple[float, float]:
    if len(x) == 0:
        return float("nan"), float("nan")
    model.eval()
    losses, errs = [], []
    with torch.inference_mode():
        for i in range(0, len(x), 4096):
            raw = model(x[i : i + 4096])
            losses.append(float(loss_fn(raw, y[i : i + 4096])) * len(raw))
            errs.append((to_collapsibility(raw) - y[i : i + 4096]).abs().sum().item())
    model.train()
    return sum(losses) / len(x), 100.0 * sum(errs) / y.numel()


def train(
    cfg: TrainConfig, on_epoch: Callable[[EpochInfo], None] | None = None
) -> tuple[Estimator, Path]:
    """Train a model on a dataset and write its checkpoint; return it and the weights path.

    Raises:
        DatasetError: the dataset is missing or corrupt.
        ValueError: a bad configuration.
    """
    from ddouble.data.benchmark_suite import benchmark_dataset_reason
    from ddouble.data.datasets import entry_trial_hash, load_dataset

    cfg.validate()
    t_start = time.monotonic()
    spec = cfg.window_spec()
    train_trials: list[Trial] = []
    val_trials: list[Trial] = []
    n_test_trials = 0
    hashes: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    data_cards: list[dict[str, Any]] = []
    seen: set[str] = set()
    for root in cfg.data_dirs:
        ds = load_dataset(root)
        held_out = benchmark_dataset_reason(ds.manifest)
        if held_out:
            raise ValueError(f"{root} is held-out benchmark data ({held_out}); training refuses it")
        train_ids, val_ids, test_ids = split_dataset(
            ds.trials, cfg.test_fraction, cfg.val_fraction if cfg.patience else 0.0, cfg.split_seed
        )
        # The same trial (by what defines it, not by its name: two protocols may both
        # call a trial rand_00000) must not come twice.
        clash = sorted(e["trial_id"] for e in ds.trials if entry_trial_hash(e) in seen)
        if clash:
            raise ValueError(
                f"{root}: trials {clash[:3]} are also in another dataset (same trial hash)"
            )
        seen.update(entry_trial_hash(e) for e in ds.trials)
        # A rigid trial in which the real robot fell is a locomotion failure, not a
        # negative for perception (C = 0 on a robot rolling over): it is left out, said so.
        fallen = {e["trial_id"] for e in ds.trials if _fell_on_rigid(e)}
        if fallen:
            left_out = sorted(fallen & (set(train_ids) | set(val_ids)))
            train_ids = [i for i in train_ids if i not in fallen]
            val_ids = [i for i in val_ids if i not in fallen]
            if left_out:  # (those in the test split stay there: they are scored as they are)
                warnings.warn(
                    f"{root}: {len(left_out)} rigid trials left out of training and "
                    "validation (the real robot fell in them)",
                    stacklevel=1,
                )
        if not train_ids:
            raise ValueError(f"{root}: no training trials after the split")
        trials = {t.trial_id: t for t in load_trials(ds)}
        train_trials += [trials[i] for i in train_ids]
        val_trials += [trials[i] for i in val_ids]
        n_test_trials += len(test_ids)
        by_id = {e["trial_id"]: entry_trial_hash(e) for e in ds.trials}
        for part, ids in (("train", train_ids), ("val", val_ids), ("test", test_ids)):
            hashes[part] += [by_id[i] for i in ids]
        data_cards.append(
            {
                "root": str(root),
                "checksum": ds.checksum,
                "protocol": ds.manifest.get("config", {}).get("protocol"),
                "n_trials": len(ds.trials),
                "train_trials": train_ids,
                "val_trials": val_ids,
                "test_trials": test_ids,
                # (only when there are some: the cards of older recipes stay as they were)
                **({"fell_rigid_trials_left_out": left_out} if fallen else {}),
            }
        )
    norm = fit_normalizer(train_trials, spec)
    wtr = build_windows(train_trials, spec)
    x_tr, y_tr = _tensor(norm.apply(wtr.x)), _tensor(wtr.y)
    x_va, y_va = _split_tensors(val_trials, spec, norm, x_tr, y_tr)
    if len(x_tr) == 0:
        raise ValueError(f"{cfg.data_dirs}: the training trials are shorter than one window")
    loss_fn = _LOSSES[cfg.loss]()
    history: list[dict[str, float]] = []
    t_train = time.monotonic()
    with deterministic(cfg.seed, cfg.threads):
        model = build_model(
            cfg.model, spec.n_channels, spec.length, spec.n_outputs, **cfg.model_kwargs
        )
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        gen = torch.Generator().manual_seed(cfg.seed)
        best = (math.inf, 0, {k: v.clone() for k, v in model.state_dict().items()})
        stopped_early = False
        model.train()
        for epoch in range(1, cfg.epochs + 1):
            order = torch.randperm(len(x_tr), generator=gen)
            total = 0.0
            for i in range(0, len(order), cfg.batch_size):
                idx = order[i : i + cfg.batch_size]
                opt.zero_grad(set_to_none=True)
                loss = loss_fn(model(x_tr[idx]), y_tr[idx])
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            _, val_mae = _evaluate_windows(model, x_va, y_va, loss_fn)
            score = val_mae if math.isfinite(val_mae) else total
            if score < best[0]:
                best = (score, epoch, {k: v.clone() for k, v in model.state_dict().items()})
            history.append(
                {
                    "epoch": epoch,
                    "train_loss": total / len(x_tr),
                    "val_mae_pct": val_mae,
                }
            )
            if on_epoch:
                on_epoch(
                    EpochInfo(
                        epoch,
                        cfg.epochs,
                        total / len(x_tr),
                        val_mae,
                        best[1],
                        time.monotonic() - t_train,
                    )
                )
            if cfg.patience and epoch - best[1] >= cfg.patience:
                stopped_early = True
                break
        if cfg.patience:
            model.load_state_dict(best[2])
        model.eval()
        _, final_val_mae = _evaluate_windows(model, x_va, y_va, loss_fn)
    train_s = time.monotonic() - t_train
    metrics = {
        "epochs_run": len(history),
        "best_epoch": best[1] if cfg.patience else len(history),
        "stopped_early": stopped_early,
        "weights_from_epoch": best[1] if cfg.patience else len(history),
        "final_train_loss": history[-1]["train_loss"],
        "first_train_loss": history[0]["train_loss"],
        "val_window_mae_pct": final_val_mae,
        "n_train_windows": len(x_tr),
        "n_val_windows": len(x_va),
        "n_test_trials": n_test_trials,
        "train_time_s": train_s,
        "total_time_s": time.monotonic() - t_start,
    }
    card = model_card(
        cfg,
        spec=spec,
        normalizer=norm,
        parameters=count_parameters(model),
        datasets=data_cards,
        metrics=metrics,
        history=history,
        trial_hashes=hashes,
    )
    path = save_checkpoint(model, card, cfg.out)
    return Estimator(cfg.model, model, spec, norm, card), path


# -- command line ----------------------------------------------------------------------------
def train_with_progress(cfg: TrainConfig, quiet: bool = False) -> tuple[Estimator, Path]:
    """:func:`train` with a rich progress bar (unless ``quiet``)."""
    with count_progress(f"training {cfg.model}", quiet) as progress:
        progress(0, cfg.epochs, "loading data")

        def update(info: EpochInfo) -> None:
            progress(
                info.epoch,
                cfg.epochs,
                f"loss {info.train_loss:.4g} · val MAE {info.val_mae_pct:.2f} % "
                f"(best epoch {info.best_epoch})",
            )

        return train(cfg, update)


def train_summary(est: Estimator, path: Path) -> dict[str, Any]:
    """The figures ``ddouble train`` prints."""
    m = est.card["metrics"]
    return {
        "model": est.name,
        "parameters": est.card["parameters"],
        "epochs_run": m["epochs_run"],
        "weights_from_epoch": m["weights_from_epoch"],
        "first_train_loss": m["first_train_loss"],
        "final_train_loss": m["final_train_loss"],
        "val_window_mae_pct": m["val_window_mae_pct"],
        "train_windows": m["n_train_windows"],
        "val_windows": m["n_val_windows"],
        "test_trials_held_out": m["n_test_trials"],
        "train_time_s": m["train_time_s"],
        "dataset_checksums": [d["checksum"] for d in est.card["datasets"]],
        "checkpoint": str(path),
    }
