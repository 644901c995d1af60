"""``ddouble ros2-bridge``: publish a running session on ROS 2 topics (an observer)."""

from __future__ import annotations

import argparse
import time

from ddouble.cli._common import CliError, dds_domain, emit, positive_float, ros2_bridge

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
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    return p


def run(args: argparse.Namespace) -> int:
    from ddouble.runs.session import Recorder
    from ddouble.sync.client import parse_address

    try:
        host, port = parse_address(args.connect)
    except ValueError as exc:
        raise CliError(f"--connect: {exc}") from None
    with ros2_bridge(args.domain) as bridge:
        try:
            recorder = Recorder(host, port, listeners=[bridge])
        except (ConnectionError, OSError) as exc:
            raise CliError(f"cannot observe the synchronizer at {args.connect}: {exc}") from None
        recorder.start()
        start = time.monotonic()
        interrupted = False
        try:
            while recorder.is_alive():
                recorder.join(0.2)
                if args.duration is not None and time.monotonic() - start >= args.duration:
                    break
        except KeyboardInterrupt:
            interrupted = True
        recorder.stop()
        recorder.join(5)
        published = dict(bridge.published)
    summary = {
        "domain_id": args.domain,
        "pairs_received": recorder.pairs,
        **{f"published{topic.replace('/', '_')}": n for topic, n in published.items()},
        "interrupted": interrupted,
        "wall_s": time.monotonic() - start,
    }
    emit(summary, None, args.json, "ddouble ros2-bridge")
    return 130 if interrupted else 0
