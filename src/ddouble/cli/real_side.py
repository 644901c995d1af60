"""``ddouble real-side``: the real side (simulated, MuJoCo, an A1 or a replay)."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from ddouble import backends
from ddouble.cli._common import (
    PERCEPTION_LOST_EXIT,
    CliError,
    add_camera_args,
    add_gui_arg,
    add_real_args,
    add_reflex_gain_arg,
    add_scenario_args,
    add_support_reflex_arg,
    add_token_arg,
    check_backend_flags,
    check_gui,
    load_scenario_or_error,
    parse_times,
    positive_float,
    token_from_args,
)

if TYPE_CHECKING:
    from ddouble.runs.children import RealSideChild

NAME = "real-side"


def add_parser(sub) -> argparse.ArgumentParser:
    real = sub.add_parser(NAME, help="the real side (simulated, MuJoCo or a replay)")
    real.add_argument("--connect", required=True, metavar="HOST:PORT")
    add_token_arg(real, "(to join as the real side)")
    add_real_args(real)
    real.add_argument("--duration", type=positive_float, default=None, metavar="S")
    real.add_argument("--seed", type=int, default=0)
    real.add_argument(
        "--no-imperfections",
        action="store_true",
        help="an ideal simulated real robot (no noise, delay, mismatch)",
    )
    real.add_argument(
        "--loop-period-ms",
        type=positive_float,
        default=None,
        help="wall-clock control period (default: 1000 / control rate)",
    )
    real.add_argument(
        "--no-reflex",
        action="store_true",
        help="record the estimator's ESTIMATEs but never act on them",
    )
    real.add_argument(
        "--perception-timeout-ms",
        type=positive_float,
        default=100.0,
        metavar="MS",
        help="stop and stand when the newest estimate is older than this (default 100 ms; "
        "the watchdog runs from the first ESTIMATE, or from the start with --expect-estimates)",
    )
    real.add_argument(
        "--expect-estimates",
        action="store_true",
        help="an estimator is part of the run: no estimate by the grace period is a loss too",
    )
    real.add_argument(
        "--allow-perception-loss",
        action="store_true",
        help="exit 0 even when the perception was lost (default: exit 3)",
    )
    add_camera_args(real)
    add_scenario_args(real)
    add_gui_arg(real, "the real robot (simulated backends)")
    add_support_reflex_arg(real)
    add_reflex_gain_arg(real)
    real.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="P",
        help="run the control loop in SCHED_FIFO at priority P (1-99; Linux, root, "
        "CAP_SYS_NICE or RLIMIT_RTPRIO): on a core shared with other work the loop misses "
        "ticks without it (benchmarks/README.md)",
    )
    return real


def config_from_args(args: argparse.Namespace) -> RealSideChild:
    """The flags as the config a session hands over in a file (the pictures' times are
    checked where they always were: after the backend and the scenario)."""
    from ddouble.io.config import ConfigError
    from ddouble.io.realtime import valid_priority
    from ddouble.sync.client import parse_address

    try:
        parse_address(args.connect)  # a bad address first, as it always was
        backend, _ = backends.parse_real(args.real)
        options = backend.options_from_args(args)
    except ValueError as exc:
        raise CliError(exc) from None
    check_backend_flags(args, args.real)
    check_gui(args)
    if args.rt_priority is not None:
        if backend.recorded:
            raise CliError("--rt-priority is for a live real side, not --real replay")
        if not valid_priority(args.rt_priority):
            raise CliError(f"--rt-priority takes a priority from 1 to 99, got {args.rt_priority}")
    try:
        return _child(args, options)
    except ConfigError as exc:
        raise CliError(exc) from None


def _child(args: argparse.Namespace, options: dict) -> RealSideChild:
    from ddouble.runs.children import RealSideChild

    return RealSideChild(
        connect=args.connect,
        token=token_from_args(args),
        real=args.real,
        real_options=options,
        scenario=args.scenario,
        overrides=tuple(args.set),
        duration_s=args.duration,
        seed=args.seed,
        imperfect=not args.no_imperfections,
        loop_period_ms=args.loop_period_ms,
        reflex=not args.no_reflex,
        snapshot_dir=args.snapshot_dir,
        expect_estimates=True if args.expect_estimates else None,
        perception_timeout_ms=args.perception_timeout_ms,
        allow_perception_loss=args.allow_perception_loss,
        gui=args.gui,
        support_reflex=args.support_reflex,
        reflex_gain=args.reflex_gain,
        realtime_priority=args.rt_priority,
    )


def run(args: argparse.Namespace) -> int:
    return run_config(config_from_args(args), snapshots=args.snapshots)


def run_config(cfg: RealSideChild, snapshots: str | None = None) -> int:
    """Run the real side of ``cfg`` (``snapshots``: the flag's text, parsed late)."""
    from ddouble.control.command_mux import MuxConfig
    from ddouble.double.runtime import RealSideConfig, run_real_side
    from ddouble.double.sides import SideSpec
    from ddouble.io.realtime import RealtimeUnavailable
    from ddouble.sim.snapshot import Camera
    from ddouble.sim.viewer import ViewerUnavailable
    from ddouble.sync.client import parse_address

    try:
        host, port = parse_address(cfg.connect)
        backend, argument = backends.parse_real(cfg.real)
        options = cfg.real_options
        backend.check(options, lockstep=False, argument=argument)
    except ValueError as exc:
        raise CliError(exc) from None
    if backend.recorded:
        from ddouble.double.replay import run_replay_side

        try:
            out = run_replay_side(argument, host, port, cfg.token)
        except (ValueError, FileNotFoundError, ConnectionError, TimeoutError) as exc:
            raise CliError(exc) from None
        print(json.dumps(out), flush=True)
        return 0
    scenario = load_scenario_or_error(cfg.scenario, cfg.overrides)
    if backend.verbose_log:
        import logging

        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    duration = cfg.duration_s if cfg.duration_s is not None else scenario.duration_s
    spec = SideSpec(
        scenario=scenario,
        backend=backend.name,
        imperfect=cfg.imperfect,
        seed=cfg.seed,
        options=options,
        gui=cfg.gui,
    )
    period = cfg.loop_period_ms / 1e3 if cfg.loop_period_ms else None
    try:
        times = tuple(parse_times(snapshots)) if snapshots else cfg.snapshots_s
        out = run_real_side(
            RealSideConfig(
                spec=spec,
                host=host,
                port=port,
                token=cfg.token,
                duration_s=duration,
                loop_period_s=period,
                reflex=cfg.reflex,
                mux=MuxConfig(
                    perception_timeout_s=cfg.perception_timeout_ms / 1e3,
                    **({} if cfg.reflex_gain is None else {"reflex_gain": cfg.reflex_gain}),
                ),
                expect_estimates=cfg.expect_estimates,
                camera=Camera(times, cfg.snapshot_dir or ".", "real"),
                support_reflex=cfg.support_reflex,
                realtime_priority=cfg.realtime_priority,
            )
        )
    except (
        ValueError,
        ImportError,
        ConnectionError,
        TimeoutError,
        ViewerUnavailable,
        RealtimeUnavailable,
    ) as exc:
        raise CliError(exc) from None
    print(json.dumps(out), flush=True)
    if out.get("robot_fault"):
        return 1  # the robot went to damping
    if out.get("perception_lost_s") is not None and not cfg.allow_perception_loss:
        return PERCEPTION_LOST_EXIT  # it stopped safely, blind: the run did not do its job
    return 0
