"""Shared fixtures: the pinocchio model, headless PyBullet worlds and closed-loop runs.

Closed-loop runs are expensive (a few seconds of wall time each), so they are recorded once
per session and shared by the estimator and controller tests.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np
import pybullet as pb
import pytest

from ddouble.control.controller import Controller
from ddouble.robot import a1_constants as a1
from ddouble.robot.model import A1Model
from ddouble.robot.types import Command, quat_to_rpy
from ddouble.sim.pybullet_world import PyBulletA1

# The synchronizer accepts steering roles (real side, double, estimator, operator) only with a
# session token: every test process and the processes it starts share this one.
os.environ.setdefault("DDOUBLE_TOKEN", "ddouble-test-session-token")

#: Phases of the shared trot run: stand, trot forward, stop (seconds).
TROT_STAND_S = 0.5
TROT_WALK_S = 3.0
TROT_STOP_S = 1.0
TROT_VX_M_S = 0.5
STAND_STILL_S = 3.0
#: The scripts of tools/ (not a package: imported by path).
TOOLS_DIR = Path(__file__).resolve().parents[1] / "tools"


@pytest.fixture(scope="session")
def tool() -> Callable[[str], ModuleType]:
    """``tool("withstand")`` imports ``tools/withstand.py`` (once per session)."""
    loaded: dict[str, ModuleType] = {}

    def load(name: str) -> ModuleType:
        if name not in loaded:
            spec = importlib.util.spec_from_file_location(f"tools_{name}", TOOLS_DIR / f"{name}.py")
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            loaded[name] = module
        return loaded[name]

    return load


@pytest.fixture(scope="session")
def model() -> A1Model:
    """One pinocchio model for the whole session (each call recomputes from its arguments)."""
    return A1Model()


@pytest.fixture(scope="module")
def sim() -> Iterator[PyBulletA1]:
    """A headless PyBullet A1, reset once per test module."""
    world = PyBulletA1()
    world.reset()
    yield world
    world.close()


def set_configuration(
    world: PyBulletA1,
    base_pos: np.ndarray,
    quat_xyzw: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray | None = None,
) -> None:
    """Place the simulated robot (trunk origin pose, joints in our order), at rest."""
    world.set_base_pose(np.asarray(base_pos, float), np.asarray(quat_xyzw, float))
    dq = np.zeros(a1.N_JOINTS) if dq is None else dq
    for j, qj, dqj in zip(world.joint_ids, q, dq, strict=True):
        pb.resetJointState(world.robot_id, j, float(qj), float(dqj), physicsClientId=world.client)


@pytest.fixture(scope="session")
def place() -> Callable[..., None]:
    """``place(world, base_pos, quat_xyzw, q, dq=None)``: set the simulator's configuration."""
    return set_configuration


def random_quaternion(rng: np.random.Generator) -> np.ndarray:
    """Uniformly random unit quaternion (x, y, z, w) with w ≥ 0."""
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    return quat if quat[3] >= 0 else -quat


@pytest.fixture(scope="session")
def random_quat() -> Callable[[np.random.Generator], np.ndarray]:
    return random_quaternion


@dataclass
class RunLog:
    """Per-tick record of a closed-loop run (arrays indexed by control tick)."""

    t: np.ndarray  # (n,) controller time at the tick
    command_vx: np.ndarray  # (n,) operator forward command
    true_pos: np.ndarray  # (n, 3) true trunk origin after the tick
    true_vel: np.ndarray  # (n, 3)
    true_rpy: np.ndarray  # (n, 3)
    est_pos: np.ndarray  # (n, 3) estimate the controller used at the tick
    est_vel: np.ndarray  # (n, 3)
    est_true_pos: np.ndarray  # (n, 3) true trunk origin at the measurement of the tick
    est_true_vel: np.ndarray  # (n, 3)
    gait: list[str]
    stance: np.ndarray  # (n, 4)
    progress: np.ndarray  # (n, 4)
    damping: np.ndarray  # (n,) damping command issued
    tau_ff: np.ndarray  # (n, 12)
    wbc_ok: np.ndarray  # (n,)


def run_closed_loop(
    world: PyBulletA1,
    controller: Controller,
    duration_s: float,
    vx_at: Callable[[float], float],
) -> RunLog:
    """Drive the simulator with the controller for ``duration_s`` and record every tick."""
    state = world.reset()
    controller.reset()
    dt = 1.0 / world.control_rate_hz
    n = round(duration_s / dt)
    rec: dict[str, list] = {k: [] for k in RunLog.__dataclass_fields__}
    for k in range(n):
        t = k * dt
        vx = vx_at(t)
        before = world.true_base_state()
        cmd = controller.step(state, Command(vx_m_s=vx), t)
        tel = None if cmd.damping else controller.telemetry  # stale after a damping command
        state = world.step(cmd)
        after = world.true_base_state()
        rec["t"].append(t)
        rec["command_vx"].append(vx)
        rec["true_pos"].append(after.position_world_m)
        rec["true_vel"].append(after.lin_vel_world_m_s)
        rec["true_rpy"].append(quat_to_rpy(after.quat_xyzw))
        rec["est_true_pos"].append(before.position_world_m)
        rec["est_true_vel"].append(before.lin_vel_world_m_s)
        rec["damping"].append(cmd.damping)
        rec["tau_ff"].append(cmd.tau_ff_nm.copy())
        if tel is None:
            rec["est_pos"].append(np.full(3, np.nan))
            rec["est_vel"].append(np.full(3, np.nan))
            rec["gait"].append("")
            rec["stance"].append(np.zeros(a1.N_LEGS, dtype=bool))
            rec["progress"].append(np.zeros(a1.N_LEGS))
            rec["wbc_ok"].append(False)
        else:
            rec["est_pos"].append(tel.estimate.position_world_m)
            rec["est_vel"].append(tel.estimate.lin_vel_world_m_s)
            rec["gait"].append(tel.gait)
            rec["stance"].append(tel.phase.stance.copy())
            rec["progress"].append(tel.phase.progress.copy())
            rec["wbc_ok"].append(tel.wbc_ok)
    return RunLog(**{k: (v if k == "gait" else np.array(v)) for k, v in rec.items()})


def _trot_command(t: float) -> float:
    return TROT_VX_M_S if TROT_STAND_S <= t < TROT_STAND_S + TROT_WALK_S else 0.0


@pytest.fixture(scope="session")
def trot_log() -> Iterator[RunLog]:
    """Stand 0.5 s, trot 3 s at 0.5 m/s, then a zero command for 1 s (4.5 s simulated)."""
    world = PyBulletA1()
    try:
        yield run_closed_loop(
            world, Controller(), TROT_STAND_S + TROT_WALK_S + TROT_STOP_S, _trot_command
        )
    finally:
        world.close()


@pytest.fixture(scope="session")
def stand_log() -> Iterator[RunLog]:
    """A zero command for 3 s from the reset pose."""
    world = PyBulletA1()
    try:
        yield run_closed_loop(world, Controller(), STAND_STILL_S, lambda t: 0.0)
    finally:
        world.close()
