"""Support-loss detection and reflex (ddouble.control.support) and its place in the
controller."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from ddouble.control.command_mux import MuxConfig
from ddouble.control.controller import Controller, ControllerConfig
from ddouble.control.support import (
    SupportConfig,
    SupportMonitor,
    SupportReflex,
    SupportReport,
)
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
def test_a_foot_planned_down_that_feels_nothing_is_late_after_brace_after_s_and_not_before():
    mon = _monitor(brace_after_s=0.04)
    # Leg 1 swings, then is planned down at t = 0 and never feels the ground.
    mon.update(-DT, _planned(1, 0, 1, 1), _planned(1, 0, 1, 1), DOWN, None)
    first = None
    for k in range(100):
        t = k * DT
        reports = mon.update(t, DOWN, _planned(1, 0, 1, 1), DOWN, None)
        if reports and first is None:
            first = t
            assert [(r.leg, r.kind) for r in reports] == [(1, "late")]
            assert "nothing felt" in reports[0].why
    assert first == pytest.approx(0.04, abs=DT / 2)
    assert mon.touchdown_s(1) == 0.0


def test_a_foot_that_touches_down_in_time_is_never_late():
    mon = _monitor(brace_after_s=0.04)
    mon.update(-DT, _planned(1, 0, 1, 1), _planned(1, 0, 1, 1), DOWN, None)
    for k in range(200):
        sensed = DOWN if k >= 15 else _planned(1, 0, 1, 1)  # felt 30 ms late
        assert mon.update(k * DT, DOWN, sensed, DOWN, None) == []


def test_a_felt_foot_whose_ground_gives_way_is_handed_to_the_velocity_reflex_not_reported():
    mon = _monitor(lost_collapsibility=0.6)
    c_hat = np.array([0.0, 0.59, 0.0, 0.0])
    assert mon.update(0.0, DOWN, DOWN, DOWN, c_hat) == [] and mon.handed == []
    c_hat[1] = 0.6
    # At the threshold: no report (no catch, the foot stays in stance), but handed over,
    # and counted once per stance however long Ĉ stays high.
    assert mon.update(DT, DOWN, DOWN, DOWN, c_hat) == []
    assert mon.handed == [1] and mon.handoffs == 1
    assert mon.update(2 * DT, DOWN, DOWN, DOWN, c_hat) == [] and mon.handoffs == 1
    # Not a foot in the air, nor one the reflex is already moving.
    mon.update(3 * DT, DOWN, DOWN, _planned(1, 0, 1, 1), c_hat)
    assert mon.handed == []
    mon.update(4 * DT, DOWN, DOWN, DOWN, c_hat, ignore={1})
    assert mon.handed == []
    # A new stance of that foot on the same ground counts again.
    mon.update(5 * DT, _planned(1, 0, 1, 1), _planned(1, 0, 1, 1), _planned(1, 0, 1, 1), c_hat)
    mon.update(6 * DT, DOWN, DOWN, DOWN, c_hat)
    assert mon.handed == [1] and mon.handoffs == 2


def test_a_late_foot_is_reported_late_whatever_the_collapsibility_under_it():
    mon = _monitor(brace_after_s=0.04, lost_collapsibility=0.6)
    mon.update(-DT, _planned(1, 0, 1, 1), _planned(1, 0, 1, 1), DOWN, None)
    c_hat = np.array([0.0, 0.9, 0.0, 0.0])
    assert mon.update(0.0, DOWN, _planned(1, 0, 1, 1), DOWN, c_hat) == []  # due down now
    reports = mon.update(0.04, DOWN, _planned(1, 0, 1, 1), DOWN, c_hat)
    assert [(r.leg, r.kind) for r in reports] == [(1, "late")] and mon.handed == []


def _unload(mon, t_s, force_fr_n, plan_n=60.0):
    """One tick of four felt stance feet, the front-right one (leg 1) at ``force_fr_n``."""
    force = np.array([60.0, force_fr_n, 60.0, 60.0])
    return mon.update(
        t_s, DOWN, DOWN, DOWN, None, force_n=force, planned_force_n=np.full(4, plan_n)
    )


def test_a_felt_foot_whose_load_stays_far_below_the_plan_is_counted_unloaded_once_per_stance():
    mon = _monitor(unloaded_fraction=0.2, unloaded_after_s=0.06, unloaded_for_s=0.02)
    mon.update(-DT, _planned(1, 0, 1, 1), _planned(1, 0, 1, 1), DOWN, None)
    seen = None
    for k in range(100):
        t = k * DT
        # Loaded at first, then its load goes (5 N of 60 N planned) from 40 ms on.
        reports = _unload(mon, t, 60.0 if t < 0.04 else 5.0)
        assert reports == []  # counted, not reported: act_on_unloaded is off by default
        if mon.unloaded and seen is None:
            seen = t
    # Past the load-up (60 ms after touchdown), and then 20 ms without a break.
    assert seen == pytest.approx(0.08, abs=DT / 2)
    assert mon.unloaded_stances == 1
    # A load back above the fraction breaks it; a new stance counts again.
    assert _unload(mon, 0.2, 20.0) == [] and mon.unloaded == []
    mon.update(0.21, _planned(1, 0, 1, 1), _planned(1, 0, 1, 1), DOWN, None)
    for k in range(60):
        _unload(mon, 0.22 + k * DT, 5.0)
    assert mon.unloaded == [1] and mon.unloaded_stances == 2


def test_a_foot_loaded_as_planned_or_with_little_planned_on_it_is_never_unloaded():
    mon = _monitor(unloaded_fraction=0.2, unloaded_min_plan_n=40.0)
    for k in range(100):
        _unload(mon, k * DT, 13.0)  # above 0.2 × 60 N
    assert mon.unloaded_stances == 0
    mon = _monitor(unloaded_fraction=0.2, unloaded_min_plan_n=40.0)
    for k in range(100):
        _unload(mon, k * DT, 1.0, plan_n=30.0)  # the plan puts little on it
    assert mon.unloaded_stances == 0
    # Without force readings there is no such evidence at all.
    mon = _monitor()
    for k in range(100):
        mon.update(k * DT, DOWN, DOWN, DOWN, None)
    assert mon.unloaded_stances == 0


def test_with_act_on_unloaded_an_unloaded_foot_is_reported_with_its_load():
    mon = _monitor(act_on_unloaded=True, unloaded_after_s=0.0, unloaded_for_s=0.01)
    reports = []
    for k in range(20):
        reports = _unload(mon, k * DT, 4.0) or reports
    assert [(r.leg, r.kind) for r in reports] == [(1, "unloaded")]
    assert "load 4 N of 60 N planned" in reports[0].why


def test_an_unloaded_foot_on_soft_ground_is_still_handed_over_unless_the_reflex_acts_on_it():
    c_hat = np.array([0.0, 0.9, 0.0, 0.0])
    for act, handed in ((False, [1]), (True, [])):
        mon = _monitor(act_on_unloaded=act, unloaded_after_s=0.0, unloaded_for_s=0.01)
        force, plan = np.array([60.0, 4.0, 60.0, 60.0]), np.full(4, 60.0)
        for k in range(20):
            reports = mon.update(
                k * DT, DOWN, DOWN, DOWN, c_hat, force_n=force, planned_force_n=plan
            )
        assert mon.unloaded == [1] and mon.handed == handed
        assert [r.kind for r in reports] == (["unloaded"] if act else [])


def test_support_config_names_the_bad_field():
    with pytest.raises(ValueError, match="brace_after_s"):
        SupportConfig(brace_after_s=0.0)
    with pytest.raises(ValueError, match="lost_after_s"):
        SupportConfig(brace_after_s=0.1, lost_after_s=0.05)
    with pytest.raises(ValueError, match="lost_collapsibility"):
        SupportConfig(lost_collapsibility=1.5)
    with pytest.raises(ValueError, match="hold_mpc_weights"):
        SupportConfig(hold_mpc_weights=(1.0, 2.0))
    with pytest.raises(ValueError, match="unloaded_fraction"):
        SupportConfig(unloaded_fraction=1.5)
    with pytest.raises(ValueError, match="act_on_unloaded"):
        SupportConfig(act_on_unloaded=1)


def test_with_hold_liftoff_s_the_feet_due_up_stay_down_while_a_foot_due_down_feels_nothing():
    mon = _monitor(hold_liftoff_s=0.05)
    # Legs 0 and 3 in stance, 1 and 2 in the air; at t = 0 the pairs swap.
    mon.update(-DT, _planned(1, 0, 0, 1), _planned(1, 0, 0, 1), DOWN, None)
    assert mon.held == []
    mon.update(0.0, _planned(0, 1, 1, 0), _planned(1, 0, 1, 1), DOWN, None)
    assert mon.held == [0, 3]  # leg 1 has felt nothing yet
    mon.update(0.048, _planned(0, 1, 1, 0), _planned(1, 0, 1, 1), DOWN, None)
    assert mon.held == [0, 3]
    mon.update(0.05, _planned(0, 1, 1, 0), _planned(1, 0, 1, 1), DOWN, None)
    assert mon.held == []  # held for at most hold_liftoff_s
    # Off by default, and released as soon as the foot due down is felt.
    off = _monitor()
    off.update(-DT, _planned(1, 0, 0, 1), DOWN, DOWN, None)
    off.update(0.0, _planned(0, 1, 1, 0), _planned(1, 0, 1, 1), DOWN, None)
    assert off.held == []
    mon = _monitor(hold_liftoff_s=0.05)
    mon.update(-DT, _planned(1, 0, 0, 1), DOWN, DOWN, None)
    mon.update(0.0, _planned(0, 1, 1, 0), DOWN, DOWN, None)
    assert mon.held == []
    # A hold already running lets go in the tick the foot due down is felt (here at 20 ms).
    mon = _monitor(hold_liftoff_s=0.05)
    mon.update(-DT, _planned(1, 0, 0, 1), _planned(1, 0, 0, 1), DOWN, None)
    mon.update(0.0, _planned(0, 1, 1, 0), _planned(1, 0, 1, 1), DOWN, None)
    assert mon.held == [0, 3]
    mon.update(0.02, _planned(0, 1, 1, 0), _planned(1, 1, 1, 1), DOWN, None)
    assert mon.held == []


# -- the reflex's phases ---------------------------------------------------------------------
FEET = np.array([[0.2, 0.13, 0.05], [0.25, -0.13, -0.01], [-0.2, 0.13, 0.02], [-0.2, -0.13, 0.06]])
#: Where each foot was last felt on the ground.
SUPPORT = FEET - np.array([0.1, 0.0, 0.0]) * np.ones((4, 1))
SUPPORT[:, 2] = 0.02
#: Where each foot would stop the body (ahead of its last support).
CAPTURE = SUPPORT + np.array([0.15, 0.0, 0.0])


def _braced(config: SupportConfig) -> SupportReflex:
    """Trot: leg 1 was due down and is late; leg 2 is down; legs 0 and 3 are in the air."""
    reflex = SupportReflex(4, config)
    late = [SupportReport(1, "late", "nothing felt")]
    supporting = np.array([False, False, True, False])
    reflex.react(1.0, late, FEET, SUPPORT, supporting, (0.5, 0.0), 0.0, [0.96] * 4, CAPTURE)
    return reflex


def test_a_late_foot_makes_the_robot_brace_and_search_and_the_feet_in_the_air_come_down():
    cfg = SupportConfig(enabled=True, edge_margin_m=0.04)
    reflex = _braced(cfg)
    assert reflex.phase == "brace" and reflex.braces == 1 and reflex.lost == []
    assert sorted(reflex.moves) == [0, 1, 3]  # the stance foot (2) stays
    search = reflex.moves[1]
    assert search.kind == "search" and reflex.landing_time(1) == float("inf")
    # It searches straight down, at most reach_m below its last support.
    pos = search.at(1.0 + 10.0)[0]
    assert pos[:2] == pytest.approx(FEET[1][:2].tolist())
    assert pos[2] == pytest.approx(SUPPORT[1][2] - cfg.reach_m)
    # The feet in the air land where they would stop the body, but no further forward than
    # the frontmost last support of the feet not in doubt (leg 0's, x = 0.1), less the margin.
    assert reflex.moves[0].kind == "return"
    end0 = reflex.moves[0].at(1.0 + cfg.catch_swing_s)[0]
    assert end0[0] == pytest.approx(0.1 - 0.04) and end0[1] == pytest.approx(0.13)
    end3 = reflex.moves[3].at(1.0 + cfg.catch_swing_s)[0]
    assert end3[0] == pytest.approx(CAPTURE[3][0])


def test_with_midline_fraction_the_front_foot_next_to_the_late_one_lands_towards_the_midline():
    # Leg 0 is the front neighbour of the late leg 1 (nearest capture point).
    reflex = _braced(SupportConfig(enabled=True, midline_fraction=0.5))
    end0 = reflex.moves[0].at(1.0 + reflex.config.catch_swing_s)[0]
    assert end0[1] == pytest.approx(0.5 * (CAPTURE[0][1] + CAPTURE[1][1]))
    # The hind foot in the air is not next to a doubtful one: under its hip as before.
    end3 = reflex.moves[3].at(1.0 + reflex.config.catch_swing_s)[0]
    assert end3[1] == pytest.approx(CAPTURE[3][1])
    # Off by default.
    default = _braced(SupportConfig(enabled=True))
    assert default.moves[0].at(1.0 + 0.03)[0][1] == pytest.approx(CAPTURE[0][1])


def test_with_crouch_m_the_body_is_lowered_while_the_reflex_holds_it():
    reflex = _braced(SupportConfig(enabled=True, crouch_m=0.05))
    assert reflex.command(Command(vx_m_s=0.5)).body_height_m == pytest.approx(0.28 - 0.05)
    reflex.phase = "back_out"
    assert reflex.command(Command(vx_m_s=0.5)).body_height_m == pytest.approx(0.28)
    assert _braced(SupportConfig(enabled=True)).command(Command()).body_height_m == 0.28


def test_the_experimental_levers_name_their_bad_values():
    with pytest.raises(ValueError, match="hold_liftoff_s"):
        SupportConfig(hold_liftoff_s=-0.01)
    with pytest.raises(ValueError, match="midline_fraction"):
        SupportConfig(midline_fraction=1.5)
    with pytest.raises(ValueError, match="crouch_m"):
        SupportConfig(crouch_m=-0.1)


def test_a_late_foot_that_finds_the_ground_within_reach_lets_the_robot_walk_on():
    reflex = _braced(SupportConfig(enabled=True))
    t = 1.0
    for _ in range(30):
        t += DT
        reflex.update_landings(t, np.array([False, False, True, False]))
    assert reflex.phase == "brace"
    reflex.update_landings(t + DT, DOWN)  # the late foot touches (a step down)
    assert reflex.phase == "idle" and reflex.losses == 0 and reflex.moves == {}
    assert reflex.command(Command(vx_m_s=0.5)).vx_m_s == 0.5


def test_a_late_foot_with_no_ground_within_reach_is_lifted_back_to_known_ground():
    cfg = SupportConfig(enabled=True)
    reflex = _braced(cfg)
    # The foot reached the bottom of its search and felt nothing.
    deep = FEET.copy()
    deep[1, 2] = SUPPORT[1][2] - cfg.reach_m
    reflex.react(
        1.2,
        [],
        deep,
        SUPPORT,
        np.array([True, False, True, True]),
        (0.5, 0.0),
        0.0,
        [0.96] * 4,
        CAPTURE,
    )
    assert reflex.phase == "catch" and reflex.lost == [1] and reflex.losses == 1
    assert "no ground within 12 cm" in reflex.reason
    lift = reflex.moves[1]
    assert lift.kind == "lift"
    # Straight up first, clear of both ends, then back to known ground.
    apex = max(float(lift.end[2]), float(deep[1, 2])) + cfg.retreat_clearance_m
    assert lift.at(1.2 + 0.5 * cfg.retreat_swing_s)[0][2] == pytest.approx(apex)
    early = lift.at(1.2 + 0.2 * cfg.retreat_swing_s)[0]
    assert early[0] == pytest.approx(FEET[1][0]) and early[2] > deep[1, 2]
    assert lift.end[0] <= 0.1 - cfg.edge_margin_m + 1e-12


def test_after_a_catch_the_robot_settles_backs_out_against_the_motion_and_holds_until_released():
    cfg = SupportConfig(enabled=True, settle_s=0.2, back_out_s=0.5, back_out_speed_m_s=0.3)
    reflex = SupportReflex(4, cfg)
    late = [SupportReport(1, "late", "nothing felt")]
    reflex.react(1.0, late, FEET, SUPPORT, DOWN, (0.5, 0.0), 0.0, [0.9] * 4, CAPTURE)
    # Its search reaches the bottom of its reach and feels nothing: the foot is lost.
    deep = FEET.copy()
    deep[1, 2] = SUPPORT[1][2] - cfg.reach_m
    reflex.react(1.0 + DT, [], deep, SUPPORT, DOWN, (0.5, 0.0), 0.0, [0.9] * 4, CAPTURE)
    assert reflex.phase == "catch" and reflex.lost == [1]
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


def _walk(data: dict, config: ControllerConfig, until_s: float, c_hat=None):
    sc = build_scenario(data)
    sim = PyBulletA1(SimConfig(), sc.terrain, Imperfections.none())
    ctl = Controller(config)
    ticks = []
    try:
        state = sim.reset()
        for k in range(round(until_s / DT)):
            t = k * DT
            joint_cmd = ctl.step(state, sc.command_at(t), t, collapsibility=c_hat)
            tel = ctl.telemetry
            ticks.append(
                (t, tel.support_phase, tel.phase.stance.copy(), tel.mpc_forces_world_n.copy())
            )
            state = sim.step(joint_cmd)
    finally:
        sim.close()
    return ctl, ticks


@pytest.mark.slow
def test_over_a_hidden_pit_the_robot_braces_at_brace_after_s_and_drops_the_late_foot():
    cfg = ControllerConfig(support=SupportConfig(enabled=True, brace_after_s=0.04))
    ctl, ticks = _walk(_pit_scenario(0.3), cfg, 3.0)
    braced = [i for i, (_, phase, _, _) in enumerate(ticks) if phase == "brace"]
    assert braced, "the robot never braced over the pit"
    k = braced[0]
    t_brace = ticks[k][0]
    # The front-right foot (leg 1) was planned down at the last touchdown before it.
    touchdown = min(t for t, _, stance, _ in ticks[:k] if stance[1] and t > t_brace - 0.15)
    assert t_brace - touchdown == pytest.approx(0.04, abs=DT * 1.01)
    # From that tick on, the MPC plans no force on it; it finds no ground and is lost.
    assert all(np.all(forces[1] == 0.0) for _, _, _, forces in ticks[k:])
    assert ctl.support_reflex.losses >= 1
    assert "catch" in {phase for _, phase, _, _ in ticks[k:]}


@pytest.mark.slow
def test_the_reflex_never_engages_on_flat_ground_at_speed_and_is_off_by_default():
    flat = {
        "name": "flat",
        "duration_s": 3.0,
        "commands": [{"t_s": 0.0}, {"t_s": 0.3, "vx_m_s": 1.0}],
    }
    on = ControllerConfig(support=SupportConfig(enabled=True))
    ctl, ticks = _walk(flat, on, 3.0)
    assert ctl.support_reflex.braces == 0 and {p for _, p, _, _ in ticks} == {"idle"}
    assert ctl.support_figures()["support_unloaded"] == 0
    assert ControllerConfig().support.enabled is False
    off, ticks = _walk(_pit_scenario(0.3), ControllerConfig(), 2.9)
    assert off.support_reflex.braces == 0 and {p for _, p, _, _ in ticks} == {"idle"}


def test_a_felt_foot_on_ground_that_gives_way_stays_in_stance_and_the_layer_stays_idle():
    # Ĉ 0.9 under the front-right foot all along, on rigid flat ground it does feel: the
    # layer counts a handoff per stance of that foot and never engages.
    flat = {
        "name": "flat",
        "duration_s": 1.6,
        "commands": [{"t_s": 0.0}, {"t_s": 0.3, "vx_m_s": 0.5}],
    }
    on = ControllerConfig(support=SupportConfig(enabled=True))
    c_hat = np.array([0.0, 0.9, 0.0, 0.0])
    ctl, ticks = _walk(flat, on, 1.6, c_hat)
    assert {p for _, p, _, _ in ticks} == {"idle"}
    figures = ctl.support_figures()
    assert figures["support_braces"] == 0 and figures["support_losses"] == 0
    # Rigid ground bears every foot as planned: no stance lost its load.
    assert figures["support_unloaded"] == 0
    # One handoff per planned stance of leg 1 (standing counts as one).
    stances = 1 + sum(
        1 for (_, _, a, _), (_, _, b, _) in itertools.pairwise(ticks) if b[1] and not a[1]
    )
    assert figures["support_handoffs"] == stances and stances >= 3
    # The MPC keeps planning force on it in its stance.
    assert any(forces[1][2] > 10.0 for _, _, stance, forces in ticks[200:] if stance[1])
    assert ctl.telemetry.support_handoffs == stances


@pytest.mark.slow
def test_walk_support_reflex_turns_it_on_and_reports_braces_and_losses(tmp_path):
    from ddouble.runs.walk import WalkConfig, run_walk
    from ddouble.sim.scenario import load_scenario

    config = WalkConfig(scenario=load_scenario("pitfall_grass"), support_reflex=True)
    summary = run_walk(config).summary
    assert summary["support_braces"] >= 1 and summary["support_losses"] >= 1
    assert summary["support_handoffs"] == 0  # (a walk has no estimator, so no Ĉ)
    off = run_walk(WalkConfig(duration_s=0.5)).summary
    assert "support_braces" not in off


@pytest.mark.slow
def test_a_networked_run_turns_it_on_for_the_real_side_and_reports_it(capsys):
    from ddouble.cli import main

    args = ["run", "--scenario", "pitfall_grass", "--duration", "4", "--json"]
    main([*args, "--support-reflex"])
    summary = json.loads(capsys.readouterr().out)
    # The real robot's controller braced over the pit (the double, on rigid ground, runs
    # its usual controller).
    assert summary["support_braces"] >= 1 and summary["support_losses"] >= 1
    assert summary["support_handoffs"] >= 0
    assert main(["run", "--scenario", "flat", "--lockstep", "--support-reflex"]) == 2
    assert "--support-reflex runs on the networked real side" in capsys.readouterr().err


@pytest.mark.slow
def test_reflex_gain_sets_the_speed_the_real_side_backs_out_at(tmp_path):
    import pyarrow.parquet as pq

    from ddouble.cli import main
    from ddouble.sync.protocol import CommandSource

    out = tmp_path / "run"
    args = ["run", "--scenario", "collapsible_fr", "--model", "default", "--duration", "3.2"]
    main([*args, "--reflex-gain", "1.6", "--real-loop-ms", "5", "--out", str(out)])
    log = pq.read_table(out / "log.parquet").to_pydict()
    reflex = [
        vx
        for vx, src in zip(log["cmd_vx_m_s"], log["cmd_source"], strict=True)
        if src == CommandSource.REFLEX
    ]
    # The walk at 0.5 m/s is reversed at 1.6 times its speed (the default backs out at 1.0).
    assert MuxConfig().reflex_gain != 1.6
    assert reflex and max(abs(v) for v in reflex) <= 0.8 + 1e-6
    assert min(reflex) == pytest.approx(-0.8, abs=0.05)


@pytest.mark.slow
def test_on_the_doubles_rigid_flat_ground_a_foot_touches_down_within_a_tick_of_the_plan():
    # The double walks the real robot's gait clock on ideal flat ground: "its double touched
    # down and the real foot did not" is "the planned touchdown passed and the foot felt
    # nothing" (the late evidence), without the network hop.
    sim = PyBulletA1(SimConfig(physics_rate_hz=1000.0, control_rate_hz=500.0))
    ctl = Controller(ControllerConfig(control_rate_hz=500.0))
    state, prev_plan, prev_felt = sim.reset(), None, None
    due: list[float | None] = [None] * 4
    offsets_s: list[float] = []
    try:
        for k in range(1750):
            t = k / 500.0
            joint_cmd = ctl.step(state, Command() if t < 0.3 else Command(vx_m_s=1.0), t)
            plan, felt = ctl.telemetry.phase.stance.tolist(), state.foot_contact.tolist()
            if prev_plan is not None and t > 1.5:
                for i in range(4):
                    if plan[i] and not prev_plan[i]:
                        due[i] = t
                    if due[i] is not None and felt[i]:
                        # (a foot already down when it was due counts as 0)
                        offsets_s.append(t - due[i] if not prev_felt[i] else 0.0)
                        due[i] = None
            prev_plan, prev_felt = plan, felt
            state = sim.step(joint_cmd)
    finally:
        sim.close()
    assert len(offsets_s) >= 20
    assert max(offsets_s) <= 0.002 + 1e-9  # felt on the next control tick at the latest
