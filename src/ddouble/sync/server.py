"""The time synchronizer: one real side, one double, any number of observers.

* Both sides say HELLO; once both have, a common START begins them at step 0.
* The real side streams STATE frames at its own pace and never waits for the server.
* The double asks with READY(n) for the next step; it is GRANTed the real robot's latest
  step m ≥ n as soon as the real robot has reached n — so the double is never ahead of the
  real robot, and a double that fell behind catches up in one batch.
* The real side's COMMANDs are forwarded to the double (and observers), so that the double
  executes the same command from the same step.  COMMANDs from observers (the reflex) go to
  the real side, whose command multiplexer decides what is executed.
* STATE frames of the same step are paired and published to observers every
  ``pair_every`` steps (50 Hz at 500 Hz control).
* Authorised peers only (see :mod:`ddouble.sync.token`): every steering role (real side,
  double, estimator, operator: :data:`~ddouble.sync.protocol.STEERING_ROLES`) must present
  the session token, compared in constant time; a read-only observer may connect without
  one from this machine only, and its COMMANDs and ESTIMATEs are dropped (counted, logged).
  A server without a token refuses every steering role unless
  ``allow_tokenless_loopback`` says otherwise (loopback only).  Failed authentications are
  logged and limited per address (a token bucket: over budget, HELLOs from that address
  are refused unchecked); a connection must say HELLO within ``hello_timeout_s``; at most
  ``max_pending`` connections wait for their HELLO (a new one closes the oldest, so idle
  connections cannot lock a legitimate client out) and at most ``max_observers`` read-only
  observers are served.
* Nothing here blocks on a slow peer: writes go to per-connection buffers, and a peer whose
  buffer is over its limit loses frames (counted, reported as EVENTs) or, if it sends
  garbage, gets an ERROR and is disconnected while the others keep being served.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import math
import socket
import time
from dataclasses import dataclass, field

from ddouble.sync import protocol as P
from ddouble.sync import token as T

log = logging.getLogger(__name__)

#: Pending bytes in a connection's write buffer above which frames to it are dropped.
WRITE_LIMIT_BYTES = 256 * 1024


EVENT_LOOPS = ("auto", "uvloop", "asyncio")


def uvloop_available() -> bool:
    """Is the uvloop package installed?"""
    try:
        import uvloop  # noqa: F401
    except ImportError:
        return False
    return True


def new_event_loop(kind: str = "auto") -> asyncio.AbstractEventLoop:
    """An event loop of ``kind`` (see :attr:`ServerConfig.event_loop`)."""
    if kind == "uvloop" or (kind == "auto" and uvloop_available()):
        import uvloop

        return uvloop.new_event_loop()
    return asyncio.new_event_loop()


def is_loopback(host: str) -> bool:
    """True for localhost / 127.0.0.0/8 / ::1.  ``""`` (like ``0.0.0.0``) means every
    interface: not loopback."""
    if host == "localhost":
        return True
    try:
        ip = ipaddress.ip_address(host.split("%", 1)[0])
    except ValueError:
        return False
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def check_port(name: str, port: int, *, allow_any: bool = True) -> None:
    """Raise ValueError unless ``port`` is a TCP/UDP port (1–65535, or 0 for "any")."""
    low = 0 if allow_any else 1
    if isinstance(port, bool) or not isinstance(port, int) or not low <= port <= 65535:
        any_note = " or 0 for any free port" if allow_any else ""
        raise ValueError(f"{name} must be a port number 1–65535{any_note}, got {port!r}")


@dataclass(frozen=True, kw_only=True)
class ServerConfig:
    """Synchronizer settings.

    Attributes:
        host: bind address (loopback by default; anything else, ``""`` and ``0.0.0.0``
            included, needs ``token``).
        port: TCP port 1–65535 (0 picks a free one).
        token: the session token every steering role must present ("": the one in the
            environment, ``DDOUBLE_TOKEN`` / ``DDOUBLE_TOKEN_FILE``, if any).
        allow_tokenless_loopback: with no token, accept steering roles on loopback anyway
            (any local user can then steer the robot: tests and benchmarks only).  Default
            off: a server without a token serves read-only observers only.
        hello_timeout_s: a connection that has not said HELLO by then is closed.
        max_pending: connections waiting for their HELLO at most; one more closes the
            oldest of them.
        max_observers: read-only observers served at most (more are refused).
        auth_burst, auth_refill_per_s: failed authentications allowed per address (a
            token bucket: ``auth_burst`` at once, refilled at ``auth_refill_per_s``).
        pair_every: publish every k-th paired step to observers.
        keep_steps: how many unpaired real states are kept waiting for the double.
        sync: pace the double by the real robot (False: the double runs free and states
            are paired by arrival, each real state with the double's latest — what a host
            without step synchronization would see).
        exit_when_done: close the server once a started session's real side has left and
            the double too (or ``linger_s`` after the real side left).
        linger_s: see ``exit_when_done``.
        event_loop: ``"uvloop"`` (libuv: about a quarter less CPU per step than asyncio's
            own loop, see ``ddouble bench sync``), ``"asyncio"``, or ``"auto"`` (uvloop when
            installed).
    """

    host: str = "127.0.0.1"
    port: int = 0
    token: str = ""
    allow_tokenless_loopback: bool = False
    hello_timeout_s: float = 2.0
    max_pending: int = 16
    max_observers: int = 32
    auth_burst: int = 5
    auth_refill_per_s: float = 1.0
    pair_every: int = 10
    keep_steps: int = 5000
    sync: bool = True
    exit_when_done: bool = False
    linger_s: float = 3.0
    event_loop: str = "auto"

    def __post_init__(self) -> None:
        if not self.token:  # frozen: the environment's token is filled in once, here
            object.__setattr__(self, "token", T.from_env())
        self.validate()

    def validate(self) -> None:
        """Refuse settings the synchronizer cannot honour (ValueError naming the field)."""
        check_port("port", self.port)
        where = repr(self.host) + (" (every interface)" if self.host in ("", "0.0.0.0") else "")
        if not is_loopback(self.host) and not self.token:
            raise ValueError(
                f"binding to {where} exposes the synchronizer beyond this machine: "
                f"give it a session token ({T.ENV_TOKEN} or {T.ENV_TOKEN_FILE}) that every "
                "side must present"
            )
        if self.allow_tokenless_loopback and not is_loopback(self.host):
            raise ValueError("allow_tokenless_loopback needs a loopback bind address")
        if len(self.token) > T.MAX_TOKEN_CHARS:
            raise ValueError(f"token longer than {T.MAX_TOKEN_CHARS} characters")
        if not (self.hello_timeout_s > 0 and math.isfinite(self.hello_timeout_s)):
            raise ValueError("hello_timeout_s must be positive")
        if self.max_pending < 1 or self.max_observers < 0 or self.auth_burst < 1:
            raise ValueError("max_pending and auth_burst must be ≥ 1, max_observers ≥ 0")
        if not self.auth_refill_per_s > 0:
            raise ValueError("auth_refill_per_s must be positive")
        if self.pair_every < 1:
            raise ValueError("pair_every must be ≥ 1")
        if self.event_loop not in EVENT_LOOPS:
            raise ValueError(f"event_loop must be one of {EVENT_LOOPS}, got {self.event_loop!r}")
        if self.event_loop == "uvloop" and not uvloop_available():
            raise ValueError("event_loop 'uvloop' needs the uvloop package (pip install uvloop)")


@dataclass
class _Peer:
    role: P.Role
    transport: asyncio.Transport
    hello: P.Hello
    dropped: int = 0
    authenticated: bool = False

    def send(self, msg: P.Message) -> bool:
        """Queue a message without waiting; False if dropped (slow peer)."""
        return self.send_frame(P.encode(msg))

    def send_frame(self, frame: bytes) -> bool:
        """Queue an encoded frame without waiting; False if dropped (slow peer)."""
        transport = self.transport
        if transport.is_closing():
            return False
        if transport.get_write_buffer_size() > WRITE_LIMIT_BYTES:
            self.dropped += 1
            return False
        transport.write(frame)
        return True


class _Connection(asyncio.Protocol):
    """One client connection: frames are handled as they arrive, in the event loop's read
    callback (no per-connection coroutine to wake up: that hop cost about a fifth of the
    round trip)."""

    def __init__(self, server: SyncServer) -> None:
        self.server = server
        self.frames = P.FrameReader()
        self.peer: _Peer | None = None
        self.transport: asyncio.Transport | None = None
        self.address = "?"
        self.hello_timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        sock = transport.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        peername = transport.get_extra_info("peername")
        if peername:
            self.address = str(peername[0])
        self.server._on_connect(self)

    def hello_timed_out(self) -> None:
        self.hello_timer = None
        if self.peer is None and self.transport is not None and not self.transport.is_closing():
            self.server._note_refusal("hello_timeouts", f"no HELLO from {self.address}")
            self._close(P.Error(f"no HELLO within {self.server.config.hello_timeout_s:g} s"))

    def data_received(self, data: bytes) -> None:
        server = self.server
        try:
            for kind, payload in self.frames.feed_frames(data):
                if kind == P.MsgType.STATE and self.peer is not None:
                    server._on_state(self.peer, P.state_step(payload), payload)
                    continue
                msg = P.decode_payload(kind, payload)
                if self.peer is None:
                    server._pending.pop(self, None)
                    if self.hello_timer is not None:
                        self.hello_timer.cancel()
                        self.hello_timer = None
                    self.peer = server._on_hello(msg, self.transport, self.address)
                    continue
                if isinstance(msg, P.Bye):
                    self._close()
                    return
                server._dispatch(self.peer, msg)
        except P.ProtocolError as exc:
            server.stats.protocol_errors += 1
            self._close(P.Error(f"protocol error: {exc}"))
        except _Refused as exc:
            self._close(P.Error(str(exc)))

    def _close(self, reply: P.Message | None = None) -> None:
        """Close after sending ``reply`` (a transport flushes what it holds before closing)."""
        assert self.transport is not None
        if reply is not None and not self.transport.is_closing():
            self.transport.write(P.encode(reply))
        self.transport.close()

    def connection_lost(self, exc: Exception | None) -> None:
        self.server._pending.pop(self, None)
        if self.hello_timer is not None:
            self.hello_timer.cancel()
            self.hello_timer = None
        if self.peer is not None:
            self.server._on_leave(self.peer)
            self.peer = None


@dataclass
class SyncStats:
    """Counters of a session."""

    real_states: int = 0
    double_states: int = 0
    pairs_published: int = 0
    grants: int = 0
    max_lag_steps: int = 0
    protocol_errors: int = 0
    double_ahead_violations: int = 0
    frames_dropped: int = 0
    #: HELLOs with a wrong or missing token (or over the per-address budget).
    auth_failures: int = 0
    #: HELLOs refused for another reason (role taken, tokenless server, observer cap).
    hellos_refused: int = 0
    #: connections closed for not saying HELLO in time.
    hello_timeouts: int = 0
    #: connections waiting for HELLO closed to admit a newer one (the cap).
    pending_evicted: int = 0
    #: COMMANDs / ESTIMATEs dropped because their sender's role may not send them.
    steering_dropped: int = 0
    lags: list[int] = field(default_factory=list)


class SyncServer:
    """Asyncio implementation of the synchronizer (see the module docstring)."""

    def __init__(self, config: ServerConfig | None = None) -> None:
        self.config = config or ServerConfig()
        self.config.validate()
        self.real: _Peer | None = None
        self.double: _Peer | None = None
        self.observers: list[_Peer] = []
        self.started = False
        self.real_step = -1
        self.double_step = -1
        self.double_wants = 0
        # Validated STATE payloads by step, in arrival (= step) order.
        self._real_states: dict[int, bytes] = {}
        self._double_states: dict[int, bytes] = {}
        self._granted = -1
        self._latest_double: bytes | None = None
        self.stats = SyncStats()
        self._server: asyncio.base_events.Server | None = None
        self.port = self.config.port
        self.closed = asyncio.Event()
        # Connections waiting for their HELLO, oldest first (a dict keeps insertion order).
        self._pending: dict[_Connection, None] = {}
        # Failed-authentication budget per address: (tokens left, clock time).
        self._auth_budget: dict[str, tuple[float, float]] = {}
        self._refusal_counts: dict[str, int] = {}

    # -- lifecycle -----------------------------------------------------------------------
    async def start(self) -> int:
        """Start listening; return the bound port."""
        loop = asyncio.get_running_loop()
        self._server = await loop.create_server(
            lambda: _Connection(self), self.config.host, self.config.port
        )
        sock = self._server.sockets[0]
        self.port = sock.getsockname()[1]
        return self.port

    async def serve_forever(self) -> None:
        if self._server is None:
            await self.start()
        assert self._server is not None
        async with self._server:
            await self.closed.wait()

    def close(self) -> None:
        self.closed.set()
        if self._server is not None:
            self._server.close()
        for peer in [self.real, self.double, *self.observers]:
            if peer is not None and not peer.transport.is_closing():
                with contextlib.suppress(Exception):
                    peer.transport.write(P.encode(P.Bye()))
                    peer.transport.close()

    # -- connections -----------------------------------------------------------------------
    def _on_connect(self, conn: _Connection) -> None:
        """A new connection: capped while it has not said HELLO, timed out if it never does."""
        cfg = self.config
        while len(self._pending) >= cfg.max_pending:
            oldest = next(iter(self._pending))
            del self._pending[oldest]
            self._note_refusal("pending_evicted", f"idle connection from {oldest.address}")
            oldest._close(P.Error("closed: too many connections waiting for HELLO"))
        self._pending[conn] = None
        loop = asyncio.get_running_loop()
        conn.hello_timer = loop.call_later(cfg.hello_timeout_s, conn.hello_timed_out)

    def _note_refusal(self, counter: str, text: str) -> None:
        """Count a refusal in ``stats.<counter>``; log it (and tell observers) at the 1st,
        10th, 100th, … of its kind, so that a flood cannot flood the log."""
        setattr(self.stats, counter, getattr(self.stats, counter) + 1)
        n = self._refusal_counts.get(counter, 0) + 1
        self._refusal_counts[counter] = n
        if math.log10(n).is_integer():
            log.warning("synchronizer refused: %s (%s: %d so far)", text, counter, n)
            self._event(f"refused: {text} ({counter}: {n} so far)")

    def _auth_allowed(self, address: str) -> bool:
        """Whether ``address`` still has failed-authentication budget."""
        tokens, _ = self._refill(address)
        return tokens >= 1.0

    def _refill(self, address: str) -> tuple[float, float]:
        cfg = self.config
        now = time.monotonic()
        tokens, then = self._auth_budget.get(address, (float(cfg.auth_burst), now))
        tokens = min(float(cfg.auth_burst), tokens + (now - then) * cfg.auth_refill_per_s)
        return tokens, now

    def _auth_failed(self, address: str) -> None:
        tokens, now = self._refill(address)
        if len(self._auth_budget) > 4096:  # forget addresses whose budget is full again
            full = float(self.config.auth_burst)
            self._auth_budget = {a: v for a, v in self._auth_budget.items() if v[0] < full}
        self._auth_budget[address] = (max(tokens - 1.0, 0.0), now)

    def _authenticate(self, msg: P.Hello, address: str) -> bool:
        """Check a HELLO's credentials; True if it carries the session token.

        Raises:
            _Refused: the role needs a token it does not carry, or the address is over its
                failed-authentication budget.
        """
        cfg = self.config
        role = msg.role.name.lower()
        local = is_loopback(address)
        steering = msg.role in P.STEERING_ROLES
        if not cfg.token:
            if not local:
                self._note_refusal("hellos_refused", f"{role} from {address} (not loopback)")
                raise _Refused("this synchronizer serves this machine only")
            if steering and not cfg.allow_tokenless_loopback:
                self._note_refusal("hellos_refused", f"{role} from {address}: no session token")
                raise _Refused(
                    f"this synchronizer has no session token, so it accepts no {role}: start "
                    f"it and every side with the same {T.ENV_TOKEN} (or {T.ENV_TOKEN_FILE})"
                )
            return steering  # allowed by allow_tokenless_loopback (tests, benchmarks)
        if not (steering or msg.token or not local):
            return False  # a read-only observer on this machine
        if not self._auth_allowed(address):
            self._note_refusal("auth_failures", f"{role} from {address}: over the budget")
            raise _Refused(
                f"too many failed authentications from {address}: refused unchecked, retry later"
            )
        if not T.matches(msg.token, cfg.token):
            self._auth_failed(address)
            what = "wrong token" if msg.token else "no token"
            self._note_refusal("auth_failures", f"{role} from {address}: {what}")
            raise _Refused("authentication failed: wrong or missing token")
        return True

    def _on_hello(self, msg: P.Message, transport: asyncio.Transport, address: str = "?") -> _Peer:
        if not isinstance(msg, P.Hello):
            raise P.ProtocolError(f"expected HELLO first, got {type(msg).__name__}")
        authenticated = self._authenticate(msg, address)
        peer = _Peer(msg.role, transport, msg, authenticated=authenticated)
        if msg.role == P.Role.REAL:
            if self.real is not None:
                self._note_refusal("hellos_refused", "a second real side")
                raise _Refused("a real side is already connected to this session")
            if self.started:
                # Its step count restarts from 0 while the double is far ahead: refuse
                # rather than pair unrelated steps.
                raise _Refused(
                    "this session has already started (its real side left): start a new "
                    "synchronizer for a new run"
                )
            self.real = peer
            self._event("real side joined")
        elif msg.role == P.Role.DOUBLE:
            if self.double is not None:
                self._note_refusal("hellos_refused", "a second double")
                raise _Refused("a double is already connected to this session")
            self.double = peer
            self._event("double joined")
            if self.started:
                # A double joining a running session starts at the real robot's step.
                self.double_wants = max(self.real_step, 0)
                self._double_states.clear()
                peer.send(P.Start(self.double_wants))
        else:
            if not authenticated:
                readonly = sum(1 for o in self.observers if not o.authenticated)
                if readonly >= self.config.max_observers:
                    self._note_refusal("hellos_refused", f"observer from {address}: cap")
                    raise _Refused(f"too many observers (at most {self.config.max_observers})")
            self.observers.append(peer)
        self._maybe_start()
        return peer

    def _on_leave(self, peer: _Peer) -> None:
        if peer is self.real:
            self.real = None
            self._event("real side left")
        elif peer is self.double:
            self.double = None
            self._granted = -1
            self._event(P.DOUBLE_LEFT)
            if self.real is not None:
                # The real side must know: it has lost what it runs with.
                self.real.send(P.Event(max(self.real_step, 0), P.DOUBLE_LEFT))
        elif peer in self.observers:
            self.observers.remove(peer)
        if self.config.exit_when_done and self.started and self.real is None:
            if self.double is None:
                asyncio.get_running_loop().call_later(0.2, self.close)
            else:
                asyncio.get_running_loop().call_later(self.config.linger_s, self.close)

    def _maybe_start(self) -> None:
        if not self.started and self.real is not None and self.double is not None:
            self.started = True
            self.real.send(P.Start(0))
            self.double.send(P.Start(0))
            self._event("start")

    # -- messages --------------------------------------------------------------------------
    def _dispatch(self, peer: _Peer, msg: P.Message) -> None:
        if isinstance(msg, P.Ready):
            if peer is not self.double:
                raise P.ProtocolError("only the double sends READY")
            self.double_wants = msg.step
            if self.config.sync:
                self._grant()
        elif isinstance(msg, P.CommandMsg):
            if peer is self.real:
                if self.double is not None:
                    self.double.send(msg)
                for obs in self.observers:
                    self._offer(obs, msg)
            elif peer.role == P.Role.OPERATOR and peer.authenticated:
                if self.real is not None:
                    self.real.send(msg)
            else:
                self._note_refusal(
                    "steering_dropped", f"COMMAND from a {peer.role.name.lower()} (not an operator)"
                )
        elif isinstance(msg, P.Estimate):
            if peer not in self.observers:
                raise P.ProtocolError("only observers send ESTIMATE")
            if not (peer.role == P.Role.ESTIMATOR and peer.authenticated):
                role = peer.role.name.lower()
                self._note_refusal("steering_dropped", f"ESTIMATE from a {role} (not an estimator)")
                return
            if self.real is not None:
                self.real.send(msg)
            for obs in self.observers:
                if obs is not peer:
                    self._offer(obs, msg)
        elif isinstance(msg, P.Hello):
            raise P.ProtocolError("HELLO sent twice")

    def _on_state(self, peer: _Peer, step: int, payload: bytes) -> None:
        """A validated STATE payload: kept as bytes, paired and forwarded as they are."""
        if peer is self.real:
            self._on_real_state(step, payload)
        elif peer is self.double:
            self._on_double_state(step, payload)
        else:
            raise P.ProtocolError("observers do not send STATE")

    def _on_real_state(self, step: int, payload: bytes) -> None:
        self.real_step = step
        self.stats.real_states += 1
        states = self._real_states
        states[step] = payload
        if len(states) > self.config.keep_steps:
            del states[next(iter(states))]  # steps arrive in order: the first is the oldest
        if self.config.sync:
            self._grant()
            self._pair(step)
        elif self._latest_double is not None:
            self._publish(step, payload, self._latest_double)

    def _on_double_state(self, step: int, payload: bytes) -> None:
        if step > self.real_step:
            self.stats.double_ahead_violations += 1
        self.double_step = step
        self.stats.double_states += 1
        lag = self.real_step - step
        if lag > self.stats.max_lag_steps:
            self.stats.max_lag_steps = lag
        if len(self.stats.lags) < 2_000_000:
            self.stats.lags.append(lag)
        if self.config.sync:
            doubles = self._double_states
            doubles[step] = payload
            if len(doubles) > self.config.keep_steps:  # their real states are long gone
                del doubles[next(iter(doubles))]
            self._pair(step)
        else:
            self._latest_double = payload

    def _grant(self) -> None:
        if self.double is None or not self.started:
            return
        if self.real_step >= self.double_wants and self.real_step > self._granted:
            self._granted = self.real_step
            self.double.send_frame(P.encode_grant(self.real_step))
            self.stats.grants += 1

    def _pair(self, step: int) -> None:
        reals, doubles = self._real_states, self._double_states
        real = reals.get(step)
        double = doubles.get(step)
        if real is None or double is None:
            return
        del doubles[step]
        # Real states up to the double's progress are paired now or never (steps arrive
        # in order, so they are the first ones).
        while reals and (first := next(iter(reals))) <= step:
            del reals[first]
        self._publish(step, real, double)

    def _publish(self, step: int, real: bytes, double: bytes) -> None:
        if step % self.config.pair_every == 0 and self.observers:
            frame = P.encode_pair(real, double)
            for obs in self.observers:
                if self._offer(obs, frame):
                    self.stats.pairs_published += 1

    def _offer(self, peer: _Peer, msg: P.Message | bytes) -> bool:
        """Send a message or an encoded frame to a peer that may be slow; count drops and
        report them as EVENTs (at the 1st, 10th, 100th, … drop for that peer, so that
        reporting cannot flood anyone)."""
        if peer.send_frame(msg if isinstance(msg, bytes) else P.encode(msg)):
            return True
        self.stats.frames_dropped += 1
        if peer.dropped > 0 and math.log10(peer.dropped).is_integer():
            self._event(
                f"dropped {peer.dropped} frames for a slow {peer.role.name.lower()} "
                f"(its write buffer is over {WRITE_LIMIT_BYTES} bytes)"
            )
        return False

    def _event(self, text: str) -> None:
        step = max(self.real_step, 0)
        for obs in self.observers:
            obs.send(P.Event(step, text))


class _Refused(Exception):
    """A HELLO was understood but refused (role taken, bad token)."""


def run_server(config: ServerConfig, on_ready=None) -> SyncStats:
    """Run a synchronizer until it is closed (blocking); return its counters.

    Args:
        config: settings.
        on_ready: called with the bound port once listening.
    """

    async def main() -> SyncStats:
        server = SyncServer(config)
        port = await server.start()
        if on_ready is not None:
            on_ready(port, server)
        await server.serve_forever()
        return server.stats

    with asyncio.Runner(loop_factory=lambda: new_event_loop(config.event_loop)) as runner:
        return runner.run(main())
