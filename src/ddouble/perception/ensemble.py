"""Ensembles: one recipe trained with several seeds, combined into one checkpoint.

Two trainings of the same recipe that differ only in their seed differ on held-out data by
as much as two recipes do (``docs/perception_benchmark.md``, "The same recipe, retrained"):
a spike on rigid ground that one seed learned, another did not.  :func:`combine` puts the
members into one :class:`~ddouble.perception.models.MeanEnsemble`, whose Ĉ is the mean of
the members' Ĉ, and writes it as an ordinary checkpoint: everything that loads a model
(``evaluate``, ``benchmark``, ``run --model``) takes it unchanged.

The members must be one recipe: the same model, window, normalisation, datasets and trial
split (the trial split has its own seed, so seeds of one recipe share it), and so the same
seen trials, which the ensemble's card carries as every trained card does.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any

from ddouble.perception.checkpoint import checkpoint_paths, load_model, save_checkpoint
from ddouble.perception.models import MODELS, MeanEnsemble

#: Card entries that must be equal in every member (what makes them one recipe).
SAME_RECIPE = (
    "model",
    "model_args",
    "window",
    "normalization",
    "data_checksum",
    "seen_trial_hashes",
    "test_trial_hashes",
)
#: Training settings that may differ between the members (the rest must be equal).
MEMBER_TRAINING = ("seed", "out")


class EnsembleError(ValueError):
    """Checkpoints that cannot be combined (one line, for the user)."""


def ensemble_card(cards: list[dict[str, Any]], paths: list[str], out: str) -> dict[str, Any]:
    """The card of the ensemble of ``cards`` (checked to be one recipe).

    Raises:
        EnsembleError: fewer than two members, a member that is itself combined, members
            that differ in a :data:`SAME_RECIPE` entry or in a training setting other than
            :data:`MEMBER_TRAINING`, or the same weights twice.
    """
    if len(cards) < 2:
        raise EnsembleError(f"an ensemble needs at least 2 members, got {len(cards)}")
    first = cards[0]
    if first["model"] not in MODELS:
        raise EnsembleError(f"{paths[0]}: a {first['model']!r} model cannot be a member")
    for path, card in zip(paths[1:], cards[1:], strict=True):
        for key in SAME_RECIPE:
            if card.get(key) != first.get(key):
                raise EnsembleError(
                    f"{path}: its {key} differs from {paths[0]}'s (members are one recipe "
                    "trained with several seeds)"
                )
        other = {k: v for k, v in card["training"].items() if k not in MEMBER_TRAINING}
        mine = {k: v for k, v in first["training"].items() if k not in MEMBER_TRAINING}
        diff = sorted(k for k in set(other) | set(mine) if other.get(k) != mine.get(k))
        if diff:
            raise EnsembleError(
                f"{path}: trained with other settings than {paths[0]} ({', '.join(diff)}); "
                "members differ only in their seed"
            )
    shas = [c.get("weights_sha256") for c in cards]
    if len(set(shas)) < len(shas):
        raise EnsembleError("the same weights are listed twice (give each seed once)")
    seeds = [c["training"].get("seed") for c in cards]
    if len(set(map(repr, seeds))) < len(seeds):
        raise EnsembleError(
            f"members trained with the same seed ({', '.join(map(str, seeds))}): "
            "an ensemble's members differ in their seed"
        )
    card = copy.deepcopy(first)
    for key in ("weights_file", "weights_sha256", "tensors", "config", "history"):
        card.pop(key, None)
    n = len(cards)
    card.update(
        model="ensemble",
        label=f"{first['model']}×{n}",
        model_class=MeanEnsemble.__name__,
        model_args={**first["model_args"], "member": first["model"], "members": n},
        parameters=sum(int(c["parameters"]) for c in cards),
        created_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),  # not the first's
        output="mean of the members' Ĉ, each clamped to [0, 1]",
        command=" ".join(["ddouble", "ensemble", *(f"--member {p}" for p in paths), "--out", out]),
        members=[
            {
                "checkpoint": p,
                "seed": c["training"]["seed"],
                "weights_sha256": c.get("weights_sha256"),
                "command": c.get("command"),
                "metrics": c["metrics"],
                "versions": c.get("versions"),
            }
            for p, c in zip(paths, cards, strict=True)
        ],
    )
    card["training"] = {**first["training"], "seed": [c["training"]["seed"] for c in cards]}
    card["training"]["out"] = out
    card["metrics"] = {
        k: first["metrics"][k]
        for k in ("n_train_windows", "n_val_windows", "n_test_trials")
        if k in first["metrics"]
    }
    card["metrics"]["train_time_s"] = sum(float(c["metrics"]["train_time_s"]) for c in cards)
    card["config"] = {k: card[k] for k in ("model_class", "model_args", "window", "normalization")}
    card["config"]["training"] = card["training"]
    return card


def combine(members: list[str | Path], out: str | Path) -> Path:
    """Combine trained checkpoints of one recipe into one ensemble checkpoint at ``out``;
    return the weights path.

    Raises:
        EnsembleError: see :func:`ensemble_card`.
        ModelLoadError: a member that is missing or corrupt.
    """
    paths = [str(p) for p in members]
    out_weights = checkpoint_paths(out)[0].resolve()
    for p in paths:
        if checkpoint_paths(p)[0].resolve() == out_weights:
            raise EnsembleError(f"--out {out} is the member {p}: write the ensemble elsewhere")
    estimators = [load_model(p) for p in paths]
    card = ensemble_card([e.card for e in estimators], paths, str(out))
    args = {k: v for k, v in card["model_args"].items() if k not in ("member", "members")}
    model = MeanEnsemble(member=card["model_args"]["member"], members=len(paths), **args)
    for slot, est in zip(model.members, estimators, strict=True):
        slot.load_state_dict(est.model.state_dict())
    return save_checkpoint(model.eval(), card, out)
