"""``ddouble demo``: the main job on the demo scenario (a soft patch and a hidden pit)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ddouble import backends
from ddouble.cli._common import (
    CliError,
    add_gui_arg,
    add_live_arg,
    add_perception_loss_arg,
    add_real_loop_arg,
    add_ros2_arg,
    add_support_reflex_arg,
    add_video_arg,
    check_gui,
    out_dir,
    positive_float,
    stops_on_sigterm,
    write_video,
)

NAME = "demo"


def add_parser(sub) -> argparse.ArgumentParser:
    demo = sub.add_parser(
        NAME,
        help="the main job: a soft patch and a hidden pit, the online estimator and the reflex",
    )
    demo.add_argument("--out", type=out_dir, metavar="DIR", help="run folder (default runs/demo)")
    demo.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_video_arg(demo)
    add_gui_arg(demo, "the real robot and its double (one window each)")
    add_support_reflex_arg(demo)
    add_ros2_arg(demo)
    demo.add_argument("--real", default="sim", help="sim | mujoco (default sim)")
    demo.add_argument("--model", default=None, metavar="PATH", help="default: the shipped model")
    demo.add_argument("--no-reflex", action="store_true", help="estimate but never react")
    demo.add_argument("--seed", type=int, default=0, help="seed of the real robot's imperfections")
    demo.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="simulated seconds (default: the demo scenario's 8 s)",
    )
    add_perception_loss_arg(demo)
    add_real_loop_arg(demo)
    add_live_arg(demo)
    return demo


@stops_on_sigterm
def run(args: argparse.Namespace) -> int:
    from ddouble.cli._main_job import perceive_and_report
    from ddouble.io.config import did_you_mean
    from ddouble.runs.perceive import DEMO_SCENARIO, PerceiveConfig
    from ddouble.runs.session import SessionConfig

    # The demo is scored against the true ground: a simulated real side, checked before
    # any process starts.
    simulated = [n for n in backends.names() if backends.get(n).ground_truth]
    if args.real not in simulated:
        hint = did_you_mean(args.real, simulated)
        raise CliError(f"--real takes {' or '.join(simulated)}, got {args.real!r}{hint}")
    try:
        backends.get(args.real).check({}, lockstep=False)
    except ValueError as exc:
        raise CliError(exc) from None
    check_gui(args)
    cfg = PerceiveConfig(
        session=SessionConfig(
            scenario=DEMO_SCENARIO,
            real=args.real,
            model=args.model,
            reflex=not args.no_reflex,
            seed=args.seed,
            duration_s=args.duration,
            snapshots_s=(2.5, 3.5, 6.5),
            real_loop_period_ms=args.real_loop_ms,
            gui=args.gui,
            support_reflex=args.support_reflex,
        )
    )
    out = Path(args.out or "runs/demo")
    code = perceive_and_report(
        cfg, out, args.json, "ddouble demo", args.live, args.allow_perception_loss, args.ros2
    )
    if args.video:
        write_video(out, args.video, args.json, "ddouble demo")
    return code
