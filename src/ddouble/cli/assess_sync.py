"""``ddouble assess-sync``: sync quality with and without sync (the paper's Figs. 5-6)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ddouble.cli._common import add_real_loop_arg, emit, out_dir, positive_float

NAME = "assess-sync"


def add_parser(sub) -> argparse.ArgumentParser:
    assess = sub.add_parser(NAME, help="sync quality with and without sync (Figs. 5-6)")
    assess.add_argument("--duration", type=positive_float, default=6.0, metavar="S")
    add_real_loop_arg(assess, 2.5)
    assess.add_argument("--seed", type=int, default=0)
    assess.add_argument("--out", type=out_dir, metavar="DIR")
    assess.add_argument("--json", action="store_true")
    return assess


def run(args: argparse.Namespace) -> int:
    from ddouble.report.sync_plots import plot_assessment
    from ddouble.runs.assess import AssessConfig, run_assessment

    cfg = AssessConfig(
        duration_s=args.duration, real_loop_period_ms=args.real_loop_ms, seed=args.seed
    )
    summary, logs = run_assessment(cfg)
    out = Path(args.out) if args.out else None
    if out is not None:
        for mode, log in logs.items():
            log.write(out / f"log_{mode}.parquet")
        plot_assessment(logs, out, cfg.window_s)
    emit(summary, out, args.json, "ddouble assess-sync (flat, imperfect real robot)")
    return 0
