"""The MuJoCo A1 (the second physics engine): model, closed loop, soft tiles, ground truth.

Every test needs the optional ``mujoco`` extra and is skipped without it.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from ddouble.control.controller import Controller
from ddouble.robot import a1_constants as a1
from ddouble.robot.types import Command, JointCommand
from ddouble.sim import mujoco_world as mw
from ddouble.sim.mujoco_world import MuJoCoA1
from ddouble.sim.pybullet_world import SimConfig
from ddouble.sim.scenario import load_scenario, scenario_dir
from ddouble.sim.terrain import (
    Box,
    Incline,
    Pit,
    SoftTile,
    Terrain,
    ideal_terrain,
    static_sinking,
)

mujoco = pytest.importorskip(
    "mujoco", reason="needs the mujoco extra: pip install 'ddouble[mujoco]'"
)

RATE = 500.0
G = a1.GRAVITY_M_S2


def _run(world: MuJoCoA1, duration_s: float, command_at, on_tick=None) -> np.ndarray:
    """Drive ``world`` with the unchanged controller; return the true trunk origins (n, 3)."""
    controller = Controller()
    state = world.reset()
    n = round(duration_s * world.control_rate_hz)
    positions = np.empty((n, 3))
    for k in range(n):
        t = k / world.control_rate_hz
        cmd = controller.step(state, command_at(t), t)
        assert not cmd.damping, f"controller fell back to damping at t={t:.3f}: {cmd.reason}"
        state = world.step(cmd)
        positions[k] = world.true_base_state().position_world_m
        if on_tick is not None:
            on_tick(world, t)
    return positions


def _hold_stand(world: MuJoCoA1, duration_s: float) -> None:
    """Hold the stand pose with stiff joint PD (no controller)."""
    cmd = JointCommand(
        q_des_rad=a1.STAND_JOINT_ANGLES_RAD.copy(),
        kp_nm_per_rad=np.full(a1.N_JOINTS, 80.0),
        kd_nm_s_per_rad=np.full(a1.N_JOINTS, 2.0),
    )
    for _ in range(round(duration_s * world.control_rate_hz)):
        world.step(cmd)


# -- model ---------------------------------------------------------------------------------
def test_model_comes_from_the_urdf(model):
    world = MuJoCoA1()
    try:
        state = world.reset()
        m = world.model
        assert world.robot_mass_kg == pytest.approx(a1.TOTAL_MASS_KG, abs=1e-6)
        assert world.robot_mass_kg == pytest.approx(model.mass_kg, abs=1e-6)
        # No joint damping, armature or friction loss (none in the URDF, none added).
        assert np.all(m.dof_damping == 0.0)
        assert np.all(m.dof_armature == 0.0)
        assert np.all(m.dof_frictionloss == 0.0)
        # Leg / joint order and the stand pose of the reset.
        assert np.allclose(state.q_rad, a1.STAND_JOINT_ANGLES_RAD)
        true = world.true_base_state()
        expected = model.foot_positions_world(true.position_world_m, true.quat_xyzw, state.q_rad)
        np.testing.assert_allclose(world.foot_positions_world(), expected, atol=1e-6)
        # Feet start just above the ground, the trunk at rest and level.
        assert np.all(np.abs(world.foot_positions_world()[:, 2] - a1.FOOT_RADIUS_M - 1e-3) < 1e-6)
        np.testing.assert_allclose(true.quat_xyzw, [0, 0, 0, 1], atol=1e-12)
    finally:
        world.close()


def test_kinematics_and_mass_matrix_match_pinocchio(model, random_quat):
    """At random poses: foot positions and the joint-space inertia M(q) equal pinocchio's,
    so every URDF mass, centre of mass and inertia made it into MuJoCo."""
    world = MuJoCoA1()
    world.reset()
    rng = np.random.default_rng(3)
    m, d = world.model, world.data
    dof = np.concatenate([np.arange(6), world._dof_adr])  # our velocity order in MuJoCo's
    try:
        for _ in range(5):
            pos = rng.uniform(-1, 1, 3)
            quat = random_quat(rng)
            q = rng.uniform(a1.JOINT_LOWER_RAD, a1.JOINT_UPPER_RAD)
            world.set_configuration(pos, quat, q)
            expected = model.foot_positions_world(pos, quat, q)
            np.testing.assert_allclose(world.foot_positions_world(), expected, atol=1e-6)
            true = world.true_base_state()
            np.testing.assert_allclose(true.position_world_m, pos, atol=1e-12)
            assert abs(abs(np.dot(true.quat_xyzw, quat)) - 1.0) < 1e-12
            # MuJoCo's free joint velocity is (v world, ω body), pinocchio's (v body, ω body).
            full = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, full)
            m_mj = full[np.ix_(dof, dof)]
            snap = model.update(quat, q, np.zeros(3), np.zeros(3), np.zeros(a1.N_JOINTS))
            t = np.eye(m_mj.shape[0])
            t[:3, :3] = snap.rotation_world_base
            m_pin = np.triu(snap.mass_matrix) + np.triu(snap.mass_matrix, 1).T
            np.testing.assert_allclose(t.T @ m_mj @ t, m_pin, atol=1e-6)
    finally:
        world.close()


def test_missing_mujoco_gives_an_actionable_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ImportError, match=r"pip install 'ddouble\[mujoco\]'"):
        MuJoCoA1()


# -- terrain ---------------------------------------------------------------------------------
def _ray_height(world: MuJoCoA1, x: float, y: float) -> float:
    """Height of the first terrain geom (group 0: not the robot, not grass) below (x, y)."""
    geomid = np.zeros(1, dtype=np.int32)
    group = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
    top = 2.0
    dist = mujoco.mj_ray(
        world.model,
        world.data,
        np.array([x, y, top]),
        np.array([0, 0, -1.0]),
        group,
        1,
        -1,
        geomid,
    )
    assert dist >= 0, f"nothing below ({x}, {y})"
    return top - dist


@pytest.mark.parametrize("name", sorted(p.stem for p in scenario_dir().glob("*.toml")))
def test_terrain_surfaces_are_where_the_terrain_says(name):
    """Rays cast down onto every shipped scenario's MuJoCo world (and its ideal twin) hit the
    nominal surface; an open pit's floor is at −depth (grass has no collision), unless
    another element stands in it there (a stepping stone)."""
    terrain = load_scenario(name).terrain
    for t in (terrain, ideal_terrain(terrain)):
        world = MuJoCoA1(terrain=t)
        world.reset()
        try:
            assert _ray_height(world, -0.5, 0.3) == pytest.approx(0.0, abs=1e-9)
            for e in t.elements:
                points = _sample_points(e)
                for x, y in points:
                    expected = t.nominal_height(x, y)
                    if isinstance(e, Pit) and e.cover is None:
                        inside = [o.surface_height(x, y) for o in t.elements if o is not e]
                        inside = [h for h in inside if h is not None]
                        expected = max(inside) if inside else -e.depth_m
                    assert _ray_height(world, x, y) == pytest.approx(expected, abs=1e-6), (e, x, y)
        finally:
            world.close()


def test_the_missing_stepping_stone_is_a_hole_in_the_real_world_and_ground_in_the_doubles():
    terrain = load_scenario("stepping_stone_missing").terrain
    for t, missing, stone in ((terrain, -0.3, 0.0), (ideal_terrain(terrain), 0.0, 0.0)):
        world = MuJoCoA1(terrain=t)
        world.reset()
        try:
            assert _ray_height(world, 1.05, -0.15) == pytest.approx(missing, abs=1e-6)
            assert _ray_height(world, 1.05, 0.15) == pytest.approx(stone, abs=1e-6)
        finally:
            world.close()


def _sample_points(e) -> list[tuple[float, float]]:
    if isinstance(e, Incline):
        c, s = math.cos(e.yaw_rad), math.sin(e.yaw_rad)
        us = [0.1, e.length_m / 2, e.length_m - 0.05, e.length_m + e.plateau_m / 2]
        return [(e.start_xy_m[0] + c * u, e.start_xy_m[1] + s * u) for u in us]
    cx, cy = e.center_xy_m
    size = e.size_m if isinstance(e, Box) else e.size_xy_m
    return [(cx, cy), (cx + 0.4 * size[0], cy - 0.4 * size[1])]


def test_every_element_kind_builds():
    """Box, incline, raised / tilted / flush tiles and a covered, grassed pit in one world."""
    terrain = Terrain(
        elements=(
            Box(center_xy_m=(2.0, 1.0)),
            Incline(start_xy_m=(4.0, 0.0), yaw_rad=0.5),
            SoftTile(center_xy_m=(2.0, -1.0), flush=False, surface_height_m=0.05),
            SoftTile(center_xy_m=(3.0, -1.0), flush=False, surface_height_m=0.1, tilt_deg=5.0),
            SoftTile(center_xy_m=(1.5, 1.5)),
            Pit(center_xy_m=(-2.0, 0.0), cover=SoftTile(stiffness_n_m=800.0)),
        )
    )
    world = MuJoCoA1(terrain=terrain)
    try:
        world.reset()
        built = world.built_terrain
        assert len(built.tiles) == 4
        assert len(built.grass_geom_ids) == 1
        assert set(built.element_of_geom.values()) == {-1, 0, 1, 2, 3, 4, 5}
        # The covered pit looks flat; the tilted mat's surface falls along +x.
        assert _ray_height(world, -2.0, 0.0) == pytest.approx(0.0, abs=1e-6)
        # (Its top face is th/2 (1/cos a − 1) = 8e-5 m above the nominal surface, exactly
        # as the PyBullet tile built by ddouble.sim.terrain.)
        assert _ray_height(world, 3.1, -1.0) == pytest.approx(
            0.1 - 0.1 * math.tan(math.radians(5.0)), abs=1e-4
        )
    finally:
        world.close()


def test_static_load_sinks_a_soft_tile():
    """A free block resting on a raised MuJoCo tile sinks it by (m + m_tile) g / k (2 %)."""
    tile = SoftTile(
        center_xy_m=(0.0, 0.0),
        flush=False,
        surface_height_m=0.2,
        stiffness_n_m=3000.0,
        damping_n_s_m=60.0,
    )
    spec = mujoco.MjSpec()
    mw.configure_options(spec, 1000.0)
    layout = mw.add_terrain(spec, Terrain(elements=(tile,)))
    load_kg = 5.0
    block = spec.worldbody.add_body(name="load", pos=[0.0, 0.0, 0.2 + 0.05 + 1e-3])
    block.add_freejoint()
    block.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.05, 0.05, 0.05],
        mass=load_kg,
        contype=0,
        conaffinity=1,
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    built = layout.bind(model)
    (mj_tile,) = built.tiles.values()
    for _ in range(3000):
        built.apply_springs(data)
        mujoco.mj_step(model, data)
    sinking, speed = mj_tile.sinking(data)
    expected = (load_kg + tile.mass_kg) * G / tile.stiffness_n_m
    assert expected == pytest.approx(static_sinking(tile, load_kg))
    assert sinking == pytest.approx(expected, rel=0.02)
    assert abs(speed) < 1e-3


def test_a1_standing_on_a_flush_tile_sinks_it_by_its_weight():
    """All four feet on one flush tile: the A1 (12.458 kg) sinks it (M + m_tile) g / k."""
    tile = SoftTile(center_xy_m=(0.0, 0.0), size_xy_m=(0.8, 0.6), stiffness_n_m=8000.0)
    world = MuJoCoA1(terrain=Terrain(elements=(tile,)))
    try:
        world.reset()
        _hold_stand(world, 2.0)
        (mj_tile,) = world.built_terrain.tiles.values()
        sinking = mj_tile.sinking(world.data)[0]
        expected = (world.robot_mass_kg + tile.mass_kg) * G / tile.stiffness_n_m
        assert sinking == pytest.approx(expected, rel=0.02)
        # The feet carry the weight, and the ground truth sees the tile under every foot.
        assert world.foot_contact_forces().sum() == pytest.approx(world.robot_mass_kg * G, rel=0.02)
        gt = world.ground_truth()
        assert np.all(gt.in_contact) and np.all(gt.element == 0)
        np.testing.assert_allclose(gt.sinking_m, sinking)
        np.testing.assert_allclose(gt.k_gt_n_m, tile.stiffness_n_m)
    finally:
        world.close()


# -- closed loop with the unchanged controller ---------------------------------------------
@pytest.mark.slow
def test_controller_stands_still_on_mujoco():
    world = MuJoCoA1()
    try:
        pos = _run(world, 2.0, lambda t: Command())
    finally:
        world.close()
    assert np.all(pos[:, 2] > 0.2)
    drift = np.linalg.norm(pos[:, :2] - pos[0, :2], axis=1)
    assert drift.max() < 0.02
    assert np.abs(pos[-250:, 2] - a1.NOMINAL_BODY_HEIGHT_M).max() < 0.01


@pytest.mark.slow
def test_controller_trots_on_mujoco():
    """Stand 0.5 s, then trot 4 s at 0.5 m/s: no fall, > 1 m forward, about the speed."""
    stand_s, walk_s, vx = 0.5, 4.0, 0.5
    world = MuJoCoA1()
    try:
        pos = _run(world, stand_s + walk_s, lambda t: Command(vx_m_s=vx if t >= stand_s else 0.0))
        assert world.foot_contact_forces().shape == (4,)
    finally:
        world.close()
    assert np.all(pos[:, 2] > 0.2)
    start = round(stand_s * RATE)
    assert pos[-1, 0] - pos[start, 0] > 1.0
    last_second = pos[-round(RATE) :]
    assert (last_second[-1, 0] - last_second[0, 0]) / (1.0 - 1.0 / RATE) == pytest.approx(
        vx, abs=0.1
    )
    assert abs(pos[-1, 1] - pos[start, 1]) < 0.1


@pytest.mark.slow
def test_semi_fr_ground_truth_labels_the_front_right_foot():
    """semi_fr on MuJoCo: the FR foot steps on the soft tile, which sinks under it."""
    scenario = load_scenario("semi_fr")
    config = SimConfig(start_xy_m=scenario.start_xy_m, start_yaw_rad=scenario.start_yaw_rad)
    world = MuJoCoA1(config, scenario.terrain)
    tile = scenario.terrain.elements[0]
    log = []

    def record(w, t):
        log.append(w.ground_truth())

    try:
        _run(world, 3.2, scenario.command_at, record)
    finally:
        world.close()
    c_gt = np.array([g.c_gt for g in log])
    element = np.array([g.element for g in log])
    k_gt = np.array([g.k_gt_n_m for g in log])
    fr = a1.LEGS.index("FR")
    on_tile = element[:, fr] == 0
    assert on_tile.any()
    assert c_gt[:, fr].max() > 0.0
    # A trotting foot (about half the weight) sinks a k = 4905 N/m tile by 1-3 cm.
    assert 0.05 < c_gt[:, fr].max() < 0.4
    np.testing.assert_allclose(k_gt[on_tile, fr], tile.stiffness_n_m)
    # The left feet never touch it.
    assert np.all(c_gt[:, [a1.LEGS.index("FL"), a1.LEGS.index("RL")]] == 0.0)
