"""``--real replay:PATH``: a recorded run's real side replayed at its recorded pace.

The log (``log.parquet`` of ``ddouble run``) holds the real robot's state every k-th step;
the replay publishes those frames at the steps and wall-clock pace they were recorded, with
the recorded commands, so a fresh double (granted up to each recorded step) re-runs the
experiment against the recorded real robot.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ddouble.double.discrepancy import STATE_NAMES
from ddouble.double.sides import REAL_EXTRAS
from ddouble.io.table_log import read_log, read_log_schema
from ddouble.robot import a1_constants as a1
from ddouble.sync import protocol as P
from ddouble.sync.client import RealLink

#: The columns a replay reads from a recorded run's log.
NEEDED = (
    "step",
    "time_s",
    "cmd_vx_m_s",
    "cmd_vy_m_s",
    "cmd_yaw_rate_rad_s",
    "cmd_body_height_m",
    *(f"real_{n}" for n in STATE_NAMES),
)


def _check_columns(path: str, names: list[str]) -> None:
    missing = [c for c in NEEDED if c not in names]
    if missing:
        raise ValueError(f"{path} is not a `ddouble run` log: missing columns {missing[:5]}…")


def check_replay(path: str) -> None:
    """Refuse, before any process starts, a log that cannot be replayed (missing, not
    Parquet, not a run log): ``FileNotFoundError`` or ``ValueError``, reading only its
    schema."""
    _check_columns(path, read_log_schema(path).names)


def load_replay(path: str) -> dict[str, np.ndarray]:
    """Columns needed to replay a run, with a clear error if the log is not one."""
    table = read_log(path)
    _check_columns(path, table.column_names)
    return {c: table.column(c).to_numpy() for c in table.column_names}


def run_replay_side(
    path: str, host: str, port: int, token: str = "", speed: float = 1.0
) -> dict[str, Any]:
    """Publish a recorded real side to the synchronizer; return counts."""
    cols = load_replay(path)
    link = RealLink(host, port, REAL_EXTRAS, token)
    if not link.wait_start(60.0):
        link.close()
        raise TimeoutError("no START from the synchronizer within 60 s")
    steps = cols["step"].astype(int)
    t0 = time.monotonic()
    last = None
    for i, step in enumerate(steps):
        target = t0 + float(cols["time_s"][i]) / speed
        while (remaining := target - time.monotonic()) > 0:
            time.sleep(min(remaining, 0.005))
        cmd = tuple(
            float(cols[k][i])
            for k in ("cmd_vx_m_s", "cmd_vy_m_s", "cmd_yaw_rate_rad_s", "cmd_body_height_m")
        )
        if cmd != last:
            link.publish(P.CommandMsg(int(step), *cmd, P.CommandSource.SCRIPT), int(step))
            last = cmd
        vector = np.array([cols[f"real_{n}"][i] for n in STATE_NAMES], dtype=float)
        contact = np.array(
            [bool(cols.get(f"real_contact_{leg}", np.zeros(len(steps)))[i]) for leg in a1.LEGS]
        )
        extras = np.array(
            [float(cols[f"real_{n}"][i]) if f"real_{n}" in cols else 0.0 for n in REAL_EXTRAS]
        )
        frame = P.State(
            int(step),
            float(cols["time_s"][i]),
            time.monotonic(),
            float(cols.get("real_loop_dt_ms", np.zeros(len(steps)))[i]) / 1e3,
            float(cols.get("real_compute_ms", np.zeros(len(steps)))[i]) / 1e3,
            vector,
            contact,
            extras,
        )
        link.publish(frame, int(step))
    link.close()
    return {"frames": len(steps), "dropped_frames": link.stats.dropped}
