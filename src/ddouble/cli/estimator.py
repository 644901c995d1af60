"""``ddouble estimator``: the online collapsibility estimator (an observer)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ddouble.cli._common import CliError, add_token_arg, token_from_args

if TYPE_CHECKING:
    from ddouble.runs.children import EstimatorChild

NAME = "estimator"


def add_parser(sub) -> argparse.ArgumentParser:
    est = sub.add_parser(
        NAME, help="the online collapsibility estimator (an observer of a synchronizer)"
    )
    est.add_argument("--connect", required=True, metavar="HOST:PORT")
    add_token_arg(est, "(to join as the estimator)")
    est.add_argument("--model", default=None, metavar="PATH", help="default: the shipped model")
    est.add_argument("--pair-every", type=int, default=10, metavar="K")
    est.add_argument("--ready-file", default=None, help=argparse.SUPPRESS)
    return est


def config_from_args(args: argparse.Namespace) -> EstimatorChild:
    """The flags as the config a session hands over in a file."""
    from ddouble.runs.children import EstimatorChild

    try:
        return EstimatorChild(
            connect=args.connect,
            token=token_from_args(args),
            model=args.model,
            pair_every=args.pair_every,
            ready_file=args.ready_file,
        )
    except ValueError as exc:
        raise CliError(exc) from None


def run(args: argparse.Namespace) -> int:
    return run_config(config_from_args(args))


def run_config(cfg: EstimatorChild) -> int:
    from ddouble.perception.checkpoint import ModelLoadError, load_model
    from ddouble.perception.online import default_model_path, run_estimator
    from ddouble.sync.client import parse_address

    try:
        host, port = parse_address(cfg.connect)
        model = Path(cfg.model) if cfg.model else default_model_path()
        load_model(model)  # fail here, clearly, rather than inside the loop
    except (ValueError, ModelLoadError, FileNotFoundError) as exc:
        raise CliError(exc) from None
    ready = Path(cfg.ready_file) if cfg.ready_file else None

    def connected() -> None:
        if ready is not None:
            ready.write_text("ok")

    try:
        stats = run_estimator(host, port, model, cfg.token, cfg.pair_every, on_connected=connected)
    except ConnectionError as exc:
        raise CliError(exc) from None
    print(json.dumps(stats.summary()), flush=True)
    if stats.link_lost:
        print(f"ddouble estimator: error: {stats.link_lost}", file=sys.stderr)
        return 1
    return 0
