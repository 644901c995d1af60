"""``ddouble ensemble``: combine checkpoints of one recipe (several seeds) into one model."""

from __future__ import annotations

import argparse

from ddouble.cli._common import CliError, emit
from ddouble.cli.train import checkpoint_out

NAME = "ensemble"


def add_parser(sub) -> argparse.ArgumentParser:
    ens = sub.add_parser(
        NAME, help="combine checkpoints of one recipe (several seeds) into one model"
    )
    ens.add_argument(
        "--member",
        required=True,
        action="append",
        metavar="PATH",
        help="a trained checkpoint (repeat: at least 2, one recipe with different --seed)",
    )
    ens.add_argument(
        "--out",
        required=True,
        type=checkpoint_out,
        metavar="PATH",
        help="checkpoint: a folder (model.safetensors/.json/.md) or STEM.safetensors",
    )
    ens.add_argument("--json", action="store_true", help="print JSON")
    return ens


def run(args: argparse.Namespace) -> int:
    from ddouble.perception.checkpoint import ModelLoadError, read_card
    from ddouble.perception.ensemble import EnsembleError, combine
    from ddouble.report.markdown import write_model_card_markdown

    try:
        path = combine(args.member, args.out)
    except (EnsembleError, ModelLoadError) as exc:
        raise CliError(exc) from None
    write_model_card_markdown(path)
    card = read_card(path)
    summary = {
        "model": card["label"],
        "members": len(card["members"]),
        "seeds": card["training"]["seed"],
        "parameters": card["parameters"],
        "member_val_window_mae_pct": [m["metrics"]["val_window_mae_pct"] for m in card["members"]],
        "checkpoint": str(path),
        "weights_sha256": card["weights_sha256"],
    }
    emit(summary, None, args.json, "ddouble ensemble")
    return 0
