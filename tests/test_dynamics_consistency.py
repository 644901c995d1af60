"""Floating-base dynamics: pinocchio against PyBullet, and the WBC's physical consistency."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest
from numpy.testing import assert_allclose

from ddouble.control.wbc import WBCConfig, WBCTargets, WholeBodyController
from ddouble.robot import a1_constants as a1
from ddouble.robot.types import quat_to_matrix
from ddouble.sim.pybullet_world import PyBulletA1

AIR_POS = np.array([0.0, 0.0, 3.0])  # far above the ground: no contact


def _undamp(world: PyBulletA1) -> None:
    """Remove PyBullet's default velocity damping (0.04 on every body) from the robot."""
    c, rid = world.client, world.robot_id
    for link in range(-1, pb.getNumJoints(rid, physicsClientId=c)):
        pb.changeDynamics(rid, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)


@pytest.fixture(scope="module")
def air_sim() -> Iterator[PyBulletA1]:
    """A world whose robot has rigid-body dynamics only (no extra velocity damping)."""
    world = PyBulletA1()
    world.reset()
    _undamp(world)
    yield world
    world.close()


def _one_step_accelerations(
    world: PyBulletA1, place, quat, q, v, tau
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Put the robot in the air at (q, v), apply τ for one physics step, difference velocities.

    Returns world-frame base-origin linear and angular accelerations and joint accelerations.
    ``v`` is pinocchio's velocity (base linear/angular in the base frame).
    """
    c, rid = world.client, world.robot_id
    place(world, AIR_POS, quat, q, v[6:])
    rot = quat_to_matrix(quat)
    omega = rot @ v[3:6]
    com = np.array(pb.getBasePositionAndOrientation(rid, physicsClientId=c)[0])
    v_com = rot @ v[0:3] + np.cross(omega, com - AIR_POS)
    pb.resetBaseVelocity(rid, v_com.tolist(), omega.tolist(), physicsClientId=c)
    pb.setJointMotorControlArray(
        rid, world.joint_ids, pb.TORQUE_CONTROL, forces=list(tau), physicsClientId=c
    )
    before = world.true_base_state()
    dq0 = np.array([s[1] for s in pb.getJointStates(rid, world.joint_ids, physicsClientId=c)])
    pb.stepSimulation(physicsClientId=c)
    after = world.true_base_state()
    dq1 = np.array([s[1] for s in pb.getJointStates(rid, world.joint_ids, physicsClientId=c)])
    dt = 1.0 / world.config.physics_rate_hz
    return (
        (after.lin_vel_world_m_s - before.lin_vel_world_m_s) / dt,
        (after.ang_vel_world_rad_s - before.ang_vel_world_rad_s) / dt,
        (dq1 - dq0) / dt,
    )


def _random_flight_state(rng, random_quat, base_motion: bool):
    q = a1.STAND_JOINT_ANGLES_RAD + rng.uniform(-0.4, 0.4, 12)
    quat = random_quat(rng)
    v = np.zeros(18)
    v[6:] = rng.uniform(-3.0, 3.0, 12)
    if base_motion:
        v[0:3] = rng.uniform(-0.5, 0.5, 3)
        v[3:6] = rng.uniform(-1.0, 1.0, 3)
    tau = rng.uniform(-5.0, 5.0, 12)
    return q, quat, v, tau


def _expected_world_accelerations(rot, v, dv):
    """Classical base-origin acceleration and angular acceleration (world) from pinocchio's."""
    lin = rot @ (dv[0:3] + np.cross(v[3:6], v[0:3]))
    return lin, rot @ dv[3:6]


@pytest.mark.parametrize(("seed", "base_motion"), [(0, False), (1, False), (2, True), (3, True)])
def test_aba_matches_pybullet_in_flight(model, air_sim, place, random_quat, seed, base_motion):
    rng = np.random.default_rng(seed)
    q, quat, v, tau = _random_flight_state(rng, random_quat, base_motion)
    lin_pb, ang_pb, ddq_pb = _one_step_accelerations(air_sim, place, quat, q, v, tau)

    config = model.configuration(AIR_POS, quat, q)
    dv = pin.aba(model.model, model.data, config, v, np.r_[np.zeros(6), tau])
    rot = quat_to_matrix(quat)
    lin, ang = _expected_world_accelerations(rot, v, dv)
    scale = np.abs(dv[6:]).max()
    assert scale > 50.0  # the test is not vacuous: joints accelerate hard
    assert_allclose(ddq_pb, dv[6:], atol=1e-6 * scale)
    assert_allclose(ang_pb, ang, atol=1e-6 * np.abs(ang).max() + 1e-4)
    # One explicit step moves the CoM lever arm: O(dt) error on the origin's acceleration.
    assert_allclose(lin_pb, lin, atol=1e-3 * np.abs(lin).max() + 2e-3)
    # Free flight: the centre of mass falls at g whatever the joints do.
    pin.centerOfMass(model.model, model.data, config, v, dv)
    assert_allclose(model.data.acom[0], [0.0, 0.0, -a1.GRAVITY_M_S2], atol=1e-9)


@pytest.mark.parametrize("seed", [4, 5])
def test_snapshot_dynamics_match_pybullet_in_flight(model, air_sim, place, random_quat, seed):
    """dv = M⁻¹ (Sᵀτ − h) from ``A1Model.update`` (what the WBC uses) is PyBullet's."""
    rng = np.random.default_rng(seed)
    q, quat, v, tau = _random_flight_state(rng, random_quat, base_motion=True)
    lin_pb, ang_pb, ddq_pb = _one_step_accelerations(air_sim, place, quat, q, v, tau)
    rot = quat_to_matrix(quat)
    snap = model.update(quat, q, rot @ v[0:3], v[3:6], v[6:])
    dv = np.linalg.solve(snap.mass_matrix, np.r_[np.zeros(6), tau] - snap.nonlinear_effects)
    lin, ang = _expected_world_accelerations(rot, v, dv)
    scale = np.abs(dv[6:]).max()
    assert_allclose(ddq_pb, dv[6:], atol=1e-6 * scale)
    assert_allclose(ang_pb, ang, atol=1e-6 * np.abs(ang).max() + 1e-4)
    assert_allclose(lin_pb, lin, atol=1e-3 * np.abs(lin).max() + 2e-3)


def test_simulated_robot_has_no_extra_velocity_damping(sim, place):
    """In free flight with zero torque the CoM accelerates at exactly g."""
    sim.reset()
    place(sim, AIR_POS, np.array([0.0, 0.0, 0.0, 1.0]), a1.STAND_JOINT_ANGLES_RAD)
    c, rid = sim.client, sim.robot_id
    pb.resetBaseVelocity(rid, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=c)
    pb.setJointMotorControlArray(
        rid, sim.joint_ids, pb.TORQUE_CONTROL, forces=[0.0] * 12, physicsClientId=c
    )
    v0 = np.array(pb.getBaseVelocity(rid, physicsClientId=c)[0])
    pb.stepSimulation(physicsClientId=c)
    v1 = np.array(pb.getBaseVelocity(rid, physicsClientId=c)[0])
    acc = (v1 - v0) * sim.config.physics_rate_hz
    assert_allclose(acc, [0.0, 0.0, -a1.GRAVITY_M_S2], atol=1e-3)


# -- whole-body control --------------------------------------------------------------------
def _standing_snapshot(model, rng=None):
    """Snapshot at the standing pose; with ``rng``, a slightly perturbed moving state."""
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    q = a1.STAND_JOINT_ANGLES_RAD.copy()
    lin, gyro, dq = np.zeros(3), np.zeros(3), np.zeros(12)
    if rng is not None:
        rpy = rng.uniform(-0.1, 0.1, 3)
        quat = np.array(pb.getQuaternionFromEuler(rpy))
        q += rng.uniform(-0.1, 0.1, 12)
        lin, gyro, dq = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.5, 0.5, 3), rng.normal(0, 1, 12)
    return model.update(quat, q, lin, gyro, dq)


WEIGHT = 12.458 * 9.81

WBC_CASES = {
    "stand": dict(
        stance=[True] * 4, base_acc=[0.0, 0.0, 0.0], ang_acc=[0.0, 0.0, 0.0], moving=False
    ),
    "stand-moving": dict(
        stance=[True] * 4, base_acc=[0.5, -0.3, 1.0], ang_acc=[1.0, -2.0, 0.5], moving=True
    ),
    "trot-pair": dict(
        stance=[True, False, False, True],
        base_acc=[0.3, 0.0, 0.0],
        ang_acc=[0.0, 0.0, 0.0],
        moving=True,
    ),
    "three-legs": dict(
        stance=[True, True, False, True],
        base_acc=[0.0, 0.0, 0.0],
        ang_acc=[0.0, 0.0, 0.0],
        moving=False,
    ),
    # Far beyond the motors (and the friction cone): the limits must bind.
    "jump": dict(
        stance=[True] * 4,
        base_acc=[20.0, 0.0, 5.0],
        ang_acc=[0.0, 0.0, 0.0],
        moving=False,
        force=[150.0, 0.0, 190.0],
    ),
    # The same with weaker motors, so that the torque limits bind.
    "jump-weak-motors": dict(
        stance=[True] * 4,
        base_acc=[20.0, 0.0, 5.0],
        ang_acc=[0.0, 0.0, 0.0],
        moving=False,
        force=[150.0, 0.0, 190.0],
        config=dict(torque_limit_nm=12.0),
    ),
}


@pytest.mark.parametrize("case", list(WBC_CASES))
def test_wbc_solution_is_physically_consistent(model, case):
    spec = WBC_CASES[case]
    rng = np.random.default_rng(3) if spec["moving"] else None
    snap = _standing_snapshot(model, rng)
    stance = np.array(spec["stance"])
    cfg = WBCConfig(**spec.get("config", {}))
    wbc = WholeBodyController(cfg)
    forces = np.zeros((4, 3))
    forces[stance] = spec.get("force", [0.0, 0.0, WEIGHT / stance.sum()])
    foot_acc = np.zeros((4, 3))
    foot_acc[~stance] = [0.5, 0.0, 2.0]
    targets = WBCTargets(
        stance, forces, np.array(spec["base_acc"]), np.array(spec["ang_acc"]), foot_acc
    )
    res = wbc.solve(snap, targets)
    assert res.ok
    assert np.all(np.isfinite(res.tau_nm)) and np.all(np.isfinite(res.dv))
    assert res.tau_nm.shape == (12,) and res.dv.shape == (18,)
    assert np.all(np.abs(res.tau_nm) <= cfg.torque_limit_nm + 1e-9)
    assert np.all(np.abs(res.tau_nm) <= a1.TORQUE_LIMIT_NM)

    f = res.forces_world_n
    mu = cfg.friction_coefficient
    assert np.all(f[~stance] == 0.0)
    fs = f[stance]
    tol = 1e-6
    assert np.all(fs[:, 2] >= -tol)
    assert np.all(fs[:, 2] <= cfg.force_max_n + tol)
    assert np.all(np.abs(fs[:, 0]) <= mu * fs[:, 2] + tol)
    assert np.all(np.abs(fs[:, 1]) <= mu * fs[:, 2] + tol)

    M, h, J = snap.mass_matrix, snap.nonlinear_effects, snap.foot_jacobian_world
    jtf = sum(J[i].T @ f[i] for i in range(a1.N_LEGS))
    assert_allclose(M[:6] @ res.dv + h[:6], jtf[:6], atol=1e-6)
    assert_allclose(res.tau_nm, M[6:] @ res.dv + h[6:] - jtf[6:], atol=1e-6)
    if case.startswith("jump"):  # the friction cone binds (fx asked for is 150 N)
        assert np.any(np.abs(fs[:, 0]) > mu * fs[:, 2] - 1e-3)
    if case == "jump-weak-motors":
        assert np.abs(res.tau_nm).max() > cfg.torque_limit_nm - 1e-3  # limits are active
    # Stance feet barely accelerate (a heavily weighted task).
    stance_acc = np.einsum("lij,j->li", J[stance], res.dv) + snap.foot_drift_world_m_s2[stance]
    assert np.abs(stance_acc).max() < (2.0 if case.startswith("jump") else 0.5)


def test_wbc_standing_holds_the_robot_still(model):
    """Consistent targets at rest: no acceleration, the weight shared by the four feet."""
    snap = _standing_snapshot(model)
    forces = np.tile([0.0, 0.0, WEIGHT / 4], (4, 1))
    targets = WBCTargets(np.ones(4, bool), forces, np.zeros(3), np.zeros(3), np.zeros((4, 3)))
    res = WholeBodyController().solve(snap, targets)
    assert res.ok
    assert np.abs(res.dv).max() < 0.3
    assert res.forces_world_n[:, 2].sum() == pytest.approx(WEIGHT, rel=0.01)
    assert np.all(res.forces_world_n[:, 2] > 0.2 * WEIGHT / 4)
    # The knees carry the weight, all four the same way.
    knees = res.tau_nm[2::3]
    assert np.all(np.abs(knees) > 1.0)
    assert len(set(np.sign(knees))) == 1
