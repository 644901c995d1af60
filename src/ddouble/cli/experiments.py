"""``ddouble experiments``: the paper's experiment suite (section 3)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ddouble import backends
from ddouble.cli._common import CliError, add_real_loop_arg, add_reflex_gain_arg, out_dir

NAME = "experiments"


def add_parser(sub) -> argparse.ArgumentParser:
    exp = sub.add_parser(NAME, help="the paper's experiment suite (section 3)")
    exp.add_argument("--out", required=True, type=out_dir, metavar="DIR")
    exp.add_argument(
        "--only",
        nargs="+",
        metavar="NAME",
        help="experiments to run, or a group: paper (the default), withstand (hidden pits, "
        "collapsible tiles 150-600 N/m, a missing stepping stone; add --support-reflex for "
        "the full reflex's condition)",
    )
    exp.add_argument("--repeats", type=int, default=2, help="seeds per condition (default 2)")
    exp.add_argument("--real", default="sim", help="sim, mujoco or sim,mujoco (default sim)")
    exp.add_argument("--model", default=None, metavar="PATH", help="default: the shipped model")
    exp.add_argument(
        "--support-reflex",
        action="store_true",
        help="also run every experiment with the full reflex (the controller's experimental "
        "support-loss reflex under the velocity reflex): three conditions where the suite "
        "compares (full, velocity only, none); docs/withstand.md",
    )
    exp.add_argument("--json", action="store_true")
    add_real_loop_arg(exp)
    add_reflex_gain_arg(exp)
    return exp


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from ddouble.runs.experiments import SuiteConfig, run_suite, select, table_markdown

    try:
        select(args.only)
        reals = tuple(r.strip() for r in args.real.split(",") if r.strip())
        simulated = [n for n in backends.names() if backends.get(n).ground_truth]
        bad = [r for r in reals if r not in simulated]
        if bad or not reals:
            raise ValueError(
                f"--real takes {' and/or '.join(simulated)} (comma-separated), got {args.real!r}"
            )
        if args.repeats < 1:
            raise ValueError("--repeats must be ≥ 1")
        cfg = SuiteConfig(
            out=args.out,
            only=args.only,
            repeats=args.repeats,
            reals=reals,
            model=args.model,
            real_loop_ms=args.real_loop_ms,
            support_reflex=args.support_reflex,
            reflex_gain=args.reflex_gain,
        )
    except ValueError as exc:
        raise CliError(exc) from None
    _check_model(args.model)
    console = Console(stderr=True)

    def progress(label: str, i: int, n: int) -> None:
        if not args.json:
            console.print(f"[{i + 1}/{n}] {label}")

    summary = run_suite(cfg, progress)
    if args.json:
        from ddouble.io.summary import summary_text

        print(summary_text(summary))
    else:
        print(table_markdown(summary["table"]))
        print(f"wrote {Path(args.out) / 'report.html'}, results.md, summary.json")
    return 0


def _check_model(model: str | None) -> None:
    """Refuse, before the first of the suite's runs, a model that is missing or does not
    load (``None``: the shipped one); a :class:`CliError`."""
    from ddouble.perception.checkpoint import ModelLoadError, load_model
    from ddouble.perception.online import default_model_path

    path = model or default_model_path()
    try:
        load_model(path)
    except ModelLoadError as exc:
        hint = "" if model else " (run `make model` or pass --model PATH)"
        raise CliError(f"{exc}{hint}") from None
