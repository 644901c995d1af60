"""``ddouble walk``: one A1 in PyBullet under the shared controller, logged at 50 Hz.

The run steps the simulator and the controller alternately at the control rate (1 kHz
physics, 500 Hz control by default), with either a constant velocity command or a
scenario's timed command script on the scenario's true terrain.  It stops early when the
robot falls (trunk under 0.15 m above the nominal ground, or roll/pitch above 1 rad).

The summary reports velocity tracking (true velocity in the heading frame, averaged over
the time the cruise command has been in force for at least ``settle_s``), body height,
attitude, whether it fell, the controller's step time, and per-foot C_gt maxima.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ddouble.control.controller import Controller, ControllerConfig
from ddouble.control.support import SupportConfig
from ddouble.io.table_log import TableLog
from ddouble.robot import a1_constants as a1
from ddouble.robot.types import Command, quat_to_rpy
from ddouble.sim.imperfections import Imperfections
from ddouble.sim.pybullet_world import PyBulletA1, SimConfig
from ddouble.sim.scenario import Scenario

#: Trunk height above the nominal ground under which the robot counts as fallen, m.
FALL_HEIGHT_M = 0.15
#: Roll or pitch beyond which the robot counts as fallen, rad.
FALL_TILT_RAD = 1.0


#: The longest walk, s: a sanity bound well past any experiment, not a measured limit (a
#: walk keeps its log and per-step timings in memory until the end; an absurd duration
#: failed in numpy's allocation with a traceback).
MAX_WALK_S = 3600.0


@dataclass(frozen=True, kw_only=True)
class WalkConfig:
    """A single-robot run.

    Attributes:
        vx_m_s, vy_m_s, yaw_rate_rad_s: constant velocity command (heading frame), used
            after ``start_delay_s`` when there is no scenario; with a scenario they are set
            to the script's cruise command (its fastest set-point) for reporting.
        body_height_m: commanded trunk height.
        duration_s: simulated time.
        seed: seed of the imperfections (used only when ``imperfect``).
        scenario: terrain, start pose and command script (None: flat ground).
        use_scenario_duration: take ``duration_s`` from the scenario.
        snapshots_s: simulated times at which to render a picture.
        log_rate_hz: rate of the log rows.
        imperfect: give the robot the real robot's imperfections (noise, bias, delay).
        support_reflex: turn on the controller's support-loss reflex
            (:mod:`ddouble.control.support`; off by default, see docs/withstand.md).
        gui: watch it live in PyBullet's window, paced to the wall clock (needs a display;
            the wall-time figures then measure the pacing).
        start_delay_s: standing time before a constant command starts.
        settle_s: time after the cruise command starts that tracking figures skip.
        physics_rate_hz, control_rate_hz: rates.
    """

    vx_m_s: float = 0.5
    vy_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    body_height_m: float = 0.28
    duration_s: float = 20.0
    seed: int = 0
    scenario: Scenario | None = None
    use_scenario_duration: bool = True
    snapshots_s: tuple[float, ...] = ()
    log_rate_hz: float = 50.0
    imperfect: bool = False
    support_reflex: bool = False
    gui: bool = False
    start_delay_s: float = 0.3
    settle_s: float = 1.0
    physics_rate_hz: float = 1000.0
    control_rate_hz: float = 500.0
    _cruise: Command = field(init=False, repr=False, default_factory=Command)

    def __post_init__(self) -> None:
        # Derived once, here (the config is frozen afterwards): the cruise command, and
        # with a scenario the velocity and duration it reports.
        put = object.__setattr__
        if self.scenario is not None:
            cruise = max(
                (c for _, c in self.scenario.commands),
                key=lambda c: math.hypot(c.vx_m_s, c.vy_m_s) + 0.1 * abs(c.yaw_rate_rad_s),
            )
            put(self, "_cruise", cruise)
            put(self, "vx_m_s", cruise.vx_m_s)
            put(self, "vy_m_s", cruise.vy_m_s)
            put(self, "yaw_rate_rad_s", cruise.yaw_rate_rad_s)
            if self.use_scenario_duration:
                put(self, "duration_s", self.scenario.duration_s)
        else:
            put(
                self,
                "_cruise",
                Command(self.vx_m_s, self.vy_m_s, self.yaw_rate_rad_s, self.body_height_m),
            )
        put(self, "snapshots_s", tuple(self.snapshots_s))
        self.validate()

    def validate(self) -> None:
        """Refuse values the run cannot honour (ValueError naming the field); done at
        construction, kept callable."""
        values = {
            "vx_m_s": self.vx_m_s,
            "vy_m_s": self.vy_m_s,
            "yaw_rate_rad_s": self.yaw_rate_rad_s,
            "body_height_m": self.body_height_m,
            "duration_s": self.duration_s,
            "log_rate_hz": self.log_rate_hz,
        }
        for name, v in values.items():
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
        if not 0 < self.duration_s <= MAX_WALK_S:
            raise ValueError(
                f"duration_s must be in (0, {MAX_WALK_S:g}] s (a walk keeps its log in "
                f"memory), got {self.duration_s:g}"
            )
        if not 0.15 <= self.body_height_m <= 0.35:
            raise ValueError(f"body_height_m must be in [0.15, 0.35] m, got {self.body_height_m}")
        if not 0 < self.log_rate_hz <= self.control_rate_hz:
            raise ValueError(f"log_rate_hz must be in (0, {self.control_rate_hz}]")
        if any(t < 0 or t > self.duration_s for t in self.snapshots_s):
            raise ValueError(f"snapshot times must lie in [0, {self.duration_s}] s")

    def command_at(self, t_s: float) -> Command:
        """The velocity command in force at simulated time ``t_s``."""
        if self.scenario is not None:
            return self.scenario.command_at(t_s)
        if t_s < self.start_delay_s:
            return Command(body_height_m=self.body_height_m)
        return self._cruise

    @property
    def cruise(self) -> Command:
        """The command tracking figures are computed for."""
        return self._cruise


def config_dict(config: WalkConfig) -> dict[str, Any]:
    """The config as plain JSON-able data (for the log's metadata)."""
    return {
        "vx_m_s": config.vx_m_s,
        "vy_m_s": config.vy_m_s,
        "yaw_rate_rad_s": config.yaw_rate_rad_s,
        "body_height_m": config.body_height_m,
        "duration_s": config.duration_s,
        "seed": config.seed,
        "scenario": config.scenario.name if config.scenario is not None else None,
        "scenario_source": config.scenario.source if config.scenario is not None else None,
        "imperfect": config.imperfect,
        "log_rate_hz": config.log_rate_hz,
        "physics_rate_hz": config.physics_rate_hz,
        "control_rate_hz": config.control_rate_hz,
        # (Only when on: a walk without it keeps the metadata it always had.)
        **({"support_reflex": True} if config.support_reflex else {}),
    }


@dataclass
class WalkResult:
    """A finished run: its 50 Hz log, its figures and its pictures.

    Attributes:
        log: one row per log sample.
        summary: figures (names carry units).
        snapshots: simulated time → RGB image (H, W, 3) uint8.
    """

    log: TableLog
    summary: dict[str, Any]
    snapshots: dict[float, np.ndarray] = field(default_factory=dict)


def _heading_frame(v_world: np.ndarray, yaw: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1]


def run_walk(config: WalkConfig, on_progress: Callable[[float], None] | None = None) -> WalkResult:
    """Run the robot; ``on_progress(sim_time_s)`` is called about ten times a second."""
    from ddouble.sim.snapshot import render

    sc = config.scenario
    sim_cfg = SimConfig(
        physics_rate_hz=config.physics_rate_hz,
        control_rate_hz=config.control_rate_hz,
        start_xy_m=sc.start_xy_m if sc is not None else (0.0, 0.0),
        start_yaw_rad=sc.start_yaw_rad if sc is not None else 0.0,
        gui=config.gui,
    )
    imp = Imperfections(seed=config.seed) if config.imperfect else Imperfections.none()
    sim = PyBulletA1(sim_cfg, sc.terrain if sc is not None else None, imp)
    ctl = Controller(
        ControllerConfig(
            control_rate_hz=config.control_rate_hz,
            support=SupportConfig(enabled=config.support_reflex),
        ),
        timer=time.perf_counter,
    )
    rate = config.control_rate_hz
    n_steps = round(config.duration_s * rate)
    log_every = max(1, round(rate / config.log_rate_hz))
    progress_every = max(1, round(rate / 10))
    pending_snaps = sorted(config.snapshots_s)
    snapshots: dict[float, np.ndarray] = {}
    log = TableLog()
    step_s = np.zeros(n_steps)
    fell, fall_time = False, None
    wall0 = time.perf_counter()
    k = 0
    try:
        state = sim.reset()
        for k in range(n_steps):
            t = k / rate
            command = config.command_at(t)
            a = time.perf_counter()
            joint_cmd = ctl.step(state, command, t)
            step_s[k] = time.perf_counter() - a
            while pending_snaps and pending_snaps[0] <= t + 0.5 / rate:
                target = sim.true_base_state().position_world_m
                snapshots[pending_snaps.pop(0)] = render(sim.client, target)
            if k % log_every == 0:
                log.append(_row(sim, state, command, ctl, t, k))
            state = sim.step(joint_cmd)
            true = sim.true_base_state()
            ground = sim.terrain.nominal_height(*true.position_world_m[:2])
            tilt = max(abs(state.base_rpy_rad[0]), abs(state.base_rpy_rad[1]))
            if true.position_world_m[2] - ground < FALL_HEIGHT_M or tilt > FALL_TILT_RAD:
                fell, fall_time = True, (k + 1) / rate
                break
            if on_progress is not None and k % progress_every == 0:
                on_progress(t)
    finally:
        sim.close()
    wall = time.perf_counter() - wall0
    simulated = (k + 1) / rate
    summary = _summary(config, log, step_s[: k + 1], simulated, wall, fell, fall_time)
    if config.support_reflex:
        summary.update(ctl.support_figures())
    return WalkResult(log, summary, snapshots)


def _row(sim: PyBulletA1, state, command: Command, ctl: Controller, t: float, k: int) -> dict:
    true = sim.true_base_state()
    rpy_true = quat_to_rpy(true.quat_xyzw)
    yaw = float(rpy_true[2])
    tvx, tvy = _heading_frame(true.lin_vel_world_m_s, yaw)
    row: dict[str, Any] = {
        "time_s": t,
        "step": k,
        "cmd_vx_m_s": command.vx_m_s,
        "cmd_vy_m_s": command.vy_m_s,
        "cmd_yaw_rate_rad_s": command.yaw_rate_rad_s,
        "cmd_body_height_m": command.body_height_m,
        "roll_rad": float(state.base_rpy_rad[0]),
        "pitch_rad": float(state.base_rpy_rad[1]),
        "yaw_rad": float(state.base_rpy_rad[2]),
        "true_vx_heading_m_s": tvx,
        "true_vy_heading_m_s": tvy,
        "true_yaw_rate_rad_s": float(true.ang_vel_world_rad_s[2]),
        "nominal_ground_z_m": sim.terrain.nominal_height(*true.position_world_m[:2]),
    }
    for axis, p in zip("xyz", true.position_world_m, strict=True):
        row[f"true_pos_{axis}_m"] = float(p)
    tel = ctl.telemetry
    if tel is not None:
        est = tel.estimate
        evx, evy = _heading_frame(est.lin_vel_world_m_s, float(state.base_rpy_rad[2]))
        row["est_vx_heading_m_s"], row["est_vy_heading_m_s"] = evx, evy
        for axis, p in zip("xyz", est.position_world_m, strict=True):
            row[f"est_pos_{axis}_m"] = float(p)
        row["tracked_vx_m_s"] = tel.command.vx_m_s
        row["tracked_vy_m_s"] = tel.command.vy_m_s
        row["gait"] = tel.gait
        stance, mpc_fz = tel.phase.stance, tel.mpc_forces_world_n[:, 2]
    else:
        row["est_vx_heading_m_s"] = row["est_vy_heading_m_s"] = 0.0
        for axis in "xyz":
            row[f"est_pos_{axis}_m"] = float(true.position_world_m["xyz".index(axis)])
        row["tracked_vx_m_s"] = row["tracked_vy_m_s"] = 0.0
        row["gait"] = "stand"
        stance, mpc_fz = np.ones(a1.N_LEGS, bool), np.zeros(a1.N_LEGS)
    gt = sim.ground_truth()
    for i, leg in enumerate(a1.LEGS):
        row[f"stance_{leg}"] = bool(stance[i])
        row[f"contact_{leg}"] = bool(state.foot_contact[i])
        row[f"foot_force_{leg}_n"] = float(state.foot_force_n[i])
        row[f"mpc_fz_{leg}_n"] = float(mpc_fz[i])
        row[f"c_gt_{leg}"] = float(gt.c_gt[i])
        row[f"sinking_{leg}_m"] = float(gt.sinking_m[i])
        row[f"k_gt_{leg}_n_m"] = float(gt.k_gt_n_m[i])
        row[f"gt_element_{leg}"] = int(gt.element[i])
    for j, name in enumerate(a1.JOINT_NAMES):
        short = name.removesuffix("_joint")
        row[f"q_{short}_rad"] = float(state.q_rad[j])
        row[f"tau_{short}_nm"] = float(state.tau_measured_nm[j])
    return row


def _summary(
    config: WalkConfig,
    log: TableLog,
    step_s: np.ndarray,
    simulated_s: float,
    wall_s: float,
    fell: bool,
    fall_time_s: float | None,
) -> dict[str, Any]:
    t = log.column("time_s")
    cruise = config.cruise
    cmd = np.stack([log.column("cmd_vx_m_s"), log.column("cmd_vy_m_s")], axis=1)
    in_cruise = np.all(np.abs(cmd - [cruise.vx_m_s, cruise.vy_m_s]) < 1e-9, axis=1)
    start = t[in_cruise][0] if in_cruise.any() else math.inf
    track = in_cruise & (t >= start + config.settle_s)
    if not track.any():
        track = in_cruise

    def mean(name: str) -> float | None:
        return float(np.mean(log.column(name)[track])) if track.any() else None

    height = log.column("true_pos_z_m") - log.column("nominal_ground_z_m")
    ms = step_s * 1e3
    summary: dict[str, Any] = {
        "scenario": config.scenario.name if config.scenario is not None else None,
        "duration_s": config.duration_s,
        "simulated_s": simulated_s,
        "cmd_vx_m_s": cruise.vx_m_s,
        "cmd_vy_m_s": cruise.vy_m_s,
        "cmd_yaw_rate_rad_s": cruise.yaw_rate_rad_s,
        "mean_vx_m_s": mean("true_vx_heading_m_s"),
        "mean_vy_m_s": mean("true_vy_heading_m_s"),
        "mean_yaw_rate_rad_s": mean("true_yaw_rate_rad_s"),
        "body_height_mean_m": float(height[track].mean()) if track.any() else None,
        "body_height_min_m": float(height.min()),
        "max_abs_roll_rad": float(np.abs(log.column("roll_rad")).max()),
        "max_abs_pitch_rad": float(np.abs(log.column("pitch_rad")).max()),
        "fell": fell,
        "fall_time_s": fall_time_s,
        "step_median_ms": float(np.median(ms)),
        "step_p99_ms": float(np.percentile(ms, 99)),
        "real_time_factor": simulated_s / wall_s if wall_s > 0 else None,
        "imperfect": config.imperfect,
        "seed": config.seed,
    }
    if summary["mean_vx_m_s"] is not None:
        summary["vx_error_m_s"] = summary["mean_vx_m_s"] - cruise.vx_m_s
        summary["vy_error_m_s"] = summary["mean_vy_m_s"] - cruise.vy_m_s
    for leg, paper in zip(a1.LEGS, a1.PAPER_LEG_NAMES, strict=True):
        summary[f"c_gt_max_{paper}"] = float(log.column(f"c_gt_{leg}").max())
    return summary
