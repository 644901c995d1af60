"""Closing the reality gap in training: rigid negatives, randomized dynamics, confirmation.

The training protocol ``rigid`` (unmapped rigid negatives), the per-trial dynamics
randomization of the simulated real robot, and the reflex trigger's temporal confirmation.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from ddouble.control.command_mux import CommandMux, MuxConfig, ReflexTrigger
from ddouble.data import benchmark_suite as B
from ddouble.data.datasets import trial_hash
from ddouble.data.protocols import (
    DYNAMICS_RANGES,
    TRAIN_RIGID_RANGES,
    TRAIN_RIGID_WIDE_RANGES,
    make_protocol,
    randomize_dynamics,
)
from ddouble.io.config import ConfigError
from ddouble.robot import a1_constants as a1
from ddouble.robot.types import Command, JointCommand
from ddouble.runs.collect import CollectConfig, protocol_specs
from ddouble.runs.perception_benchmark import reflex_times
from ddouble.sim.imperfections import Imperfections
from ddouble.sim.pybullet_world import PyBulletA1, SimConfig
from ddouble.sim.terrain import ideal_terrain


@pytest.mark.parametrize(
    ("name", "ranges"), [("rigid", TRAIN_RIGID_RANGES), ("rigid_wide", TRAIN_RIGID_WIDE_RANGES)]
)
def test_each_rigid_protocol_is_reproducible_unmapped_and_within_its_own_ranges(
    name: str, ranges: dict[str, tuple[float, float]]
) -> None:
    a, b = make_protocol(name, 40, seed=3), make_protocol(name, 40, seed=3)
    assert [t.to_dict() for t in a] == [t.to_dict() for t in b]
    assert [trial_hash(t.to_dict()) for t in a] != [
        trial_hash(t.to_dict()) for t in make_protocol(name, 40, seed=4)
    ]
    assert {t.family for t in a} == {"step_up", "step_down", "slope", "stairs", "rough"}
    for t in a:
        assert t.kind == "rigid" and t.protocol == name
        terrain = t.build().terrain
        # The double walks on flat ground over all of it: its contact differs.
        assert terrain.elements and not ideal_terrain(terrain).elements
        for e in t.scenario["terrain"]["elements"]:
            if t.family in ("step_up", "step_down"):
                lo, hi = ranges["step_height_m"]
                assert lo <= e["size_m"][2] <= hi
            elif t.family == "slope":
                lo, hi = ranges["slope_deg"]
                assert lo <= e["angle_deg"] <= hi
            elif t.family == "rough":
                lo, hi = ranges["rough_height_m"]
                assert lo <= e["size_m"][2] <= hi
    sizes = ("step_height_m", "slope_deg", "stair_riser_m", "rough_height_m")
    if name == "rigid":
        # Its ranges stop short of the benchmark's upper ends: the benchmark extrapolates.
        assert all(ranges[k][1] < B.RIGID_RANGES[k][1] for k in sizes)
    else:
        # The wide protocol covers the specified range; no trial shares a benchmark hash.
        assert all(ranges[k][1] >= B.RIGID_RANGES[k][1] for k in sizes)
        bench = {h for hs in B.suite_trial_hashes().values() for h in hs}
        assert bench.isdisjoint(trial_hash(t.to_dict()) for t in a)
    # The two protocols never draw the same trial.
    other = "rigid_wide" if name == "rigid" else "rigid"
    assert {trial_hash(t.to_dict()) for t in a}.isdisjoint(
        trial_hash(t.to_dict()) for t in make_protocol(other, 40, seed=3)
    )


def test_randomized_dynamics_are_reproducible_valid_and_change_the_trial_hash() -> None:
    plain = make_protocol("randomized", 20, seed=5)
    dyn = make_protocol("randomized", 20, seed=5, dynamics=True)
    assert dyn == randomize_dynamics(plain, 5)
    assert all("dynamics" not in t.to_dict() for t in plain)  # old trials keep their hashes
    assert {trial_hash(t.to_dict()) for t in plain}.isdisjoint(trial_hash(t.to_dict()) for t in dyn)
    compliant = 0
    for t in dyn:
        imp = Imperfections.of(seed=t.seed).with_overrides(t.dynamics)  # every key is a field
        lo, hi = DYNAMICS_RANGES["payload_kg"]
        assert lo <= imp.payload_kg <= hi
        assert 0 <= imp.actuator_delay_physics_steps <= 3
        compliant += imp.foot_contact_stiffness_n_m > 0
    assert 0 < compliant < len(dyn)  # about half the trials have a compliant foot contact
    # Draws differ between trials and seeds.
    assert len({t.dynamics["kp_scale"] for t in dyn}) == len(dyn)
    assert dyn[0].dynamics != make_protocol("randomized", 1, seed=6, dynamics=True)[0].dynamics


def test_imperfection_overrides_name_a_bad_field_and_refuse_a_bad_value() -> None:
    with pytest.raises(ConfigError, match=r"kpscale.*valid: .*kp_scale"):
        Imperfections().with_overrides({"kpscale": 1.0})
    with pytest.raises(ConfigError, match="motor_strength_scale"):
        Imperfections(motor_strength_scale=0.0)
    with pytest.raises(ConfigError, match="payload_kg"):
        Imperfections().with_overrides({"payload_kg": float("nan")})
    assert Imperfections.none().is_ideal()
    assert not Imperfections.none().with_overrides({"kd_scale": 1.2}).is_ideal()


def test_motor_strength_and_gain_scales_change_the_executed_torque() -> None:
    cmd = JointCommand(
        tau_ff_nm=np.full(12, 1.0),
        q_des_rad=np.full(12, 0.1),
        kp_nm_per_rad=np.full(12, 10.0),
        kd_nm_s_per_rad=np.full(12, 1.0),
    )
    q, dq = np.zeros(12), np.full(12, 0.5)
    nominal = Imperfections()
    assert nominal.motor_command(cmd) is cmd
    weak = Imperfections(motor_strength_scale=0.9, kp_scale=1.2, kd_scale=0.5)
    tau = weak.motor_command(cmd).torque(q, dq, 33.5)
    # 0.9 · (1 + 1.2 · 10 · 0.1 − 0.5 · 1 · 0.5)
    assert tau == pytest.approx(np.full(12, 0.9 * (1.0 + 1.2 - 0.25)))


def _standing_height_m(imp: Imperfections, ticks: int = 300) -> float:
    sim = PyBulletA1(SimConfig(), imperfections=imp)
    try:
        sim.reset()
        stand = JointCommand(
            q_des_rad=a1.STAND_JOINT_ANGLES_RAD.copy(),
            kp_nm_per_rad=np.full(12, 80.0),
            kd_nm_s_per_rad=np.full(12, 2.0),
        )
        for _ in range(ticks):
            sim.step(stand)
        dyn = pb.getDynamicsInfo(sim.robot_id, sim.foot_link_ids[0], physicsClientId=sim.client)
        assert (dyn[9] > 0) == (imp.foot_contact_stiffness_n_m > 0)  # contact stiffness set
        return float(sim.true_base_state().position_world_m[2])
    finally:
        sim.close()


def test_a_compliant_foot_contact_lets_the_standing_robot_sink() -> None:
    rigid = _standing_height_m(Imperfections.none())
    soft = _standing_height_m(
        Imperfections.none().with_overrides(
            {"foot_contact_stiffness_n_m": 2e4, "foot_contact_damping_n_s_m": 500.0}
        )
    )
    # ~30 N per foot on 2e4 N/m: about 1.5 mm lower, not a collapse.
    assert 0.0005 < rigid - soft < 0.01


def test_collection_records_randomized_dynamics_and_the_benchmark_refuses_them() -> None:
    cfg = CollectConfig(protocol="rigid", trials=3, seed=9, randomize_dynamics=True)
    assert all(s.dynamics for s in protocol_specs(cfg))
    with pytest.raises(ValueError, match="frozen"):
        protocol_specs(CollectConfig(protocol="benchmark", randomize_dynamics=True))
    with pytest.raises(ConfigError, match="randomize_dynamics"):
        CollectConfig(randomize_dynamics="yes")
    with pytest.raises(ConfigError, match="workers"):
        CollectConfig(workers=-1)  # the config validates itself


def test_the_reflex_trigger_confirms_one_foot_held_above_the_threshold() -> None:
    trig = ReflexTrigger(0.2, confirm_s=0.04)
    fr = np.array([0.0, 0.3, 0.0, 0.0])
    assert not trig.update(fr, 0.00)
    assert not trig.update(fr, 0.02)
    assert trig.update(fr, 0.04)  # three estimates, 40 ms
    # A dip below resets the run; two feet taking turns never confirm.
    trig = ReflexTrigger(0.2, confirm_s=0.04)
    rl = np.array([0.0, 0.0, 0.3, 0.0])
    for k, c in enumerate([fr, rl, fr, rl, fr, rl]):
        assert not trig.update(c, 0.02 * k)
    # NaN is below the threshold.
    trig = ReflexTrigger(0.2, confirm_s=0.02)
    assert not trig.update(fr, 0.0)
    assert not trig.update(np.full(4, np.nan), 0.02)
    assert not trig.update(fr, 0.04)
    # No confirmation time: the first estimate at or above fires.
    assert ReflexTrigger(0.2).update(fr, 0.0)


def test_the_mux_and_the_offline_benchmark_share_the_confirmation() -> None:
    c_hat = np.zeros((50, 4))
    c_hat[10, 1] = 0.5  # a one-sample spike: no reflex with confirmation
    c_hat[30:34, 0] = 0.5  # 4 samples, 60 ms: a reflex at the third (40 ms in)
    time_s = np.arange(50) * 0.02
    assert reflex_times(c_hat, time_s, 0.2, 0.3) == pytest.approx([0.2, 0.6])
    assert reflex_times(c_hat, time_s, 0.2, 0.3, confirm_s=0.04) == pytest.approx([0.64])
    mux = CommandMux(MuxConfig(reflex_confirm_s=0.04, perception_timeout_s=None))
    mux.submit("script", Command(0.5, 0.0), 0.0)
    mux.select(0.0)
    fired = [t for row, t in zip(c_hat, time_s, strict=True) if mux.observe_collapsibility(row, t)]
    assert fired == pytest.approx([0.64])
    with pytest.raises(ConfigError, match="reflex_confirm_s"):
        MuxConfig(reflex_confirm_s=-0.1)
