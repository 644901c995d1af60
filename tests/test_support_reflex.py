"""Support-loss detection and reflex (ddouble.control.support) and its place in the
controller."""

from __future__ import annotations

import numpy as np
import pytest

from ddouble.control.controller import Controller, ControllerConfig
from ddouble.control.support import SupportConfig, SupportMonitor, SupportReflex
from ddouble.robot.types import Command
from ddouble.sim.imperfections import Imperfections
from ddouble.sim.pybullet_world import PyBulletA1, SimConfig
from ddouble.sim.scenario import build_scenario

DT = 0.002
DOWN = np.array([True, True, True, True])


def _monitor(**changes) -> SupportMonitor:
    return SupportMonitor(4, SupportConfig(enabled=True, **changes))


def _planned(*down: int) -> np.ndarray:
    return np.array([bool(d) for d in down])


# -- the evidence ----------------------------------------------------------------------------
def test_a_foot_planned_down_that_feels_nothing_is_lost_after_lost_after_s_and_not_before():
    mon = _monitor(lost_after_s=0.1)
    # Leg 1 swings, then is planned down at t = 0 and never feels the ground.
    mon.update(-DT, _planned(1, 0, 1, 1), _planned(1, 0, 1, 1), DOWN, None)
    first = None
    for k in range(100):
        t = k * DT
        lost = mon.update(t, DOWN, _planned(1, 0, 1, 1), DOWN, None)
        if lost and first is None:
            first = t
            assert [leg for leg, _ in lost] == [1]
            assert "nothing felt" in lost[0][1]
    assert first == pytest.approx(0.1, abs=DT / 2)


def test_a_foot_that_touches_down_in_time_is_never_lost():
    mon = _monitor(lost_after_s=0.1)
    mon.update(-DT, _planned(1, 0, 1, 1), _planned(1, 0, 1, 1), DOWN, None)
    for k in range(200):
        sensed = DOWN if k >= 20 else _planned(1, 0, 1, 1)  # felt 40 ms late
        assert mon.update(k * DT, DOWN, sensed, DOWN, None) == []


def test_a_stance_foot_whose_ground_gives_way_is_lost_at_the_collapsibility_threshold():
    mon = _monitor(lost_collapsibility=0.6)
    c_hat = np.array([0.0, 0.59, 0.0, 0.0])
    assert mon.update(0.0, DOWN, DOWN, DOWN, c_hat) == []
    c_hat[1] = 0.6
    lost = mon.update(DT, DOWN, DOWN, DOWN, c_hat)
    assert [leg for leg, _ in lost] == [1] and "gives way" in lost[0][1]
    # ... but not a foot in the air, nor one the reflex is already moving.
    assert mon.update(2 * DT, DOWN, DOWN, _planned(1, 0, 1, 1), c_hat) == []
    assert mon.update(3 * DT, DOWN, DOWN, DOWN, c_hat, ignore={1}) == []


def test_support_config_names_the_bad_field():
    with pytest.raises(ValueError, match="lost_after_s"):
        SupportConfig(lost_after_s=0.0)
    with pytest.raises(ValueError, match="lost_collapsibility"):
        SupportConfig(lost_collapsibility=1.5)
    with pytest.raises(ValueError, match="catch_mpc_weights"):
        SupportConfig(catch_mpc_weights=(1.0, 2.0))


# -- the reflex's phases ---------------------------------------------------------------------
def _engaged(config: SupportConfig) -> tuple[SupportReflex, np.ndarray]:
    reflex = SupportReflex(4, config)
    feet = np.array(
        [[0.2, 0.13, 0.05], [0.25, -0.13, -0.05], [-0.2, 0.13, 0.02], [-0.2, -0.13, 0.06]]
    )
    support = feet.copy()
    support[:, 0] -= 0.1
    support[:, 2] = 0.02
    # Trot: legs 1 (lost) and 2 were due down; 0 and 3 are in the air.
    reflex.engage(
        1.0,
        [(1, "nothing felt")],
        feet,
        support,
        np.array([False, False, True, False]),
        (0.5, 0.0),
        (0.25, -0.13),
    )
    return reflex, support


def test_the_reflex_puts_the_lost_foot_and_the_feet_in_the_air_back_where_they_last_stood():
    cfg = SupportConfig(enabled=True)
    reflex, support = _engaged(cfg)
    assert reflex.phase == "catch" and reflex.lost == [1]
    assert sorted(reflex.moves) == [0, 1, 3]  # the stance foot (2) stays
    lost = reflex.moves[1]
    assert lost.lift and np.allclose(lost.end, support[1])
    # The lost foot is lifted clear of both ends before it moves back.
    apex = max(support[1][2], -0.05) + cfg.retreat_clearance_m
    mid = lost.at(1.0 + 0.5 * cfg.retreat_swing_s)[0]
    assert mid[2] == pytest.approx(apex)
    early = lost.at(1.0 + 0.2 * cfg.retreat_swing_s)[0]
    assert early[0] == pytest.approx(0.25) and early[2] > -0.05  # straight up first
    end = lost.at(1.0 + cfg.retreat_swing_s)[0]
    assert np.allclose(end, support[1])
    assert np.allclose(reflex.moves[0].at(1.0 + cfg.catch_swing_s)[0], support[0])


def test_the_reflex_settles_backs_out_against_the_motion_and_holds_until_released():
    cfg = SupportConfig(enabled=True, settle_s=0.2, back_out_s=0.5, back_out_speed_m_s=0.3)
    reflex, _ = _engaged(cfg)
    forward = Command(vx_m_s=0.5)
    assert reflex.command(forward).vx_m_s == 0.0  # catching: stand still
    t = 1.0
    while reflex.phase == "catch":
        t += DT
        reflex.update_landings(t, DOWN)
        assert t < 1.5, "the catch never ended"
    assert reflex.phase == "settle"
    while reflex.phase == "settle":
        t += DT
        reflex.update_landings(t, DOWN)
    assert reflex.phase == "back_out"
    backing = reflex.command(forward)
    assert backing.vx_m_s == pytest.approx(-0.3) and backing.vy_m_s == pytest.approx(0.0)
    while reflex.phase == "back_out":
        t += DT
        reflex.update_landings(t, DOWN)
    assert reflex.phase == "hold"
    # The operator still pushes forward: the robot stands; a released stick ends the hold.
    assert reflex.command(forward).vx_m_s == 0.0 and reflex.phase == "hold"
    assert reflex.command(Command()).vx_m_s == 0.0 and reflex.phase == "idle"
    assert reflex.command(forward).vx_m_s == 0.5


# -- in the controller, in closed loop -------------------------------------------------------
def _pit_scenario(depth_m: float) -> dict:
    return {
        "name": "pit",
        "duration_s": 3.2,
        "commands": [{"t_s": 0.0}, {"t_s": 0.5, "vx_m_s": 0.5}],
        "terrain": {
            "elements": [
                {
                    "type": "pit",
                    "name": "pit",
                    "center_xy_m": [1.5, 0.0],
                    "size_xy_m": [0.6, 1.2],
                    "depth_m": depth_m,
                    "grass": True,
                }
            ]
        },
    }


def _walk(data: dict, config: ControllerConfig, until_s: float):
    sc = build_scenario(data)
    sim = PyBulletA1(SimConfig(), sc.terrain, Imperfections.none())
    ctl = Controller(config)
    ticks = []
    try:
        state = sim.reset()
        for k in range(round(until_s / DT)):
            t = k * DT
            joint_cmd = ctl.step(state, sc.command_at(t), t)
            tel = ctl.telemetry
            ticks.append(
                (t, tel.support_phase, tel.phase.stance.copy(), tel.mpc_forces_world_n.copy())
            )
            state = sim.step(joint_cmd)
    finally:
        sim.close()
    return ctl, ticks


@pytest.mark.slow
def test_over_a_hidden_pit_the_reflex_engages_at_lost_after_s_and_drops_the_lost_foot():
    cfg = ControllerConfig(support=SupportConfig(enabled=True, lost_after_s=0.1))
    ctl, ticks = _walk(_pit_scenario(0.3), cfg, 2.9)
    engaged = [i for i, (_, phase, _, _) in enumerate(ticks) if phase == "catch"]
    assert engaged, "the reflex never engaged over the pit"
    k = engaged[0]
    t_engage = ticks[k][0]
    # The front-right foot (leg 1) was planned down at the last touchdown before it.
    planned_down = [t for t, _, stance, _ in ticks[:k] if stance[1]]
    touchdown = min(t for t in planned_down if t > t_engage - 0.15)
    assert t_engage - touchdown == pytest.approx(0.1, abs=DT * 1.01)
    assert ctl.support_reflex.lost == [1]
    # From the tick it engaged on, the MPC plans no force on the lost foot.
    assert all(np.all(forces[1] == 0.0) for _, _, _, forces in ticks[k:])


@pytest.mark.slow
def test_the_reflex_never_engages_on_flat_ground_at_speed_and_is_off_by_default():
    flat = {
        "name": "flat",
        "duration_s": 3.0,
        "commands": [{"t_s": 0.0}, {"t_s": 0.3, "vx_m_s": 1.0}],
    }
    on = ControllerConfig(support=SupportConfig(enabled=True))
    ctl, ticks = _walk(flat, on, 3.0)
    assert ctl.support_reflex.events == 0 and {p for _, p, _, _ in ticks} == {"idle"}
    assert ControllerConfig().support.enabled is False
    off, ticks = _walk(_pit_scenario(0.3), ControllerConfig(), 2.9)
    assert off.support_reflex.events == 0 and {p for _, p, _, _ in ticks} == {"idle"}
