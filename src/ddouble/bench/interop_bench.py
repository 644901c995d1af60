"""``ddouble bench interop``: operator latency, the ROS 2 bridge at 500 Hz, video rendering.

1. **Teleop, key press → executed.**  A networked session (``run_session`` on the flat
   scenario: synchronizer, double and simulated real robot in their own processes) with
   :func:`~ddouble.runs.teleop.run_teleop` attached as the authenticated operator.  A
   scripted keyboard presses ``w`` and ``s`` in turn every 0.25 s (the forward speed goes
   0.1 ↔ 0.0 m/s).  Timed from the moment the key is handed to the teleop loop to the
   moment the session's recorder (an observer) receives the real side's executed command
   with that speed from the operator: key → teleop → synchronizer → real side (which
   applies it at its next control tick and publishes the executed command) → synchronizer
   → observer.  The last hop makes it an upper bound of key → executed.
2. **The ROS 2 bridge at 500 Hz.**  Log rows at 500 Hz (and an estimate at 50 Hz) go
   through :class:`~ddouble.report.ros2.Ros2Bridge` (seven topics), paced to the wall
   clock.  A Cyclone DDS subscriber in another process takes ``/real/joint_states`` and
   notes when each arrives; latency is arrival minus the wall time the row reached the
   bridge (one machine, one monotonic clock), and the bridge's own cost per row.
3. **Video rendering.**  A 3 s lockstep run of the flat scenario rendered from its log as a
   GIF and, with PyAV, as an MP4 (10 frames per simulated second, both robots): wall
   seconds of rendering per simulated second.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ddouble.sync import protocol as P

#: The ROS 2 bridge's rate in a session with ``pair_every=1``, Hz.
STATE_RATE_HZ = 500.0
TARGETS = {
    # One control tick (2 ms) plus the synchronizer's two hops, with room for a loaded box.
    "teleop_key_to_executed_p99_ms": 10.0,
    "bridge_rows_per_s": STATE_RATE_HZ,
    "bridge_latency_p99_ms": 5.0,
    # Rendering after the run should not take much longer than the run.
    "video_render_s_per_sim_s": 2.0,
}


def _stats_ms(x: list[float], prefix: str) -> dict[str, float | None]:
    if not x:
        return {f"{prefix}_median_ms": None, f"{prefix}_p99_ms": None}
    ms = np.asarray(x) * 1e3
    return {
        f"{prefix}_median_ms": float(np.median(ms)),
        f"{prefix}_p99_ms": float(np.percentile(ms, 99)),
    }


# -- 1. teleop ---------------------------------------------------------------------------
class _TimedKeys:
    """Once ``started`` is set, ``w`` and ``s`` in turn every ``period_s`` (the first
    ``start_s`` later), for ``presses`` presses, then ``x``; notes each press's time and
    the speed it sets."""

    is_pad = False

    def __init__(self, presses: int, period_s: float = 0.25, start_s: float = 0.5) -> None:
        self.presses, self.period_s, self.start_s = presses, period_s, start_s
        self.started = threading.Event()
        self.next_s: float | None = None
        self.pressed: list[tuple[float, float]] = []  # (time, vx it sets)

    def read(self, timeout_s: float) -> list[str]:
        if self.next_s is None:
            if not self.started.wait(timeout_s):
                return []
            self.next_s = time.monotonic() + self.start_s
        now = time.monotonic()
        if now < self.next_s:
            time.sleep(min(timeout_s, self.next_s - now))
            return []
        if len(self.pressed) >= self.presses:
            return ["x"]
        key = "w" if len(self.pressed) % 2 == 0 else "s"
        self.pressed.append((time.monotonic(), 0.1 if key == "w" else 0.0))
        self.next_s += self.period_s
        return [key]

    def close(self) -> None:
        pass


class _TeleopProbe:
    """A recorder listener: starts the operator when the session is up and notes when the
    real side's executed operator commands arrive."""

    def __init__(self, presses: int) -> None:
        self.keys = _TimedKeys(presses)
        self.executed: list[tuple[float, float]] = []  # (arrival time, vx)
        self.figures: dict[str, Any] = {}
        self.error: str | None = None
        self.thread: threading.Thread | None = None

    def on_session(self, address: tuple[str, int]) -> None:
        self.thread = threading.Thread(target=self._drive, args=address, daemon=True)
        self.thread.start()

    def on_row(self, row: dict[str, Any]) -> None:
        self.keys.started.set()  # both robots are stepping

    def on_command(self, msg: P.CommandMsg) -> None:
        if msg.source == P.CommandSource.OPERATOR:
            self.executed.append((time.monotonic(), round(float(msg.vx_m_s), 4)))

    def _drive(self, host: str, port: int) -> None:
        from ddouble.runs.teleop import TeleopConfig, run_teleop
        from ddouble.sync.client import ObserverLink
        from ddouble.sync.token import from_env

        try:
            link = ObserverLink(host, port, from_env(), role=P.Role.OPERATOR)
            self.figures = run_teleop(link, self.keys, TeleopConfig())
        except (ConnectionError, OSError) as exc:
            self.error = str(exc)

    def latencies_s(self) -> list[float]:
        """Per press: the first executed command with its speed after it, minus the press
        time (a press with no such command before the next press counts as lost)."""
        out = []
        presses = self.keys.pressed
        for i, (t_press, vx) in enumerate(presses):
            t_next = presses[i + 1][0] if i + 1 < len(presses) else float("inf")
            hits = [t for t, v in self.executed if t_press <= t < t_next and v == vx]
            if hits:
                out.append(hits[0] - t_press)
        return out


def bench_teleop(presses: int = 40, real_loop_ms: float | None = None) -> dict[str, Any]:
    """Key press → executed command in a networked session (see the module docstring)."""
    from ddouble.runs.session import SessionConfig, run_session
    from ddouble.sync import token as sync_token

    os.environ.setdefault(sync_token.ENV_TOKEN, sync_token.generate())  # shared with children
    probe = _TeleopProbe(presses)
    duration_s = 1.5 + presses * probe.keys.period_s + 1.0
    cfg = SessionConfig(
        scenario="flat", duration_s=duration_s, model=None, real_loop_period_ms=real_loop_ms
    )
    result = run_session(cfg, listeners=(probe,))
    if probe.thread is not None:
        probe.thread.join(5)
    lat = probe.latencies_s()
    return {
        **_stats_ms(lat, "teleop_key_to_executed"),
        "teleop_key_to_executed_max_ms": max(lat) * 1e3 if lat else None,
        "teleop_presses": len(probe.keys.pressed),
        "teleop_presses_executed": len(lat),
        "teleop_error": probe.error or "; ".join(f"{k}: {v}" for k, v in result.errors.items()),
        "teleop_session_exit_codes": dict(result.exit_codes),
    }


# -- 2. the ROS 2 bridge -----------------------------------------------------------------
def receive_joint_states(domain: int, ready, quiet_s: float) -> list[tuple[int, float]]:
    """Take ``/real/joint_states`` on ``domain`` (ROS 2's QoS) until ``quiet_s`` passes
    without one after the first (30 s at most); (stamp ns, arrival monotonic s) of each.
    ``ready`` (an event) is set once the reader exists."""
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    from ddouble.report import ros2

    types = ros2._types()
    participant = ros2.participant(domain)
    topic = Topic(participant, ros2.dds_topic("/real/joint_states"), types.JointState)
    reader = DataReader(participant, topic, qos=ros2.ros_qos())
    ready.set()
    got: list[tuple[int, float]] = []
    last = time.monotonic()
    while time.monotonic() - last < quiet_s or not got:
        samples = reader.take(N=256)
        now = time.monotonic()
        for s in samples:
            if isinstance(s, types.JointState):
                got.append((s.header.stamp.sec * 1_000_000_000 + s.header.stamp.nanosec, now))
                last = now
        if not samples:
            time.sleep(0.0002)
        if time.monotonic() - last > 30:
            break
    return got


def _subscriber(domain: int, ready, results, quiet_s: float) -> None:
    """Child process: :func:`receive_joint_states`, put on ``results``."""
    results.put(receive_joint_states(domain, ready, quiet_s))


def paced(n: int, rate_hz: float, call: Callable[[int], None]) -> tuple[list, list, int]:
    """``call(k)`` for k = 0 … n−1 at ``rate_hz``, paced to the wall clock (sleeping
    until 0.4 ms before each due time, then spinning); (start times, durations, calls
    that began more than a period late)."""
    period = 1.0 / rate_hz
    starts: list[float] = []
    costs: list[float] = []
    late = 0
    t_next = time.monotonic()
    for k in range(n):
        while (now := time.monotonic()) < t_next:
            if t_next - now > 0.0005:
                time.sleep(t_next - now - 0.0004)
        late += now - t_next > period
        t_next += period
        a = time.monotonic()
        call(k)
        starts.append(a)
        costs.append(time.monotonic() - a)
    return starts, costs, late


def _bridge_row(step: int) -> dict[str, Any]:
    """A run log row with every column the bridge reads (values vary with the step)."""
    from ddouble.robot.robots.a1 import A1

    row: dict[str, Any] = {"step": step, "time_s": step / STATE_RATE_HZ, "cmd_source": 0}
    phase = 0.01 * step
    for side in ("real", "double"):
        for pattern in ("q_{joint}_rad", "dq_{joint}_rad_s", "tau_{joint}_nm"):
            for i, col in enumerate(A1.joint_columns(f"{side}_{pattern}")):
                row[col] = float(np.sin(phase + i))
        for a in "xyz":
            row[f"{side}_est_{a}_m"] = phase
            row[f"{side}_est_v{a}_m_s"] = 0.5
        row.update({f"{side}_roll_rad": 0.0, f"{side}_pitch_rad": 0.0, f"{side}_yaw_rad": 0.1})
    return row


class _Estimate:
    def __init__(self, step: int) -> None:
        self.step, self.c_hat = step, [0.0, 0.1, 0.0, 0.0]


def bench_ros2_bridge(seconds: float = 6.0, warmup_s: float = 2.0, domain: int = 42) -> dict:
    """The bridge at 500 Hz (see the module docstring); ``{}``-like figures with a note
    when the ``ros2`` extra is missing."""
    from ddouble.report.ros2 import Ros2Bridge, Ros2Unavailable

    try:
        bridge = Ros2Bridge(domain)
    except Ros2Unavailable as exc:
        return {"bridge_skipped": str(exc)}
    ctx = mp.get_context("spawn")
    ready, results = ctx.Event(), ctx.Queue()
    child = ctx.Process(target=_subscriber, args=(domain, ready, results, 2.0), daemon=True)
    child.start()
    if not ready.wait(30):
        child.kill()
        bridge.close()
        return {"bridge_skipped": "the subscriber process did not start within 30 s"}
    n_warm, n = int(warmup_s * STATE_RATE_HZ), int(seconds * STATE_RATE_HZ)
    rows = [_bridge_row(k) for k in range(n_warm + n)]

    def publish(k: int) -> None:
        bridge.on_row(rows[k])
        if k % 10 == 0:
            bridge.on_estimate(_Estimate(k))

    paced(n_warm, STATE_RATE_HZ, publish)  # the warm-up: not scored
    starts, cost, late = paced(n, STATE_RATE_HZ, lambda k: publish(n_warm + k))
    sent_at = {round(rows[n_warm + k]["time_s"] * 1e9): a for k, a in enumerate(starts)}
    t_first, t_last = starts[0], time.monotonic()
    got = results.get(timeout=60)
    child.join(10)
    bridge.close()
    lat = [t - sent_at[stamp] for stamp, t in got if stamp in sent_at]
    return {
        "bridge_rows_sent": n,
        "bridge_rows_per_s": n / (t_last - t_first) if t_first is not None else None,
        "bridge_rows_late": late,
        "bridge_joint_states_received": len(lat),
        "bridge_joint_states_lost": n - len(lat),
        **_stats_ms(lat, "bridge_latency"),
        **_stats_ms(cost, "bridge_publish_per_row"),
    }


# -- 3. video ----------------------------------------------------------------------------
def bench_video(sim_s: float = 3.0) -> dict[str, Any]:
    """Render time per simulated second of a lockstep run's log, GIF and MP4."""
    from ddouble.io.table_log import read_log
    from ddouble.report.video import VideoConfig, video_of_log

    with tempfile.TemporaryDirectory(prefix="ddouble-bench-video-") as tmp:
        run_dir = Path(tmp) / "run"
        args = [sys.executable, "-m", "ddouble.cli", "run", "--scenario", "flat", "--lockstep"]
        args += ["--duration", str(sim_s), "--out", str(run_dir), "--json"]
        subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        table = read_log(run_dir / "log.parquet")
        out: dict[str, Any] = {"video_sim_s": sim_s}
        formats = ["gif"]
        try:
            import av  # noqa: F401

            formats.append("mp4")
        except ImportError:
            out["video_mp4_skipped"] = "PyAV is not installed (the video extra)"
        for fmt in formats:
            t0 = time.monotonic()
            video_of_log(table, Path(tmp) / f"run.{fmt}", VideoConfig(), name="the bench run")
            wall = time.monotonic() - t0
            out[f"video_{fmt}_render_s"] = wall
            out[f"video_{fmt}_render_s_per_sim_s"] = wall / sim_s
    return out


def run_interop_bench(real_loop_ms: float | None = None, presses: int = 40) -> dict[str, Any]:
    """All three measurements, with the targets and ratios against them."""
    summary: dict[str, Any] = {}
    summary.update(bench_teleop(presses, real_loop_ms))
    summary.update(bench_ros2_bridge())
    summary.update(bench_video())
    for key, target in TARGETS.items():
        summary[f"target_{key}"] = target
    checks = {
        "teleop_key_to_executed_p99_ms": lambda v, t: v <= t,
        "bridge_rows_per_s": lambda v, t: v >= 0.98 * t,
        "bridge_latency_p99_ms": lambda v, t: v <= t,
    }
    for key, ok in checks.items():
        value = summary.get(key)
        summary[f"meets_{key}"] = None if value is None else bool(ok(value, TARGETS[key]))
    gif = summary.get("video_gif_render_s_per_sim_s")
    summary["meets_video_render_s_per_sim_s"] = (
        None if gif is None else gif <= TARGETS["video_render_s_per_sim_s"]
    )
    summary["load_average_1min"] = os.getloadavg()[0]
    return summary
