"""``ddouble sync-server``: the time synchronizer."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from ddouble.cli._common import CliError, add_token_arg, token_from_args

if TYPE_CHECKING:
    from ddouble.runs.children import SyncServerChild

NAME = "sync-server"


def add_parser(sub) -> argparse.ArgumentParser:
    srv = sub.add_parser(NAME, help="the time synchronizer (localhost by default)")
    srv.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    srv.add_argument("--port", type=int, default=7700, help="TCP port (default 7700; 0: any)")
    add_token_arg(srv, "(required off loopback)")
    srv.add_argument(
        "--pair-every",
        type=int,
        default=10,
        metavar="K",
        help="publish every K-th paired step to observers (default 10: 50 Hz)",
    )
    srv.add_argument("--no-sync", action="store_true", help="let the double run free")
    srv.add_argument(
        "--event-loop",
        choices=("auto", "uvloop", "asyncio"),
        default="auto",
        help="auto (default): uvloop when installed, else asyncio's own",
    )
    srv.add_argument("--port-file", help=argparse.SUPPRESS)
    srv.add_argument(
        "--exit-when-done",
        action="store_true",
        help="exit when the session's real side and double have left",
    )
    return srv


def config_from_args(args: argparse.Namespace) -> SyncServerChild:
    """The flags as the config a session hands over in a file."""
    from ddouble.runs.children import SyncServerChild

    try:
        return SyncServerChild(
            host=args.host,
            port=args.port,
            token=token_from_args(args),
            pair_every=args.pair_every,
            sync=not args.no_sync,
            exit_when_done=args.exit_when_done,
            event_loop=args.event_loop,
            port_file=args.port_file,
        )
    except ValueError as exc:
        raise CliError(exc) from None


def run(args: argparse.Namespace) -> int:
    return run_config(config_from_args(args))


def run_config(child: SyncServerChild) -> int:
    from ddouble.sync.server import ServerConfig, run_server

    try:
        cfg = ServerConfig(
            host=child.host,
            port=child.port,
            token=child.token,
            pair_every=child.pair_every,
            sync=child.sync,
            exit_when_done=child.exit_when_done,
            event_loop=child.event_loop,
        )
    except ValueError as exc:
        raise CliError(exc) from None

    def ready(port: int, _server) -> None:
        print(f"synchronizer listening on {child.host}:{port}", flush=True)
        if child.port_file:
            Path(child.port_file).write_text(str(port))

    try:
        stats = run_server(cfg, ready)
    except OSError as exc:  # the port (usually: in use) or the host cannot be bound
        import errno

        if exc.errno == errno.EADDRINUSE:
            raise CliError(
                f"{child.host}:{child.port} is in use (another sync-server?): choose another "
                "--port, or --port 0 for any free one"
            ) from None
        raise CliError(
            f"cannot listen on {child.host}:{child.port}: {exc.strerror or exc}"
        ) from None
    print(json.dumps({k: v for k, v in vars(stats).items() if k != "lags"}), flush=True)
    return 0
