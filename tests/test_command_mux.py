"""The command multiplexer: priorities, timeouts, clamps, the reflex."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ddouble.control.command_mux import CommandMux, MuxConfig
from ddouble.robot.types import Command


def test_highest_priority_fresh_source_wins_and_times_out() -> None:
    mux = CommandMux()
    mux.submit("script", Command(0.5), 0.0)
    assert mux.select(0.1).source == "script"
    mux.submit("operator", Command(-0.3), 0.2)
    out = mux.select(0.3)
    assert out.source == "operator" and out.command.vx_m_s == pytest.approx(-0.3)
    # The operator's command expires after its timeout: the script takes over again.
    out = mux.select(0.2 + MuxConfig().timeouts_s["operator"] + 0.01)
    assert out.source == "script" and out.command.vx_m_s == pytest.approx(0.5)


def test_commands_are_clamped_and_non_finite_ones_become_a_stop() -> None:
    mux = CommandMux()
    mux.submit("script", Command(9.0, -9.0, 9.0), 0.0)
    out = mux.select(0.0)
    cfg = mux.config
    assert out.command.vx_m_s == cfg.max_vx_m_s
    assert out.command.vy_m_s == -cfg.max_vy_m_s
    assert out.command.yaw_rate_rad_s == cfg.max_yaw_rate_rad_s
    mux.submit("operator", Command(math.nan), 0.1)
    out = mux.select(0.1)
    assert out.source == "safety" and out.command.is_zero()


def test_reflex_reverses_the_motion_for_its_hold_time_then_hands_back() -> None:
    mux = CommandMux(
        MuxConfig(reflex_gain=2.5, reflex_hold_s=1.0, reflex_confirm_s=0.0, reflex_threshold=0.2)
    )
    mux.submit("script", Command(0.4, 0.0), 0.0)
    mux.select(0.0)
    assert not mux.observe_collapsibility(np.array([0.0, 0.19, 0.0, 0.0]), 0.5)
    assert mux.observe_collapsibility(np.array([0.0, 0.25, 0.0, 0.0]), 0.6)
    out = mux.select(0.7)
    assert out.reflex_active and out.source == "reflex"
    assert out.command.vx_m_s == pytest.approx(-1.0)  # opposite, 2.5× the 0.4 m/s motion
    # Estimates during the hold do not re-trigger it.
    assert not mux.observe_collapsibility(np.ones(4), 1.0)
    assert mux.select(1.61).source == "script"
    assert mux.reflex_count == 1


def test_sideways_reflex_steps_back_sideways() -> None:
    # 20 ms at or above the threshold to confirm; the paper's 2.5 times the speed.
    mux = CommandMux(MuxConfig(reflex_confirm_s=0.02, reflex_gain=2.5))
    mux.submit("operator", Command(0.0, -0.3), 0.0)
    mux.select(0.0)
    assert not mux.observe_collapsibility(np.array([0.0, 0.3, 0.0, 0.3]), 0.08)
    assert mux.observe_collapsibility(np.array([0.0, 0.3, 0.0, 0.3]), 0.1)
    out = mux.select(0.2)
    assert out.command.vx_m_s == pytest.approx(0.0)
    assert out.command.vy_m_s == pytest.approx(0.75)


def test_unknown_source_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown command source"):
        CommandMux().submit("joystick2", Command(), 0.0)


def test_a_low_body_height_command_is_clamped_to_the_safe_range() -> None:
    """An operator asking for 0.05 m (the trunk on the ground) gets the minimum, 0.18 m."""
    mux = CommandMux()
    mux.submit("operator", Command(0.2, 0.0, 0.0, 0.05), 0.0)
    out = mux.select(0.0)
    assert out.source == "operator"
    assert out.command.body_height_m == pytest.approx(0.18)
    mux.submit("operator", Command(0.2, 0.0, 0.0, 0.9), 0.1)
    assert mux.select(0.1).command.body_height_m == pytest.approx(0.34)
    mux.submit("operator", Command(0.2, 0.0, 0.0, 0.30), 0.2)
    assert mux.select(0.2).command.body_height_m == pytest.approx(0.30)


def test_every_commanded_field_is_clamped_whatever_the_source() -> None:
    mux = CommandMux(MuxConfig(reflex_confirm_s=0.02))
    mux.submit("script", Command(-9.0, 9.0, -9.0, 0.0), 0.0)
    out = mux.select(0.0).command
    cfg = mux.config
    assert out.vx_m_s == -cfg.max_vx_m_s and out.vy_m_s == cfg.max_vy_m_s
    assert out.yaw_rate_rad_s == -cfg.max_yaw_rate_rad_s
    assert out.body_height_m == cfg.min_body_height_m
    # The reflex keeps the (clamped) height of the motion it reverses.
    for t in (0.08, 0.1):  # confirmed: 20 ms at or above the threshold
        mux.observe_collapsibility(np.array([0.0, 0.9, 0.0, 0.0]), t, Command(0.5, 0, 0, 0.01))
    reflex = mux.select(0.1)
    assert reflex.source == "reflex" and reflex.command.body_height_m == cfg.min_body_height_m


def test_the_body_height_range_follows_the_robot_spec() -> None:
    from ddouble.robot.robots.a1 import A1

    cfg = MuxConfig.for_robot(A1)
    assert (cfg.min_body_height_m, cfg.max_body_height_m) == pytest.approx((0.18, 0.34))
    with pytest.raises(ValueError):
        MuxConfig(min_body_height_m=0.3, max_body_height_m=0.2)


def _watched(**kw) -> CommandMux:
    mux = CommandMux(MuxConfig(perception_timeout_s=0.1, perception_grace_s=0.6, **kw))
    mux.expect_perception()
    mux.submit("script", Command(0.5, 0.0, 0.0, 0.28), 0.0)
    return mux


def test_the_mux_stops_safely_when_the_newest_estimate_is_older_than_the_bound() -> None:
    mux = _watched()
    mux.observe_estimate_time(0.55)
    assert mux.select(0.64).source == "script"  # 90 ms old: alive
    out = mux.select(0.66)  # 110 ms old
    assert out.source == "safe"
    assert mux.safe.lost_at_s == pytest.approx(0.66)
    assert "estimate" in mux.safe.reason
    # Latched: a fresh estimate does not bring the walk back.
    mux.observe_estimate_time(0.7)
    assert mux.select(0.7).source == "safe"
    assert mux.select(1.0).source == "safe"
    assert mux.safe.safe_s == pytest.approx(1.0 - 0.66)


def test_the_mux_never_stops_for_perception_before_the_grace_period() -> None:
    mux = _watched()
    for k in range(60):  # no estimate at all up to 0.59 s
        assert mux.select(k * 0.01).source == "script"
    assert mux.safe.lost_at_s is None
    assert mux.select(0.61).source == "safe"
    assert mux.safe.reason.startswith("no estimate")


def test_fresh_estimates_keep_the_normal_command() -> None:
    mux = _watched()
    for k in range(300):
        t = k * 0.002
        if k % 10 == 0 and t >= 0.5:
            mux.observe_estimate_time(t - 0.03)  # 30 ms behind
        assert mux.select(t).source == "script"
    assert mux.safe.lost_at_s is None and mux.safe.safe_s == 0.0


def test_the_safe_command_is_zero_velocity_at_nominal_height_and_outranks_operator_and_reflex():
    mux = _watched(reflex_confirm_s=0.02)
    mux.submit("operator", Command(0.8, 0.2, 0.5, 0.30), 0.69)
    assert not mux.observe_collapsibility(np.array([0.0, 0.9, 0.0, 0.0]), 0.67)
    assert mux.observe_collapsibility(np.array([0.0, 0.9, 0.0, 0.0]), 0.69)
    out = mux.select(0.7)
    assert out.source == "safe" and not out.reflex_active
    assert out.command == Command(0.0, 0.0, 0.0, 0.28)


def test_the_mux_stops_safely_when_told_the_perception_is_gone() -> None:
    mux = _watched()
    mux.observe_estimate_time(0.1)
    mux.perception_lost("synchronizer link lost")
    assert mux.select(0.2).source == "safe"  # even inside the grace period
    assert mux.safe.reason == "synchronizer link lost"


def test_unlatched_safe_stop_lets_go_once_a_fresh_estimate_arrives() -> None:
    mux = _watched(safe_latched=False)
    mux.observe_estimate_time(0.6)
    assert mux.select(0.75).source == "safe"
    mux.observe_estimate_time(0.74)
    assert mux.select(0.76).source == "script"
    assert mux.safe.lost_at_s == pytest.approx(0.75)


def test_without_a_watchdog_or_any_estimate_the_mux_never_stops_for_perception() -> None:
    off = CommandMux(MuxConfig(perception_timeout_s=None))
    off.expect_perception()
    off.observe_estimate_time(0.0)
    unarmed = CommandMux()  # a run that never sees an estimate
    for mux in (off, unarmed):
        mux.submit("script", Command(0.5), 0.0)
        assert mux.select(5.0).source == "script"


def test_a_run_exits_non_zero_naming_each_piece_that_failed(capsys) -> None:
    from ddouble.cli._common import PERCEPTION_LOST_EXIT, PIECE_LOST_EXIT, perception_exit

    ok = {"perception_lost_s": None, "exit_codes": {"server": 0, "double": 0, "real": 0}}
    assert perception_exit(ok, False) == 0
    lost = {
        "perception_lost_s": None,
        "exit_codes": {"server": -9, "double": 1, "estimator": 1, "real": 0},
        "errors": {"double": "ddouble double: error: synchronizer link lost: reset"},
    }
    assert perception_exit(lost, False) == PIECE_LOST_EXIT
    err = capsys.readouterr().err
    assert "the double process exited with code 1: ddouble double: error: synchronizer" in err
    assert "the server process exited with code -9" in err
    # With --allow-perception-loss the estimator's end is forgiven, the others' are not.
    assert perception_exit(lost, True) == PIECE_LOST_EXIT
    assert "estimator" not in capsys.readouterr().err
    only_estimator = {"perception_lost_s": None, "exit_codes": {"estimator": 1, "real": 0}}
    assert perception_exit(only_estimator, True) == 0
    # Allowed: the real side's own "perception lost" exit (3) is not a failed piece.
    allowed = {"perception_lost_s": 1.9, "exit_codes": {"real": PERCEPTION_LOST_EXIT}}
    assert perception_exit(allowed, True) == 0
    assert perception_exit({"perception_lost_s": None, "exit_codes": {"real": 1}}, True) == 4
    assert perception_exit({**lost, "perception_lost_s": 1.2}, False) == PERCEPTION_LOST_EXIT


def test_a_stop_request_ends_the_wait_for_start_at_once() -> None:
    from ddouble.double.runtime import _Stop, wait_for_start

    class Link:
        def __init__(self, answers):
            self.answers, self.calls = list(answers), []

        def wait_start(self, timeout_s):
            self.calls.append(timeout_s)
            return self.answers.pop(0) if self.answers else None

    stop = _Stop()
    link = Link([None, None, 0])  # START at step 0 on the third slice
    assert wait_for_start(link, stop, timeout_s=5.0) == 0
    assert max(link.calls) <= 0.25  # never blind to a stop request for longer
    stop.requested = True
    with pytest.raises(KeyboardInterrupt):
        wait_for_start(Link([]), stop, timeout_s=5.0)
    assert wait_for_start(Link([False] * 3), _Stop(), timeout_s=0.0) is None


def test_the_safe_stop_stands_then_damps_once_the_operators_link_is_gone_too() -> None:
    mux = _watched(safe_damping_after_s=1.0)
    mux.observe_estimate_time(0.1)
    mux.perception_lost("synchronizer link lost")
    out = mux.select(0.2)
    assert out.source == "safe" and not out.damping  # the operator could still steer
    mux.operator_link_lost("the operator's link is gone with it")
    assert not mux.select(1.1).damping  # standing first, for safe_damping_after_s
    out = mux.select(1.2)
    assert out.source == "safe" and out.damping
    assert mux.safe.damping_since_s == pytest.approx(1.2)
    assert "operator" in mux.safe.damping_reason
    assert mux.select(5.0).damping  # and it stays so


def test_a_local_operator_keeps_the_safe_stop_standing_and_none_never_damps() -> None:
    mux = _watched(safe_damping_after_s=0.5)
    mux.perception_lost("synchronizer link lost")
    mux.operator_link_lost("gone")
    for k in range(10):  # e.g. the robot's own remote, every 0.2 s
        t = 0.2 * k
        mux.submit("operator", Command(), t)
        assert not mux.select(t + 0.1).damping
    never = _watched(safe_damping_after_s=None)
    never.perception_lost("lost")
    never.operator_link_lost("gone")
    assert not never.select(10.0).damping
    with pytest.raises(ValueError, match="safe_damping_after_s"):
        MuxConfig(safe_damping_after_s=-1.0)


def test_a_lost_piece_stops_even_a_run_without_an_estimator() -> None:
    mux = CommandMux(MuxConfig(perception_timeout_s=None))
    mux.submit("script", Command(0.5, 0.0, 0.0, 0.28), 0.0)
    assert mux.select(0.1).source == "script"
    mux.piece_lost("the double left the session")
    out = mux.select(0.2)
    assert out.source == "safe" and out.command.vx_m_s == 0.0
    assert mux.safe.reason == "the double left the session"
