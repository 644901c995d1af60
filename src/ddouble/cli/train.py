"""``ddouble train``: train a collapsibility model on collected datasets."""

from __future__ import annotations

import argparse
from pathlib import Path

from ddouble.cli._common import CliError, emit, out_dir, positive_float

NAME = "train"


def checkpoint_out(text: str) -> str:
    """``--out``: a checkpoint folder, or ``STEM.safetensors`` in a folder (no file in the
    way of either)."""
    path = Path(text)
    out_dir(str(path.parent if path.suffix in (".safetensors", ".json", ".md") else path))
    return text


def add_parser(sub) -> argparse.ArgumentParser:
    trn = sub.add_parser(NAME, help="train a collapsibility model on collected datasets")
    trn.add_argument(
        "--model",
        default="cnn",
        metavar="NAME",
        help="a model of the registry (ddouble.perception.models.MODELS: cnn, gru, rnn, tcn, …)",
    )
    trn.add_argument(
        "--data",
        required=True,
        action="extend",
        nargs="+",
        metavar="DIR",
        help="dataset folder(s) (`ddouble collect --out`); each is split by trial on its own",
    )
    trn.add_argument(
        "--out",
        required=True,
        type=checkpoint_out,
        metavar="PATH",
        help="checkpoint: a folder (model.safetensors/.json/.md) or STEM.safetensors",
    )
    trn.add_argument("--epochs", type=int, default=100, help="maximum epochs (default 100)")
    trn.add_argument("--lr", type=positive_float, default=1e-4, help="Adam learning rate")
    trn.add_argument("--seed", type=int, default=0)
    trn.add_argument("--batch-size", type=int, default=64)
    trn.add_argument(
        "--patience",
        type=int,
        default=0,
        help="early stopping on held-out validation trials after N epochs without gain (0 off)",
    )
    trn.add_argument(
        "--val-fraction",
        type=float,
        default=0.15,
        help="share of training trials held out for early stopping (with --patience)",
    )
    trn.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    trn.add_argument("--loss", choices=["mse", "l1", "huber"], default="mse")
    trn.add_argument(
        "--calibrate",
        nargs=2,
        type=float,
        metavar=("START_S", "END_S"),
        help="standing calibration: subtract each trial's (and online, each session's) mean "
        "discrepancy over START_S ≤ t < END_S, while the robot stands before walking "
        "(e.g. 0.2 0.5; must end by the first window, 0.5 s)",
    )
    trn.add_argument(
        "--extras",
        nargs="+",
        metavar="NAME",
        help="the window's extra input channels, in place of the model's default ones (foot "
        "layout: force = the foot's force discrepancy, contact = the real foot's contact "
        "flag, other_legs = the other three legs' joint discrepancies; robot layout: "
        "contact, real_force)",
    )
    trn.add_argument("--json", action="store_true", help="no progress bar; print JSON")
    return trn


def _window(args: argparse.Namespace) -> dict:
    """The window overrides of the command line (``WindowSpec`` fields)."""
    window: dict = {}
    if args.calibrate:
        window["calibration_s"] = tuple(args.calibrate)
    if args.extras:
        window["extras"] = tuple(args.extras)
    return window


def run(args: argparse.Namespace) -> int:
    from ddouble.data.datasets import DatasetError
    from ddouble.perception.models import MODELS
    from ddouble.perception.train import TrainConfig, train_summary, train_with_progress
    from ddouble.perception.windows import WindowError
    from ddouble.report.markdown import write_model_card_markdown

    if args.model not in MODELS:
        from ddouble.io.config import did_you_mean

        hint = did_you_mean(args.model, MODELS)
        raise CliError(f"unknown model {args.model!r}{hint} (choose from {', '.join(MODELS)})")
    try:
        cfg = TrainConfig(
            model=args.model,
            data=args.data,
            out=args.out,
            epochs=args.epochs,
            lr=args.lr,
            seed=args.seed,
            batch_size=args.batch_size,
            patience=args.patience,
            val_fraction=args.val_fraction,
            threads=args.threads,
            loss=args.loss,
            window=_window(args),
        )
        est, path = train_with_progress(cfg, quiet=args.json)
    except (DatasetError, WindowError, ValueError) as exc:
        raise CliError(exc) from None
    write_model_card_markdown(path)
    emit(train_summary(est, path), None, args.json, f"ddouble train {args.model}")
    return 0
