"""A ROS 2 bridge over DDS (Cyclone DDS, no ROS install): a run's robots on ROS 2 topics.

ROS 2 nodes on the same machine and DDS domain, using ``rmw_cyclonedds_cpp``, see these
topics as if a ROS 2 node published them:

==============================  ===============================  ===========================
topic                           type                             content
==============================  ===============================  ===========================
``/real/joint_states``          ``sensor_msgs/msg/JointState``   URDF joint names, q (rad),
``/double/joint_states``                                         q̇ (rad/s), τ (N·m)
``/real/odom``                  ``nav_msgs/msg/Odometry``        the robot's own estimate:
``/double/odom``                                                 ``world`` → ``{side}_trunk``
``/tf``                         ``tf2_msgs/msg/TFMessage``       ``world`` → ``real_trunk``,
                                                                 ``double_trunk``
``/collapsibility``             ``std_msgs/msg/Float32MultiArray``  Ĉ per foot (FL FR RL RR)
``/reflex``                     ``std_msgs/msg/Bool``            True while the reflex drives
==============================  ===============================  ===========================

The DDS side follows what ``rmw_cyclonedds_cpp`` expects:
- topic names carry the ``rt/`` prefix;
- type names have the form ``<pkg>::msg::dds_::<Type>_``;
- data use XCDR1 (classic CDR);
- QoS is reliable, volatile and keep-last 10 (ROS 2's defaults).

Timestamps are the run's simulated time (``time_s``), as ``use_sim_time`` nodes expect. The
bridge is a :class:`ddouble.runs.session.Recorder` listener: ``run --ros2`` and ``demo
--ros2`` attach it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ddouble.robot.robots.a1 import A1
from ddouble.robot.spec import RobotSpec

INSTALL_HINT = "pip install 'ddouble[ros2]'"


class Ros2Unavailable(ImportError):
    """The ``ros2`` extra (cyclonedds) is not installed."""


def _types() -> Any:
    """The ROS 2 message types (:mod:`ddouble.report.ros2_msgs`, loaded on first use)."""
    try:
        from ddouble.report import ros2_msgs
    except ImportError as exc:
        raise Ros2Unavailable(f"the ROS 2 bridge needs Cyclone DDS: {INSTALL_HINT}") from exc
    return ros2_msgs


#: ROS 2 topic → message type name (of :func:`_types`).
TOPICS: dict[str, str] = {
    "/real/joint_states": "JointState",
    "/double/joint_states": "JointState",
    "/real/odom": "Odometry",
    "/double/odom": "Odometry",
    "/tf": "TFMessage",
    "/collapsibility": "Float32MultiArray",
    "/reflex": "Bool",
}
WORLD_FRAME = "world"


def dds_topic(ros_topic: str) -> str:
    """The DDS topic name of a ROS 2 topic (``/real/odom`` → ``rt/real/odom``)."""
    return "rt" + ros_topic


def ros_qos() -> Any:
    """ROS 2's default QoS (reliable, volatile, keep last 10) on XCDR1 data."""
    from cyclonedds.qos import Policy, Qos
    from cyclonedds.util import duration

    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(10),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def _stamp(t: Any, time_s: float) -> Any:
    sec = math.floor(time_s)
    return t.Time(sec=int(sec), nanosec=round((time_s - sec) * 1e9) % 1_000_000_000)


def _quat(t: Any, roll: float, pitch: float, yaw: float) -> Any:
    from ddouble.report.robot_scene import quat_from_rpy

    x, y, z, w = quat_from_rpy(roll, pitch, yaw)
    return t.Quaternion(x=x, y=y, z=z, w=w)


def row_messages(row: Mapping[str, Any], robot: RobotSpec = A1) -> dict[str, Any]:
    """The ROS 2 messages of one log row (a :func:`~ddouble.double.record.pair_row` dict),
    by ROS 2 topic; a side whose columns the row lacks is left out."""
    t = _types()
    time_s = float(row["time_s"])
    stamp = _stamp(t, time_s)
    out: dict[str, Any] = {}
    transforms = []
    zeros36 = [0.0] * 36
    for side in ("real", "double"):
        q_cols = robot.joint_columns(f"{side}_q_{{joint}}_rad")
        if q_cols[0] not in row:
            continue
        dq_cols = robot.joint_columns(f"{side}_dq_{{joint}}_rad_s")
        tau_cols = robot.joint_columns(f"{side}_tau_{{joint}}_nm")
        out[f"/{side}/joint_states"] = t.JointState(
            header=t.Header(stamp=stamp, frame_id=""),
            name=list(robot.joint_names),
            position=[float(row[c]) for c in q_cols],
            velocity=[float(row.get(c, 0.0)) for c in dq_cols],
            effort=[float(row.get(c, 0.0)) for c in tau_cols] if tau_cols[0] in row else [],
        )
        if f"{side}_est_x_m" not in row:
            continue
        rot = _quat(
            t, *(float(row.get(f"{side}_{n}", 0.0)) for n in ("roll_rad", "pitch_rad", "yaw_rad"))
        )
        pos = [float(row[f"{side}_est_{a}_m"]) for a in "xyz"]
        vel = [float(row.get(f"{side}_est_v{a}_m_s", 0.0)) for a in "xyz"]
        child = f"{side}_{robot.base_link}"
        header = t.Header(stamp=stamp, frame_id=WORLD_FRAME)
        out[f"/{side}/odom"] = t.Odometry(
            header=header,
            child_frame_id=child,
            pose=t.PoseWithCovariance(
                pose=t.Pose(position=t.Point(*pos), orientation=rot), covariance=zeros36
            ),
            twist=t.TwistWithCovariance(
                twist=t.Twist(linear=t.Vector3(*vel), angular=t.Vector3(0.0, 0.0, 0.0)),
                covariance=zeros36,
            ),
        )
        transforms.append(
            t.TransformStamped(
                header=header,
                child_frame_id=child,
                transform=t.Transform(translation=t.Vector3(*pos), rotation=rot),
            )
        )
    if transforms:
        out["/tf"] = t.TFMessage(transforms=transforms)
    if "cmd_source" in row:
        from ddouble.sync import protocol as P

        out["/reflex"] = t.Bool(data=int(row["cmd_source"]) == int(P.CommandSource.REFLEX))
    return out


def collapsibility_message(c_hat: list[float]) -> Any:
    """``std_msgs/Float32MultiArray`` of Ĉ per foot, labelled ``foot`` (FL FR RL RR)."""
    t = _types()
    dim = t.MultiArrayDimension(label="foot", size=len(c_hat), stride=len(c_hat))
    return t.Float32MultiArray(
        layout=t.MultiArrayLayout(dim=[dim], data_offset=0), data=[float(c) for c in c_hat]
    )


class Ros2Bridge:
    """Publishes a run on ROS 2 topics (see the module docstring); a Recorder listener.

    Args:
        domain_id: the DDS domain (ROS 2's ``ROS_DOMAIN_ID``).
        robot: the robot (its URDF joint names).

    Raises:
        Ros2Unavailable: the ``ros2`` extra is missing.
    """

    def __init__(self, domain_id: int = 0, robot: RobotSpec = A1) -> None:
        t = _types()
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        self.robot = robot
        self.participant = DomainParticipant(domain_id)
        qos = ros_qos()
        self.writers = {
            topic: DataWriter(
                self.participant,
                Topic(self.participant, dds_topic(topic), getattr(t, kind)),
                qos=qos,
            )
            for topic, kind in TOPICS.items()
        }
        self.published = dict.fromkeys(TOPICS, 0)

    def _write(self, topic: str, msg: Any) -> None:
        self.writers[topic].write(msg)
        self.published[topic] += 1

    def on_row(self, row: Mapping[str, Any]) -> None:
        """Publish one logged pair (joint states, odometry, TF, the reflex state)."""
        for topic, msg in row_messages(row, self.robot).items():
            self._write(topic, msg)

    def on_estimate(self, estimate: Any) -> None:
        """Publish one estimate (``P.Estimate``) on ``/collapsibility``."""
        self._write("/collapsibility", collapsibility_message(list(estimate.c_hat)))

    def close(self) -> None:
        """Leave the DDS domain."""
        self.writers.clear()
        self.participant = None


__all__ = [
    "TOPICS",
    "Ros2Bridge",
    "Ros2Unavailable",
    "collapsibility_message",
    "dds_topic",
    "row_messages",
]
