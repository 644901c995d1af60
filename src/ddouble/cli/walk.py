"""``ddouble walk``: trot the A1 in PyBullet under the shared controller."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ddouble.cli._common import (
    CliError,
    add_gui_arg,
    add_support_reflex_arg,
    add_video_arg,
    check_gui,
    emit,
    finite_float,
    load_scenario_or_error,
    out_dir,
    positive_float,
    with_progress,
    write_video,
)

NAME = "walk"


def add_parser(sub) -> argparse.ArgumentParser:
    walk = sub.add_parser(NAME, help="trot the A1 in PyBullet under the shared controller")
    walk.add_argument(
        "--vx",
        type=finite_float,
        default=0.5,
        metavar="M_S",
        help="forward velocity (default 0.5)",
    )
    walk.add_argument(
        "--vy",
        type=finite_float,
        default=0.0,
        metavar="M_S",
        help="lateral velocity, left positive (default 0)",
    )
    walk.add_argument(
        "--yaw-rate",
        type=finite_float,
        default=0.0,
        metavar="RAD_S",
        help="turning rate, counter-clockwise positive (default 0)",
    )
    walk.add_argument(
        "--body-height",
        type=finite_float,
        default=0.28,
        metavar="M",
        help="trunk height above the ground (default 0.28)",
    )
    walk.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="simulated seconds (default 20, or the scenario's)",
    )
    walk.add_argument(
        "--scenario",
        metavar="NAME",
        help="run a scenario (`ddouble scenarios` lists them) instead of --vx/...",
    )
    walk.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. terrain.tile.stiffness_n_m=3000",
    )
    walk.add_argument(
        "--snapshots",
        metavar="T1,T2,...",
        help="save PNG pictures of the scene at these simulated times",
    )
    walk.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of the start-pose perturbation (default 0)",
    )
    walk.add_argument(
        "--out", type=out_dir, metavar="DIR", help="write log.parquet, plots and summary.json"
    )
    walk.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_support_reflex_arg(walk)
    add_video_arg(walk)
    add_gui_arg(walk, "the robot")
    return walk


def run(args: argparse.Namespace) -> int:
    from ddouble.cli._common import parse_times
    from ddouble.runs.walk import WalkConfig, config_dict, run_walk

    if args.set and not args.scenario:
        raise CliError("--set needs --scenario NAME")
    check_gui(args)
    scenario = load_scenario_or_error(args.scenario, args.set) if args.scenario else None
    try:
        snapshots = tuple(parse_times(args.snapshots)) if args.snapshots else ()
        config = WalkConfig(
            vx_m_s=args.vx,
            vy_m_s=args.vy,
            yaw_rate_rad_s=args.yaw_rate,
            body_height_m=args.body_height,
            duration_s=args.duration if args.duration is not None else 20.0,
            seed=args.seed,
            scenario=scenario,
            use_scenario_duration=args.duration is None,
            snapshots_s=snapshots,
            support_reflex=args.support_reflex,
            gui=args.gui,
        )
        config.validate()
    except ValueError as exc:
        raise CliError(exc) from None
    from ddouble.sim.viewer import ViewerUnavailable

    try:
        result = with_progress(lambda cb: run_walk(config, cb), config.duration_s, args.json)
    except ViewerUnavailable as exc:
        raise CliError(exc) from None
    out = Path(args.out) if args.out else None
    if out is not None:
        from ddouble.report.walk_plots import plot_walk
        from ddouble.sim.snapshot import save_png

        result.log.write(out / "log.parquet", {"config": json.dumps(config_dict(config))})
        plot_walk(result.log, out)
        for t, image in sorted(result.snapshots.items()):
            save_png(image, out / f"snapshot_{t:05.2f}s.png")
    emit(result.summary, out, args.json, "ddouble walk")
    if args.video:
        table = result.log.to_arrow()
        meta = {
            **(table.schema.metadata or {}),
            b"config": json.dumps(config_dict(config)).encode(),
        }
        write_video(table.replace_schema_metadata(meta), args.video, args.json, "ddouble walk")
    return 0 if not result.summary["fell"] else 1
