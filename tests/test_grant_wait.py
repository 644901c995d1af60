"""The double's wait for its grants: the arrival predictor, the polling window, and
DoubleLink receiving grants before, inside and after the window."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from ddouble.sync import protocol as P
from ddouble.sync.client import Connection, DoubleLink, ObserverLink
from ddouble.sync.grant_wait import (
    BLOCK,
    GRANT_WAITS,
    POLL,
    GrantClock,
    GrantWait,
    grant_wait_named,
)
from sync_fakes import RawPeer, ServerThread, state, wait_until

T = 0.002


# -- GrantClock (times passed in) --------------------------------------------------------------
def test_no_prediction_before_the_first_receipt() -> None:
    assert GrantClock(T).due(5) is None


def test_regular_receipts_predict_the_next_one() -> None:
    clock = GrantClock(T)
    for k in range(10):
        clock.observe(k, 1.0 + k * T)
    assert clock.due(10) == pytest.approx(1.0 + 10 * T, abs=1e-9)
    assert clock.period_s == pytest.approx(T)


def test_late_receipts_do_not_pull_the_prediction_later() -> None:
    clock = GrantClock(T, history=8)
    for k in range(40):
        late = 0.0003 if k % 2 else 0.0  # every other step 0.3 ms late
        clock.observe(k, 1.0 + k * T + late)
    # The envelope is the on-time receipts carried forward, at the true period.
    assert clock.period_s == pytest.approx(T, abs=1e-9)
    assert clock.due(40) == pytest.approx(1.0 + 40 * T, abs=1e-9)


def test_a_real_robot_paced_at_another_rate_is_followed() -> None:
    clock = GrantClock(T)  # nominal 2 ms, the real robot runs at 2.5 ms
    for k in range(12):
        clock.observe(k, 3.0 + k * 0.0025)
    assert clock.period_s == pytest.approx(0.0025)
    assert clock.due(12) == pytest.approx(3.0 + 12 * 0.0025, abs=1e-9)


def test_a_grant_covering_several_steps_gives_per_step_intervals() -> None:
    clock = GrantClock(T)
    clock.observe(0, 0.0)
    clock.observe(3, 3 * 0.004)  # one grant for three steps, 4 ms per step
    assert clock.period_s == pytest.approx(0.004)


def test_stale_and_repeated_grants_are_ignored() -> None:
    clock = GrantClock(T)
    clock.observe(5, 1.0)
    clock.observe(5, 1.5)
    clock.observe(4, 2.0)
    assert clock.period_s == T
    assert clock.due(6) == pytest.approx(1.0 + T)


def test_a_phase_shift_of_the_real_robot_is_followed_after_the_history() -> None:
    clock = GrantClock(T, history=4)
    for k in range(4):
        clock.observe(k, k * T)
    for k in range(4, 12):  # the real robot now publishes 0.5 ms later every step
        clock.observe(k, k * T + 0.0005)
    assert clock.due(12) == pytest.approx(12 * T + 0.0005, abs=1e-6)


@pytest.mark.parametrize(("period_s", "history"), [(0.0, 8), (-1.0, 8), (T, 0)])
def test_grant_clock_refuses_nonsense(period_s: float, history: int) -> None:
    with pytest.raises(ValueError, match=r"period_s|history"):
        GrantClock(period_s, history)


# -- GrantWait -------------------------------------------------------------------------------
def test_grant_wait_choices() -> None:
    assert POLL.spins and not BLOCK.spins
    assert GRANT_WAITS == {"poll": POLL, "block": BLOCK}
    assert grant_wait_named("block") is BLOCK
    with pytest.raises(ValueError, match="poll, block"):
        grant_wait_named("spin")


@pytest.mark.parametrize("field", ["spin_before_s", "spin_after_s"])
@pytest.mark.parametrize("value", [-1e-6, 0.5, float("nan")])  # 0.5 s: a busy loop
def test_grant_wait_refuses_windows_out_of_range(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        GrantWait(**{field: value})


# -- DoubleLink against the synchronizer ------------------------------------------------------
@pytest.fixture
def session():
    """A synchronizer, a raw real side and a polling DoubleLink, both started."""
    srv = ServerThread()
    real = RawPeer(srv.port, P.Role.REAL)
    double = DoubleLink("127.0.0.1", srv.port, (), wait=GrantWait(0.001, 0.01))
    real.expect(P.Start)
    assert double.wait_start(5) == 0
    try:
        yield srv, real, double
    finally:
        double.close()
        real.close()
        srv.stop()


def _publish_later(real: RawPeer, step: int, delay_s: float) -> threading.Timer:
    timer = threading.Timer(delay_s, lambda: real.send(state(step, 1.0)))
    timer.start()
    return timer


def test_a_due_grant_is_received_by_polling(session) -> None:
    _, real, double = session
    double.wait = GrantWait(0.001, 0.08)  # an 80 ms polling window after the due time
    double.clock.observe(-1, time.monotonic() - T)  # grant 0 due now
    timer = _publish_later(real, 0, 0.02)
    assert double.request(0, timeout_s=5.0) == 0
    timer.join()
    # Received while polling: polled for about the 20 ms it took, not the whole window.
    assert 0.0 < double.spin_s_total < 0.06


def test_a_grant_before_the_window_is_received_sleeping(session) -> None:
    _, real, double = session
    double.clock.observe(-1, time.monotonic() + 10.0)  # due in 10 s: far outside
    timer = _publish_later(real, 0, 0.02)
    assert double.request(0, timeout_s=5.0) == 0
    timer.join()
    assert double.spin_s_total == 0.0


def test_a_grant_after_the_window_is_received_blocking(session) -> None:
    _, real, double = session
    double.clock.observe(-1, time.monotonic())
    timer = _publish_later(real, 0, 0.3)  # long after the window closed
    assert double.request(0, timeout_s=5.0) == 0
    timer.join()
    # Polled through its window only, then slept for the rest of the wait.
    assert 0.0 < double.spin_s_total < double.wait_s_total - 0.1


def test_commands_arriving_while_polling_are_kept(session) -> None:
    srv, real, double = session
    obs = ObserverLink("127.0.0.1", srv.port)
    try:
        wait_until(lambda: len(srv.server.observers) == 1)
        double.wait = GrantWait(0.001, 0.08)
        double.clock.observe(-1, time.monotonic() - T)

        def later() -> None:
            real.send(P.CommandMsg(0, 0.4, 0.0, 0.0, 0.28))
            time.sleep(0.005)
            real.send(state(0, 1.0))

        timer = threading.Timer(0.01, later)
        timer.start()
        assert double.request(0, timeout_s=5.0) == 0
        timer.join()
        assert 0.0 < double.spin_s_total < 0.06  # the command came while polling
        assert double.command_at(0).vx_m_s == 0.4
    finally:
        obs.close()


@pytest.mark.parametrize("due_in_s", [10.0, 0.0, -1.0], ids=["sleeping", "polling", "blocking"])
def test_no_grant_returns_none_at_the_timeout_whatever_the_prediction(session, due_in_s) -> None:
    _, _, double = session
    double.wait = GrantWait(0.001, 0.05)
    double.clock.observe(-1, time.monotonic() + due_in_s - T)
    t0 = time.monotonic()
    assert double.request(0, timeout_s=0.3) is None
    assert time.monotonic() - t0 < 2.0  # not the 10 s of a prediction past the deadline


def test_a_send_never_runs_on_a_socket_a_read_left_non_blocking() -> None:
    # A peer that takes the connection and never reads: the send buffer fills up.
    lsock = socket.create_server(("127.0.0.1", 0))
    lsock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    accepted = []
    threading.Thread(target=lambda: accepted.append(lsock.accept()), daemon=True).start()
    conn = Connection("127.0.0.1", lsock.getsockname()[1], P.Hello(P.Role.DOUBLE), timeout_s=0.3)
    try:
        assert conn.recv(0.0) is None  # a read that does not wait at all
        frame = state(1, 2.0, 200)
        with pytest.raises(ConnectionError, match=r"cannot send.*TimeoutError"):
            for _ in range(10_000):  # a full buffer: a timeout, never a half-written frame
                conn.send(frame)
    finally:
        conn.sock.close()
        lsock.close()


@pytest.mark.parametrize("wait", [POLL, BLOCK], ids=["poll", "block"])
def test_request_returns_none_when_the_server_goes_away_while_waiting(wait) -> None:
    srv = ServerThread()
    real = RawPeer(srv.port, P.Role.REAL)
    double = DoubleLink("127.0.0.1", srv.port, (), wait=wait)
    try:
        assert double.wait_start(5) == 0
        double.clock.observe(-1, time.monotonic() + 0.05)  # due while the server stops
        threading.Timer(0.05, srv.stop).start()
        assert double.request(0, timeout_s=3.0) is None
    finally:
        double.close()
        real.close()


def test_a_stream_of_steps_is_granted_in_order_while_polling(session) -> None:
    _, real, double = session
    got = []

    def publish() -> None:
        t0 = time.monotonic()
        for n in range(40):
            while time.monotonic() < t0 + n * T:
                time.sleep(0.0002)
            real.send(state(n, 1.0))

    publisher = threading.Thread(target=publish)
    publisher.start()
    granted = -1
    for n in range(40):
        if n > granted:
            granted = double.request(n, timeout_s=5.0)
            assert granted is not None and granted >= n
            got.append(granted)
    publisher.join()
    assert got == sorted(got) and got[-1] == 39
    assert double.clock.period_s < 0.02  # learnt from the receipts, near the 2 ms pace


def test_wait_readable_beyond_select_s_descriptor_limit(session, monkeypatch) -> None:
    from ddouble.sync import client

    _, real, double = session
    monkeypatch.setattr(client, "_SELECT_FD_LIMIT", 0)  # as if the descriptor were ≥ 1024
    assert not double.conn.wait_readable(0.01)
    real.send(state(0, 1.0))
    assert double.conn.wait_readable(2.0)
    assert isinstance(double.conn.recv(1.0), P.Grant)
