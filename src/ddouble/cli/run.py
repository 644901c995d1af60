"""``ddouble run``: real side + double + synchronizer on localhost (or in lockstep)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from ddouble import backends
from ddouble.cli._common import (
    CliError,
    add_anchor_arg,
    add_grant_wait_arg,
    add_gui_arg,
    add_live_arg,
    add_perception_loss_arg,
    add_real_args,
    add_real_loop_arg,
    add_reflex_gain_arg,
    add_ros2_arg,
    add_scenario_args,
    add_support_reflex_arg,
    add_video_arg,
    check_backend_flags,
    check_gui,
    emit,
    live_ready,
    live_stream,
    out_dir,
    perception_exit,
    positive_float,
    ros2_bridge,
    scenario_or_error,
    stops_on_sigterm,
    with_progress,
    write_video,
)

NAME = "run"


def add_parser(sub) -> argparse.ArgumentParser:
    run = sub.add_parser(NAME, help="real side + double + synchronizer on localhost")
    add_real_args(run)
    run.add_argument("--no-sync", action="store_true", help="do not pace the double")
    run.add_argument(
        "--lockstep",
        action="store_true",
        help="both robots in this process, stepped alternately (no sockets)",
    )
    run.add_argument("--duration", type=positive_float, default=None, metavar="S")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--no-imperfections", action="store_true")
    run.add_argument(
        "--out", type=out_dir, metavar="DIR", help="write log.parquet, plots, summary.json"
    )
    run.add_argument("--json", action="store_true")
    add_video_arg(run)
    add_gui_arg(run, "the real robot and its double (one window each)")
    add_support_reflex_arg(run)
    add_reflex_gain_arg(run)
    add_ros2_arg(run)
    run.add_argument(
        "--model",
        default=None,
        metavar="PATH|default",
        help="run the online estimator and the reflex with this model (default: shipped)",
    )
    run.add_argument("--no-reflex", action="store_true", help="with --model: never react")
    add_perception_loss_arg(run)
    add_grant_wait_arg(run, "block")  # all on this machine, with the real robot's loop
    add_anchor_arg(run)
    add_real_loop_arg(run)
    add_live_arg(run)
    add_scenario_args(run)
    return run


@stops_on_sigterm
def run(args: argparse.Namespace) -> int:
    from ddouble.runs.run import choose_mode
    from ddouble.runs.session import SessionConfig

    scenario_or_error(args)  # validate before starting processes
    if args.ros2 is not None and args.lockstep:
        raise CliError("--ros2 publishes a networked run: drop --lockstep")
    check_gui(args)
    if args.video and not args.out:
        raise CliError("--video needs --out DIR (the video is rendered from the run folder's log)")
    try:
        backend, _ = backends.parse_real(args.real)
        check_backend_flags(args, args.real)
        session = SessionConfig(
            scenario=args.scenario,
            overrides=tuple(args.set),
            real=args.real,
            sync=not args.no_sync,
            duration_s=args.duration,
            seed=args.seed,
            imperfect=not args.no_imperfections,
            real_loop_period_ms=args.real_loop_ms,
            real_options=backend.options_from_args(args),
            grant_wait=args.grant_wait,
            anchor_every_s=args.anchor_every,
            gui=args.gui,
            support_reflex=args.support_reflex,
            reflex_gain=args.reflex_gain,
        )
        mode = choose_mode(
            session,
            lockstep=args.lockstep,
            estimator=args.model is not None,
            live=args.live is not None,
        )
    except ValueError as exc:
        raise CliError(exc) from None
    out = Path(args.out) if args.out else None
    if out is not None and mode != "lockstep":  # a killed run keeps its rows there
        session = replace(session, partial_log_dir=str(out))
    title = f"ddouble run {args.scenario}"
    if mode == "perceive":
        from ddouble.cli._main_job import perceive_and_report
        from ddouble.runs.perceive import PerceiveConfig

        model = None if args.model == "default" else args.model
        cfg = PerceiveConfig(session=replace(session, model=model, reflex=not args.no_reflex))
        code = perceive_and_report(
            cfg, out, args.json, title, args.live, args.allow_perception_loss, args.ros2
        )
        if args.video:
            write_video(out, args.video, args.json, title)
        return code
    if mode == "lockstep":
        from ddouble.runs.run import lockstep_config, run_in_lockstep

        config = lockstep_config(session)
        result = with_progress(
            lambda cb: run_in_lockstep(session, config, cb),
            config.duration_s or config.scenario.duration_s,
            args.json,
        )
    else:
        from ddouble.report.foxglove_io import LiveError
        from ddouble.runs.run import run_networked
        from ddouble.runs.session import SessionError

        live_ready(args.live, "ddouble run")
        try:
            with (
                live_stream(args.live, False, args.scenario, args.set) as stream,
                ros2_bridge(args.ros2) as bridge,
            ):
                listeners = tuple(x for x in (stream, bridge) if x is not None)
                result = run_networked(session, listeners)
        except (LiveError, SessionError) as exc:
            raise CliError(exc) from None
    if out is not None:
        from ddouble.runs.run import write_run_folder

        write_run_folder(result, out)
    emit(result.summary, out, args.json, title)
    if args.video:
        write_video(out, args.video, args.json, title)
    if result.summary.get("interrupted"):
        return 130  # Ctrl-C: what was recorded is written, marked interrupted
    if result.summary.get("robot_fault"):
        return 1  # the real robot went to damping
    return perception_exit(result.summary, args.allow_perception_loss)
