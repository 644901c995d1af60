"""Imperfections of the simulated real robot: sensor noise, actuator delay, payload."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import fields, replace

import numpy as np
import pybullet as pb
import pytest

from ddouble.robot import a1_constants as a1
from ddouble.robot.types import JointCommand, RobotState, quat_to_matrix
from ddouble.sim.imperfections import Imperfections, SensorModel
from ddouble.sim.pybullet_world import PyBulletA1, SimConfig

SCALES = ("motor_strength_scale", "kp_scale", "kd_scale")
COMPLIANCE = ("foot_contact_stiffness_n_m", "foot_contact_damping_n_s_m")
READING_FIELDS = (
    "base_quat_xyzw",
    "base_rpy_rad",
    "gyro_rad_s",
    "accel_m_s2",
    "q_rad",
    "dq_rad_s",
    "tau_measured_nm",
    "foot_force_n",
    "foot_contact",
)
STAND = JointCommand(
    q_des_rad=a1.STAND_JOINT_ANGLES_RAD.copy(),
    kp_nm_per_rad=np.full(a1.N_JOINTS, 80.0),
    kd_nm_s_per_rad=np.full(a1.N_JOINTS, 2.0),
)


def _stand(imp: Imperfections, ticks: int, config: SimConfig | None = None):
    """Hold the stand pose with joint PD; return the readings and the truth at every tick."""
    sim = PyBulletA1(config, imperfections=imp)
    try:
        readings = [sim.reset()]
        truth = []
        for _ in range(ticks):
            readings.append(sim.step(STAND))
            joints = pb.getJointStates(sim.robot_id, sim.joint_ids, physicsClientId=sim.client)
            q = np.array([j[0] for j in joints])
            base = sim.true_base_state()
            truth.append(
                {
                    "q_rad": q,
                    "foot_force_n": sim.foot_contact_forces(),
                    "gyro_rad_s": quat_to_matrix(base.quat_xyzw).T @ base.ang_vel_world_rad_s,
                    "base_quat_xyzw": base.quat_xyzw,
                    "z_m": base.position_world_m[2],
                }
            )
        return readings[1:], truth
    finally:
        sim.close()


def _stack(readings: list[RobotState], name: str) -> np.ndarray:
    return np.array([getattr(s, name) for s in readings])


@pytest.fixture(scope="module")
def ideal_stand():
    return _stand(Imperfections.none(), 250)


@pytest.fixture(scope="module")
def noisy_stands() -> Iterator[dict[str, tuple]]:
    """Two runs with seed 3 and one with seed 4 (default imperfections)."""
    yield {
        "a": _stand(Imperfections(seed=3), 250),
        "b": _stand(Imperfections(seed=3), 250),
        "c": _stand(Imperfections(seed=4), 250),
    }


def test_none_switches_everything_off():
    imp = Imperfections.none()
    assert imp.is_ideal() and replace(imp, seed=9).is_ideal()
    assert not Imperfections().is_ideal()
    for f in fields(Imperfections):
        value = getattr(imp, f.name)
        if f.name == "torque_limit_nm":
            assert value == a1.TORQUE_LIMIT_NM
        elif f.name in ("foot_friction", *SCALES):
            assert value == 1.0
        elif f.name != "seed":
            assert value == 0, f.name
    # Every default is an actual imperfection (except the torque limit, the motor's, and the
    # fields only the training's dynamics randomization sets).
    default = Imperfections()
    for f in fields(Imperfections):
        if f.name not in ("torque_limit_nm", "seed", *SCALES, *COMPLIANCE):
            assert getattr(default, f.name) != getattr(imp, f.name), f.name


def test_ideal_readings_are_the_noise_free_truth(ideal_stand):
    readings, truth = ideal_stand
    for s, t in zip(readings, truth, strict=True):
        np.testing.assert_array_equal(s.q_rad, t["q_rad"])
        np.testing.assert_array_equal(s.foot_force_n, t["foot_force_n"])
        np.testing.assert_array_equal(s.base_quat_xyzw, t["base_quat_xyzw"])
        np.testing.assert_allclose(s.gyro_rad_s, t["gyro_rad_s"], atol=1e-12)
        threshold = SimConfig().contact_threshold_n
        np.testing.assert_array_equal(s.foot_contact, t["foot_force_n"] > threshold)
    # Standing still on rigid ground: all four feet loaded.
    assert _stack(readings, "foot_contact")[-50:].all()


def test_ideal_readings_do_not_depend_on_the_seed(ideal_stand):
    other, _ = _stand(replace(Imperfections.none(), seed=77), 250)
    for name in READING_FIELDS:
        np.testing.assert_array_equal(_stack(other, name), _stack(ideal_stand[0], name), name)


def test_noisy_readings_are_reproducible_for_a_seed(noisy_stands):
    a, b = noisy_stands["a"][0], noisy_stands["b"][0]
    for name in READING_FIELDS:
        np.testing.assert_array_equal(_stack(a, name), _stack(b, name), name)


def test_noisy_readings_differ_for_another_seed(noisy_stands):
    a, c = noisy_stands["a"][0], noisy_stands["c"][0]
    for name in ("gyro_rad_s", "accel_m_s2", "q_rad", "dq_rad_s", "foot_force_n"):
        # (the last 150 ticks: standing, so no foot force is clipped at zero)
        assert np.abs(_stack(a, name) - _stack(c, name))[-150:].min() > 0, name


def test_noisy_readings_deviate_from_the_truth_by_the_noise_level(noisy_stands):
    readings, truth = noisy_stands["a"]
    dq = _stack(readings, "q_rad") - np.array([t["q_rad"] for t in truth])
    assert dq.std() == pytest.approx(2e-4, rel=0.15)
    assert abs(dq.mean()) < 3e-5
    dg = _stack(readings, "gyro_rad_s") - np.array([t["gyro_rad_s"] for t in truth])
    assert dg.std(axis=0) == pytest.approx(np.full(3, 0.005), rel=0.2)
    # Gyro bias: a constant per-axis offset within ±0.003 rad/s.
    assert np.all(np.abs(dg.mean(axis=0)) < 0.003 + 0.002)
    df = _stack(readings, "foot_force_n") - np.array([t["foot_force_n"] for t in truth])
    assert np.abs(df).mean() > 1.0  # offsets, gains and noise of several newtons


def test_sensor_model_statistics():
    imp = Imperfections(seed=11)
    sensors = SensorModel(imp)
    assert np.all(np.abs(sensors.gyro_bias) <= imp.gyro_bias_rad_s)
    assert np.all(np.abs(sensors.accel_bias) <= imp.accel_bias_m_s2)
    assert np.all(np.abs(sensors.force_offset) <= imp.foot_force_offset_n)
    assert np.all(np.abs(sensors.force_gain - 1.0) <= imp.foot_force_gain_error)
    state = RobotState(foot_force_n=np.array([40.0, 40.0, 0.0, 100.0]))
    samples = [sensors.apply(state, contact_threshold_n=20.0) for _ in range(3000)]
    q = _stack(samples, "q_rad")
    assert q.std() == pytest.approx(imp.joint_position_noise_rad, rel=0.05)
    gyro = _stack(samples, "gyro_rad_s")
    np.testing.assert_allclose(gyro.mean(axis=0), sensors.gyro_bias, atol=5e-4)
    assert gyro.std() == pytest.approx(imp.gyro_noise_rad_s, rel=0.05)
    force = _stack(samples, "foot_force_n")
    expected = np.maximum(40.0 * sensors.force_gain[:2] + sensors.force_offset[:2], 0)
    np.testing.assert_allclose(force[:, :2].mean(axis=0), expected, atol=0.3)
    assert np.all(force >= 0.0)
    np.testing.assert_array_equal(_stack(samples, "foot_contact"), force > 20.0)
    quats = _stack(samples, "base_quat_xyzw")
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-12)
    # The input is not modified.
    np.testing.assert_array_equal(state.q_rad, np.zeros(a1.N_JOINTS))


# -- actuators ---------------------------------------------------------------------------------
def _tau_response(imp: Imperfections, tau_nm: float = 2.0, steps: int = 5) -> np.ndarray:
    """Physics at 1 kHz = control rate: measured torque after each step, the first three
    with a zero command, then a step change of the feed-forward torque."""
    sim = PyBulletA1(SimConfig(control_rate_hz=1000.0), imperfections=imp)
    try:
        sim.reset()
        zero = JointCommand()
        step = JointCommand(tau_ff_nm=np.full(a1.N_JOINTS, tau_nm))
        out = []
        for k in range(3 + steps):
            s = sim.step(zero if k < 3 else step)
            if k >= 3:
                np.testing.assert_array_equal(s.tau_commanded_nm, step.tau_ff_nm)
            out.append(s.tau_measured_nm.copy())
        return np.array(out[3:])
    finally:
        sim.close()


@pytest.mark.parametrize(
    ("delay", "late", "lag"),
    [(0, 0.0, 0), (1, 0.0, 1), (2, 0.0, 2), (1, 1.0, 2)],
)
def test_command_delay_makes_the_torque_lag(delay, late, lag):
    imp = replace(
        Imperfections.none(), actuator_delay_physics_steps=delay, late_command_probability=late
    )
    tau = _tau_response(imp)
    np.testing.assert_array_equal(tau[:lag], 0.0)
    np.testing.assert_array_equal(tau[lag:], 2.0)


def test_default_imperfections_delay_by_one_physics_step():
    imp = replace(Imperfections(seed=0), late_command_probability=0.0)
    tau = _tau_response(imp)
    np.testing.assert_array_equal(tau[:1], 0.0)
    np.testing.assert_array_equal(tau[1:], 2.0)


def test_torque_limit_clips_the_applied_torque():
    tau = _tau_response(replace(Imperfections.none(), torque_limit_nm=10.0), tau_nm=50.0)
    np.testing.assert_array_equal(tau, 10.0)
    tau = _tau_response(Imperfections.none(), tau_nm=-50.0)
    np.testing.assert_array_equal(tau, -a1.TORQUE_LIMIT_NM)


def test_foot_friction_mismatch_is_applied():
    sim = PyBulletA1(imperfections=Imperfections())
    try:
        sim.reset()
        for link in sim.foot_link_ids:
            info = pb.getDynamicsInfo(sim.robot_id, link, physicsClientId=sim.client)
            assert info[1] == pytest.approx(0.8)
    finally:
        sim.close()


# -- body ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("payload_kg", [0.5, 2.0])
def test_payload_adds_its_weight_to_the_foot_forces(ideal_stand, payload_kg):
    loaded, _ = _stand(replace(Imperfections.none(), payload_kg=payload_kg), 250)
    f0 = _stack(ideal_stand[0], "foot_force_n").sum(axis=1)[-100:].mean()
    f1 = _stack(loaded, "foot_force_n").sum(axis=1)[-100:].mean()
    assert f0 == pytest.approx(a1.TOTAL_MASS_KG * a1.GRAVITY_M_S2, rel=0.02)
    assert f1 - f0 == pytest.approx(payload_kg * a1.GRAVITY_M_S2, rel=0.15)
