"""Convex MPC: constraints, contact schedule, dynamics roll-out and physical sense."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from ddouble.control.gait import GaitScheduler, trot
from ddouble.control.mpc import ConvexMPC, MPCConfig, MPCProblem, gravity_state
from ddouble.robot import a1_constants as a1

BASE_HEIGHT = 0.28


@pytest.fixture(scope="module")
def standing(model):
    """CoM, foot positions and inertia of the robot standing level at the nominal height."""
    q = a1.STAND_JOINT_ANGLES_RAD
    snap = model.update(np.array([0.0, 0.0, 0.0, 1.0]), q, np.zeros(3), np.zeros(3), np.zeros(12))
    base = np.array([0.0, 0.0, BASE_HEIGHT])
    return {
        "com": base + snap.com_offset_world_m,
        "feet": base + snap.foot_offset_world_m,
        "inertia": model.centroidal_inertia_base(q),
        "mass": model.mass_kg,
    }


def make_problem(
    standing,
    config: MPCConfig,
    contact: np.ndarray | None = None,
    rpy=(0.0, 0.0, 0.0),
    v_ref=(0.0, 0.0, 0.0),
    yaw_ref: float = 0.0,
    com_shift=(0.0, 0.0, 0.0),
) -> MPCProblem:
    n, dt = config.horizon, config.dt_s
    com = standing["com"]
    x0 = np.zeros(13)
    x0[0:3] = rpy
    x0[3:6] = com + np.asarray(com_shift)
    x0[12] = gravity_state()
    k = np.arange(1, n + 1)[:, None]
    x_ref = np.zeros((n, 13))
    x_ref[:, 2] = yaw_ref
    x_ref[:, 3:6] = com + np.asarray(v_ref) * dt * k
    x_ref[:, 9:12] = v_ref
    x_ref[:, 12] = gravity_state()
    offsets = np.repeat((standing["feet"] - com)[None], n, axis=0)
    contact = np.ones((n, a1.N_LEGS), dtype=bool) if contact is None else contact
    return MPCProblem(x0, x_ref, offsets, contact, standing["mass"], standing["inertia"])


def trot_schedule(config: MPCConfig, t: float) -> np.ndarray:
    scheduler = GaitScheduler()
    scheduler.request(trot(), 0.0)
    return scheduler.contact_schedule(t, config.dt_s, config.horizon)


def assert_forces_feasible(forces: np.ndarray, contact: np.ndarray, config: MPCConfig) -> None:
    assert np.all(np.isfinite(forces))
    assert forces.shape == (config.horizon, a1.N_LEGS, 3)
    assert np.all(forces[~contact] == 0.0)  # exactly zero, step by step
    f = forces[contact]
    tol = 1e-6
    mu = config.friction_coefficient
    assert np.all(f[:, 2] >= config.force_min_n - tol)
    assert np.all(f[:, 2] <= config.force_max_n + tol)
    assert np.all(np.abs(f[:, 0]) <= mu * f[:, 2] + tol)
    assert np.all(np.abs(f[:, 1]) <= mu * f[:, 2] + tol)


def torque_about_com(standing, forces_step: np.ndarray) -> np.ndarray:
    return np.cross(standing["feet"] - standing["com"], forces_step).sum(axis=0)


# -- the discrete model --------------------------------------------------------------------
def test_dynamics_free_fall_and_hover(standing):
    """No force: free fall. Weight through the CoM: hover. A force at a lever arm: spin."""
    mpc = ConvexMPC()
    dt, n = mpc.config.dt_s, 5
    offsets = np.zeros((n, 4, 3))
    Ad, Bd = mpc.dynamics(0.0, offsets, standing["mass"], standing["inertia"])
    assert Ad.shape == (13, 13) and Bd.shape == (n, 13, 12)
    x = np.zeros(13)
    x[12] = gravity_state()
    xs = [x]
    for _ in range(n):
        xs.append(Ad @ xs[-1])
    t = n * dt
    assert_allclose(xs[-1][5], -0.5 * a1.GRAVITY_M_S2 * t * t, atol=1e-12)
    assert_allclose(xs[-1][11], -a1.GRAVITY_M_S2 * t, atol=1e-12)

    u = np.zeros(12)
    u[2::3] = standing["mass"] * a1.GRAVITY_M_S2 / 4
    x = xs[0]
    for k in range(n):
        x = Ad @ x + Bd[k] @ u
    assert_allclose(x[:12], 0.0, atol=1e-12)

    # A vertical force 0.1 m ahead of the CoM pitches the body nose-up (negative pitch).
    offsets[:, 0] = [0.1, 0.0, 0.0]
    Ad, Bd = mpc.dynamics(0.0, offsets, standing["mass"], standing["inertia"])
    u = np.zeros(12)
    u[2] = 10.0
    x = Ad @ np.zeros(13) + Bd[0] @ u
    inv = np.linalg.inv(standing["inertia"])
    assert_allclose(x[6:9], inv @ np.array([0.0, -1.0, 0.0]) * dt, atol=1e-12)
    assert_allclose(x[0:3], 0.5 * dt * x[6:9], atol=1e-12)
    assert x[1] < 0.0


def test_dynamics_rotate_with_yaw(standing):
    """At yaw ψ the world inertia is R_z I R_zᵀ and the rpy rates are R_zᵀ ω."""
    mpc = ConvexMPC()
    dt = mpc.config.dt_s
    yaw = 0.7
    offsets = np.zeros((1, 4, 3))
    offsets[0, 0] = [0.1, 0.05, -0.2]
    Ad, Bd = mpc.dynamics(yaw, offsets, standing["mass"], standing["inertia"])
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    f = np.array([3.0, -2.0, 40.0])
    torque = np.cross(offsets[0, 0], f)
    inv_world = rz @ np.linalg.inv(standing["inertia"]) @ rz.T
    assert_allclose(Bd[0][6:9, 0:3] @ f, inv_world @ torque * dt, atol=1e-12)
    assert_allclose(Bd[0][9:12, 0:3] @ f, f / standing["mass"] * dt, atol=1e-12)
    omega = np.array([0.3, -0.2, 0.5])
    x = np.zeros(13)
    x[6:9] = omega
    assert_allclose((Ad @ x)[0:3], rz.T @ omega * dt, atol=1e-12)


# -- solutions -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("label", "force_weight", "rel"), [("default", None, 0.05), ("light-reg", 1e-8, 0.005)]
)
def test_standing_supports_the_weight(standing, label, force_weight, rel):
    config = MPCConfig() if force_weight is None else MPCConfig(force_weight=force_weight)
    mpc = ConvexMPC(config)
    problem = make_problem(standing, config)
    sol = mpc.solve(problem)
    assert sol.ok
    assert_forces_feasible(sol.forces_world_n, problem.contact, config)
    weight = standing["mass"] * a1.GRAVITY_M_S2
    first = sol.forces_world_n[0]
    assert first[:, 2].sum() == pytest.approx(weight, rel=rel)
    assert np.abs(first[:, :2].sum(axis=0)).max() < 0.01 * weight
    assert np.all(first[:, 2] > 0.15 * weight)  # shared by the four feet
    assert np.abs(torque_about_com(standing, first)).max() < 0.02 * weight * 0.1
    if label == "light-reg":  # the whole horizon hovers
        assert_allclose(sol.forces_world_n[:, :, 2].sum(axis=1), weight, rtol=rel)


CONSTRAINT_CASES = {
    "stand": dict(t=0.0, trot=False, v_ref=(0.0, 0.0, 0.0), config={}),
    "trot": dict(t=0.05, trot=True, v_ref=(0.5, 0.0, 0.0), config={}),
    "trot-late": dict(t=0.21, trot=True, v_ref=(0.3, -0.2, 0.0), config={}),
    # Asks for 3 m/s at once: the friction pyramid binds.
    "trot-sprint": dict(t=0.05, trot=True, v_ref=(3.0, 0.0, 0.0), config={}),
    # A 20 cm rise with weak feet: the normal-force maximum binds.
    "weak-feet": dict(
        t=0.0, trot=False, v_ref=(0.0, 0.0, 0.0), config=dict(force_max_n=40.0), shift=-0.2
    ),
    # Fall from 10 cm above the reference: the normal-force minimum binds.
    "unload": dict(
        t=0.0, trot=False, v_ref=(0.0, 0.0, 0.0), config=dict(force_min_n=5.0), shift=0.1
    ),
}


@pytest.mark.parametrize("case", list(CONSTRAINT_CASES))
def test_forces_respect_schedule_friction_and_bounds(standing, case):
    spec = CONSTRAINT_CASES[case]
    config = MPCConfig(**spec["config"])
    mpc = ConvexMPC(config)
    contact = trot_schedule(config, spec["t"]) if spec["trot"] else None
    problem = make_problem(
        standing, config, contact, v_ref=spec["v_ref"], com_shift=(0.0, 0.0, spec.get("shift", 0))
    )
    if spec["trot"]:
        assert not problem.contact.all() and problem.contact.any(axis=1).all()
    sol = mpc.solve(problem)
    assert sol.ok
    assert_forces_feasible(sol.forces_world_n, problem.contact, config)
    f = sol.forces_world_n[problem.contact]
    mu = config.friction_coefficient
    if case == "trot-sprint":
        assert np.any(np.abs(f[:, 0]) > mu * f[:, 2] - 1e-6)
    if case == "weak-feet":
        assert np.any(f[:, 2] > config.force_max_n - 1e-6)
    if case == "unload":
        assert np.any(f[:, 2] < config.force_min_n + 1e-6)
    # Solving again gives the same plan (cached templates and inverses are not corrupted).
    again = mpc.solve(problem)
    assert_allclose(again.forces_world_n, sol.forces_world_n, atol=1e-9)


@pytest.mark.parametrize("t", [0.0, 0.05, 0.13])
def test_prediction_is_the_rollout_of_the_returned_forces(standing, t):
    config = MPCConfig()
    mpc = ConvexMPC(config)
    problem = make_problem(
        standing,
        config,
        trot_schedule(config, t),
        rpy=(0.05, -0.03, 0.2),
        v_ref=(0.4, 0.1, 0.0),
        yaw_ref=0.2,
    )
    problem.x0[6:9] = [0.1, -0.2, 0.3]
    problem.x0[9:12] = [0.2, 0.0, -0.1]
    sol = mpc.solve(problem)
    assert sol.ok
    assert sol.predicted_states.shape == (config.horizon, 13)
    Ad, Bd = mpc.dynamics(0.2, problem.foot_offsets_world_m, problem.mass_kg, problem.inertia_base)
    x = problem.x0
    for k in range(config.horizon):
        x = Ad @ x + Bd[k] @ sol.forces_world_n[k].reshape(-1)
        assert_allclose(sol.predicted_states[k], x, atol=1e-9)
    # Tracking: the plan approaches the reference velocity.
    err0 = np.abs(problem.x0[9:11] - problem.x_ref[0, 9:11]).max()
    err_end = np.abs(sol.predicted_states[-1, 9:11] - problem.x_ref[-1, 9:11]).max()
    assert err_end < err0


@pytest.mark.parametrize(("axis", "angle"), [(1, 0.1), (1, -0.1), (0, 0.1), (0, -0.1)])
def test_tilt_produces_a_restoring_torque(standing, axis, angle):
    """Pitch (or roll) error θ: the planned torque about that axis opposes θ."""
    config = MPCConfig()
    rpy = np.zeros(3)
    rpy[axis] = angle
    sol = ConvexMPC(config).solve(make_problem(standing, config, rpy=rpy))
    assert sol.ok
    torque = torque_about_com(standing, sol.forces_world_n[0])
    assert torque[axis] * angle < 0.0
    assert abs(torque[axis]) > 1.0
    assert abs(torque[axis]) > 5 * abs(torque[1 - axis])
    # The predicted tilt shrinks over the horizon.
    assert abs(sol.predicted_states[-1, axis]) < abs(angle)


def test_swing_feet_get_no_force_even_when_needed(standing):
    """Only one foot in stance for the whole horizon: the others stay exactly at zero."""
    config = MPCConfig()
    contact = np.zeros((config.horizon, 4), dtype=bool)
    contact[:, 2] = True
    contact[5:, 1] = True
    sol = ConvexMPC(config).solve(make_problem(standing, config, contact))
    assert sol.ok
    assert_forces_feasible(sol.forces_world_n, contact, config)
    assert np.all(sol.forces_world_n[:, 0] == 0.0) and np.all(sol.forces_world_n[:, 3] == 0.0)
    assert np.all(sol.forces_world_n[:5, 1] == 0.0)
    assert np.all(sol.forces_world_n[5:, 1, 2] >= config.force_min_n - 1e-6)


def test_a_solutions_prediction_ignores_later_changes_to_its_problem_and_pickles_small(standing):
    import pickle

    config = MPCConfig()
    mpc = ConvexMPC(config)
    problem = make_problem(standing, config, trot_schedule(config, 0.1), v_ref=(0.4, 0.0, 0.0))
    sol = mpc.solve(problem)
    twin = mpc.solve(problem)
    problem.x0[9] += 1.0  # the caller reuses its array
    again = mpc.solve(problem)
    assert not np.array_equal(sol.predicted_states, again.predicted_states)
    np.testing.assert_array_equal(sol.predicted_states, twin.predicted_states)
    small = pickle.loads(pickle.dumps(twin))
    np.testing.assert_array_equal(small.predicted_states, twin.predicted_states)
    assert len(pickle.dumps(twin)) < 20_000  # the prediction, not the condensed matrices
