"""The synchronizer (SyncServer) against in-process fake peers on loopback."""

from __future__ import annotations

import gc
import random
import socket
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from ddouble.runs.session import Recorder
from ddouble.sync import protocol as P
from ddouble.sync.client import Connection, DoubleLink, ObserverLink, RealLink, parse_address
from ddouble.sync.server import WRITE_LIMIT_BYTES, ServerConfig, SyncServer, is_loopback
from sync_fakes import (
    Closed,
    RawPeer,
    ServerThread,
    lockstep_steps,
    started_session,
    state,
    wait_until,
)


@pytest.fixture(params=["uvloop", "asyncio"])
def srv(request: pytest.FixtureRequest) -> Iterator[ServerThread]:
    """The synchronizer on each of its event loops (uvloop is a base dependency)."""
    s = ServerThread(ServerConfig(pair_every=5, event_loop=request.param))
    yield s
    s.stop()


# -- start -----------------------------------------------------------------------------------
def test_start_is_sent_to_both_once_real_and_double_said_hello(srv: ServerThread) -> None:
    obs = RawPeer(srv.port, P.Role.OBSERVER)
    real = RawPeer(srv.port, P.Role.REAL)
    assert real.nothing_of(P.Start, 0.2), "START before the double said HELLO"
    double = RawPeer(srv.port, P.Role.DOUBLE)
    assert real.expect(P.Start).step == 0
    assert double.expect(P.Start).step == 0
    assert obs.expect(P.Event, where=lambda e: e.text == "start")
    assert not any(isinstance(m, P.Start) for m in obs.received)
    # START only once.
    assert real.nothing_of(P.Start, 0.1) and double.nothing_of(P.Start, 0.1)


def test_start_when_the_double_says_hello_first(srv: ServerThread) -> None:
    double = RawPeer(srv.port, P.Role.DOUBLE)
    assert double.nothing_of(P.Start, 0.2)
    real = RawPeer(srv.port, P.Role.REAL)
    assert double.expect(P.Start).step == 0
    assert real.expect(P.Start).step == 0


def test_observers_see_join_and_leave_events(srv: ServerThread) -> None:
    obs = RawPeer(srv.port, P.Role.OBSERVER)
    real, double = started_session(srv)
    lockstep_steps(real, double, range(3))
    double.send(P.Bye())
    texts = []
    wait = time.monotonic() + 2
    while "double left" not in texts and time.monotonic() < wait:
        msg = obs.recv(0.5)
        if isinstance(msg, P.Event):
            texts.append(msg.text)
    assert texts[:3] == ["real side joined", "double joined", "start"]
    assert "double left" in texts


# -- granting --------------------------------------------------------------------------------
def test_double_is_never_granted_beyond_the_real_robots_latest_step(srv: ServerThread) -> None:
    real, double = started_session(srv)
    rng = random.Random(4)
    real_step = -1  # latest STATE step the real side has sent
    granted = -1
    grants: list[int] = []

    def collect(timeout_s: float) -> None:
        nonlocal granted
        while (msg := double.recv(timeout_s)) is not None:
            if isinstance(msg, P.Grant):
                assert msg.step <= real_step, f"granted {msg.step}, real at {real_step}"
                assert msg.step > granted, "grants go forwards"
                granted = msg.step
                grants.append(msg.step)
            timeout_s = 0.0

    for _ in range(25):
        want = granted + 1 + rng.randint(0, 3)
        double.send(P.Ready(want))
        if real_step < want:
            collect(0.03)
            assert granted < want, "granted a step the real robot has not reached"
            target = want + rng.randint(0, 2)
            while real_step < target:
                real_step += 1
                real.send(state(real_step, 1.0))
                collect(0.0)
        wait_until(lambda want=want: (collect(0.005), granted >= want)[1], what="the grant")
        # The double computes every granted step.
        for n in range(want, granted + 1):
            double.send(state(n, 2.0))
        # Sometimes the real side runs ahead by a few steps while the double computes.
        for _ in range(rng.randint(0, 3)):
            real_step += 1
            real.send(state(real_step, 1.0))
    collect(0.05)
    assert len(grants) >= 25
    wait_until(lambda: srv.stats.double_states > 0)
    assert srv.stats.double_ahead_violations == 0


def test_a_double_behind_is_granted_the_real_robots_latest_step(srv: ServerThread) -> None:
    real, double = started_session(srv)
    double.send(P.Ready(0))
    for n in range(8):
        real.send(state(n, 1.0))
    wait_until(lambda: srv.stats.real_states == 8)
    # However the grants were batched, the last one is the real robot's latest step and
    # none is beyond it.
    grants = [double.expect(P.Grant).step]
    while grants[-1] < 7:
        grants.append(double.expect(P.Grant).step)
    assert grants == sorted(set(grants)) and grants[-1] == 7
    double.send(P.Ready(8))
    assert double.nothing_of(P.Grant, 0.1)
    real.send(state(8, 1.0))
    assert double.expect(P.Grant).step == 8


def test_double_ahead_of_the_real_robot_is_counted(srv: ServerThread) -> None:
    real, double = started_session(srv)
    real.send(state(0, 1.0))
    double.send(state(3, 2.0))  # a double that did not wait for its grant
    wait_until(lambda: srv.stats.double_ahead_violations == 1, what="the violation count")


@pytest.mark.parametrize("ready_first", [True, False])
def test_commands_reach_the_double_before_the_grant_of_their_step(
    srv: ServerThread, ready_first: bool
) -> None:
    real, double = started_session(srv)
    obs = RawPeer(srv.port, P.Role.OBSERVER)
    wait_until(lambda: len(srv.server.observers) == 1)
    commands = {n: P.CommandMsg(n, 0.1 * n, 0.0, 0.0, 0.28) for n in range(0, 30, 3)}
    for n in range(30):
        if ready_first:
            double.send(P.Ready(n))
        if n in commands:
            real.send(commands[n])  # as the runtime does: COMMAND n, then STATE n
        real.send(state(n, 1.0))
        if not ready_first:
            time.sleep(0.002)
            double.send(P.Ready(n))
        double.expect(P.Grant, where=lambda g, n=n: g.step >= n)
        double.send(state(n, 2.0))
    seen = double.received
    for n, cmd in commands.items():
        i_cmd = next(i for i, m in enumerate(seen) if isinstance(m, P.CommandMsg) and m.step == n)
        i_grant = next(i for i, m in enumerate(seen) if isinstance(m, P.Grant) and m.step >= n)
        assert i_cmd < i_grant, f"COMMAND of step {n} arrived after its GRANT"
        assert seen[i_cmd] == cmd
    # Observers get the real side's commands too.
    got = set()
    while len(got) < len(commands):
        got.add(obs.expect(P.CommandMsg).step)
    assert got == set(commands)


def test_operator_commands_go_to_the_real_side_only(srv: ServerThread) -> None:
    real, double = started_session(srv)
    obs = RawPeer(srv.port, P.Role.OPERATOR)
    wait_until(lambda: len(srv.server.observers) == 1)
    reflex = P.CommandMsg(5, 0.0, 0.0, 0.0, 0.2, P.CommandSource.REFLEX)
    obs.send(reflex)
    assert real.expect(P.CommandMsg) == reflex
    assert double.nothing_of(P.CommandMsg, 0.1)


# -- pairs -------------------------------------------------------------------------------------
def test_observers_get_pairs_every_pair_every_steps(srv: ServerThread) -> None:
    observers = [RawPeer(srv.port, P.Role.OBSERVER) for _ in range(2)]
    real, double = started_session(srv)
    lockstep_steps(real, double, range(51), n_extras=3)
    for obs in observers:
        steps = []
        while len(steps) < 11:
            pair = obs.expect(P.Pair)
            assert pair.real.step == pair.double.step == pair.step
            assert pair.real.vector[0] == pair.step and pair.real.vector[1] == 1.0
            assert pair.double.vector[0] == pair.step and pair.double.vector[1] == 2.0
            assert np.array_equal(pair.real.extras, [1.0, 2.0, 3.0])
            assert np.array_equal(pair.double.extras, [2.0, 3.0, 4.0])
            steps.append(pair.step)
        assert steps == list(range(0, 51, 5))
        assert obs.nothing_of(P.Pair, 0.05)
    assert srv.stats.pairs_published == 22


def test_unpaired_states_are_not_published(srv: ServerThread) -> None:
    obs = RawPeer(srv.port, P.Role.OBSERVER)
    real, double = started_session(srv)
    for n in range(11):
        real.send(state(n, 1.0))
    assert obs.nothing_of(P.Pair, 0.15)
    double.send(state(5, 2.0))
    assert obs.expect(P.Pair).step == 5


# -- refusals ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("role", "why"),
    [(P.Role.REAL, "a real side is already connected"), (P.Role.DOUBLE, "a double is already")],
)
def test_a_second_real_side_or_double_is_refused(srv: ServerThread, role: P.Role, why: str) -> None:
    real, double = started_session(srv)
    intruder = RawPeer(srv.port, role)
    err = intruder.expect(P.Error)
    assert why in err.reason
    assert intruder.closed_by_server()
    # The session carries on with the original pair.
    obs = RawPeer(srv.port, P.Role.OBSERVER)
    wait_until(lambda: len(srv.server.observers) == 1)
    lockstep_steps(real, double, range(6))
    assert [obs.expect(P.Pair).step, obs.expect(P.Pair).step] == [0, 5]
    assert srv.server.real is not None and srv.server.double is not None


def test_client_classes_report_the_refusal() -> None:
    s = ServerThread()
    try:
        first = RawPeer(s.port, P.Role.DOUBLE)
        wait_until(lambda: s.server.double is not None)
        second = DoubleLink("127.0.0.1", s.port, ())
        with pytest.raises(ConnectionError, match="a double is already connected"):
            second.wait_start(2.0)
        first.close()
    finally:
        s.stop()


def test_token_protected_server_refuses_a_wrong_or_missing_token() -> None:
    s = ServerThread(ServerConfig(token="s3cret", auth_burst=100))
    try:
        for token in ("wrong", "", "s3cret "):
            for role in P.Role:
                if role == P.Role.OBSERVER and not token:
                    continue  # a read-only observer on loopback needs none
                p = RawPeer(s.port, role, token=token)
                assert "authentication failed" in p.expect(P.Error).reason
                assert p.closed_by_server()
        assert s.server.real is None and s.server.double is None and not s.server.observers
        real = RawPeer(s.port, P.Role.REAL, token="s3cret")
        double = RawPeer(s.port, P.Role.DOUBLE, token="s3cret")
        assert real.expect(P.Start) and double.expect(P.Start)
    finally:
        s.stop()


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.10", "example.org", ""])
def test_binding_beyond_loopback_needs_a_token(host: str, monkeypatch) -> None:
    monkeypatch.delenv("DDOUBLE_TOKEN")
    with pytest.raises(ValueError, match="token"):
        ServerConfig(host=host).validate()
    with pytest.raises(ValueError, match="token"):
        SyncServer(ServerConfig(host=host))
    ServerConfig(host=host, token="t").validate()


@pytest.mark.parametrize("host", ["127.0.0.1", "127.1.2.3", "localhost", "::1"])
def test_loopback_needs_no_token(host: str, monkeypatch) -> None:
    monkeypatch.delenv("DDOUBLE_TOKEN")
    assert is_loopback(host)
    ServerConfig(host=host).validate()


def test_pair_every_must_be_positive() -> None:
    with pytest.raises(ValueError, match="pair_every"):
        ServerConfig(pair_every=0).validate()


# -- misbehaving peers -----------------------------------------------------------------------
def test_garbage_gets_an_error_and_a_disconnect_while_the_session_is_served(
    srv: ServerThread,
) -> None:
    obs = RawPeer(srv.port, P.Role.OBSERVER)
    real, double = started_session(srv)
    lockstep_steps(real, double, range(6))
    assert obs.expect(P.Pair).step == 0 and obs.expect(P.Pair).step == 5

    cases = []
    g = RawPeer(srv.port, None)  # no HELLO: raw garbage
    g.send_raw(b"GARBAGE!" * 4)
    cases.append((g, "bad magic"))
    g = RawPeer(srv.port, None)
    g.send(P.Ready(3))  # a valid frame, but not a HELLO
    cases.append((g, "expected HELLO first"))
    g = RawPeer(srv.port, P.Role.OBSERVER)  # an observer that sends STATE
    g.send(state(7, 9.0))
    cases.append((g, "observers do not send STATE"))
    g = RawPeer(srv.port, P.Role.OBSERVER)  # NaN in a framed COMMAND
    g.send_raw(
        P.HEADER.pack(P.MAGIC, P.VERSION, int(P.MsgType.COMMAND), 41)
        + P._CMD.pack(1, float("nan"), 0.0, 0.0, 0.28, 0)
    )
    cases.append((g, "non-finite"))
    g = RawPeer(srv.port, P.Role.OBSERVER)
    g.send(P.Hello(P.Role.OBSERVER))
    cases.append((g, "HELLO sent twice"))
    for peer, why in cases:
        err = peer.expect(P.Error)
        assert err.reason.startswith("protocol error:") and why in err.reason, err.reason
        assert peer.closed_by_server()
    assert srv.stats.protocol_errors == len(cases)

    # The real side and double are still served: their next frames are paired.
    lockstep_steps(real, double, range(6, 16))
    assert obs.expect(P.Pair).step == 10 and obs.expect(P.Pair).step == 15
    wait_until(lambda: len(srv.server.observers) == 1, what="the bad observers to be dropped")


def test_a_real_side_breaking_the_protocol_is_dropped(
    srv: ServerThread,
) -> None:
    real, double = started_session(srv)
    lockstep_steps(real, double, range(3))
    real.send(P.Ready(3))  # only the double sends READY
    assert "only the double sends READY" in real.expect(P.Error).reason
    assert real.closed_by_server()
    wait_until(lambda: srv.server.real is None)
    double.send(P.Ready(3))
    assert double.nothing_of(P.Grant, 0.1)


# -- a stalled observer ------------------------------------------------------------------------
N_STALL_STEPS = 2500
STALL_EXTRAS = tuple(f"x{i}" for i in range(P.MAX_EXTRAS))


@pytest.fixture(scope="module")
def stalled_run() -> Iterator[dict]:
    """A real side (RealLink) at ~2 kHz, a fake double, a stalled and a healthy observer."""
    s = ServerThread(ServerConfig(pair_every=1))
    stalled = RawPeer(s.port, P.Role.OBSERVER, rcvbuf=4096)  # connects, never reads
    wait_until(lambda: len(s.server.observers) == 1)
    healthy = RawPeer(s.port, P.Role.OBSERVER)
    pair_steps: list[int] = []
    events: list[str] = []
    stop = threading.Event()

    def watch() -> None:
        while not stop.is_set():
            try:
                msg = healthy.recv(0.2)
            except Closed:
                return
            if isinstance(msg, P.Pair):
                assert msg.real.step == msg.double.step
                pair_steps.append(msg.step)
            elif isinstance(msg, P.Event):
                events.append(msg.text)

    double = RawPeer(s.port, P.Role.DOUBLE, extras=STALL_EXTRAS)

    def run_double() -> None:
        try:
            double.expect(P.Start, 10)
            n = 0
            while n < N_STALL_STEPS:
                double.send(P.Ready(n))
                g = double.expect(P.Grant, 5, where=lambda m, n=n: m.step >= n)
                for k in range(n, g.step + 1):
                    double.send(state(k, 2.0, n_extras=P.MAX_EXTRAS))
                n = g.step + 1
        except (Closed, AssertionError, OSError):
            pass

    threads = [threading.Thread(target=f, daemon=True) for f in (watch, run_double)]
    for t in threads:
        t.start()
    link = RealLink("127.0.0.1", s.port, STALL_EXTRAS)
    assert link.wait_start(5)
    frames = [state(n, 1.0, n_extras=P.MAX_EXTRAS) for n in range(N_STALL_STEPS)]
    publish_s = np.zeros(N_STALL_STEPS)
    # What is measured is whether publish() waits for the network.  Python's own pauses
    # (a collection of the frames' arrays, a 5 ms GIL hand-off to one of the five threads
    # of this process) are taken out of the picture as a real-time control loop would.
    switch = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)
    gc.disable()
    try:
        t0 = time.perf_counter()
        for n, frame in enumerate(frames):
            if (wait := t0 + n * 0.0005 - time.perf_counter()) > 0:  # ~2 kHz, GIL released
                time.sleep(wait)
            a = time.perf_counter()
            link.publish(frame, n)
            publish_s[n] = time.perf_counter() - a
    finally:
        gc.enable()
        sys.setswitchinterval(switch)
    wait_until(lambda: s.server.double_step == N_STALL_STEPS - 1, 10, "the double to finish")
    wait_until(lambda: pair_steps and pair_steps[-1] == N_STALL_STEPS - 1, 10, "the last pair")
    stalled_peer = s.call(lambda: next(o for o in s.server.observers if o.transport is not None))
    out = {
        "publish_s": publish_s,
        "pair_steps": list(pair_steps),
        "events": list(events),
        "stalled_dropped": stalled_peer.dropped,
        "stalled_buffer": s.call(lambda: stalled_peer.transport.get_write_buffer_size()),
        "pair_bytes": len(P.encode(P.Pair(frames[0], frames[0]))),
        "link_dropped": link.stats.dropped,
        "stats": s.stats,
    }
    stop.set()
    link.close()
    for t in threads:
        t.join(2)
    stalled.close()
    s.stop()
    yield out


def test_a_stalled_observer_does_not_delay_the_real_side(stalled_run: dict) -> None:
    publish_ms = stalled_run["publish_s"] * 1e3
    attempted = (N_STALL_STEPS) * stalled_run["pair_bytes"]
    assert attempted > 10e6, "the stalled observer should have been offered many MB"
    assert stalled_run["stalled_dropped"] > 0.5 * N_STALL_STEPS
    # The server's buffer for the stalled observer stays bounded.
    assert stalled_run["stalled_buffer"] <= WRITE_LIMIT_BYTES + stalled_run["pair_bytes"]
    # Publishing never waits for the network: a publish that did would wait until the
    # stalled observer read, i.e. forever (the bound is only there to fail, not hang).
    # How fast a publish is is a benchmark figure (ddouble bench sync), not asserted here.
    assert publish_ms.max() < 1000.0
    assert stalled_run["link_dropped"] == 0, "the real side's link queue overflowed"


def test_other_observers_keep_receiving_pairs(stalled_run: dict) -> None:
    steps = stalled_run["pair_steps"]
    assert steps == sorted(set(steps))
    assert len(steps) >= 0.95 * N_STALL_STEPS
    assert steps[-1] == N_STALL_STEPS - 1
    assert stalled_run["stats"].double_ahead_violations == 0


def test_frames_dropped_for_a_slow_observer_are_reported_as_events(stalled_run: dict) -> None:
    assert any("drop" in text for text in stalled_run["events"])


# -- client classes --------------------------------------------------------------------------
def test_real_link_backlog_when_the_network_stalls_keeps_the_stream_whole() -> None:
    """A synchronizer that stops reading: publish() goes on (the kernel buffer fills, then
    the backlog, then whole frames are dropped, oldest first); once it reads again every
    frame it gets decodes, in order, and none is lost without being counted."""
    listener = socket.socket()
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # inherited on accept
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    port = listener.getsockname()[1]
    accepted: dict[str, socket.socket] = {}

    def serve() -> None:
        conn, _ = listener.accept()
        accepted["conn"] = conn
        conn.sendall(P.encode(P.Start(0)))

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    extras = tuple(f"x{i}" for i in range(P.MAX_EXTRAS))  # 2.3 kB frames
    link = RealLink("127.0.0.1", port, extras, queue_size=50)
    assert link.wait_start(5)
    t.join(5)
    link.conn.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    n_frames = 3000  # ≈ 7 MB, far more than the socket buffers hold
    for n in range(n_frames):
        link.publish(state(n, 1.0, n_extras=P.MAX_EXTRAS), n)
    assert link.stats.dropped > 0, "the stalled peer should have overflowed the backlog"
    conn = accepted["conn"]
    conn.settimeout(5)
    reader = P.FrameReader()
    got: list[P.Message] = []

    def read_all() -> None:
        while True:
            try:
                data = conn.recv(1 << 16)
            except OSError:
                return
            if not data:
                return
            got.extend(reader.feed(data))

    r = threading.Thread(target=read_all, daemon=True)
    r.start()
    link.close(timeout_s=5)
    r.join(10)
    conn.close()
    listener.close()
    steps = [m.step for m in got if isinstance(m, P.State)]
    assert isinstance(got[0], P.Hello) and isinstance(got[-1], P.Bye)
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    assert steps[0] == 0 and steps[-1] == n_frames - 1
    assert len(steps) + link.stats.dropped == n_frames
    assert link.stats.sent == len(steps)


def test_real_link_carries_on_when_the_synchronizer_goes_away() -> None:
    s = ServerThread()
    double = RawPeer(s.port, P.Role.DOUBLE)
    link = RealLink("127.0.0.1", s.port, ())
    assert link.wait_start(5)
    for n in range(5):
        link.publish(state(n, 1.0), n)
    wait_until(lambda: s.stats.real_states == 5)
    s.stop()
    wait_until(lambda: not link.alive, what="the link to notice")
    assert link.error
    a = time.perf_counter()
    for n in range(5, 500):
        link.publish(state(n, 1.0), n)
    assert time.perf_counter() - a < 0.5
    link.close()
    double.close()


def test_operator_commands_reach_the_real_link() -> None:
    s = ServerThread()
    try:
        link = RealLink("127.0.0.1", s.port, ())
        double = DoubleLink("127.0.0.1", s.port, ())
        assert link.wait_start(5) and double.wait_start(5) == 0
        obs = ObserverLink("127.0.0.1", s.port, role=P.Role.OPERATOR)
        wait_until(lambda: len(s.server.observers) == 1)
        cmd = P.CommandMsg(0, 0.0, 0.0, 0.0, 0.2, P.CommandSource.OPERATOR)
        obs.send_command(cmd)
        wait_until(lambda: link.take_commands() == [cmd])
        link.publish(P.CommandMsg(0, 0.3, 0.0, 0.0, 0.28), 0)
        link.publish(state(0, 1.0), 0)
        assert double.request(0, 2.0) == 0
        assert double.command_at(0).vx_m_s == 0.3
        link.close()
        obs.close()
        double.close()
    finally:
        s.stop()


def test_the_real_side_is_told_when_its_double_leaves() -> None:
    s = ServerThread()
    try:
        link = RealLink("127.0.0.1", s.port, ())
        double = DoubleLink("127.0.0.1", s.port, ())
        assert link.wait_start(5) and double.wait_start(5) == 0
        link.publish(state(0, 1.0), 0)
        assert link.double_left_step is None
        double.close()
        wait_until(lambda: link.double_left_step is not None)
        assert link.alive  # the synchronizer is still there
        link.close()
    finally:
        s.stop()


def test_double_link_request_returns_none_when_the_server_closes() -> None:
    s = ServerThread()
    real = RawPeer(s.port, P.Role.REAL)
    double = DoubleLink("127.0.0.1", s.port, ())
    assert double.wait_start(5) == 0
    threading.Timer(0.1, s.stop).start()
    assert double.request(0, 3.0) is None
    real.close()


@pytest.mark.parametrize("text", ["nonsense", "host:", ":0", "h:70000", "h:-1", "h:1x"])
def test_parse_address_rejects_nonsense(text: str) -> None:
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_address(text)


def test_parse_address() -> None:
    assert parse_address("10.0.0.2:7700") == ("10.0.0.2", 7700)
    assert parse_address(":7700") == ("127.0.0.1", 7700)
    assert parse_address("[::1]:7700")[1] == 7700


def test_connection_raises_on_an_error_queued_behind_another_frame() -> None:
    lsock = socket.create_server(("127.0.0.1", 0))
    port = lsock.getsockname()[1]

    def fake_server() -> None:
        conn, _ = lsock.accept()
        conn.recv(1024)
        conn.sendall(P.encode(P.Start(0)) + P.encode(P.Error("session is over")))
        time.sleep(0.5)
        conn.close()

    t = threading.Thread(target=fake_server, daemon=True)
    t.start()
    c = Connection("127.0.0.1", port, P.Hello(P.Role.DOUBLE))
    assert isinstance(c.recv(2.0), P.Start)
    try:
        with pytest.raises(ConnectionError, match="session is over"):
            c.recv(2.0)
    finally:
        c.close()
        t.join(2)
        lsock.close()


def test_a_real_side_rejoining_a_started_session_is_started_or_refused(srv: ServerThread) -> None:
    real, double = started_session(srv)
    lockstep_steps(real, double, range(3))
    real.send(P.Bye())
    wait_until(lambda: srv.server.real is None)
    again = RawPeer(srv.port, P.Role.REAL)
    msg = again.recv(1.0)
    assert isinstance(msg, P.Start | P.Error)


def test_recorder_gap_flag_follows_pair_every() -> None:
    s = ServerThread(ServerConfig(pair_every=20))
    try:
        rec = Recorder("127.0.0.1", s.port, pair_every=20)
        rec.start()
        wait_until(lambda: len(s.server.observers) == 1)
        real, double = started_session(s)
        lockstep_steps(real, double, range(101))
        wait_until(lambda: len(rec.log) == 6, what="6 rows")
        rec.stop()
        rec.join(2)
        assert not rec.log.column("gap_before").any()
    finally:
        s.stop()
