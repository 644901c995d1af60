"""Foxglove output: MCAP export of a run log and the live WebSocket stream.

The round trips need the ``live`` extra (foxglove-sdk) and the ``dev`` test clients (mcap,
websockets); ``make test`` installs both.  All runs here are synthetic and in-process.
"""

from __future__ import annotations

import json
import math
import struct
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ddouble.cli import main
from ddouble.double.discrepancy import STATE_NAMES
from ddouble.double.record import pair_row
from ddouble.double.sides import DOUBLE_EXTRAS, REAL_EXTRAS
from ddouble.io.table_log import TableLog, read_log
from ddouble.report import foxglove_io as fx
from ddouble.robot import a1_constants as a1
from ddouble.sync import protocol as P

LEGS = a1.LEGS
N_ROWS = 6
EXTRA_REASON = "needs the 'live' extra: pip install 'ddouble[live]'"
CLIENT_REASON = "needs the dev extra's Foxglove test clients: pip install 'ddouble[dev]'"


def _need_live() -> None:
    pytest.importorskip("foxglove", reason=EXTRA_REASON)


def synthetic_row(i: int) -> dict:
    """The log row of pair ``i`` (step 10·i, t = 0.02·i s), as the recorder makes it."""
    step = 10 * i

    def state(side: float, names: tuple[str, ...]) -> P.State:
        vec = np.linspace(0.0, 1.0, P.STATE_DIM) * side + 0.01 * i
        extras = {n: 0.0 for n in names}
        extras.update({"true_x_m": 0.1 * i + side, "true_y_m": -0.05 * i, "true_z_m": 0.28})
        if "c_gt_FR" in extras:
            extras["c_gt_FR"] = 0.25 * i
            extras["k_gt_FR_n_m"] = 1000.0 * (i + 1)
        return P.State(
            step=step,
            time_s=step * 0.002,
            wall_time_s=100.0 + step * 0.002,
            loop_dt_s=0.002,
            compute_s=0.001,
            vector=vec,
            contact=np.array([True, i % 2 == 0, True, False]),
            extras=np.array([extras[n] for n in names]),
        )

    source = P.CommandSource.REFLEX if i >= 4 else P.CommandSource.SCRIPT
    cmd = P.CommandMsg(step, -0.3 if i >= 4 else 0.5, 0.0, 0.1, 0.28, source)
    return pair_row(
        state(1.0, REAL_EXTRAS), state(0.5, DOUBLE_EXTRAS), REAL_EXTRAS, DOUBLE_EXTRAS, cmd
    )


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    """A run folder with a synthetic log: estimator columns (no estimate for the first
    row) and two sync events."""
    log = TableLog()
    for i in range(N_ROWS):
        log.append(synthetic_row(i))
    for j, leg in enumerate(LEGS):
        log.add_column(f"c_hat_{leg}", [np.nan] + [0.1 * j + 0.01 * i for i in range(1, N_ROWS)])
    log.add_column("estimate_latency_ms", [np.nan] + [3.0] * (N_ROWS - 1))
    events = [(0, 1.0, "start"), (30, 2.0, "reflex fired")]
    log.write(tmp_path / "run" / "log.parquet", {"events": json.dumps(events)})
    return tmp_path / "run"


# -- pure parts (no extra needed) -----------------------------------------------------------
def test_quaternion_matches_scipy_zyx_euler() -> None:
    from scipy.spatial.transform import Rotation

    for rpy in [(0.0, 0.0, 0.0), (0.1, -0.2, 0.3), (-1.0, 0.4, 2.9), (0.0, 0.0, -math.pi / 2)]:
        q = np.array(fx.quaternion_from_rpy(*rpy))
        ref = Rotation.from_euler("ZYX", rpy[::-1]).as_quat()  # yaw, pitch, roll; (x,y,z,w)
        assert np.allclose(q, ref) or np.allclose(q, -ref), rpy
        assert np.linalg.norm(q) == pytest.approx(1.0)


def test_row_messages_carry_the_log_values_and_null_for_nan() -> None:
    row = synthetic_row(4)
    row["c_hat_FL"] = float("nan")
    msgs = fx.row_messages(row)
    assert set(msgs) == {"/real/state", "/double/state", "/discrepancy", "/command", "/sync"}
    assert msgs["/real/state"]["roll_rad"] == row["real_roll_rad"]
    assert msgs["/double/state"]["contact_FR"] is True
    assert msgs["/discrepancy"]["pitch_rad"] == pytest.approx(
        row["real_pitch_rad"] - row["double_pitch_rad"]
    )
    assert msgs["/command"]["source_name"] == "reflex" and msgs["/command"]["vx_m_s"] == -0.3
    c = fx.collapsibility_message(row)
    assert c["c_hat_FL"] is None and c["c_gt_FR"] == pytest.approx(1.0)
    json.dumps(c, allow_nan=False)  # valid JSON: no NaN


def test_missing_extra_gives_the_install_command(
    run_dir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "foxglove", None)  # `import foxglove` raises
    with pytest.raises(fx.FoxgloveUnavailable, match=r"ddouble\[live\]"):
        fx.require_foxglove()
    assert main(["export", "--mcap", str(run_dir)]) == 2
    assert "pip install 'ddouble[live]'" in capsys.readouterr().err
    assert main(["run", "--live", "0", "--duration", "1"]) == 2
    assert "ddouble[live]" in capsys.readouterr().err
    assert main(["demo", "--live", "--json"]) == 2
    assert "ddouble[live]" in capsys.readouterr().err


def test_export_of_a_missing_or_corrupt_log_fails_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["export", "--mcap", str(tmp_path / "nowhere")]) == 2
    assert "nowhere" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "log.parquet").write_bytes(b"not parquet at all")
    assert main(["export", "--mcap", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad / "log.parquet") in err and "error" in err
    other = tmp_path / "other"
    t = TableLog()
    t.append({"step": 0, "time_s": 0.0})
    t.write(other / "log.parquet")
    assert main(["export", "--mcap", str(other)]) == 2
    assert "neither a ddouble run log nor a walk log" in capsys.readouterr().err


def test_live_flag_is_refused_with_lockstep(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--lockstep", "--live"]) == 2
    assert "--live" in capsys.readouterr().err


# -- MCAP round trip ------------------------------------------------------------------------
def _pb(data: bytes) -> dict[int, list]:
    """Fields of a protobuf message (wire format only: varints, doubles, bytes)."""
    out: dict[int, list] = {}
    i = 0

    def varint() -> int:
        nonlocal i
        shift = value = 0
        while True:
            b = data[i]
            i += 1
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return value

    while i < len(data):
        key = varint()
        field, wire = key >> 3, key & 7
        if wire == 0:
            value = varint()
        elif wire == 1:
            value, i = struct.unpack_from("<d", data, i)[0], i + 8
        elif wire == 2:
            n = varint()
            value, i = data[i : i + n], i + n
        elif wire == 5:
            value, i = struct.unpack_from("<f", data, i)[0], i + 4
        else:
            raise ValueError(f"wire type {wire}")
        out.setdefault(field, []).append(value)
    return out


def _vec(data: bytes, n: int) -> list[float]:
    f = _pb(data)
    return [f.get(k, [0.0])[0] for k in range(1, n + 1)]


def test_mcap_round_trip(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _need_live()
    reader_mod = pytest.importorskip("mcap.reader", reason=CLIENT_REASON)
    out = run_dir / "exported.mcap"
    assert main(["export", "--mcap", str(run_dir), "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    with out.open("rb") as f:
        reader = reader_mod.make_reader(f)
        summary = reader.get_summary()
        msgs = [(s, c, m) for s, c, m in reader.iter_messages(log_time_order=True)]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    topics = {c.topic for c in summary.channels.values()}
    assert topics == set(fx.TOPICS)
    by_topic: dict[str, list] = {}
    for schema, channel, message in msgs:
        by_topic.setdefault(channel.topic, []).append((schema, message))
    for topic in fx.TOPICS:
        expected = {"/events": 2, "/robot": 1}.get(topic, N_ROWS)  # the scene: once a second
        assert len(by_topic[topic]) == expected, topic
    # log time = simulated time; JSON with a named JSON schema
    schema, _ = by_topic["/real/state"][0]
    assert (schema.name, schema.encoding) == ("ddouble.RobotState", "jsonschema")
    assert set(STATE_NAMES) <= set(json.loads(schema.data)["properties"])
    times = [m.log_time for _, m in by_topic["/real/state"]]
    assert times == [round(i * 0.02 * 1e9) for i in range(N_ROWS)]
    states = [json.loads(m.data) for _, m in by_topic["/real/state"]]
    expected_row = synthetic_row(3)
    assert states[3]["step"] == 30
    assert states[3]["q_FL_hip_rad"] == pytest.approx(expected_row["real_q_FL_hip_rad"])
    assert states[3]["contact_RR"] is False
    coll = [json.loads(m.data) for _, m in by_topic["/collapsibility"]]
    assert coll[0]["c_hat_FL"] is None and coll[0]["estimate_latency_ms"] is None
    assert coll[2]["c_hat_FR"] == pytest.approx(0.1 + 0.02)
    assert [c["c_gt_FR"] for c in coll] == pytest.approx([0.25 * i for i in range(N_ROWS)])
    assert coll[5]["k_gt_FR_n_m"] == pytest.approx(6000.0)
    cmds = [json.loads(m.data) for _, m in by_topic["/command"]]
    assert [c["source_name"] for c in cmds] == ["script"] * 4 + ["reflex"] * 2
    # well-known foxglove schemas for the 3D panel
    schema, message = by_topic["/real/pose"][2]
    assert (schema.name, schema.encoding) == ("foxglove.PoseInFrame", "protobuf")
    pose_in_frame = _pb(message.data)
    assert pose_in_frame[2] == [b"world"]
    pose = _pb(pose_in_frame[3][0])
    assert _vec(pose[1][0], 3) == pytest.approx([1.2, -0.1, 0.28])
    q = _vec(pose[2][0], 4)
    ref = fx.quaternion_from_rpy(*(synthetic_row(2)[f"real_{n}"] for n in STATE_NAMES[:3]))
    assert q == pytest.approx(list(ref))
    schema, message = by_topic["/tf"][0]
    assert schema.name == "foxglove.FrameTransforms"
    frames = {_pb(t)[3][0]: _pb(t) for t in _pb(message.data)[1]}
    assert {b"real_trunk", b"double_trunk", b"real_FR_lower", b"double_RL_toe"} <= set(frames)
    # A joint's frame turns about its axis by the row's angle (FR knee: about y).
    knee = frames[b"real_FR_lower"]
    assert knee[2] == [b"real_FR_upper"]  # parent frame
    angle = synthetic_row(0)["real_q_FR_lower_rad"]
    assert _vec(knee[5][0], 4) == pytest.approx(
        [0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)]
    )
    # The robot itself: one frame-locked entity per link with primitives, for both sides.
    schema, message = by_topic["/robot"][0]
    assert schema.name == "foxglove.SceneUpdate"
    entity_frames = {_pb(e)[2][0] for e in _pb(message.data)[2]}
    assert {b"real_trunk", b"double_trunk", b"real_FR_lower", b"double_FL_hip"} <= entity_frames
    events = [(m.log_time, _pb(m.data)) for _, m in by_topic["/events"]]
    assert events[1][0] == round(0.06 * 1e9)
    assert b"reflex fired" in events[1][1][3][0]  # foxglove.Log.message
    assert metadata["ddouble.run"]["log"] == str(run_dir / "log.parquet")


# -- live stream ----------------------------------------------------------------------------
class FoxgloveClient:
    """A minimal Foxglove WebSocket client (``foxglove.sdk.v1``, what the SDK serves)."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.channels: dict[str, dict] = {}
        self.topic_of: dict[int, str] = {}
        self.info: dict = {}

    def wait_advertised(self, topics: set[str]) -> None:
        while not topics <= set(self.channels):
            msg = json.loads(self.ws.recv(timeout=5))
            if msg["op"] == "serverInfo":
                self.info = msg
            elif msg["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for sub_id, topic in enumerate(topics, start=1):
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
            self.topic_of[sub_id] = topic
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def messages(self, n: int) -> list[tuple[str, int, bytes]]:
        """The next ``n`` data messages: (topic, log time ns, payload)."""
        out = []
        while len(out) < n:
            frame = self.ws.recv(timeout=5)
            if isinstance(frame, str):  # control message (e.g. a late advertise)
                continue
            assert frame[0] == 0x01, "MessageData opcode"
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            out.append((self.topic_of[sub_id], log_time, frame[13:]))
        return out


def _wait(cond, what: str) -> None:
    deadline = time.monotonic() + 10
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


@pytest.fixture
def live():
    _need_live()
    pytest.importorskip("websockets.sync.client", reason=CLIENT_REASON)
    from websockets.sync.client import connect

    stream = fx.LiveStream(port=0)
    try:
        with connect(stream.url, subprotocols=["foxglove.sdk.v1"], open_timeout=5) as ws:
            yield stream, FoxgloveClient(ws)
    finally:
        stream.close()


def _subscribed(stream: fx.LiveStream, topics: list[str]):
    def check() -> bool:
        chans = {
            **stream.channels.json,
            **{f"/{k}/pose": v for k, v in stream.channels.poses.items()},
        }
        return all(chans[t].has_sinks() for t in topics)

    return check


def test_live_stream_reaches_a_foxglove_client(live) -> None:
    stream, client = live
    assert stream.url.startswith("ws://127.0.0.1:")
    client.wait_advertised(set(fx.TOPICS) - {"/events"})
    assert client.info["name"] == "ddouble"
    assert client.channels["/real/pose"]["schemaName"] == "foxglove.PoseInFrame"
    topics = ["/real/state", "/collapsibility", "/command"]
    client.subscribe(topics)
    _wait(_subscribed(stream, topics), "the subscriptions")
    rows = [synthetic_row(i) for i in (1, 2, 4)]
    for row in rows:
        stream.on_row(row)
    stream.on_estimate(P.Estimate(step=20, c_hat=np.array([0.1, 0.7, 0.0, 0.05]), latency_s=0.004))
    got = client.messages(3 + 3 + 1)
    states = [(t, json.loads(p)) for topic, t, p in got if topic == "/real/state"]
    assert [s["step"] for _, s in states] == [10, 20, 40]
    assert [t for t, _ in states] == [round(s * 0.002 * 1e9) for s in (10, 20, 40)]
    assert states[1][1]["yaw_rad"] == pytest.approx(rows[1]["real_yaw_rad"])
    cmds = [json.loads(p) for topic, _, p in got if topic == "/command"]
    assert [c["source_name"] for c in cmds] == ["script", "script", "reflex"]
    (coll,) = [(t, json.loads(p)) for topic, t, p in got if topic == "/collapsibility"]
    assert coll[0] == round(0.04 * 1e9)  # the simulated time of the pair it was computed from
    assert coll[1]["step"] == 20 and coll[1]["c_hat_FR"] == pytest.approx(0.7)
    assert coll[1]["c_gt_FR"] == pytest.approx(0.5) and coll[1]["c_hat_max"] == pytest.approx(0.7)
    assert coll[1]["estimate_latency_ms"] == pytest.approx(4.0)


class _Broken:
    def on_row(self, row: dict) -> None:
        raise RuntimeError("listener bug")


@pytest.mark.filterwarnings("ignore:dropped recorder listener")
def test_recorder_streams_pairs_and_estimates_live(live) -> None:
    """Synchronizer → Recorder (listeners) → LiveStream → WebSocket client, in-process."""
    from ddouble.runs.session import Recorder
    from ddouble.sync.server import ServerConfig
    from sync_fakes import RawPeer, ServerThread, lockstep_steps, started_session

    stream, client = live
    client.wait_advertised({"/real/state", "/collapsibility"})
    topics = ["/real/state", "/collapsibility", "/real/pose"]
    client.subscribe(topics)
    _wait(_subscribed(stream, topics), "the subscriptions")
    srv = ServerThread(ServerConfig(pair_every=10))
    rec = None
    estimator = None
    try:
        rec = Recorder("127.0.0.1", srv.port, pair_every=10, listeners=[_Broken(), stream])
        rec.start()
        estimator = RawPeer(srv.port, P.Role.ESTIMATOR)
        _wait(lambda: len(srv.server.observers) == 2, "two observers")
        real, double = started_session(srv)
        lockstep_steps(real, double, range(31))  # pairs at steps 0, 10, 20, 30
        estimator.send(P.Estimate(20, np.array([0.0, 0.9, 0.0, 0.0]), 0.002))
        got = client.messages(4 + 1)  # no poses: the fake states carry no true position
        _wait(lambda: len(rec.log) == 4, "four rows")
    finally:
        if rec is not None:
            rec.stop()
            rec.join(2)
        if estimator is not None:
            estimator.close()
        srv.stop()
    steps = [json.loads(p)["step"] for topic, _, p in got if topic == "/real/state"]
    assert steps == [0, 10, 20, 30]
    (coll,) = [json.loads(p) for topic, _, p in got if topic == "/collapsibility"]
    assert coll["step"] == 20 and coll["c_hat_FR"] == pytest.approx(0.9)
    assert rec.listeners == [stream], "the raising listener is dropped, the stream kept"
    assert len(rec.log) == 4


def test_a_log_that_names_its_scenario_exports_its_terrain(run_dir: Path, tmp_path: Path) -> None:
    _need_live()
    reader_mod = pytest.importorskip("mcap.reader", reason=CLIENT_REASON)
    from ddouble.io.table_log import read_log
    from ddouble.report.terrain_scene import stiffness_rgba

    table = read_log(run_dir / "log.parquet")
    summary = {"scenario": "semi_fr", "overrides": ["terrain.tile.stiffness_n_m=300"]}
    table = table.replace_schema_metadata(
        {**(table.schema.metadata or {}), b"summary": json.dumps(summary).encode()}
    )
    import pyarrow.parquet as pq

    named = tmp_path / "named"
    named.mkdir()
    pq.write_table(table, named / "log.parquet")
    out = fx.export_mcap(named)
    with out.open("rb") as f:
        msgs = [(c.topic, m) for _, c, m in reader_mod.make_reader(f).iter_messages()]
    scenes = [m for topic, m in msgs if topic == fx.TERRAIN_TOPIC]
    assert len(scenes) == 1
    cubes = _pb(_pb(scenes[0].data)[2][0])[8]  # SceneEntity.cubes
    colors = [tuple(_vec(_pb(c)[3][0], 4)) for c in cubes]  # CubePrimitive.color (r, g, b, a)
    assert tuple(pytest.approx(v) for v in stiffness_rgba(300.0)) in colors  # the soft tile


def test_a_walk_log_exports_one_robot_its_joints_and_its_terrain(tmp_path: Path) -> None:
    _need_live()
    reader_mod = pytest.importorskip("mcap.reader", reason=CLIENT_REASON)
    walk_dir = tmp_path / "walk"
    assert main(["walk", "--scenario", "semi_fr", "--duration", "0.4", "--out", str(walk_dir)]) == 0
    assert main(["export", "--mcap", str(walk_dir)]) == 0
    with (walk_dir / "run.mcap").open("rb") as f:
        reader = reader_mod.make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        msgs = [(c.topic, m) for _, c, m in reader.iter_messages(log_time_order=True)]
    # One robot: no double, no discrepancy; its state, pose, frames, body and terrain.
    assert "/double/state" not in topics and "/discrepancy" not in topics
    assert {"/real/state", "/real/pose", "/tf", "/robot", fx.TERRAIN_TOPIC} <= topics
    states = [json.loads(m.data) for topic, m in msgs if topic == "/real/state"]
    rows = read_log(walk_dir / "log.parquet").to_pylist()
    assert len(states) == len(rows)
    assert states[-1]["q_FR_lower_rad"] == pytest.approx(rows[-1]["q_FR_lower_rad"])
    tf = [m for topic, m in msgs if topic == "/tf"]
    assert len(tf) == len(rows)
    assert b"real_FL_upper" in tf[0].data and b"double_" not in tf[0].data
