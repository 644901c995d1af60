"""Checkpoints: safetensors weights next to their JSON model card, and :func:`load_model`.

A checkpoint is three files (``<dir>/model.*`` for a folder, or ``<stem>.*`` for
``STEM.safetensors``), see :func:`checkpoint_paths`:

* ``model.safetensors`` — the weights (no pickle anywhere), whose metadata carries the
  essentials of the card (config, data checksums, metrics, the command that made it);
* ``model.json`` — the machine-readable model card (:mod:`ddouble.perception.card`) plus
  the weights' file name, SHA-256 and tensor shapes;
* ``model.md`` — the same card for a person, written by the report layer
  (:func:`ddouble.report.markdown.write_model_card_markdown`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ddouble.io.files import written_whole
from ddouble.perception.card import CARD_FORMAT, CARD_VERSION
from ddouble.perception.estimator import Estimator
from ddouble.perception.models import build_model
from ddouble.perception.windows import Normalizer, WindowSpec


class ModelLoadError(ValueError):
    """A model checkpoint is missing, corrupt or does not match its card."""


class ModelNotFoundError(ModelLoadError, FileNotFoundError):
    """A model checkpoint's file does not exist."""


def checkpoint_paths(path: str | Path) -> tuple[Path, Path, Path]:
    """(weights, JSON card, Markdown card) of a checkpoint folder or ``STEM.safetensors``."""
    p = Path(path)
    if p.suffix in (".safetensors", ".json", ".md"):
        return p.with_suffix(".safetensors"), p.with_suffix(".json"), p.with_suffix(".md")
    return p / "model.safetensors", p / "model.json", p / "model.md"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


#: Metrics of a card that time the run on the wall clock: kept in the JSON card, left out of
#: the weights' metadata so that retraining reproduces the weights file byte for byte.
WALL_CLOCK_METRICS = ("train_time_s", "total_time_s")


def weights_metadata(card: dict[str, Any]) -> dict[str, str]:
    """The safetensors metadata of a card: its essentials as JSON strings, so that the
    weights file is never an anonymous blob (no wall-clock figure: see
    :data:`WALL_CLOCK_METRICS`)."""
    metadata = {"format": CARD_FORMAT, "model": str(card["model"])}
    for key in ("training", "metrics", "command", "config", "seen_trial_hashes"):
        if key in card:
            value = card[key]
            if key == "metrics":
                value = {k: v for k, v in value.items() if k not in WALL_CLOCK_METRICS}
            metadata[key] = json.dumps(value, default=str)
    if "datasets" in card:
        keys = ("root", "protocol", "checksum")
        metadata["datasets"] = json.dumps([{k: d.get(k) for k in keys} for d in card["datasets"]])
        metadata["data_checksum"] = card["data_checksum"]
    return metadata


def _sort_header(path: Path) -> None:
    """Rewrite a safetensors file's JSON header with sorted keys (safetensors writes its
    metadata in hash order, which differs between runs), so that the same weights and card
    give the same bytes."""
    data = path.read_bytes()
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + n])
    text = json.dumps(header, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    raw = text.encode()
    raw += b" " * (-len(raw) % 8)  # the format's alignment padding
    path.write_bytes(len(raw).to_bytes(8, "little") + raw + data[8 + n :])


def save_checkpoint(model: torch.nn.Module, card: dict[str, Any], out: str | Path) -> Path:
    """Write the weights (safetensors) and the JSON card; return the weights path.

    ``card`` is a :func:`~ddouble.perception.card.model_card`; the written card adds
    ``weights_file``, ``weights_sha256`` and ``tensors`` (name → shape).
    """
    from safetensors.torch import save_file

    weights, card_path, _ = checkpoint_paths(out)
    weights.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    with written_whole(weights) as tmp:
        save_file(state, str(tmp), metadata=weights_metadata(card))
        _sort_header(tmp)
    card = {**card, "weights_file": weights.name, "weights_sha256": _sha256(weights)}
    card["tensors"] = {k: list(v.shape) for k, v in state.items()}
    card_path.write_text(json.dumps(card, indent=1) + "\n")
    return weights


def read_card(path: str | Path) -> dict[str, Any]:
    """The JSON model card of a checkpoint (checked: a ddouble card of this version).

    Raises:
        ModelNotFoundError: the card file does not exist.
        ModelLoadError: it is not JSON, not a ddouble card, or of another version.
    """
    card_path = checkpoint_paths(path)[1]
    if not card_path.is_file():
        raise ModelNotFoundError(
            f"{path}: model card file {card_path} not found (train a model with `ddouble train`)"
        )
    try:
        card = json.loads(card_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelLoadError(f"{card_path}: corrupt model card (not JSON: {exc})") from exc
    if not isinstance(card, dict) or card.get("format") != CARD_FORMAT:
        raise ModelLoadError(f"{card_path}: not a ddouble model card")
    if card.get("version") != CARD_VERSION:
        raise ModelLoadError(
            f"{card_path}: card version {card.get('version')} (this ddouble reads {CARD_VERSION})"
        )
    return card


def load_model(path: str | Path) -> Estimator:
    """Load a checkpoint written by :func:`save_checkpoint` (no pickle).

    Raises:
        ModelNotFoundError: the weights or the card file does not exist.
        ModelLoadError: a corrupt card or weights file, a checksum mismatch, an unknown
            model, tensors whose names/shapes do not match the model the card describes, or
            non-finite weights or normalisation (the model would estimate NaN).
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    weights, card_path, _ = checkpoint_paths(path)
    for f, what in ((weights, "weights"), (card_path, "model card")):
        if not f.is_file():
            raise ModelNotFoundError(
                f"{path}: {what} file {f} not found (train a model with `ddouble train`)"
            )
    card = read_card(path)
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise ModelLoadError(f"{weights}: corrupt weights file ({exc})") from exc
    expected_sha = card.get("weights_sha256")
    if expected_sha and _sha256(weights) != expected_sha:
        raise ModelLoadError(
            f"{weights}: weights are corrupt or were modified (SHA-256 differs from "
            f"{card_path.name}); retrain or restore the checkpoint"
        )
    try:
        name = card["model"]
        spec = WindowSpec.from_dict(card["window"])
        norm = Normalizer.from_dict(card["normalization"])
        model = build_model(name, **card["model_args"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelLoadError(f"{card_path}: incomplete or invalid model card ({exc})") from exc
    if len(norm.mean) != spec.n_channels or len(norm.std) != spec.n_channels:
        raise ModelLoadError(
            f"{card_path}: normalisation has {len(norm.mean)} channels, window {spec.n_channels}"
        )
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong = [
        f"{k}: file {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
        for k in own
        if k in state and tuple(state[k].shape) != tuple(own[k].shape)
    ]
    if missing or unexpected or wrong:
        parts = []
        if wrong:
            parts.append("shape mismatch " + "; ".join(wrong[:4]))
        if missing:
            parts.append(f"missing tensors {missing[:4]}")
        if unexpected:
            parts.append(f"unexpected tensors {unexpected[:4]}")
        raise ModelLoadError(
            f"{weights} does not fit the {name!r} model of {card_path.name}: " + ", ".join(parts)
        )
    bad = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    stats = np.concatenate([np.asarray(norm.mean, float), np.asarray(norm.std, float)])
    if bad or not np.isfinite(stats).all() or not (np.asarray(norm.std, float) > 0).all():
        what = f"non-finite tensors {bad[:4]}" if bad else "non-finite or zero normalisation"
        raise ModelLoadError(
            f"{weights}: {what}; the model would estimate NaN (retrain or restore the checkpoint)"
        )
    model.load_state_dict(state)
    return Estimator(name, model, spec, norm, card)
