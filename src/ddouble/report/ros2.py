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

Odometry follows ROS's convention (REP 105): the pose in ``world``, the twist in the child
frame (the trunk), so the logged world-frame velocity is rotated into the trunk's axes; the
angular velocity is not logged and is sent as zero.

Timestamps are the run's simulated time (``time_s``), as ``use_sim_time`` nodes expect. The
bridge is a :class:`ddouble.runs.session.Recorder` listener: ``run --ros2`` and ``demo
--ros2`` attach it.  ``ddouble ros2-bridge --cmd-vel`` also reads ``geometry_msgs/Twist`` on
``/cmd_vel`` (:class:`CmdVelReader`) and drives the robot with it as the operator.

:func:`export_ros2_mcap` writes the same topics from a recorded log into an MCAP file with
ROS 2 schemas (``ddouble export --ros2-mcap``), which ``ros2 bag play`` and Foxglove read.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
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
#: The operator's velocity command (``geometry_msgs/msg/Twist``), read by :class:`CmdVelReader`.
CMD_VEL_TOPIC = "/cmd_vel"


def ros_type_name(kind: str) -> str:
    """The ROS 2 name (``pkg/msg/Type``) of a message type of :func:`_types` by its class
    name (``JointState`` → ``sensor_msgs/msg/JointState``), from its DDS type name."""
    pkg, _msg, _dds, name = getattr(_types(), kind).__idl_typename__.split("::")
    return f"{pkg}/msg/{name.removesuffix('_')}"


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


def _quat_xyzw(rpy: list[float]) -> tuple[float, float, float, float]:
    from ddouble.report.robot_scene import quat_from_rpy

    return quat_from_rpy(*rpy)


def world_to_body(rpy: list[float], v_world: list[float]) -> list[float]:
    """``Rᵀ v``: a world-frame vector (3,) in the axes of a body at roll, pitch, yaw (rad;
    R = Rz Ry Rx, URDF's convention)."""
    return _into_body(_quat_xyzw(rpy), v_world)


def _into_body(quat_xyzw, v_world: list[float]) -> list[float]:
    """:func:`world_to_body` of a body at the orientation ``quat_xyzw``."""
    import numpy as np

    from ddouble.robot.types import quat_to_matrix

    return (quat_to_matrix(np.asarray(quat_xyzw)).T @ np.asarray(v_world, float)).tolist()


#: Twist covariance: the angular velocity is not logged, so it is sent as zero with a
#: variance of 1e6 (rad/s)², which tells a fuser (robot_localization) to ignore it.
_TWIST_COVARIANCE = [0.0] * 21 + [1e6, 0, 0, 0, 0, 0, 0, 1e6, 0, 0, 0, 0, 0, 0, 1e6]

#: Cyclone DDS on the loopback interface only, discovering by unicast (no multicast):
#: what the bridge uses unless told ``network=True``.  A ROS 2 node on the same machine
#: finds it with the same configuration (``CYCLONEDDS_URI``; see the README).
LOOPBACK_CONFIG = (
    '<CycloneDDS><Domain id="any"><General><Interfaces>'
    '<NetworkInterface address="127.0.0.1"/></Interfaces>'
    "<AllowMulticast>false</AllowMulticast></General><Discovery>"
    "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>"
    '<Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>'
)
_DOMAINS: dict[int, Any] = {}


def participant(domain_id: int, network: bool = False) -> Any:
    """A DDS participant of ``domain_id``: on the loopback interface only (the default:
    services bind to localhost), or on every interface with ``network``.

    Raises:
        Ros2Unavailable: the ``ros2`` extra is missing.
        ValueError: this process already joined the domain the other way.
    """
    _types()
    from cyclonedds.domain import Domain, DomainParticipant

    mode = "network" if network else "loopback"
    known = _DOMAINS.get(domain_id)
    if known is None:
        _DOMAINS[domain_id] = (mode, None if network else Domain(domain_id, LOOPBACK_CONFIG))
    elif known[0] != mode:
        raise ValueError(f"DDS domain {domain_id} is already open here on the {known[0]}")
    return DomainParticipant(domain_id)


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
            # ROS 2: an empty array when a quantity is not known (a walk log has no q̇).
            velocity=[float(row[c]) for c in dq_cols] if dq_cols[0] in row else [],
            effort=[float(row[c]) for c in tau_cols] if tau_cols[0] in row else [],
        )
        if f"{side}_est_x_m" not in row:
            continue
        rpy = [float(row.get(f"{side}_{n}", 0.0)) for n in ("roll_rad", "pitch_rad", "yaw_rad")]
        quat = _quat_xyzw(rpy)
        rot = t.Quaternion(*quat)
        pos = [float(row[f"{side}_est_{a}_m"]) for a in "xyz"]
        vel = _into_body(quat, [float(row.get(f"{side}_est_v{a}_m_s", 0.0)) for a in "xyz"])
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
                covariance=_TWIST_COVARIANCE,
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
        network: reach every network interface (default: this machine only, see
            :func:`participant`).

    Raises:
        Ros2Unavailable: the ``ros2`` extra is missing.
    """

    def __init__(self, domain_id: int = 0, robot: RobotSpec = A1, network: bool = False) -> None:
        t = _types()
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        self.robot = robot
        self.participant = participant(domain_id, network)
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


class CmdVelReader:
    """Reads ``geometry_msgs/Twist`` on ``/cmd_vel`` (ROS's axes, REP 103: x forward, y
    left, angular z counter-clockwise: those of :class:`ddouble.robot.types.Command`).

    Args:
        participant: the DDS participant (the bridge's).

    Attributes:
        received: messages taken.
        rejected: messages refused (a non-finite field); a refused message counts as a stop.
    """

    def __init__(self, participant: Any) -> None:
        t = _types()
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        topic = Topic(participant, dds_topic(CMD_VEL_TOPIC), t.Twist)
        self.reader = DataReader(participant, topic, qos=ros_qos())
        self.received = 0
        self.rejected = 0

    def take(self) -> list[tuple[float, float, float]]:
        """The velocity commands since the last call, oldest first: (vx m/s, vy m/s,
        yaw rate rad/s) each; a message with a NaN or infinite field becomes (0, 0, 0)."""
        out = []
        for msg in self.reader.take(N=64):
            if not isinstance(msg, self.reader.topic.data_type):
                continue  # an instance-state sample (a writer went away), no data
            self.received += 1
            v = (float(msg.linear.x), float(msg.linear.y), float(msg.angular.z))
            if not all(math.isfinite(x) for x in v):
                self.rejected += 1
                v = (0.0, 0.0, 0.0)
            out.append(v)
        return out


def _walk_as_run_row(row: dict[str, Any]) -> dict[str, Any]:
    """A walk row (:func:`~ddouble.report.foxglove_io.walk_row`) with the estimate under a
    run log's names: ``real_est_{x,y,z}_m`` and a world-frame velocity from the heading-frame
    one (rotated by the yaw).  A walk log has no vertical velocity: it is taken as 0, which
    the trunk-frame twist then carries through the pitch and roll (small on a walk)."""
    if "real_est_pos_x_m" not in row:
        return row
    out = dict(row)
    for a in "xyz":
        out[f"real_est_{a}_m"] = row[f"real_est_pos_{a}_m"]
    yaw = float(row.get("real_yaw_rad", 0.0))
    vx, vy = float(row["real_est_vx_heading_m_s"]), float(row["real_est_vy_heading_m_s"])
    out["real_est_vx_m_s"] = math.cos(yaw) * vx - math.sin(yaw) * vy
    out["real_est_vy_m_s"] = math.sin(yaw) * vx + math.cos(yaw) * vy
    out["real_est_vz_m_s"] = 0.0
    return out


def export_ros2_mcap(run: str | Path, out: str | Path | None = None) -> tuple[Path, dict[str, int]]:
    """Write a recorded run (or a ``ddouble walk`` log) as a ROS 2 MCAP file: the bridge's
    topics, with ROS 2 message definitions as schemas and CDR data, stamped and logged at
    the run's simulated time.  ``/collapsibility`` holds each new estimate.

    Args:
        run: a run folder (``log.parquet``, or a killed run's partial log), a walk's
            ``--out`` folder, or the log file itself.
        out: the MCAP file (default: ``run_ros2.mcap`` next to the log); overwritten.

    Returns:
        The file's path and the number of messages per topic.

    Raises:
        FileNotFoundError: no log.
        ValueError: the log is unreadable or is not a ddouble log, or ``out`` cannot be
            written.
        Ros2Unavailable: the ``ros2`` extra is missing.
    """
    from ddouble.io.files import written_whole
    from ddouble.io.table_log import read_log
    from ddouble.report import foxglove_io as fio

    path = fio.log_path(Path(run))
    table = read_log(path)
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    walk = fio.is_walk_log(table.column_names, meta)
    if not walk and "real_q_FL_hip_rad" not in table.column_names:
        raise ValueError(f"{path} is neither a ddouble run log nor a walk log")
    _types()
    try:
        from mcap_ros2.writer import Writer
    except ImportError as exc:
        raise Ros2Unavailable(f"ROS 2 MCAP files need mcap-ros2-support: {INSTALL_HINT}") from exc
    out_path = Path(out) if out is not None else path.with_name("run_ros2.mcap")
    counts = dict.fromkeys(TOPICS, 0)
    try:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        with written_whole(out_path) as tmp, open(tmp, "wb") as f:
            _write_ros2_mcap(Writer(f), table, walk, path, counts)
    except OSError as exc:
        raise ValueError(f"cannot write {out_path}: {exc.strerror or exc}") from None
    return out_path, counts


def _write_ros2_mcap(writer, table, walk: bool, path: Path, counts: dict[str, int]) -> None:
    """Every row of ``table`` (a run or walk log read from ``path``) into ``writer``."""
    from ddouble.report import foxglove_io as fio
    from ddouble.report.ros2_schemas import schema_text

    c_hat_cols = A1.leg_columns("c_hat_{leg}")
    schemas = {
        kind: writer.register_msgdef(ros_type_name(kind), schema_text(ros_type_name(kind)))
        for kind in sorted(set(TOPICS.values()))
    }
    last_c_hat: list[float] | None = None
    for i, row in enumerate(table.to_pylist()):
        if walk:
            row = _walk_as_run_row(fio.walk_row(row))
        t_ns = fio.row_log_time_ns(row, i, path)
        messages = row_messages(row)
        c_hat = [row.get(c) for c in c_hat_cols]
        if all(c is not None and math.isfinite(c) for c in c_hat) and c_hat != last_c_hat:
            messages["/collapsibility"] = collapsibility_message(c_hat)
            last_c_hat = c_hat
        for topic, msg in messages.items():
            writer.write_message(
                topic, schemas[TOPICS[topic]], msg, log_time=t_ns, publish_time=t_ns
            )
            counts[topic] += 1
    writer.finish()


__all__ = [
    "CMD_VEL_TOPIC",
    "TOPICS",
    "CmdVelReader",
    "Ros2Bridge",
    "Ros2Unavailable",
    "collapsibility_message",
    "dds_topic",
    "export_ros2_mcap",
    "participant",
    "ros_type_name",
    "row_messages",
    "world_to_body",
]
