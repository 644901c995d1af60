"""``ddouble export``: write a recorded run for other tools (Foxglove MCAP, ROS 2 MCAP,
video)."""

from __future__ import annotations

import argparse

from ddouble.cli._common import CliError, write_video

NAME = "export"


def add_parser(sub) -> argparse.ArgumentParser:
    export = sub.add_parser(
        NAME, help="write a recorded run for other tools (Foxglove MCAP) or as a video (GIF, MP4)"
    )
    what = export.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--mcap",
        metavar="RUN_DIR",
        help="run folder with log.parquet or a killed run's log.partial.arrows, a `ddouble "
        "walk --out` folder (one robot), or the log itself: write it as MCAP",
    )
    what.add_argument(
        "--ros2-mcap",
        metavar="RUN_DIR",
        help="the same, as a ROS 2 MCAP file (ROS 2 message schemas, CDR data): the topics of "
        "`ros2-bridge` (joint states, odometry, /tf, Ĉ, the reflex), for `ros2 bag play` or "
        "Foxglove; needs the ros2 extra",
    )
    what.add_argument(
        "--video",
        metavar="RUN_DIR",
        help="the same, rendered as a video (an animated GIF, or an H.264 MP4 with --out "
        "FILE.mp4 and the video extra): the real robot and its double side by side (a walk: "
        "its one robot), with the time, the command source and C per foot",
    )
    export.add_argument(
        "--out",
        metavar="FILE",
        help="output file (default RUN_DIR/run.mcap, RUN_DIR/run_ros2.mcap or RUN_DIR/run.gif)",
    )
    export.add_argument(
        "--fps", type=float, default=10.0, metavar="HZ", help="video frames per second (default 10)"
    )
    return export


def run(args: argparse.Namespace) -> int:
    if args.video is not None:
        return _video(args)
    if args.ros2_mcap is not None:
        return _ros2_mcap(args)
    from ddouble.report.foxglove_io import FoxgloveUnavailable, export_mcap

    try:
        path = export_mcap(args.mcap, args.out)
    except (FileNotFoundError, ValueError, FoxgloveUnavailable) as exc:
        raise CliError(exc) from None
    print(f"wrote {path}  (open it in Foxglove: Open local file)")
    return 0


def _video(args: argparse.Namespace) -> int:
    from ddouble.report.video import VideoConfig

    try:
        config = VideoConfig(fps=args.fps)
    except ValueError as exc:
        raise CliError(f"--fps: {exc}") from None
    write_video(args.video, args.out, False, "ddouble export", config)
    return 0


def _ros2_mcap(args: argparse.Namespace) -> int:
    from ddouble.report.ros2 import Ros2Unavailable, export_ros2_mcap

    try:
        path, counts = export_ros2_mcap(args.ros2_mcap, args.out)
    except (FileNotFoundError, ValueError, Ros2Unavailable) as exc:
        raise CliError(exc) from None
    topics = ", ".join(f"{t} {n}" for t, n in counts.items() if n)
    print(f"wrote {path}  ({topics}; `ros2 bag play {path}` or Foxglove: Open local file)")
    return 0
