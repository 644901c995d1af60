"""Runs in Foxglove: MCAP export of a recorded run and a live WebSocket stream.

Both go through :class:`RunChannels`, one set of channels and schemas on a
``foxglove.Context``: a row of the run log (the column names of
:func:`ddouble.double.record.pair_row`, plus the estimator's ``c_hat_*`` columns) becomes
one message per channel, logged at the run's **simulated** time (``time_s``, in ns).

Channels (JSON-encoded with JSON schemas unless noted; angles in rad, rates in rad/s,
forces in N, stiffness in N/m, times in ms unless the name says otherwise):

* ``/real/state``, ``/double/state``: the 31 state values of :data:`STATE_NAMES`
  (roll/pitch/yaw, joint positions and velocities, foot forces) and the contact flags.
* ``/discrepancy``: X_real − X_double for the same names (yaw wrapped to [−π, π)).
* ``/collapsibility``: Ĉ (``c_hat_<LEG>``, null without an estimate) and the ground
  truth C_gt (``c_gt_<LEG>``) per foot, the stiffness baseline and the estimate latency.
* ``/command``: the executed command (m/s, rad/s, m) and its source (script, operator,
  reflex).
* ``/sync``: loop periods of both sides and the step lag of the double.
* ``/real/pose``, ``/double/pose``: ``foxglove.PoseInFrame`` (protobuf) of each trunk in
  the ``world`` frame (simulator ground-truth position, measured roll/pitch/yaw).
* ``/tf``: ``foxglove.FrameTransforms`` world → ``real_trunk`` and world →
  ``double_trunk``, so a 3D panel shows both trunks.
* ``/events`` (export only): the run's sync events as ``foxglove.Log``.

The Foxglove SDK is the optional extra ``live`` (``pip install 'ddouble[live]'``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ddouble.double.discrepancy import STATE_NAMES
from ddouble.report.robot_scene import (
    joint_angles_of_row,
    joint_transforms,
    quat_from_rpy,
    robot_description,
    scene_entities,
)
from ddouble.robot import a1_constants as a1
from ddouble.robot.robots.a1 import A1
from ddouble.robot.spec import RobotSpec
from ddouble.sync import protocol as P

#: Address the live server binds to (loopback only).
LIVE_HOST = "127.0.0.1"
#: Default live port: the Foxglove app's default connection string.
DEFAULT_LIVE_PORT = 8765
#: The frame the poses are expressed in (the simulator's world frame, z up, m).
WORLD_FRAME = "world"
#: Child frames of ``/tf``.
TRUNK_FRAMES = {"real": "real_trunk", "double": "double_trunk"}
#: The channel topics of a run (``/events`` only in exported files).
TOPICS: tuple[str, ...] = (
    "/real/state",
    "/double/state",
    "/discrepancy",
    "/collapsibility",
    "/command",
    "/sync",
    "/real/pose",
    "/double/pose",
    "/tf",
    "/robot",
    "/events",
)
#: The terrain's scene (only when the run's terrain is known: its scenario).
TERRAIN_TOPIC = "/terrain"
#: ``cmd_source`` codes and names (:class:`ddouble.sync.protocol.CommandSource`).
SOURCE_NAMES = {int(s): s.name.lower() for s in P.CommandSource}
INSTALL_HINT = "pip install 'ddouble[live]'"

#: Columns an exported log must have.
REQUIRED_COLUMNS: tuple[str, ...] = (
    "step",
    "time_s",
    *(f"{side}_{n}" for side in ("real", "double", "disc") for n in STATE_NAMES),
)


class FoxgloveUnavailable(ImportError):
    """The ``live`` extra (foxglove-sdk) is not installed."""


class LiveError(RuntimeError):
    """The live server could not start (e.g. the port is taken)."""


def require_foxglove(what: str = "this") -> Any:
    """Import and return the ``foxglove`` module, or raise :class:`FoxgloveUnavailable`
    with the install command."""
    try:
        import foxglove
        import foxglove.channels
        import foxglove.messages
    except ImportError as exc:
        raise FoxgloveUnavailable(
            f"{what} needs the Foxglove SDK (the 'live' extra): {INSTALL_HINT}"
        ) from exc
    return foxglove


# -- schemas -----------------------------------------------------------------------------
_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_INT = {"type": "integer"}


def _unit(name: str) -> str:
    for suffix, unit in (("_rad_s", "rad/s"), ("_rad", "rad"), ("_n", "N"), ("_m", "m")):
        if name.endswith(suffix):
            return unit
    return ""


def _object(title: str, properties: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return {
        "title": title,
        "type": "object",
        "properties": {"step": _INT, "time_s": _NUM, **properties},
    }


def _state_properties() -> dict[str, dict[str, Any]]:
    return {n: {**_NUM, "description": _unit(n)} for n in STATE_NAMES}


def json_schemas() -> dict[str, dict[str, Any]]:
    """JSON schemas of the JSON channels, by topic (``step`` is the 500 Hz control step,
    ``time_s`` the simulated time in s)."""
    state = _object(
        "ddouble.RobotState",
        {
            **_state_properties(),
            **{f"contact_{leg}": {"type": "boolean"} for leg in a1.LEGS},
            "trunk_height_m": {**_NUM_OR_NULL, "description": "above the nominal ground"},
        },
    )
    return {
        "/real/state": state,
        "/double/state": state,
        "/discrepancy": _object("ddouble.Discrepancy", _state_properties()),
        "/collapsibility": _object(
            "ddouble.Collapsibility",
            {
                **{f"c_hat_{leg}": _NUM_OR_NULL for leg in a1.LEGS},
                **{f"c_gt_{leg}": _NUM_OR_NULL for leg in a1.LEGS},
                **{f"k_hat_{leg}_n_m": _NUM_OR_NULL for leg in a1.LEGS},
                **{f"k_gt_{leg}_n_m": _NUM_OR_NULL for leg in a1.LEGS},
                "c_hat_max": _NUM_OR_NULL,
                "estimate_latency_ms": _NUM_OR_NULL,
            },
        ),
        "/command": _object(
            "ddouble.Command",
            {
                "vx_m_s": _NUM,
                "vy_m_s": _NUM,
                "yaw_rate_rad_s": _NUM,
                "body_height_m": _NUM,
                "source": {**_INT, "description": "0 script, 1 operator, 2 reflex"},
                "source_name": {"type": "string", "enum": list(SOURCE_NAMES.values())},
            },
        ),
        "/sync": _object(
            "ddouble.Sync",
            {
                "real_loop_dt_ms": _NUM_OR_NULL,
                "double_loop_dt_ms": _NUM_OR_NULL,
                "double_minus_real_wall_ms": _NUM_OR_NULL,
                "step_lag": {"type": ["integer", "null"]},
            },
        ),
    }


# -- messages ----------------------------------------------------------------------------
def _num(row: Mapping[str, Any], key: str) -> float | None:
    """``row[key]`` as a float; None when missing or not finite (JSON has no NaN)."""
    value = row.get(key)
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def log_time_ns(time_s: float) -> int:
    """Simulated time (s) as an MCAP / Foxglove log time (ns)."""
    return round(float(time_s) * 1e9)


def row_log_time_ns(row: dict[str, Any], i: int, path: Path) -> int:
    """:func:`log_time_ns` of row ``i`` of the log at ``path``; a time that has none (NaN,
    inf) raises ValueError naming the file, the row and its step."""
    try:
        return log_time_ns(row["time_s"])
    except (ValueError, OverflowError) as exc:
        raise ValueError(f"{path}: row {i} (step {row.get('step')}): {exc}") from None


#: (x, y, z, w) of R = Rz(yaw)·Ry(pitch)·Rx(roll): one definition, the robot scene's.
quaternion_from_rpy = quat_from_rpy


def row_messages(row: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The JSON messages of one log row, by topic (not ``/collapsibility``: see
    :func:`collapsibility_message`).  ``/sync`` only when the row has loop times."""
    head = {"step": int(row["step"]), "time_s": float(row["time_s"])}
    out: dict[str, dict[str, Any]] = {}
    for side in ("real", "double"):
        msg = {**head, **{n: _num(row, f"{side}_{n}") for n in STATE_NAMES}}
        for leg in a1.LEGS:
            if f"{side}_contact_{leg}" in row:
                msg[f"contact_{leg}"] = bool(row[f"{side}_contact_{leg}"])
        if side == "real" and "real_trunk_height_m" in row:
            msg["trunk_height_m"] = _num(row, "real_trunk_height_m")
        out[f"/{side}/state"] = msg
    out["/discrepancy"] = {**head, **{n: _num(row, f"disc_{n}") for n in STATE_NAMES}}
    source = int(row.get("cmd_source", 0))
    out["/command"] = {
        **head,
        "vx_m_s": float(row.get("cmd_vx_m_s", 0.0)),
        "vy_m_s": float(row.get("cmd_vy_m_s", 0.0)),
        "yaw_rate_rad_s": float(row.get("cmd_yaw_rate_rad_s", 0.0)),
        "body_height_m": float(row.get("cmd_body_height_m", 0.28)),
        "source": source,
        "source_name": SOURCE_NAMES.get(source, str(source)),
    }
    if "real_loop_dt_ms" in row:
        lag = int(row["step"]) - int(row["double_step"]) if "double_step" in row else None
        out["/sync"] = {
            **head,
            "real_loop_dt_ms": _num(row, "real_loop_dt_ms"),
            "double_loop_dt_ms": _num(row, "double_loop_dt_ms"),
            "double_minus_real_wall_ms": _num(row, "double_minus_real_wall_ms"),
            "step_lag": lag,
        }
    return out


def collapsibility_message(row: Mapping[str, Any]) -> dict[str, Any]:
    """``/collapsibility`` of a row: Ĉ (null without an estimate), C_gt, k̂, k_gt per foot."""
    c_hat = {f"c_hat_{leg}": _num(row, f"c_hat_{leg}") for leg in a1.LEGS}
    finite = [v for v in c_hat.values() if v is not None]
    return {
        "step": int(row["step"]),
        "time_s": float(row["time_s"]),
        **c_hat,
        **{f"c_gt_{leg}": _num(row, f"real_c_gt_{leg}") for leg in a1.LEGS},
        **{f"k_hat_{leg}_n_m": _num(row, f"k_hat_{leg}_n_m") for leg in a1.LEGS},
        **{f"k_gt_{leg}_n_m": _num(row, f"real_k_gt_{leg}_n_m") for leg in a1.LEGS},
        "c_hat_max": max(finite) if finite else None,
        "estimate_latency_ms": _num(row, "estimate_latency_ms"),
    }


def trunk_pose(row: Mapping[str, Any], side: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """((x, y, z) m, (qx, qy, qz, qw)) of one side's trunk in the world frame, or raise
    KeyError when the row has no ground-truth position."""
    position = tuple(float(row[f"{side}_true_{a}_m"]) for a in "xyz")
    rpy = (float(row.get(f"{side}_{n}", 0.0)) for n in ("roll_rad", "pitch_rad", "yaw_rad"))
    return position, quaternion_from_rpy(*rpy)


class RunChannels:
    """The channels of a run on one ``foxglove.Context`` (an MCAP file's or a server's).

    Args:
        context: the ``foxglove.Context`` the channels belong to.
        with_events: also create ``/events`` (exported files).
        robot: the robot drawn on ``/robot`` (its URDF's primitives, moved by its joints'
            frames on ``/tf``; default: the A1).
        terrain: the real robot's terrain, drawn on ``/terrain`` (None: no such channel).
        sides: the robots the rows carry (``("real",)`` for a single robot's walk log:
            no double, no discrepancy).
    """

    #: How often the robot scene is re-sent (simulated s), for clients that join late.
    SCENE_EVERY_S = 1.0

    def __init__(
        self,
        context: Any,
        with_events: bool = False,
        robot: RobotSpec = A1,
        terrain: Any | None = None,
        sides: tuple[str, ...] = ("real", "double"),
    ) -> None:
        fg = require_foxglove("Foxglove output")
        self.sides = sides
        self._fg = fg
        self.json: dict[str, Any] = {}
        skipped = set() if "double" in sides else {"/double/state", "/discrepancy", "/sync"}
        for topic, schema in json_schemas().items():
            if topic in skipped:
                continue
            self.json[topic] = fg.Channel(
                topic,
                schema=fg.Schema(
                    name=schema["title"],
                    encoding="jsonschema",
                    data=json.dumps(schema).encode(),
                ),
                message_encoding="json",
                context=context,
            )
        ch = fg.channels
        self.poses = {
            side: ch.PoseInFrameChannel(f"/{side}/pose", context=context) for side in sides
        }
        self.tf = ch.FrameTransformsChannel("/tf", context=context)
        self.robot = robot
        self.scene = ch.SceneUpdateChannel("/robot", context=context)
        self.terrain = terrain
        self.terrain_scene = (
            ch.SceneUpdateChannel(TERRAIN_TOPIC, context=context) if terrain is not None else None
        )
        self._next_scene_s = -math.inf
        self.events = ch.LogChannel("/events", context=context) if with_events else None

    def _log_json(self, topic: str, msg: dict[str, Any], t_ns: int) -> None:
        self.json[topic].log(json.dumps(msg, allow_nan=False).encode(), log_time=t_ns)

    def publish_row(self, row: Mapping[str, Any], collapsibility: bool = True) -> None:
        """Log every channel's message of one log row at its simulated time.

        ``collapsibility``: also log ``/collapsibility`` from the row (its ``c_hat_*``
        columns, null where absent); a live stream logs it per estimate instead."""
        t_ns = log_time_ns(row["time_s"])
        for topic, msg in row_messages(row).items():
            if topic in self.json:
                self._log_json(topic, msg, t_ns)
        if collapsibility:
            self.publish_collapsibility(row)
        self._publish_poses(row, t_ns)

    def publish_collapsibility(self, row: Mapping[str, Any]) -> None:
        """Log ``/collapsibility`` of a row at its simulated time."""
        self._log_json("/collapsibility", collapsibility_message(row), log_time_ns(row["time_s"]))

    def _publish_poses(self, row: Mapping[str, Any], t_ns: int) -> None:
        m = self._fg.messages
        stamp = m.Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        transforms = []
        for side, channel in self.poses.items():
            try:
                (x, y, z), (qx, qy, qz, qw) = trunk_pose(row, side)
            except KeyError:
                continue
            position, rotation = m.Vector3(x=x, y=y, z=z), m.Quaternion(x=qx, y=qy, z=qz, w=qw)
            pose = m.Pose(position=position, orientation=rotation)
            channel.log(
                m.PoseInFrame(timestamp=stamp, frame_id=WORLD_FRAME, pose=pose), log_time=t_ns
            )
            transforms.append(
                m.FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=WORLD_FRAME,
                    child_frame_id=TRUNK_FRAMES[side],
                    translation=position,
                    rotation=rotation,
                )
            )
            transforms += self._joint_frames(row, side, stamp)
        if transforms:
            self.tf.log(m.FrameTransforms(transforms=transforms), log_time=t_ns)
            if row["time_s"] >= self._next_scene_s:
                self._publish_scene(stamp, t_ns)
                self._next_scene_s = row["time_s"] + self.SCENE_EVERY_S

    def _joint_frames(self, row: Mapping[str, Any], side: str, stamp: Any) -> list[Any]:
        """One side's joint frames (parent link → child link at the row's angles)."""
        m = self._fg.messages
        q = joint_angles_of_row(row, side, self.robot)
        if q is None:
            return []
        out = []
        for joint, (tx, ty, tz), (qx, qy, qz, qw) in joint_transforms(
            robot_description(self.robot), q
        ):
            out.append(
                m.FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=f"{side}_{joint.parent}",
                    child_frame_id=f"{side}_{joint.child}",
                    translation=m.Vector3(x=tx, y=ty, z=tz),
                    rotation=m.Quaternion(x=qx, y=qy, z=qz, w=qw),
                )
            )
        return out

    def _publish_scene(self, stamp: Any, t_ns: int) -> None:
        m = self._fg.messages
        entities = [e for side in self.sides for e in scene_entities(m, self.robot, side, stamp)]
        self.scene.log(m.SceneUpdate(entities=entities), log_time=t_ns)
        if self.terrain_scene is not None:
            from ddouble.report.terrain_scene import terrain_entity

            entity = terrain_entity(m, self.terrain, stamp, WORLD_FRAME)
            self.terrain_scene.log(m.SceneUpdate(entities=[entity]), log_time=t_ns)

    def publish_event(self, time_s: float, step: int, text: str) -> None:
        """Log a sync event on ``/events`` (simulated time ``time_s``, s)."""
        if self.events is None:
            return
        m = self._fg.messages
        t_ns = log_time_ns(time_s)
        self.events.log(
            m.Log(
                timestamp=m.Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000),
                level=m.LogLevel.Info,
                message=f"step {step}: {text}",
                name="ddouble.sync",
            ),
            log_time=t_ns,
        )


# -- MCAP export -------------------------------------------------------------------------
def log_path(run: Path) -> Path:
    """The run folder's ``log.parquet``, or its partial log when the run was killed."""
    from ddouble.io.table_log import PARTIAL_LOG_NAME

    if not run.is_dir():
        return run
    if not (run / "log.parquet").exists() and (run / PARTIAL_LOG_NAME).exists():
        return run / PARTIAL_LOG_NAME
    return run / "log.parquet"


def run_terrain(meta: Mapping[str, str]) -> Any | None:
    """The real robot's terrain of a log, from its summary's scenario and overrides (None
    when the log does not say, or the scenario cannot be loaded any more)."""
    try:
        summary = json.loads(meta.get("summary", "{}"))
    except ValueError:
        return None
    name = summary.get("scenario") if isinstance(summary, dict) else None
    if not isinstance(name, str) or not name:
        return None
    from ddouble.sim.scenario import ScenarioError, load_scenario

    try:
        return load_scenario(name, list(summary.get("overrides") or [])).terrain
    except (ScenarioError, FileNotFoundError, ValueError):
        return None


def walk_row(row: Mapping[str, Any]) -> dict[str, Any]:
    """A ``ddouble walk`` log row as the real side of a run's row (``true_pos_x_m`` →
    ``real_true_x_m``, ``q_FL_hip_rad`` → ``real_q_FL_hip_rad``, …; the step, the time and
    the command as they are)."""
    out: dict[str, Any] = {}
    for key, value in row.items():
        if key in ("step", "time_s") or key.startswith("cmd_"):
            out[key] = value
        elif key.startswith("true_pos_"):
            out[f"real_true_{key[len('true_pos_') :]}"] = value
        else:
            out[f"real_{key}"] = value
    return out


def is_walk_log(column_names: list[str], meta: Mapping[str, str]) -> bool:
    """True for the log of ``ddouble walk`` (one robot, no double)."""
    return (
        "config" in meta
        and "true_pos_x_m" in column_names
        and "real_q_FL_hip_rad" not in column_names
    )


def walk_terrain(meta: Mapping[str, str]) -> Any | None:
    """The terrain of a walk log, from the scenario its config recorded (None: flat)."""
    try:
        config = json.loads(meta.get("config", "{}"))
    except ValueError:
        return None
    source = config.get("scenario_source") if isinstance(config, dict) else None
    if not isinstance(source, dict):
        return None
    from ddouble.sim.scenario import ScenarioError, build_scenario

    try:
        return build_scenario(source).terrain
    except (ScenarioError, ValueError, TypeError):
        return None


def export_mcap(run: str | Path, out: str | Path | None = None) -> Path:
    """Write a recorded run (or a ``ddouble walk`` log) as an MCAP file for Foxglove;
    return its path.

    Args:
        run: a run folder holding ``log.parquet`` (or ``log.partial.arrows``, what a
            killed run kept), a walk's ``--out`` folder, or the log file itself.
        out: the MCAP file (default: ``run.mcap`` next to the log); overwritten.

    Raises:
        FileNotFoundError: no log.
        ValueError: the log is unreadable or lacks the state columns (the message names
            the file).
        FoxgloveUnavailable: the ``live`` extra is missing.
    """
    from ddouble.io.files import written_whole
    from ddouble.io.table_log import read_log

    path = log_path(Path(run))
    table = read_log(path)
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    walk = is_walk_log(table.column_names, meta)
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing and not walk:
        raise ValueError(
            f"{path} is neither a ddouble run log nor a walk log: missing columns {missing[:5]}"
        )
    fg = require_foxglove("ddouble export --mcap")
    out_path = Path(out) if out is not None else path.with_name("run.mcap")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    rows = table.to_pylist()
    context = fg.Context()
    if walk:
        rows = [walk_row(r) for r in rows]
        channels = RunChannels(
            context, with_events=True, terrain=walk_terrain(meta), sides=("real",)
        )
    else:
        channels = RunChannels(context, with_events=True, terrain=run_terrain(meta))
    try:
        with (
            written_whole(out_path) as tmp,
            fg.open_mcap(tmp, allow_overwrite=True, context=context) as writer,
        ):
            writer.write_metadata(
                "ddouble.run",
                {"log": str(path), **{k: v for k, v in meta.items() if k != "events"}},
            )
            for i, row in enumerate(rows):
                row_log_time_ns(row, i, path)  # a row without a time is named, not a traceback
                channels.publish_row(row)
            if rows and "events" in meta:
                steps = np.array([r["step"] for r in rows], float)
                times = np.array([r["time_s"] for r in rows], float)
                try:
                    events = json.loads(meta["events"])
                except ValueError:
                    events = []
                for step, _wall, text in events:
                    channels.publish_event(
                        float(np.interp(step, steps, times)), int(step), str(text)
                    )
    except OSError as exc:
        raise ValueError(f"cannot write {out_path}: {exc.strerror or exc}") from None
    return out_path


# -- live --------------------------------------------------------------------------------
class LiveStream:
    """A Foxglove WebSocket server on 127.0.0.1 streaming a session as it runs.

    A listener of :class:`ddouble.runs.session.Recorder`: :meth:`on_row` gets every
    logged pair (a :func:`~ddouble.double.record.pair_row` dict), :meth:`on_estimate`
    every ESTIMATE (its Ĉ is logged with the C_gt of the pair it was computed from).

    Args:
        port: TCP port (0: any free port; see :attr:`port`).
        estimates: an estimator runs (``/collapsibility`` per estimate); False: log
            ``/collapsibility`` (C_gt only) with every row.

    Raises:
        FoxgloveUnavailable: the ``live`` extra is missing.
        LiveError: the server could not start.
    """

    _KEEP_ROWS = 256

    def __init__(
        self, port: int = DEFAULT_LIVE_PORT, estimates: bool = True, terrain: Any | None = None
    ) -> None:
        fg = require_foxglove("--live")
        self.context = fg.Context()
        self.channels = RunChannels(self.context, terrain=terrain)
        self.estimates = estimates
        self._rows: dict[int, Mapping[str, Any]] = {}
        self._last_time_s = 0.0
        try:
            self.server = fg.start_server(
                name="ddouble", host=LIVE_HOST, port=port, context=self.context
            )
        except Exception as exc:  # the SDK raises its own error types
            raise LiveError(
                f"cannot start the Foxglove server on {LIVE_HOST}:{port}: {exc}"
            ) from exc

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self.server.port)

    @property
    def url(self) -> str:
        """The WebSocket URL to open in Foxglove."""
        return f"ws://{LIVE_HOST}:{self.port}"

    def on_row(self, row: Mapping[str, Any]) -> None:
        """Stream one logged pair (states, discrepancy, command, sync, poses)."""
        self.channels.publish_row(row, collapsibility=not self.estimates)
        step = int(row["step"])
        self._rows[step] = row
        self._last_time_s = float(row["time_s"])
        if len(self._rows) > self._KEEP_ROWS:
            del self._rows[next(iter(self._rows))]

    def on_estimate(self, estimate: Any) -> None:
        """Stream one estimate (``P.Estimate``: step, c_hat (4,), latency_s)."""
        step = int(estimate.step)
        base = self._rows.get(step) or {"step": step, "time_s": self._last_time_s}
        row = dict(base)
        for i, leg in enumerate(a1.LEGS):
            row[f"c_hat_{leg}"] = float(estimate.c_hat[i])
        row["estimate_latency_ms"] = float(estimate.latency_s) * 1e3
        self.channels.publish_collapsibility(row)

    def close(self) -> None:
        """Stop the server."""
        self.server.stop()
