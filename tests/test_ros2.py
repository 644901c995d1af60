"""The ROS 2 bridge (ddouble.report.ros2): ROS 2 messages of a run over Cyclone DDS.

There is no ROS 2 install here: the tests subscribe with Cyclone DDS itself, with the same
IDL types, on the topic names and QoS that rmw_cyclonedds_cpp uses."""

from __future__ import annotations

import json
import math
import threading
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
    # REP 105: the twist in the child frame; (0.5, 0, 0) m/s in the world, yaw 0.3 rad.
    assert odom.twist.twist.linear.x == pytest.approx(0.5 * math.cos(0.3))
    assert odom.twist.twist.linear.y == pytest.approx(-0.5 * math.sin(0.3))
    frames = [tf.child_frame_id for tf in msgs["/tf"].transforms]
    assert frames == ["real_trunk", "double_trunk"]
    assert msgs["/reflex"].data is True
    assert ros2.row_messages(_row(source=0))["/reflex"].data is False


def test_collapsibility_is_a_labelled_float32_array_per_foot():
    msg = ros2.collapsibility_message([0.0, 0.25, 0.5, 1.0])
    assert msg.layout.dim[0].label == "foot" and msg.layout.dim[0].size == 4
    assert list(msg.data) == pytest.approx([0.0, 0.25, 0.5, 1.0])


def test_the_bridge_publishes_on_the_topics_rmw_cyclonedds_reads():
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    domain = 17
    types = ros2._types()
    bridge = ros2.Ros2Bridge(domain)
    participant = ros2.participant(domain)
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


def test_the_live_structs_and_the_ros2_definitions_serialize_to_the_same_bytes():
    """The wire format against the ROS 2 type definitions: each topic's Cyclone DDS struct
    and the same message encoded from its ``.msg`` definition (mcap-ros2-support's CDR
    encoder) give the same bytes."""
    serialize_dynamic = pytest.importorskip("mcap_ros2._dynamic").serialize_dynamic
    from ddouble.report.ros2_schemas import schema_text

    msgs = ros2.row_messages(_row(step=1251, source=2))
    msgs["/collapsibility"] = ros2.collapsibility_message([0.1, 0.2, 0.3, 0.4])
    t = ros2._types()
    msgs["/cmd_vel"] = t.Twist(linear=t.Vector3(0.4, -0.1, 0.0), angular=t.Vector3(0.0, 0.0, 0.3))
    kinds = {**ros2.TOPICS, "/cmd_vel": "Twist"}
    assert set(msgs) == set(kinds)
    for topic, msg in msgs.items():
        name = ros2.ros_type_name(kinds[topic])
        encode = serialize_dynamic(name, schema_text(name))[name]
        assert msg.serialize(use_version_2=False) == encode(msg), topic


def test_a_schema_lists_each_nested_type_once_after_its_own_fields():
    from ddouble.report.ros2_schemas import dependencies, schema_text

    deps = dependencies("nav_msgs/msg/Odometry")
    assert deps[:2] == ["std_msgs/msg/Header", "builtin_interfaces/msg/Time"]
    assert len(deps) == len(set(deps)) and "geometry_msgs/msg/Vector3" in deps
    text = schema_text("tf2_msgs/msg/TFMessage")
    assert text.startswith("geometry_msgs/TransformStamped[] transforms\n")
    assert text.count("MSG: geometry_msgs/Vector3") == 1


def _write_log(rows: list[dict], folder) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(rows), folder / "log.parquet")


def test_export_ros2_mcap_writes_a_run_and_a_walk_that_ros2_readers_decode(tmp_path):
    reader = pytest.importorskip("mcap_ros2.reader")
    rows = [_row(step=s, source=2 if s >= 60 else 0) for s in range(40, 80, 10)]
    for k, r in enumerate(rows):
        r.update({f"c_hat_{leg}": 0.1 * (k // 2) for leg in A1.legs})
    _write_log(rows, tmp_path / "run")
    assert main(["export", "--ros2-mcap", str(tmp_path / "run")]) == 0
    got: dict[str, list] = {}
    for m in reader.read_ros2_messages(str(tmp_path / "run" / "run_ros2.mcap")):
        got.setdefault(m.channel.topic, []).append(m)
    assert {t: len(v) for t, v in got.items()} == {
        **dict.fromkeys(ros2.TOPICS, 4),
        "/collapsibility": 2,  # a new message only when the estimate changes
    }
    js = got["/real/joint_states"][0]
    assert js.schema.name == "sensor_msgs/msg/JointState" and js.log_time_ns == 80_000_000
    assert list(js.ros_msg.position)[3] == pytest.approx(0.3)
    assert [m.ros_msg.data for m in got["/reflex"]] == [False, False, True, True]
    assert got["/collapsibility"][1].ros_msg.data[0] == pytest.approx(0.1)

    walk = tmp_path / "walk"
    assert (
        main(["walk", "--scenario", "flat", "--duration", "0.3", "--out", str(walk), "--json"]) == 0
    )
    assert main(["export", "--ros2-mcap", str(walk), "--out", str(tmp_path / "w.mcap")]) == 0
    topics = {m.channel.topic for m in reader.read_ros2_messages(str(tmp_path / "w.mcap"))}
    assert topics == {"/real/joint_states", "/real/odom", "/tf"}  # one robot, no reflex column


def test_export_ros2_mcap_of_a_missing_log_or_to_an_unwritable_place_is_one_line(tmp_path, capsys):
    assert main(["export", "--ros2-mcap", str(tmp_path / "nothing")]) == 2
    assert "not found" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    _write_log([_row()], tmp_path / "run")
    out = tmp_path / "file" / "x.mcap"
    assert main(["export", "--ros2-mcap", str(tmp_path / "run"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write" in err


class _FakeReader:
    def __init__(self, batches):
        self.batches, self.received, self.rejected = list(batches), 0, 0

    def take(self):
        return self.batches.pop(0) if self.batches else []


def test_cmd_vel_becomes_clamped_operator_targets_and_a_quiet_topic_a_stop():
    from ddouble.runs.cmd_vel import CmdVelInput
    from ddouble.runs.teleop import TeleopConfig, TeleopState, VelocityTarget

    # (A timeout long against a loaded machine's scheduling delays: the "nothing yet" read
    # below must come back before it.)
    source = CmdVelInput(_FakeReader([[(0.4, 2.0, -0.3)]]), timeout_s=0.5)
    state = TeleopState(TeleopConfig())
    first = source.read(0.01)
    assert first == [VelocityTarget(0.4, 2.0, -0.3)]
    state.apply(first[0])
    c = state.command
    assert (c.vx_m_s, c.vy_m_s, c.yaw_rate_rad_s) == (0.4, 0.5, -0.3)  # vy clamped to 0.5
    assert c.body_height_m == TeleopConfig().nominal_body_height_m
    assert source.read(0.01) == []  # quiet for less than the timeout: nothing yet
    deadline = time.monotonic() + 5.0
    got: list = []
    while not got and time.monotonic() < deadline:
        got = source.read(0.02)
    assert got == [VelocityTarget()] and source.stale_stops == 1
    assert source.read(0.08) == []  # one stop, not a stream of them
    with pytest.raises(ValueError, match="timeout"):
        CmdVelInput(_FakeReader([]), timeout_s=0.0)
    with pytest.raises(ValueError, match="timeout"):
        CmdVelInput(_FakeReader([]), timeout_s=2.0)  # would keep a dead node's robot walking
    state.apply(VelocityTarget(math.nan, 0.1, math.inf))
    assert (state.command.vx_m_s, state.command.yaw_rate_rad_s) == (0.0, 1.0)


def test_a_fast_changing_input_is_sent_at_most_every_ten_ms(capsys):
    from ddouble.runs.teleop import MIN_SEND_GAP_S, VelocityTarget, run_teleop

    class Changing:
        is_pad = False

        def __init__(self):
            self.k = 0

        def read(self, timeout_s):
            time.sleep(0.001)
            self.k += 1
            return [VelocityTarget(0.001 * (self.k % 500), 0.0, 0.0)]

        def close(self):
            pass

    class Link:
        def __init__(self):
            self.times = []

        def recv(self, timeout_s):
            return None

        def send_command(self, cmd):
            self.times.append(time.monotonic())

        def close(self):
            pass

    link = Link()
    run_teleop(link, Changing(), max_s=1.0)
    gaps = [b - a for a, b in zip(link.times[:-2], link.times[1:-1], strict=True)]
    assert len(link.times) > 30  # changes do go out sooner than the 20 Hz tick
    assert min(gaps) >= MIN_SEND_GAP_S - 1e-4 and len(link.times) <= 1.0 / MIN_SEND_GAP_S + 2
    with pytest.raises(SystemExit):  # argparse's own one-line error
        main(["ros2-bridge", "--connect", "127.0.0.1:1", "--cmd-vel-timeout", "5"])
    assert "at most 1 s" in capsys.readouterr().err


def test_the_bridge_stays_on_this_machine_unless_told_and_a_domain_keeps_its_mode():
    cfg = ros2.LOOPBACK_CONFIG
    assert '<NetworkInterface address="127.0.0.1"/>' in cfg and "<AllowMulticast>false" in cfg
    ros2.participant(27)
    with pytest.raises(ValueError, match="already open here on the loopback"):
        ros2.participant(27, network=True)


def test_ros2_bridge_drives_the_real_side_from_cmd_vel_as_the_authenticated_operator(capsys):
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from ddouble.sync import protocol as P
    from sync_fakes import ServerThread, started_session, wait_until

    domain = 19
    t = ros2._types()
    participant = ros2.participant(domain)
    writer = DataWriter(participant, Topic(participant, "rt/cmd_vel", t.Twist), qos=ros2.ros_qos())

    def twist(vx: float, vy: float, yaw: float):
        return t.Twist(linear=t.Vector3(vx, vy, 0.0), angular=t.Vector3(0.0, 0.0, yaw))

    srv = ServerThread()
    box: dict = {}
    got: list = []

    def collect_until(cond, publish=None, timeout_s: float = 8.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond() and time.monotonic() < deadline:
            if publish is not None:
                writer.write(publish)
            while (m := real.recv(0.02)) is not None:
                if isinstance(m, P.CommandMsg):
                    got.append(m)

    try:
        real, _double = started_session(srv)
        args = ["ros2-bridge", "--connect", f"127.0.0.1:{srv.port}", "--domain", str(domain)]
        args += ["--cmd-vel", "--cmd-vel-timeout", "0.3", "--duration", "8", "--json"]
        th = threading.Thread(target=lambda: box.setdefault("rc", main(args)), daemon=True)
        th.start()
        wait_until(lambda: len(srv.server.observers) == 2, timeout_s=10)
        # Publish until the command arrives (DDS discovery takes a moment), then a NaN one.
        collect_until(lambda: any(m.vx_m_s != 0.0 for m in got), publish=twist(0.4, 2.0, 0.3))
        collect_until(lambda: got[-1].vx_m_s == 0.0, publish=twist(math.nan, 0.0, 0.0))
        th.join(15)
        collect_until(lambda: False, timeout_s=0.2)
    finally:
        srv.stop()
    assert box.get("rc") == 0
    assert got and all(m.source == P.CommandSource.OPERATOR for m in got)
    driving = next(m for m in got if m.vx_m_s != 0.0)
    assert (driving.vx_m_s, driving.vy_m_s, driving.yaw_rate_rad_s) == (
        pytest.approx(0.4),
        pytest.approx(0.5),  # clamped to the operator's 0.5 m/s
        pytest.approx(0.3),
    )
    assert got[-1].vx_m_s == 0.0  # a stop comes last
    out = capsys.readouterr().out
    summary = json.loads(out[out.index("{") :])
    assert summary["cmd_vel_received"] >= 2 and summary["cmd_vel_rejected"] >= 1
    assert summary["operator_commands_sent"] >= 2


def test_the_teleop_probe_pairs_each_press_with_the_first_executed_command_of_its_speed():
    from ddouble.bench.interop_bench import _TeleopProbe

    probe = _TeleopProbe(presses=3)
    probe.keys.pressed = [(10.0, 0.1), (10.25, 0.0), (10.5, 0.1)]
    # The first press executed after 4 ms (then again: ignored), the second never (lost),
    # the third after 6 ms; a command of the wrong speed does not count.
    probe.executed = [(10.004, 0.1), (10.006, 0.1), (10.3, 0.1), (10.506, 0.1)]
    assert probe.latencies_s() == pytest.approx([0.004, 0.006])


@pytest.mark.slow
def test_the_bridge_bench_delivers_every_row_to_a_subscriber_in_another_process():
    from ddouble.bench.interop_bench import bench_ros2_bridge

    fig = bench_ros2_bridge(seconds=0.5, warmup_s=1.0, domain=43)
    assert fig["bridge_rows_sent"] == 250
    assert fig["bridge_joint_states_received"] + fig["bridge_joint_states_lost"] == 250
    assert fig["bridge_joint_states_received"] >= 200  # reliable QoS, keep-last 10
    assert fig["bridge_latency_median_ms"] > 0.0


def test_the_readme_gives_ros2_users_the_bridges_own_dds_configuration():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert f"CYCLONEDDS_URI='{ros2.LOOPBACK_CONFIG}'" in readme
