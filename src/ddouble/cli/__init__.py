"""The ``ddouble`` command: argument parsing only, one module per command.

Each command module has ``NAME``, ``add_parser(subparsers)`` and ``run(args) -> int``; the
work lives in the packages (mostly the drivers in :mod:`ddouble.runs`).  A command that
cannot go on raises :class:`CliError`: :func:`main` prints it as one line,
``ddouble COMMAND: error: MESSAGE``, and exits 2.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys

from ddouble import __version__
from ddouble.cli import (
    a1_emulator,
    assess_anchor,
    assess_sync,
    bench,
    benchmark,
    child,
    collect,
    demo,
    double,
    ensemble,
    estimator,
    evaluate,
    experiments,
    export,
    real_side,
    ros2_bridge,
    run,
    scenarios,
    sync_server,
    teleop,
    train,
    walk,
)
from ddouble.cli._common import CliError

__all__ = ["COMMANDS", "CliError", "build_parser", "main"]

#: The commands, in the order ``ddouble --help`` lists them.
COMMANDS = (
    walk,
    scenarios,
    bench,
    sync_server,
    double,
    real_side,
    estimator,
    teleop,
    run,
    assess_sync,
    assess_anchor,
    collect,
    train,
    ensemble,
    evaluate,
    benchmark,
    a1_emulator,
    experiments,
    demo,
    export,
    ros2_bridge,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ddouble",
        description="A real-time digital double that lets a legged robot feel the ground.",
    )
    parser.add_argument("--version", action="version", version=f"ddouble {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub).set_defaults(func=command.run)
    child.add_parser(sub).set_defaults(func=child.run)  # internal: a session's children
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``ddouble`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except CliError as exc:
        print(f"{exc.prog or f'ddouble {args.command}'}: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"ddouble {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:
        return int(exc.code or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`ddouble … | head`): stop quietly, as Unix tools do.
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
