"""The simulated world's own ground truth: a standing A1 on rigid ground and on a soft tile."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from ddouble.robot import a1_constants as a1
from ddouble.robot.types import JointCommand
from ddouble.sim.ground_truth import GROUND
from ddouble.sim.pybullet_world import PyBulletA1, SimConfig
from ddouble.sim.scenario import load_scenario
from ddouble.sim.terrain import RIGID_STIFFNESS_N_M, X_MAX_M

FR = 1
STAND = JointCommand(
    q_des_rad=a1.STAND_JOINT_ANGLES_RAD.copy(),
    kp_nm_per_rad=np.full(a1.N_JOINTS, 80.0),
    kd_nm_s_per_rad=np.full(a1.N_JOINTS, 2.0),
)


def _stand(sim: PyBulletA1, ticks: int = 300) -> None:
    sim.reset()
    for _ in range(ticks):
        sim.step(STAND)


def test_ground_truth_of_a_robot_standing_on_rigid_ground():
    sim = PyBulletA1()
    try:
        _stand(sim)
        gt = sim.ground_truth()
        assert gt.in_contact.all()
        np.testing.assert_array_equal(gt.element, GROUND)
        np.testing.assert_array_equal(gt.c_gt, 0.0)
        np.testing.assert_array_equal(gt.k_gt_n_m, RIGID_STIFFNESS_N_M)
    finally:
        sim.close()


def test_standing_fr_foot_on_a_tile_sinks_it_by_its_load_over_k():
    scenario = load_scenario("semi_fr")
    (tile,) = scenario.terrain.elements
    # Trunk placed so that the FR foot (≈ 0.18 m ahead, 0.13 m right) stands on the tile.
    sim = PyBulletA1(SimConfig(start_xy_m=(1.12, -0.06)), scenario.terrain)
    try:
        _stand(sim, 400)
        feet = sim.foot_positions_world()
        assert tile.contains_xy(*feet[FR, :2])
        assert not any(tile.contains_xy(*feet[i, :2]) for i in (0, 2, 3))
        gt = sim.ground_truth()
        assert gt.in_contact.all()
        assert gt.element[FR] == 0 and (gt.element[[0, 2, 3]] == GROUND).all()
        assert gt.k_gt_n_m[FR] == tile.stiffness_n_m
        (body,) = sim.built_terrain.tiles.values()
        sinking = body.sinking(sim.client)[0]
        assert gt.sinking_m[FR] == sinking and gt.c_gt[FR] == pytest.approx(sinking / X_MAX_M)
        # Statics: the tile carries the foot's load and its own weight.
        load = sim.foot_contact_forces()[FR]
        assert 20.0 < load < 45.0
        assert sinking == pytest.approx((load + tile.mass_kg * 9.81) / tile.stiffness_n_m, rel=0.05)
        # The foot is down in the tile by as much.
        assert feet[FR, 2] - a1.FOOT_RADIUS_M == pytest.approx(-sinking, abs=1.5e-3)
    finally:
        sim.close()


def test_true_base_state_follows_the_physics():
    sim = PyBulletA1()
    try:
        sim.reset()
        pos, quat = sim.start_base_pose()
        sim.set_base_pose(pos + np.array([0.0, 0.0, 1.0]), quat)  # in the air
        before = sim.true_base_state()
        pb.stepSimulation(physicsClientId=sim.client)
        after = sim.true_base_state()
        dt = 1.0 / sim.config.physics_rate_hz
        dv = after.lin_vel_world_m_s - before.lin_vel_world_m_s
        assert dv[2] == pytest.approx(-a1.GRAVITY_M_S2 * dt, rel=1e-3)
    finally:
        sim.close()


def test_motor_torques_are_exactly_the_joint_command_torques():
    # The physics-rate PD loop works on PyBullet's tuples for speed; it must give the very
    # values of JointCommand.torque (the controller's numerics depend on them), clipping
    # and NaN propagation included.
    sim = PyBulletA1()
    rng = np.random.default_rng(0)
    try:
        sim.reset()
        states = pb.getJointStates(sim.robot_id, sim.joint_ids, physicsClientId=sim.client)
        q = np.array([s[0] for s in states])
        dq = np.array([s[1] for s in states])
        for k in range(200):
            arrays = [rng.normal(size=a1.N_JOINTS) * 30.0 for _ in range(5)]
            if k % 10 == 0:
                arrays[2][k % a1.N_JOINTS] = np.nan
            cmd = JointCommand(*arrays)
            expected = cmd.torque(q, dq, a1.TORQUE_LIMIT_NM)
            got = np.array(sim._motor_torques(cmd, a1.TORQUE_LIMIT_NM))
            assert np.array_equal(got, expected, equal_nan=True)
    finally:
        sim.close()
