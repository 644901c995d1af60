"""Keyboard teleoperation: keys set a clamped operator command that reaches the real side.

Driven from a scripted key source against a real synchronizer (in a thread) with a fake
real side; the real side's own multiplexer logic is tested in test_command_mux.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from ddouble.cli import main
from ddouble.runs.teleop import ScriptedKeys, TeleopConfig, TeleopState, run_teleop
from ddouble.sync import protocol as P
from ddouble.sync.client import ObserverLink
from ddouble.sync.token import from_env
from sync_fakes import RawPeer, ServerThread, started_session, wait_until


def test_keys_step_the_command_within_the_operators_limits() -> None:
    st = TeleopState(TeleopConfig(max_vx_m_s=0.3))
    for key in "wwwww":  # five steps of 0.1 m/s, clamped at 0.3
        st.press(key)
    st.press("a")
    st.press("e")
    assert (st.command.vx_m_s, st.command.vy_m_s) == (0.3, 0.1)
    assert st.command.yaw_rate_rad_s == pytest.approx(-0.2)
    for _ in range(20):
        st.press("f")
    assert st.command.body_height_m == pytest.approx(0.2)  # the lowest allowed
    st.press(" ")
    assert (st.command.vx_m_s, st.command.vy_m_s, st.command.yaw_rate_rad_s) == (0, 0, 0)
    st.press("?")  # unknown keys change nothing
    assert not st.quit
    st.press("x")
    assert st.quit
    msg = st.message()
    assert msg.source == P.CommandSource.OPERATOR and msg.vx_m_s == 0.0


def test_teleop_commands_reach_the_real_side_and_end_with_a_stop() -> None:
    srv = ServerThread()
    try:
        real, _double = started_session(srv)
        link = ObserverLink("127.0.0.1", srv.port, from_env(), role=P.Role.OPERATOR)
        wait_until(lambda: len(srv.server.observers) == 1)
        keys = ScriptedKeys(["ww", None, None, "q", None, None, None])
        box: dict = {}
        th = threading.Thread(
            target=lambda: box.setdefault("fig", run_teleop(link, keys, TeleopConfig(rate_hz=50))),
            daemon=True,
        )
        th.start()
        th.join(10)
        got = []
        while (m := real.recv(0.3)) is not None:
            if isinstance(m, P.CommandMsg):
                got.append(m)
    finally:
        srv.stop()
    assert got and all(m.source == P.CommandSource.OPERATOR for m in got)
    assert max(m.vx_m_s for m in got) == pytest.approx(0.2)
    assert max(m.yaw_rate_rad_s for m in got) == pytest.approx(0.2)
    assert (got[-1].vx_m_s, got[-1].yaw_rate_rad_s) == (0.0, 0.0)  # a stop comes last
    assert box["fig"]["quit_by_key"] and box["fig"]["commands_sent"] >= len(got)


def test_without_the_token_the_operator_steers_nothing() -> None:
    srv = ServerThread()
    try:
        real, _double = started_session(srv)
        peer = RawPeer(srv.port, P.Role.OPERATOR, token="wrong")
        assert peer.closed_by_server()
        assert real.nothing_of(P.CommandMsg)
    finally:
        srv.stop()


def test_teleop_without_a_terminal_is_one_clear_line(capsys) -> None:
    assert main(["teleop", "--connect", "127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "ddouble teleop: error: ddouble teleop needs a terminal (standard input is not one)"
    ]


def test_an_estimate_and_an_executed_command_are_shown() -> None:
    st = TeleopState()
    st.absorb(P.Estimate(10, np.array([0.0, 0.3, 0.0, 0.0]), 0.02))
    st.absorb(P.CommandMsg(10, -0.5, 0.0, 0.0, 0.28, P.CommandSource.REFLEX))
    assert st.c_hat[1] == 0.3 and st.executed.source == P.CommandSource.REFLEX
