"""The ROS 2 bridge (ddouble.report.ros2): ROS 2 messages of a run over Cyclone DDS.

There is no ROS 2 install here: the tests subscribe with Cyclone DDS itself, with the same
IDL types, on the topic names and QoS that rmw_cyclonedds_cpp uses."""

from __future__ import annotations

import time

import pytest

from ddouble.cli import main
from ddouble.robot.robots.a1 import A1

pytest.importorskip("cyclonedds", reason="the ros2 extra (cyclonedds) is not installed")

from ddouble.report import ros2


def _row(step: int = 40, source: int = 0) -> dict:
    row = {"step": step, "time_s": step / 500.0, "cmd_source": source}
    for side, offset in (("real", 0.0), ("double", 0.01)):
        for i, col in enumerate(A1.joint_columns(f"{side}_q_{{joint}}_rad")):
            row[col] = 0.1 * i + offset
        for i, col in enumerate(A1.joint_columns(f"{side}_dq_{{joint}}_rad_s")):
            row[col] = -0.01 * i
        for i, col in enumerate(A1.joint_columns(f"{side}_tau_{{joint}}_nm")):
            row[col] = 1.0 + i
        row.update(
            {
                f"{side}_est_x_m": 1.0 + offset,
                f"{side}_est_y_m": -0.2,
                f"{side}_est_z_m": 0.28,
                f"{side}_est_vx_m_s": 0.5,
                f"{side}_roll_rad": 0.0,
                f"{side}_pitch_rad": 0.0,
                f"{side}_yaw_rad": 0.3,
            }
        )
    return row


def test_a_log_row_becomes_ros2_joint_states_odometry_tf_and_the_reflex_flag():
    msgs = ros2.row_messages(_row(step=1251, source=2))  # 2.502 s, the reflex driving
    js = msgs["/real/joint_states"]
    assert list(js.name) == list(A1.joint_names)  # the URDF's joint names
    assert js.position[3] == pytest.approx(0.3) and js.effort[0] == pytest.approx(1.0)
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (2, 502_000_000)
    assert msgs["/double/joint_states"].position[0] == pytest.approx(0.01)
    odom = msgs["/real/odom"]
    assert (odom.header.frame_id, odom.child_frame_id) == ("world", "real_trunk")
    assert odom.pose.pose.position.x == pytest.approx(1.0)
    assert odom.pose.pose.orientation.z == pytest.approx(0.149438, abs=1e-6)  # yaw 0.3 rad
    assert odom.twist.twist.linear.x == pytest.approx(0.5)
    frames = [tf.child_frame_id for tf in msgs["/tf"].transforms]
    assert frames == ["real_trunk", "double_trunk"]
    assert msgs["/reflex"].data is True
    assert ros2.row_messages(_row(source=0))["/reflex"].data is False


def test_collapsibility_is_a_labelled_float32_array_per_foot():
    msg = ros2.collapsibility_message([0.0, 0.25, 0.5, 1.0])
    assert msg.layout.dim[0].label == "foot" and msg.layout.dim[0].size == 4
    assert list(msg.data) == pytest.approx([0.0, 0.25, 0.5, 1.0])


def test_the_bridge_publishes_on_the_topics_rmw_cyclonedds_reads():
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    domain = 17
    types = ros2._types()
    bridge = ros2.Ros2Bridge(domain)
    participant = DomainParticipant(domain)
    readers = {
        topic: DataReader(
            participant,
            Topic(participant, ros2.dds_topic(topic), getattr(types, kind)),
            qos=ros2.ros_qos(),
        )
        for topic, kind in ros2.TOPICS.items()
    }
    assert ros2.dds_topic("/real/odom") == "rt/real/odom"
    assert types.JointState.__idl_typename__ == "sensor_msgs::msg::dds_::JointState_"

    class Estimate:
        step, c_hat = 40, [0.1, 0.2, 0.3, 0.4]

    got: dict[str, list] = {topic: [] for topic in readers}
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not all(got.values()):
        bridge.on_row(_row())
        bridge.on_estimate(Estimate())
        time.sleep(0.1)
        for topic, reader in readers.items():
            got[topic] += [s for s in reader.take(N=50) if isinstance(s, reader.topic.data_type)]
    bridge.close()
    assert all(got.values()), {t: len(v) for t, v in got.items()}
    assert got["/collapsibility"][0].data[3] == pytest.approx(0.4)
    assert got["/real/joint_states"][0].position[1] == pytest.approx(0.1)


def test_ros2_flags_are_refused_where_they_cannot_work(capsys):
    assert main(["run", "--scenario", "flat", "--lockstep", "--ros2"]) == 2
    assert "--ros2 publishes a networked run" in capsys.readouterr().err
    assert main(["ros2-bridge", "--connect", "127.0.0.1:1"]) == 2
    assert "cannot observe the synchronizer" in capsys.readouterr().err
