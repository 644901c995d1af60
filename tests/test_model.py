"""The pinocchio A1 model against PyBullet, finite differences and independent formulas."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest
from numpy.testing import assert_allclose

from ddouble.robot import a1_constants as a1
from ddouble.robot.model import A1Model, leg_forward_kinematics, leg_inverse_kinematics
from ddouble.robot.types import quat_to_matrix, quat_to_rpy

SEEDS = range(5)
STAND_QUAT = np.array([0.0, 0.0, 0.0, 1.0])


def _random_joints(rng: np.random.Generator, margin: float = 0.05) -> np.ndarray:
    return rng.uniform(a1.JOINT_LOWER_RAD + margin, a1.JOINT_UPPER_RAD - margin)


def _random_pose(rng, random_quat) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-1.0, 1.0, 3) + np.array([0.0, 0.0, 1.0]), random_quat(rng)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _snapshot(model: A1Model, quat, q, v=None):
    """``model.update`` from a pinocchio velocity (18,) given in pinocchio's conventions."""
    v = np.zeros(18) if v is None else v
    rot = quat_to_matrix(quat / np.linalg.norm(quat))
    return model.update(quat, q, rot @ v[0:3], v[3:6], v[6:])


# -- constants ---------------------------------------------------------------------------
def test_total_mass(model, sim):
    assert model.mass_kg == pytest.approx(12.458, abs=1e-9)
    assert a1.TOTAL_MASS_KG == pytest.approx(model.mass_kg, abs=1e-9)
    # PyBullet's bodies, summed independently of pinocchio.
    c = sim.client
    masses = [pb.getDynamicsInfo(sim.robot_id, -1, physicsClientId=c)[0]]
    masses += [
        pb.getDynamicsInfo(sim.robot_id, link, physicsClientId=c)[0]
        for link in range(pb.getNumJoints(sim.robot_id, physicsClientId=c))
    ]
    assert sum(masses) == pytest.approx(12.458, abs=1e-9)


def test_joint_limits_match_urdf(model):
    assert_allclose(a1.JOINT_LOWER_RAD, model.model.lowerPositionLimit[7:], atol=1e-9)
    assert_allclose(a1.JOINT_UPPER_RAD, model.model.upperPositionLimit[7:], atol=1e-9)
    assert_allclose(a1.JOINT_VELOCITY_LIMIT_RAD_S, model.model.velocityLimit[6:], atol=1e-9)
    assert np.all(a1.STAND_JOINT_ANGLES_RAD > a1.JOINT_LOWER_RAD)
    assert np.all(a1.STAND_JOINT_ANGLES_RAD < a1.JOINT_UPPER_RAD)


def test_joint_limits_match_pybullet(sim):
    for k, j in enumerate(sim.joint_ids):
        info = pb.getJointInfo(sim.robot_id, j, physicsClientId=sim.client)
        assert info[1].decode() == a1.JOINT_NAMES[k]
        assert info[8] == pytest.approx(a1.JOINT_LOWER_RAD[k], abs=1e-9)
        assert info[9] == pytest.approx(a1.JOINT_UPPER_RAD[k], abs=1e-9)


def test_leg_order_and_geometry(model):
    """FL, FR, RL, RR: front legs at +x, left legs at +y (base frame, standing pose)."""
    feet = model.foot_positions_world(np.zeros(3), STAND_QUAT, a1.STAND_JOINT_ANGLES_RAD)
    assert_allclose(np.sign(feet[:, 0]), [1, 1, -1, -1])
    assert_allclose(np.sign(feet[:, 1]), [1, -1, 1, -1])
    assert np.all(feet[:, 2] < -0.2)
    assert_allclose(np.sign(a1.HIP_OFFSETS_IN_BASE_M[:, :2]), np.sign(feet[:, :2]))
    assert_allclose(np.sign(a1.LEG_SIDE_SIGN), np.sign(feet[:, 1]))


# -- forward kinematics ------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_foot_positions_match_pybullet(model, sim, place, random_quat, seed):
    rng = np.random.default_rng(seed)
    q = _random_joints(rng)
    pos, quat = _random_pose(rng, random_quat)
    place(sim, pos, quat, q)
    expected = sim.foot_positions_world()
    assert_allclose(model.foot_positions_world(pos, quat, q), expected, atol=1e-6)
    # The simulator reports the trunk origin it was given (it stores the CoM pose).
    true = sim.true_base_state()
    assert_allclose(true.position_world_m, pos, atol=1e-6)
    assert_allclose(true.quat_xyzw, quat, atol=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_analytic_leg_kinematics_match_model(model, random_quat, seed):
    rng = np.random.default_rng(seed)
    q = _random_joints(rng)
    pos, quat = _random_pose(rng, random_quat)
    rot = quat_to_matrix(quat)
    feet = model.foot_positions_world(pos, quat, q)
    for leg in range(a1.N_LEGS):
        in_base = leg_forward_kinematics(leg, q[3 * leg : 3 * leg + 3])
        assert_allclose(pos + rot @ in_base, feet[leg], atol=1e-9)
    snap = model.update(quat, q, np.zeros(3), np.zeros(3), np.zeros(12))
    assert_allclose(snap.foot_offset_world_m, feet - pos, atol=1e-9)
    assert_allclose(snap.rotation_world_base, rot, atol=1e-12)


# -- Jacobians -----------------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_foot_jacobian_matches_finite_differences(model, random_quat, seed):
    """All 18 columns, with base perturbations along pinocchio's local free-flyer motion."""
    rng = np.random.default_rng(seed)
    q = _random_joints(rng)
    pos, quat = _random_pose(rng, random_quat)
    config = model.configuration(pos, quat, q)
    J = _snapshot(model, quat, q).foot_jacobian_world  # (4, 3, 18)
    eps = 1e-6
    fd = np.empty_like(J)
    for i in range(model.nv):
        dv = np.zeros(model.nv)
        dv[i] = eps
        plus = pin.integrate(model.model, config, dv)
        minus = pin.integrate(model.model, config, -dv)
        fd[:, :, i] = (
            model.foot_positions_world(plus[:3], plus[3:7], plus[7:])
            - model.foot_positions_world(minus[:3], minus[3:7], minus[7:])
        ) / (2 * eps)
    assert_allclose(J, fd, atol=1e-7)
    # Each foot depends on its own leg's joints only.
    for leg in range(a1.N_LEGS):
        others = [6 + k for k in range(12) if k // 3 != leg]
        assert np.all(J[leg][:, others] == 0.0)


@pytest.mark.parametrize("seed", SEEDS)
def test_foot_jacobian_base_columns_closed_form(model, random_quat, seed):
    """v_foot = R v_b + (R ω_b) × (p_foot − p_base): columns R and −[p_foot − p_base]× R."""
    rng = np.random.default_rng(seed)
    q = _random_joints(rng)
    quat = random_quat(rng)
    snap = _snapshot(model, quat, q)
    rot = snap.rotation_world_base
    for leg in range(a1.N_LEGS):
        J = snap.foot_jacobian_world[leg]
        assert_allclose(J[:, 0:3], rot, atol=1e-12)
        assert_allclose(J[:, 3:6], -_skew(snap.foot_offset_world_m[leg]) @ rot, atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_foot_jacobian_matches_pybullet(model, sim, place, random_quat, seed):
    """Joint columns against ``calculateJacobian`` (mapped by joint index, not leg order).

    For a floating base PyBullet returns (3, 6 + 12) with the base columns first and the
    joint columns in its own u-index order, expressed in the base's *inertial* frame.
    """
    rng = np.random.default_rng(seed)
    q = _random_joints(rng)
    pos, quat = _random_pose(rng, random_quat)
    place(sim, pos, quat, q)
    c, rid = sim.client, sim.robot_id
    movable = [
        j
        for j in range(pb.getNumJoints(rid, physicsClientId=c))
        if pb.getJointInfo(rid, j, physicsClientId=c)[2] != pb.JOINT_FIXED
    ]
    q_pb = [s[0] for s in pb.getJointStates(rid, movable, physicsClientId=c)]
    column = {j: pb.getJointInfo(rid, j, physicsClientId=c)[4] for j in movable}  # u-index
    cols = [column[j] for j in sim.joint_ids]
    assert sorted(cols) == list(range(6, 18))
    _, com_quat = pb.getBasePositionAndOrientation(rid, physicsClientId=c)
    r_inertial = np.array(pb.getMatrixFromQuaternion(com_quat)).reshape(3, 3)
    zeros = [0.0] * len(movable)
    J = _snapshot(model, quat, q).foot_jacobian_world
    for leg, link in enumerate(sim.foot_link_ids):
        state = pb.getLinkState(rid, link, physicsClientId=c)
        local_point = pb.invertTransform(state[2], state[3])[0]  # link origin, CoM frame
        lin, _ang = pb.calculateJacobian(
            rid, link, list(local_point), q_pb, zeros, zeros, physicsClientId=c
        )
        lin = np.array(lin)
        assert lin.shape == (3, 18)
        assert_allclose(r_inertial @ lin[:, cols], J[leg][:, 6:], atol=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_foot_drift_matches_finite_differences(model, random_quat, seed):
    """J̇v = d/dt [J(q(t)) v] along q(t) = q ⊕ v t (constant pinocchio velocity)."""
    rng = np.random.default_rng(seed)
    q = _random_joints(rng, margin=0.2)
    quat = random_quat(rng)
    v = rng.uniform(-1.0, 1.0, 18) * np.r_[np.full(6, 1.0), np.full(12, 3.0)]
    config = model.configuration(np.zeros(3), quat, q)
    snap = _snapshot(model, quat, q, v)
    assert_allclose(snap.v, v, atol=1e-12)
    h = 1e-5

    def foot_velocity(t: float) -> np.ndarray:
        c = pin.integrate(model.model, config, v * t)
        return _snapshot(model, c[3:7], c[7:], v).foot_velocity_world_m_s

    fd = (foot_velocity(h) - foot_velocity(-h)) / (2 * h)
    assert np.abs(snap.foot_drift_world_m_s2).max() > 0.1  # not trivially zero
    assert_allclose(snap.foot_drift_world_m_s2, fd, atol=1e-5)
    assert_allclose(snap.foot_velocity_world_m_s, snap.foot_jacobian_world @ v, atol=1e-12)


def test_contact_point_velocity_of_rolling_foot(model):
    """The sphere's ground point moves at v_centre + ω × (0, 0, −r)."""
    q = a1.STAND_JOINT_ANGLES_RAD
    omega = np.array([0.7, -0.4, 0.2])  # base rotation only: every foot frame spins at ω
    snap = model.update(STAND_QUAT, q, np.array([0.1, 0.2, 0.0]), omega, np.zeros(12))
    expected = snap.foot_velocity_world_m_s + np.cross(omega, [0.0, 0.0, -a1.FOOT_RADIUS_M])
    assert_allclose(snap.foot_contact_velocity_world_m_s, expected, atol=1e-12)
    # A rolling foot: leg joints spin the foot about y; its ground point must lag by ω r.
    dq = np.zeros(12)
    dq[1] = 2.0  # FL hip
    snap = model.update(STAND_QUAT, q, np.zeros(3), np.zeros(3), dq)
    shift = snap.foot_contact_velocity_world_m_s[0] - snap.foot_velocity_world_m_s[0]
    assert_allclose(shift, [-a1.FOOT_RADIUS_M * dq[1], 0.0, 0.0], atol=1e-12)


# -- dynamics ------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_spd_and_kinetic_energy(model, sim, place, random_quat, seed):
    """½ vᵀ M v equals pinocchio's kinetic energy and PyBullet's, summed over its links."""
    rng = np.random.default_rng(seed)
    q = _random_joints(rng)
    pos, quat = _random_pose(rng, random_quat)
    v = rng.uniform(-1.0, 1.0, 18)
    snap = _snapshot(model, quat, q, v)
    M = snap.mass_matrix
    assert M.shape == (18, 18)
    assert_allclose(M, M.T, atol=1e-12)
    eig = np.linalg.eigvalsh(M)
    assert eig.min() > 1e-6
    assert_allclose(M[0:3, 0:3], model.mass_kg * np.eye(3), atol=1e-9)
    ke = 0.5 * v @ M @ v
    ke_pin = pin.computeKineticEnergy(model.model, model.data, model.configuration(pos, quat, q), v)
    assert ke == pytest.approx(ke_pin, rel=1e-10)

    # PyBullet: Σ ½ m |v_com|² + ½ ωᵀ I_world ω over its bodies (its own inertial frames).
    place(sim, pos, quat, q, v[6:])
    c, rid = sim.client, sim.robot_id
    rot = snap.rotation_world_base
    omega = rot @ v[3:6]
    com_pos, com_quat = pb.getBasePositionAndOrientation(rid, physicsClientId=c)
    v_com = rot @ v[0:3] + np.cross(omega, np.array(com_pos) - pos)
    pb.resetBaseVelocity(rid, v_com.tolist(), omega.tolist(), physicsClientId=c)

    def body_energy(mass, inertia_diag, quat_inertial, lin, ang) -> float:
        r = np.array(pb.getMatrixFromQuaternion(quat_inertial)).reshape(3, 3)
        inertia = r @ np.diag(inertia_diag) @ r.T
        return 0.5 * mass * lin @ lin + 0.5 * ang @ inertia @ ang

    info = pb.getDynamicsInfo(rid, -1, physicsClientId=c)
    ke_pb = body_energy(info[0], info[2], com_quat, v_com, omega)
    links = list(range(pb.getNumJoints(rid, physicsClientId=c)))
    states = pb.getLinkStates(rid, links, computeLinkVelocity=1, physicsClientId=c)
    for link, s in zip(links, states, strict=True):
        info = pb.getDynamicsInfo(rid, link, physicsClientId=c)
        ke_pb += body_energy(info[0], info[2], s[1], np.array(s[6]), np.array(s[7]))
    assert ke == pytest.approx(ke_pb, rel=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_nonlinear_effects_at_rest_are_gravity(model, random_quat, seed):
    """h(q, 0) = g(q): weight in the base frame and its moment about the base origin."""
    rng = np.random.default_rng(seed)
    q = _random_joints(rng)
    quat = random_quat(rng)
    snap = _snapshot(model, quat, q)
    rot = snap.rotation_world_base
    weight_base = model.mass_kg * a1.GRAVITY_M_S2 * rot.T @ np.array([0.0, 0.0, 1.0])
    com_base = rot.T @ snap.com_offset_world_m
    h = snap.nonlinear_effects
    assert_allclose(h[0:3], weight_base, atol=1e-9)
    assert_allclose(h[3:6], np.cross(com_base, weight_base), atol=1e-9)
    # Joint rows: minus the weight's virtual work through each body's CoM Jacobian.
    config = model.configuration(np.zeros(3), quat, q)
    jcom = pin.jacobianCenterOfMass(model.model, model.data, config)
    assert_allclose(h[6:], model.mass_kg * a1.GRAVITY_M_S2 * jcom[2, 6:], atol=1e-9)


def test_centroidal_inertia(model):
    """Locked inertia about the CoM by the parallel-axis theorem over pinocchio's bodies."""
    q = a1.STAND_JOINT_ANGLES_RAD
    inertia = model.centroidal_inertia_base(q)
    assert_allclose(inertia, inertia.T, atol=1e-12)
    assert np.linalg.eigvalsh(inertia).min() > 0.0
    config = model.configuration(np.zeros(3), STAND_QUAT, q)
    mdl, data = model.model, model.data
    pin.forwardKinematics(mdl, data, config)
    com = pin.centerOfMass(mdl, data, config)
    total = np.zeros((3, 3))
    for i in range(1, mdl.njoints):
        body, placement = mdl.inertias[i], data.oMi[i]
        r = placement.rotation
        c = placement.act(body.lever) - com
        total += r @ body.inertia @ r.T + body.mass * (c @ c * np.eye(3) - np.outer(c, c))
    assert_allclose(inertia, total, atol=1e-9)
    # The A1 trunk is long and narrow: roll inertia is the smallest, yaw the largest.
    assert inertia[0, 0] < inertia[1, 1] < inertia[2, 2]


# -- leg inverse kinematics ----------------------------------------------------------------
def _leg_plane_height(q_leg: np.ndarray) -> float:
    """Foot height in the leg's (abduction-rotated) plane: negative below the hip axis."""
    _, q2, q3 = q_leg
    return -a1.THIGH_LENGTH_M * np.cos(q2) - a1.CALF_LENGTH_M * np.cos(q2 + q3)


def test_leg_ik_fk_round_trip():
    """Random reachable footholds (foot below the hip, as when walking), every leg."""
    rng = np.random.default_rng(7)
    lo = np.array([-0.8, -0.9, -2.65])
    hi = np.array([0.8, 2.0, -0.95])
    checked = 0
    while checked < 200:
        q_leg = rng.uniform(lo, hi)
        if _leg_plane_height(q_leg) > -0.05:
            continue
        leg = checked % a1.N_LEGS
        target = leg_forward_kinematics(leg, q_leg)
        solved = leg_inverse_kinematics(leg, target)
        assert_allclose(leg_forward_kinematics(leg, solved), target, atol=1e-9)
        assert_allclose(solved, q_leg, atol=1e-7)
        checked += 1


def test_leg_ik_of_unreachable_target_is_finite_and_reaches_towards_it():
    for leg in range(a1.N_LEGS):
        hip = a1.HIP_OFFSETS_IN_BASE_M[leg]
        target = hip + np.array([0.1, a1.LEG_SIDE_SIGN[leg] * a1.THIGH_OFFSET_M, -1.0])
        solved = leg_inverse_kinematics(leg, target)
        assert np.all(np.isfinite(solved))
        foot = leg_forward_kinematics(leg, solved)
        # Fully stretched (up to the 0.1 mm margin) along the target direction, no abduction.
        sagittal = (target - hip)[[0, 2]]
        reach = a1.THIGH_LENGTH_M + a1.CALF_LENGTH_M - 1e-4
        direction = sagittal / np.linalg.norm(sagittal)
        assert_allclose((foot - hip)[[0, 2]], reach * direction, atol=1e-9)
        assert_allclose(foot[1], target[1], atol=1e-9)


# -- quaternion helpers --------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_quaternion_helpers_match_pybullet(random_quat, seed):
    quat = random_quat(np.random.default_rng(seed))
    assert_allclose(
        quat_to_matrix(quat), np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3), atol=1e-12
    )
    assert_allclose(quat_to_rpy(quat), pb.getEulerFromQuaternion(quat), atol=1e-9)
