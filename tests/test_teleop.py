"""Keyboard teleoperation: keys set a clamped operator command that reaches the real side.

Driven from a scripted key source against a real synchronizer (in a thread) with a fake
real side; the real side's own multiplexer logic is tested in test_command_mux.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from ddouble.cli import main
from ddouble.runs import gamepad as G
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


# -- the gamepad ------------------------------------------------------------------------------
class FakePad:
    """A stand-in for an evdev device: queued events behind a readable file descriptor."""

    def __init__(self, events=(), ranges=None) -> None:
        import os
        from types import SimpleNamespace as NS

        self._r, self._w = os.pipe()
        self.ranges = ranges or {G.ABS_X: (-32768, 32767), G.ABS_Y: (-32768, 32767),
                                 G.ABS_RX: (-32768, 32767)}  # fmt: skip
        self.queue = [NS(type=t, code=c, value=v) for t, c, v in events]
        self.unplugged = False
        if self.queue:
            os.write(self._w, b"x")

    def fileno(self) -> int:
        return self._r

    def absinfo(self, code):
        from types import SimpleNamespace as NS

        lo, hi = self.ranges[code]
        return NS(min=lo, max=hi)

    def read(self):
        import os

        if self.unplugged:
            raise OSError(19, "No such device")
        os.read(self._r, 1)
        out, self.queue = self.queue, []
        return out

    def close(self) -> None:
        import os

        os.close(self._r)
        os.close(self._w)


def test_the_gamepad_drives_only_while_lb_is_held_and_maps_sticks_to_the_limits() -> None:
    pad = G.PadMapper({G.ABS_X: (0, 255), G.ABS_Y: (0, 255), G.ABS_RX: (0, 255)})
    st = TeleopState(TeleopConfig(max_vx_m_s=0.8, max_vy_m_s=0.4, max_yaw_rate_rad_s=1.0))
    pad.feed(G.EV_ABS, G.ABS_Y, 0)  # left stick full up, LB not held
    st.apply(pad.reading())
    assert st.command.vx_m_s == 0.0
    pad.feed(G.EV_KEY, G.BTN_TL, 1)
    st.apply(pad.reading())
    assert st.command.vx_m_s == pytest.approx(0.8, abs=0.01)
    pad.feed(G.EV_ABS, G.ABS_X, 0)  # full left: +y
    pad.feed(G.EV_ABS, G.ABS_RX, 255)  # right stick right: clockwise
    st.apply(pad.reading())
    assert st.command.vy_m_s == pytest.approx(0.4, abs=0.01)
    assert st.command.yaw_rate_rad_s == pytest.approx(-1.0, abs=0.01)
    pad.feed(G.EV_ABS, G.ABS_X, 135)  # inside the dead zone: centred
    st.apply(pad.reading())
    assert st.command.vy_m_s == 0.0
    pad.feed(G.EV_KEY, G.BTN_TL, 0)  # let go of LB: a stop
    st.apply(pad.reading())
    assert (st.command.vx_m_s, st.command.yaw_rate_rad_s) == (0.0, 0.0)
    assert pad.reading() is None  # nothing changed since


def test_gamepad_a_stops_until_the_sticks_are_centred_and_the_d_pad_steps_the_height() -> None:
    pad = G.PadMapper({G.ABS_X: (-100, 100), G.ABS_Y: (-100, 100), G.ABS_RX: (-100, 100)})
    st = TeleopState()
    for ev in ((G.EV_KEY, G.BTN_TL, 1), (G.EV_ABS, G.ABS_Y, -100), (G.EV_KEY, G.BTN_SOUTH, 1)):
        pad.feed(*ev)
    st.apply(pad.reading())
    assert st.command.vx_m_s == 0.0  # A wins over a stick held forward
    pad.feed(G.EV_ABS, G.ABS_Y, -90)
    st.apply(pad.reading())
    assert st.command.vx_m_s == 0.0  # still stopped: the stick never came back
    pad.feed(G.EV_ABS, G.ABS_Y, 0)
    st.apply(pad.reading())
    pad.feed(G.EV_ABS, G.ABS_Y, -100)
    st.apply(pad.reading())
    assert st.command.vx_m_s == pytest.approx(1.0)  # centred, then forward again: drives
    h0 = st.command.body_height_m
    for value in (-1, 0, -1, 0):  # d-pad up twice
        pad.feed(G.EV_ABS, G.ABS_HAT0Y, value)
    st.apply(pad.reading())
    assert st.command.body_height_m == pytest.approx(h0 + 0.02)
    pad.feed(G.EV_KEY, G.BTN_START, 1)
    st.apply(pad.reading())
    assert st.quit and st.command.vx_m_s == 0.0


def test_teleop_gamepad_without_a_pad_is_one_clear_line(capsys) -> None:
    pytest.importorskip("evdev")
    assert main(["teleop", "--connect", "127.0.0.1:1", "--gamepad", "/nonexistent/event9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot open the gamepad /nonexistent/event9" in err[0]


def test_a_gamepad_without_two_sticks_is_refused_in_one_line() -> None:
    with pytest.raises(ValueError, match="no axis 3"):
        G.PadMapper({G.ABS_X: (0, 255), G.ABS_Y: (0, 255)})
    with pytest.raises(OSError, match="no gamepad found"):
        G.find_gamepad(lambda: [], None)


def test_gamepad_commands_reach_the_real_side_and_an_unplugged_pad_ends_with_a_stop() -> None:
    events = [(G.EV_KEY, G.BTN_TL, 1), (G.EV_ABS, G.ABS_Y, -32768)]
    fake = FakePad(events)
    source = G.EvdevGamepad(device=fake)
    srv = ServerThread()
    try:
        real, _double = started_session(srv)
        link = ObserverLink("127.0.0.1", srv.port, from_env(), role=P.Role.OPERATOR)
        wait_until(lambda: len(srv.server.observers) == 1)
        box: dict = {}

        def drive() -> None:
            try:
                run_teleop(link, source, TeleopConfig(rate_hz=50, max_vx_m_s=0.6))
            except OSError as exc:
                box["error"] = str(exc)

        th = threading.Thread(target=drive, daemon=True)
        th.start()
        got = []
        deadline = 50
        while deadline and not any(m.vx_m_s > 0.5 for m in got):
            if isinstance(m := real.recv(0.1), P.CommandMsg):
                got.append(m)
            deadline -= 1
        fake.unplugged = True
        import os

        os.write(fake._w, b"x")
        th.join(10)
        while (m := real.recv(0.3)) is not None:
            if isinstance(m, P.CommandMsg):
                got.append(m)
    finally:
        srv.stop()
    assert max(m.vx_m_s for m in got) == pytest.approx(0.6, abs=0.01)
    assert "gamepad lost" in box["error"]
    assert got[-1].vx_m_s == 0.0  # the stop went out on the way down
