"""``ddouble ros2-bridge``: publish a running session on ROS 2 topics (an observer), and
with ``--cmd-vel`` drive it from ``/cmd_vel`` as the operator."""

from __future__ import annotations

import argparse
import sys
import time

from ddouble.cli._common import (
    CliError,
    add_token_arg,
    dds_domain,
    emit,
    positive_float,
    ros2_bridge,
    token_from_args,
)

NAME = "ros2-bridge"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        NAME,
        help="publish a running session's robots on ROS 2 topics (joint states, odometry, "
        "/tf, Ĉ, the reflex) over DDS, as a read-only observer of its synchronizer",
        description="Topics: /real/joint_states, /double/joint_states (sensor_msgs/JointState), "
        "/real/odom, /double/odom (nav_msgs/Odometry), /tf (tf2_msgs/TFMessage), "
        "/collapsibility (std_msgs/Float32MultiArray: FL FR RL RR), /reflex (std_msgs/Bool); "
        "stamped with the run's simulated time. ROS 2 nodes using rmw_cyclonedds_cpp on the "
        "same DDS domain see them. Needs the ros2 extra.",
    )
    p.add_argument("--connect", required=True, metavar="HOST:PORT", help="the synchronizer")
    p.add_argument(
        "--domain",
        type=dds_domain,
        default=0,
        metavar="ID",
        help="DDS domain (ROS 2's ROS_DOMAIN_ID, default 0)",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="stop after this many seconds (default: when the session ends)",
    )
    p.add_argument(
        "--cmd-vel",
        action="store_true",
        help="also drive the robot from geometry_msgs/Twist on /cmd_vel, as the operator "
        "(x forward, y left, angular z turn; clamped to 1.0 m/s, 0.5 m/s, 1.0 rad/s; a stop "
        "when /cmd_vel is quiet for --cmd-vel-timeout); needs the session token",
    )
    p.add_argument(
        "--cmd-vel-timeout",
        type=cmd_vel_timeout,
        default=0.5,
        metavar="S",
        help="a stop is sent when /cmd_vel has been quiet this long (default 0.5 s, at most 1.0 s)",
    )
    p.add_argument(
        "--network",
        action="store_true",
        help="publish and subscribe on every network interface (default: this machine only, "
        "Cyclone DDS on loopback; with --cmd-vel, any DDS participant that can reach the bridge "
        "may steer, so use it only on a network you trust)",
    )
    add_token_arg(p, "(with --cmd-vel, to join as the operator)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    return p


def cmd_vel_timeout(text: str) -> float:
    """argparse type of ``--cmd-vel-timeout``: (0, 1.0] s (a longer one would keep a robot
    whose ROS node died walking)."""
    from ddouble.runs.cmd_vel import MAX_CMD_VEL_TIMEOUT_S

    value = positive_float(text)
    if value > MAX_CMD_VEL_TIMEOUT_S:
        raise argparse.ArgumentTypeError(f"at most {MAX_CMD_VEL_TIMEOUT_S:g} s, got {text}")
    return value


def run(args: argparse.Namespace) -> int:
    from ddouble.runs.session import Recorder
    from ddouble.sync.client import parse_address

    try:
        host, port = parse_address(args.connect)
    except ValueError as exc:
        raise CliError(f"--connect: {exc}") from None
    token = token_from_args(args)  # (also checks $DDOUBLE_TOKEN_FILE, which the observer reads)
    with ros2_bridge(args.domain, args.network) as bridge:
        try:
            recorder = Recorder(host, port, listeners=[bridge])
        except (ConnectionError, OSError) as exc:
            raise CliError(f"cannot observe the synchronizer at {args.connect}: {exc}") from None
        recorder.start()
        start = time.monotonic()
        operator: dict = {}
        try:
            if args.cmd_vel:
                operator = _drive_from_cmd_vel(args, host, port, token, bridge, recorder)
                interrupted = operator.pop("interrupted")
            else:
                interrupted = _observe(args, recorder, start)
        finally:
            recorder.stop()
            recorder.join(5)
        published = dict(bridge.published)
    summary = {
        "domain_id": args.domain,
        "pairs_received": recorder.pairs,
        **{f"published{topic.replace('/', '_')}": n for topic, n in published.items()},
        **operator,
        "interrupted": interrupted,
        "wall_s": time.monotonic() - start,
    }
    emit(summary, None, args.json, "ddouble ros2-bridge")
    if interrupted:
        return 130
    if recorder.error:
        print(f"ddouble ros2-bridge: error: {recorder.error}", file=sys.stderr)
        return 1
    return 0


def _observe(args: argparse.Namespace, recorder, start: float) -> bool:
    """Publish until the session ends, ``--duration`` passes or Ctrl-C (True)."""
    try:
        while recorder.is_alive():
            recorder.join(0.2)
            if args.duration is not None and time.monotonic() - start >= args.duration:
                break
    except KeyboardInterrupt:
        return True
    return False


def _drive_from_cmd_vel(args: argparse.Namespace, host, port, token, bridge, recorder) -> dict:
    """Run the operator loop on ``/cmd_vel`` until the session ends, ``--duration`` passes
    or Ctrl-C; its figures (and ``interrupted``)."""
    import math

    from ddouble.report.ros2 import CmdVelReader
    from ddouble.runs.cmd_vel import CmdVelInput
    from ddouble.runs.teleop import run_teleop
    from ddouble.sync import protocol as P
    from ddouble.sync.client import ObserverLink

    reader = CmdVelReader(bridge.participant)
    source = CmdVelInput(reader, timeout_s=args.cmd_vel_timeout)
    try:
        link = ObserverLink(host, port, token, role=P.Role.OPERATOR)
    except (ConnectionError, OSError) as exc:
        raise CliError(f"cannot join the synchronizer as the operator: {exc}") from None
    max_s = args.duration if args.duration is not None else math.inf
    try:
        figures = run_teleop(link, source, max_s=max_s)
    except ConnectionError as exc:
        recorder.join(1.0)
        if not recorder.said_bye:  # not the session's end: the synchronizer went away
            raise CliError(
                f"synchronizer link lost ({exc}); the robot stops within 0.5 s"
            ) from None
        figures = {"commands_sent": None, "quit_by_key": False}  # the session ended
    return {
        "cmd_vel_received": reader.received,
        "cmd_vel_rejected": reader.rejected,
        "cmd_vel_stale_stops": source.stale_stops,
        "operator_commands_sent": figures["commands_sent"],
        "interrupted": bool(figures["quit_by_key"]),
    }
