"""``ddouble evaluate``: the paper's Table 1 (and more) for trained models."""

from __future__ import annotations

import argparse
from pathlib import Path

from ddouble.cli._common import CliError, out_dir

NAME = "evaluate"


def add_parser(sub) -> argparse.ArgumentParser:
    evl = sub.add_parser(NAME, help="the paper's Table 1 (and more) for trained models")
    evl.add_argument(
        "--model", required=True, action="append", metavar="PATH", help="checkpoint (repeatable)"
    )
    evl.add_argument("--data", required=True, metavar="DIR", help="dataset folder")
    evl.add_argument("--out", required=True, type=out_dir, metavar="DIR", help="output folder")
    evl.add_argument(
        "--split",
        choices=["auto", "test", "all"],
        default="auto",
        help="trials to score: the models' test split of this dataset (auto/test) or all",
    )
    evl.add_argument(
        "--split-from",
        metavar="PATH",
        help="score the test trials of this checkpoint's split of the dataset (overrides --split)",
    )
    evl.add_argument(
        "--exclude-seen",
        action="store_true",
        help="score only trials no model saw in training or validation (default: refuse)",
    )
    evl.add_argument("--timing-repeats", type=int, default=2000, metavar="N")
    evl.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    evl.add_argument("--json", action="store_true", help="print summary.json")
    return evl


def run(args: argparse.Namespace) -> int:
    from ddouble.data.datasets import DatasetError
    from ddouble.io.config import ConfigError
    from ddouble.perception.checkpoint import ModelLoadError
    from ddouble.perception.evaluate import EvalConfig, EvaluationError, evaluate, print_report
    from ddouble.perception.windows import WindowError
    from ddouble.report.markdown import write_table1_markdown

    try:
        cfg = EvalConfig(
            models=args.model,
            data=args.data,
            out=args.out,
            split=args.split,
            timing_repeats=args.timing_repeats,
            figures=not args.no_figures,
            split_from=args.split_from,
            exclude_seen=args.exclude_seen,
        )
        summary = evaluate(cfg)
    except (ConfigError, DatasetError, ModelLoadError, EvaluationError, WindowError) as exc:
        raise CliError(exc) from None
    write_table1_markdown(summary, args.out)
    if args.json:
        print((Path(args.out) / "summary.json").read_text())
    else:
        print_report(summary)
        print(f"wrote {Path(args.out) / 'table.md'} and summary.json")
    return 0
