"""``ddouble double``: the digital double (connects to a synchronizer)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from ddouble.cli._common import (
    CliError,
    add_anchor_arg,
    add_camera_args,
    add_grant_wait_arg,
    add_gui_arg,
    add_scenario_args,
    add_token_arg,
    check_gui,
    load_scenario_or_error,
    scenario_or_error,
    snapshot_times,
    token_from_args,
)

if TYPE_CHECKING:
    from ddouble.runs.children import DoubleChild

NAME = "double"


def add_parser(sub) -> argparse.ArgumentParser:
    dbl = sub.add_parser(NAME, help="the digital double (connects to a synchronizer)")
    dbl.add_argument("--connect", required=True, metavar="HOST:PORT")
    add_token_arg(dbl, "(to join as the double)")
    dbl.add_argument("--no-sync", action="store_true", help="run free, not paced by the real")
    add_grant_wait_arg(dbl, "poll")  # split deployment: the real robot runs elsewhere
    add_anchor_arg(dbl)
    add_camera_args(dbl)
    add_scenario_args(dbl)
    add_gui_arg(dbl, "the double")
    return dbl


def config_from_args(args: argparse.Namespace) -> DoubleChild:
    """The flags as the config a session hands over in a file."""
    from ddouble.runs.children import DoubleChild

    scenario_or_error(args)  # a bad scenario first, as it always was
    check_gui(args)
    try:
        return DoubleChild(
            connect=args.connect,
            token=token_from_args(args),
            scenario=args.scenario,
            overrides=tuple(args.set),
            sync=not args.no_sync,
            snapshots_s=snapshot_times(args),
            snapshot_dir=args.snapshot_dir,
            grant_wait=args.grant_wait,
            anchor_every_s=args.anchor_every,
            gui=args.gui,
        )
    except ValueError as exc:
        raise CliError(exc) from None


def run(args: argparse.Namespace) -> int:
    return run_config(config_from_args(args))


def run_config(cfg: DoubleChild) -> int:
    from ddouble.double.anchor import AnchorConfig
    from ddouble.double.runtime import DoubleSideConfig, run_double_side
    from ddouble.double.sides import SideSpec
    from ddouble.sim.snapshot import Camera
    from ddouble.sim.viewer import ViewerUnavailable
    from ddouble.sync.client import parse_address
    from ddouble.sync.grant_wait import grant_wait_named

    scenario = load_scenario_or_error(cfg.scenario, cfg.overrides)
    try:
        host, port = parse_address(cfg.connect)
        every = cfg.anchor_every_s
        out = run_double_side(
            DoubleSideConfig(
                spec=SideSpec(scenario=scenario, backend="double", imperfect=False, gui=cfg.gui),
                host=host,
                port=port,
                token=cfg.token,
                sync=cfg.sync,
                camera=Camera(cfg.snapshots_s, cfg.snapshot_dir or ".", "double"),
                grant_wait=grant_wait_named(cfg.grant_wait),
                anchor=None if every is None else AnchorConfig(every_s=every),
            )
        )
    except (ValueError, ConnectionError, TimeoutError, ViewerUnavailable) as exc:
        raise CliError(exc) from None
    print(json.dumps(out), flush=True)
    if out.get("link_lost"):
        print(f"ddouble double: error: {out['link_lost']}", file=sys.stderr)
        return 1
    return 0
