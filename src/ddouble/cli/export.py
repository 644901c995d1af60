"""``ddouble export``: write a recorded run for other tools (Foxglove MCAP)."""

from __future__ import annotations

import argparse

from ddouble.cli._common import CliError

NAME = "export"


def add_parser(sub) -> argparse.ArgumentParser:
    export = sub.add_parser(NAME, help="write a recorded run for other tools (Foxglove MCAP)")
    export.add_argument(
        "--mcap",
        required=True,
        metavar="RUN_DIR",
        help="run folder with log.parquet or a killed run's log.partial.arrows, a `ddouble "
        "walk --out` folder (one robot), or the log itself: write it as MCAP",
    )
    export.add_argument("--out", metavar="FILE", help="MCAP file (default RUN_DIR/run.mcap)")
    return export


def run(args: argparse.Namespace) -> int:
    from ddouble.report.foxglove_io import FoxgloveUnavailable, export_mcap

    try:
        path = export_mcap(args.mcap, args.out)
    except (FileNotFoundError, ValueError, FoxgloveUnavailable) as exc:
        raise CliError(exc) from None
    print(f"wrote {path}  (open it in Foxglove: Open local file)")
    return 0
