"""``ddouble benchmark perception``: the frozen held-out perception benchmark.

Collects the suite once (cached by trial hash, PyBullet and MuJoCo real sides), scores a
model on it, and writes ``summary.json`` (see ``docs/perception_benchmark.md``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ddouble.cli._common import CliError, emit, out_dir
from ddouble.io.progress import count_progress

NAME = "benchmark"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        NAME, help="the frozen held-out perception benchmark (PyBullet and MuJoCo real sides)"
    )
    p.add_argument("what", choices=["perception"], help="what to benchmark")
    p.add_argument(
        "--model",
        default="models/default.safetensors",
        metavar="PATH",
        help="checkpoint to score (default: the shipped model)",
    )
    p.add_argument(
        "--data",
        default="data/benchmark",
        metavar="DIR",
        help="cache of the collected suite (default data/benchmark; collected once)",
    )
    p.add_argument(
        "--out",
        default="runs/benchmark/perception",
        type=out_dir,
        metavar="DIR",
        help="summary.json folder",
    )
    p.add_argument(
        "--engines",
        default="pybullet,mujoco",
        metavar="LIST",
        help="real sides to score, comma-separated (default pybullet,mujoco)",
    )
    p.add_argument(
        "--workers", type=int, default=0, metavar="N", help="collection workers (0: all cores)"
    )
    p.add_argument(
        "--score-only",
        action="store_true",
        help="do not collect: score the cached suite (a missing trial is an error)",
    )
    p.add_argument("--json", action="store_true", help="print summary.json")
    return p


def run(args: argparse.Namespace) -> int:
    from ddouble.data.datasets import DatasetError
    from ddouble.runs.perception_benchmark import (
        BenchmarkConfig,
        print_benchmark,
        run_benchmark,
    )

    try:
        cfg = BenchmarkConfig(
            model=args.model,
            out=args.out,
            data=args.data,
            engines=tuple(e.strip() for e in args.engines.split(",") if e.strip()),
            workers=args.workers,
            collect=not args.score_only,
        )
        with count_progress("benchmark", args.json) as update:
            summary = run_benchmark(cfg, on_progress=update)
    except (DatasetError, ValueError, FileNotFoundError) as exc:
        raise CliError(exc) from None
    if args.json:
        emit(summary, None, True, "ddouble benchmark perception")
    else:
        print_benchmark(summary)
        print(f"wrote {Path(args.out) / 'summary.json'}")
    return 0
