"""Authorised peers only: tokens, read-only observers, refusals, HELLO timeout, the cap, the
double slot, non-finite states at the sender, port checks, and a protocol fuzzer."""

from __future__ import annotations

import logging
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ddouble.sync import protocol as P
from ddouble.sync import token as T
from ddouble.sync.client import DoubleLink, ObserverLink, RealLink
from ddouble.sync.server import ServerConfig, SyncServer
from sync_fakes import RawPeer, ServerThread, lockstep_steps, started_session, state, wait_until

TOKEN = "unit-test-token"


@pytest.fixture
def srv():
    s = ServerThread(ServerConfig(token=TOKEN))
    yield s
    s.stop()


def _peer(s: ServerThread, role: P.Role, token: str | None = TOKEN) -> RawPeer:
    return RawPeer(s.port, role, token=token)


# -- steering needs the token ------------------------------------------------------------------
def test_a_fake_estimate_from_an_unauthenticated_observer_does_not_reach_the_real_side(srv):
    real, _double = started_session(srv, token=TOKEN)
    fake = _peer(srv, P.Role.OBSERVER, token="")  # read-only: accepted on loopback
    wait_until(lambda: len(srv.server.observers) == 1)
    fake.send(P.Estimate(0, np.ones(4), 0.0))  # Ĉ = 1 would fire the reflex
    assert real.nothing_of(P.Estimate, 0.3)
    wait_until(lambda: srv.stats.steering_dropped == 1)
    # The estimator, with the token, does reach it.
    est = _peer(srv, P.Role.ESTIMATOR)
    wait_until(lambda: len(srv.server.observers) == 2)
    est.send(P.Estimate(0, np.full(4, 0.5), 0.0))
    assert real.expect(P.Estimate).c_hat[0] == 0.5


def test_an_operator_command_from_an_unauthenticated_observer_does_not_reach_the_real_side(srv):
    real, _double = started_session(srv, token=TOKEN)
    fake = _peer(srv, P.Role.OBSERVER, token="")
    wait_until(lambda: len(srv.server.observers) == 1)
    fake.send(P.CommandMsg(0, 0.0, 0.0, 0.0, 0.05, P.CommandSource.OPERATOR))
    assert real.nothing_of(P.CommandMsg, 0.3)
    assert srv.stats.steering_dropped == 1
    # An observer claiming the operator role without the token is refused outright.
    liar = _peer(srv, P.Role.OPERATOR, token="")
    assert "authentication failed" in liar.expect(P.Error).reason
    assert liar.closed_by_server()


def test_a_vacated_double_slot_cannot_be_taken_by_a_peer_without_the_token(srv):
    real, double = started_session(srv, token=TOKEN)
    lockstep_steps(real, double, range(3))
    obs = _peer(srv, P.Role.OBSERVER, token="")
    double.close()
    wait_until(lambda: srv.server.double is None)
    for token in ("", "guess"):
        fake = _peer(srv, P.Role.DOUBLE, token=token)
        assert "authentication failed" in fake.expect(P.Error).reason
        assert fake.closed_by_server()
        assert srv.server.double is None
    # No invented state goes out in a pair; the rightful double (with the token) rejoins.
    rejoined = _peer(srv, P.Role.DOUBLE)
    start = rejoined.expect(P.Start).step
    for n in range(start, start + 11):
        rejoined.send(P.Ready(n))
        real.send(state(n, 1.0))
        rejoined.expect(P.Grant, where=lambda m, n=n: m.step >= n)
        rejoined.send(state(n, 2.0))
    pair = obs.expect(P.Pair, where=lambda m: m.step >= start)
    assert pair.double.vector[1] == 2.0


def test_a_second_double_cannot_hijack_the_slot_even_with_the_token(srv):
    real, double = started_session(srv, token=TOKEN)
    other = _peer(srv, P.Role.DOUBLE)
    assert "already connected" in other.expect(P.Error).reason
    lockstep_steps(real, double, range(2))


def test_a_tokenless_server_refuses_every_steering_role_by_default(monkeypatch):
    monkeypatch.delenv(T.ENV_TOKEN)
    s = ServerThread(ServerConfig())
    try:
        for role in P.STEERING_ROLES:
            p = _peer(s, role, token="")
            assert "no session token" in p.expect(P.Error).reason
            assert p.closed_by_server()
        obs = _peer(s, P.Role.OBSERVER, token="")  # read-only: served
        wait_until(lambda: len(s.server.observers) == 1)
        obs.close()
    finally:
        s.stop()
    # The explicit opt-in (tests, benchmarks) serves them on loopback only.
    s = ServerThread(ServerConfig(allow_tokenless_loopback=True))
    try:
        started_session(s, token="")
    finally:
        s.stop()
    with pytest.raises(ValueError):
        ServerConfig(host="0.0.0.0", token="t", allow_tokenless_loopback=True).validate()


def test_an_empty_host_means_every_interface_and_requires_the_token(monkeypatch):
    monkeypatch.delenv(T.ENV_TOKEN)
    with pytest.raises(ValueError, match="every interface"):
        SyncServer(ServerConfig(host=""))
    ServerConfig(host="", token="t").validate()


def test_the_token_comes_from_the_environment_or_a_private_file(tmp_path, monkeypatch):
    monkeypatch.setenv(T.ENV_TOKEN, "from-env")
    assert ServerConfig().token == "from-env"
    monkeypatch.delenv(T.ENV_TOKEN)
    path = T.write_token_file(tmp_path / "token", T.generate())
    assert path.stat().st_mode & 0o777 == 0o600
    monkeypatch.setenv(T.ENV_TOKEN_FILE, str(path))
    assert ServerConfig().token == path.read_text().strip()
    path.chmod(0o644)
    with pytest.raises(T.TokenError, match="accessible by others"):
        T.from_env()
    with pytest.raises(FileExistsError):
        T.write_token_file(path, "x")
    assert len(T.generate()) >= 43 and T.generate() != T.generate()


def test_a_token_file_that_is_a_directory_or_not_text_is_named_as_such(tmp_path):
    folder = tmp_path / "tokens"
    folder.mkdir(mode=0o700)
    with pytest.raises(T.TokenError, match="tokens is a directory"):
        T.read_token_file(folder)
    binary = tmp_path / "binary.token"
    binary.write_bytes(b"\xad\xff\x00 not text")
    binary.chmod(0o600)
    with pytest.raises(T.TokenError, match=r"binary\.token is not text"):
        T.read_token_file(binary)


# -- refusals ----------------------------------------------------------------------------------
def test_wrong_tokens_are_compared_in_constant_time_rate_limited_and_logged(caplog, monkeypatch):
    calls = []
    real_compare = T.hmac.compare_digest

    def spy(a, b):
        calls.append((a, b))
        return real_compare(a, b)

    monkeypatch.setattr(T.hmac, "compare_digest", spy)
    s = ServerThread(ServerConfig(token=TOKEN, auth_burst=3, auth_refill_per_s=2.0))
    caplog.set_level(logging.WARNING, logger="ddouble.sync.server")
    try:
        reasons = []
        for k in range(12):
            p = _peer(s, P.Role.REAL, token=f"guess-{k}")
            reasons.append(p.expect(P.Error).reason)
            p.close()
        assert all("authentication failed" in r for r in reasons[:3])
        assert all("too many failed authentications" in r for r in reasons[3:])
        assert len(calls) == 3  # over the budget, guesses are not even compared
        assert s.stats.auth_failures == 12
        logged = [r for r in caplog.records if "auth_failures" in r.getMessage()]
        assert [r.getMessage().split("auth_failures: ")[1] for r in logged] == [
            "1 so far)",
            "10 so far)",
        ]
        time.sleep(0.6)  # the budget refills: the rightful side gets in
        real = _peer(s, P.Role.REAL)
        double = _peer(s, P.Role.DOUBLE)
        assert real.expect(P.Start) and double.expect(P.Start)
    finally:
        s.stop()


def test_the_hello_timeout_closes_an_idle_connection():
    s = ServerThread(ServerConfig(token=TOKEN, hello_timeout_s=0.2))
    try:
        idle = RawPeer(s.port, None)
        t0 = time.monotonic()
        assert "no HELLO" in idle.expect(P.Error, 2.0).reason
        assert idle.closed_by_server()
        assert 0.15 < time.monotonic() - t0 < 1.5
        assert s.stats.hello_timeouts == 1
    finally:
        s.stop()


def test_the_connection_cap_closes_idle_connections_first_so_a_legitimate_client_gets_in():
    s = ServerThread(ServerConfig(token=TOKEN, max_pending=8, hello_timeout_s=30.0))
    idle = []
    try:
        for _ in range(100):
            c = socket.create_connection(("127.0.0.1", s.port), timeout=5)
            idle.append(c)
        wait_until(lambda: s.stats.pending_evicted >= 92, 5.0, "the idle ones evicted")
        assert len(s.server._pending) <= 8
        real, double = started_session(s, token=TOKEN)
        lockstep_steps(real, double, range(3))
    finally:
        for c in idle:
            c.close()
        s.stop()


def test_read_only_observers_are_capped():
    s = ServerThread(ServerConfig(token=TOKEN, max_observers=2))
    try:
        _a, _b = (_peer(s, P.Role.OBSERVER, token="") for _ in range(2))
        wait_until(lambda: len(s.server.observers) == 2)
        c = _peer(s, P.Role.OBSERVER, token="")
        assert "too many observers" in c.expect(P.Error).reason
        est = _peer(s, P.Role.ESTIMATOR)  # an authenticated one is not capped
        wait_until(lambda: len(s.server.observers) == 3)
        est.close()
    finally:
        s.stop()


# -- non-finite states, ports ------------------------------------------------------------------
def test_a_nan_state_is_refused_at_the_sender_and_the_session_continues(srv):
    link = RealLink("127.0.0.1", srv.port, (), token=TOKEN)
    double = DoubleLink("127.0.0.1", srv.port, (), token=TOKEN)
    try:
        assert link.wait_start(5) and double.wait_start(5) == 0
        link.publish(state(0, 1.0), 0)
        assert double.request(0, 2.0) == 0
        bad = state(1, 1.0)
        bad.vector[5] = np.nan
        link.publish(bad, 1)
        assert link.stats.nonfinite_refused == 1 and link.stats.first_nonfinite_step == 1
        link.publish(state(2, 1.0), 2)
        assert double.request(1, 2.0) == 2  # the session goes on past the refused frame
        assert link.alive and srv.stats.protocol_errors == 0
        nan_double = state(2, 2.0)
        nan_double.vector[0] = np.inf
        double.send_state(nan_double)  # the double's sender refuses it too
        assert double.stats.nonfinite_refused == 1
    finally:
        link.close()
        double.close()
    with pytest.raises(P.ProtocolError, match="non-finite"):
        P.encode(bad)


@pytest.mark.parametrize("port", [70000, -1, 65536])
def test_an_out_of_range_port_is_refused(port):
    with pytest.raises(ValueError, match="port number 1–65535"):
        ServerConfig(port=port).validate()


def test_sync_server_port_70000_is_refused_with_one_line():
    proc = subprocess.run(
        [sys.executable, "-m", "ddouble.cli", "sync-server", "--port", "70000"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "port" in lines[0] and "65535" in lines[0] and "70000" in lines[0]


# -- fuzzing -----------------------------------------------------------------------------------
_frames = st.one_of(
    st.binary(max_size=200),
    st.builds(
        lambda kind, payload: P.HEADER.pack(P.MAGIC, P.VERSION, kind, len(payload)) + payload,
        st.integers(0, 255),
        st.binary(max_size=120),
    ),
    st.builds(
        lambda role, tok, rest: P.encode(P.Hello(P.Role(role), "a1", tok)) + rest,
        st.sampled_from([int(r) for r in P.Role]),
        st.sampled_from(["", "wrong", TOKEN]),
        st.binary(max_size=120),
    ),
    st.builds(
        lambda n, lie: (
            struct.pack("<2sBBI", P.MAGIC, P.VERSION, int(P.MsgType.STATE), lie) + b"\0" * n
        ),
        st.integers(0, 400),
        st.integers(0, 1 << 32 - 1),
    ),
)


def test_a_protocol_fuzzer_leaves_the_server_up_and_a_real_session_beside_it_granted():
    s = ServerThread(ServerConfig(token=TOKEN))
    real, double = started_session(s, token=TOKEN)
    step = [0]
    try:

        @settings(
            max_examples=200,
            deadline=None,
            suppress_health_check=[HealthCheck.too_slow],
            derandomize=True,
        )
        @given(data=_frames)
        def fuzz(data: bytes) -> None:
            c = socket.create_connection(("127.0.0.1", s.port), timeout=5)
            try:
                c.sendall(data)
            except OSError:
                pass  # the server may close it mid-send
            c.close()
            n = step[0]
            lockstep_steps(real, double, range(n, n + 1))
            step[0] += 1

        fuzz()
        assert s.thread.is_alive()
        lockstep_steps(real, double, range(step[0], step[0] + 5))
        assert s.server.real is not None and s.server.double is not None
        ObserverLink("127.0.0.1", s.port, token="").close()  # still accepting
    finally:
        s.stop()
