"""Clients of the synchronizer: the real side's (never blocks), the double's, observers'."""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import logging
import math
import os
import select
import socket
import threading
import time
from dataclasses import dataclass

from ddouble.sync import protocol as P
from ddouble.sync import token as T
from ddouble.sync.grant_wait import BLOCK, GrantClock, GrantWait

log = logging.getLogger(__name__)

#: select() watches descriptors below FD_SETSIZE only (1024 on Linux).
_SELECT_FD_LIMIT = 1024


def parse_address(text: str) -> tuple[str, int]:
    """``"host:port"`` → (host, port), with a clear error."""
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not (0 < int(port) < 65536):
        raise ValueError(f"expected HOST:PORT (e.g. 127.0.0.1:7700), got {text!r}")
    return host or "127.0.0.1", int(port)


class CommandHistory:
    """Commands in force from given steps (as forwarded by the real side)."""

    def __init__(self) -> None:
        self._items: list[P.CommandMsg] = []

    def add(self, msg: P.CommandMsg) -> None:
        self._items.append(msg)
        if len(self._items) > 256:
            self._items = self._items[-128:]

    def at(self, step: int) -> P.CommandMsg | None:
        """The latest command whose step is ≤ ``step``."""
        best = None
        for c in self._items:
            if c.step <= step and (best is None or c.step >= best.step):
                best = c
        return best

    def latest(self) -> P.CommandMsg | None:
        return self._items[-1] if self._items else None


class Connection:
    """A TCP connection speaking the sync protocol (blocking socket, TCP_NODELAY).

    Between calls the socket rests with a timeout of ``timeout_s`` (s): a read that waits
    less, or not at all, puts it back, so that a send never runs on a non-blocking socket
    (which could write part of a frame) and a stalled synchronizer fails it after
    ``timeout_s`` with ConnectionError.

    A HELLO without a token carries the one in the environment (``DDOUBLE_TOKEN`` /
    ``DDOUBLE_TOKEN_FILE``, see :mod:`ddouble.sync.token`), if any.
    """

    def __init__(self, host: str, port: int, hello: P.Hello, timeout_s: float = 5.0) -> None:
        if not hello.token:
            hello = dataclasses.replace(hello, token=T.from_env())
        self.timeout_s = timeout_s
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as exc:
            raise ConnectionError(f"cannot reach the synchronizer at {host}:{port}: {exc}") from exc
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        #: The synchronizer's address, HOST:PORT, for messages.
        self.peer = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
        self.reader = P.FrameReader()
        self._frames = 0  # decoded so far
        self._broken = ""  # why the stream can no longer be read (a malformed frame)
        self._pending: list[P.Message] = []
        self._send_lock = threading.Lock()
        self.send(hello)

    def send(self, *msgs: P.Message) -> None:
        """Send messages in one write (one wake-up of the synchronizer, not one each)."""
        data = b"".join(P.encode(m) for m in msgs)
        with self._send_lock:
            try:
                self.sock.sendall(data)
            except OSError as exc:  # a timeout too: the synchronizer stopped reading
                raise ConnectionError(f"cannot send to the synchronizer: {exc!r}") from exc

    def recv(self, timeout_s: float | None) -> P.Message | None:
        """Next message, or None on timeout; raises ConnectionError when closed or refused
        (an ERROR from the synchronizer, wherever it sits in the stream)."""
        if self._pending:
            return self._checked(self._pending.pop(0))
        sock = self.sock
        sock.settimeout(timeout_s)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        try:
            while True:
                try:
                    msg = self._read()
                except (TimeoutError, BlockingIOError):
                    return None
                if msg is not None:
                    return msg
                if deadline is not None:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        return None
                    sock.settimeout(remaining)
        finally:
            with contextlib.suppress(OSError):  # closed meanwhile: nothing to put back
                sock.settimeout(self.timeout_s)

    def wait_readable(self, timeout_s: float) -> bool:
        """Whether a message is buffered or data arrives within ``timeout_s`` (s; µs
        resolution, where a socket timeout rounds up to whole milliseconds)."""
        if self._pending:
            return True
        timeout_s = max(timeout_s, 0.0)
        try:
            if self.sock.fileno() < _SELECT_FD_LIMIT:
                return bool(select.select((self.sock,), (), (), timeout_s)[0])
            # select() cannot watch this descriptor: poll(), to the millisecond.
            poller = select.poll()
            poller.register(self.sock, select.POLLIN)
            return bool(poller.poll(math.ceil(timeout_s * 1e3)))
        except OSError as exc:
            raise ConnectionError(f"synchronizer connection lost: {exc}") from exc

    def spin(self, until_s: float) -> P.Message | None:
        """Poll without sleeping until a message arrives (returned) or ``time.monotonic()``
        reaches ``until_s`` (None).  Keeps this CPU awake, so use it for short windows."""
        if self._pending:
            return self._checked(self._pending.pop(0))
        sock = self.sock
        sock.setblocking(False)
        try:
            while True:
                try:
                    msg = self._read()
                except BlockingIOError:
                    if time.monotonic() >= until_s:
                        return None
                    continue
                if msg is not None:
                    return msg
        finally:
            with contextlib.suppress(OSError):
                sock.settimeout(self.timeout_s)

    def _read(self) -> P.Message | None:
        """One read in the socket's current mode: the first complete message, or None
        (part of a frame).  TimeoutError / BlockingIOError pass through (nothing came);
        ConnectionError when the connection is closed, lost or refused, or once the peer
        sent a malformed frame (on this read and every later one)."""
        if self._broken:
            raise ConnectionError(self._broken)
        try:
            data = self.sock.recv(65536)
        except (TimeoutError, BlockingIOError):
            raise
        except OSError as exc:
            raise ConnectionError(f"synchronizer connection lost: {exc}") from exc
        if not data:
            raise ConnectionError("synchronizer closed the connection")
        try:
            decoded = self.reader.feed(data)
        except P.ProtocolError as exc:
            if self._frames:
                self._broken = f"the synchronizer at {self.peer} sent a malformed frame ({exc})"
            else:
                self._broken = (
                    f"the peer at {self.peer} does not speak the ddouble sync protocol ({exc}): "
                    "is a ddouble synchronizer listening there?"
                )
            with contextlib.suppress(OSError):  # the stream is lost: say so to the peer too
                self.sock.shutdown(socket.SHUT_RDWR)
            raise ConnectionError(self._broken) from exc
        self._frames += len(decoded)
        self._pending.extend(decoded)
        return self._checked(self._pending.pop(0)) if self._pending else None

    @staticmethod
    def _checked(msg: P.Message) -> P.Message:
        if isinstance(msg, P.Error):
            raise ConnectionError(f"synchronizer refused: {msg.reason}")
        return msg

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.send(P.Bye())
        with contextlib.suppress(OSError):
            self.sock.close()


@dataclass
class LinkStats:
    """Counters of a real side's link.

    Attributes:
        sent, dropped: frames written, frames dropped (the network could not keep up).
        lost_at_step: the step at which the synchronizer went away (None: never).
        nonfinite_refused: STATE frames not sent because they held a NaN/inf (the
            synchronizer would have closed the session for them).
        first_nonfinite_step: the step of the first of them.
    """

    sent: int = 0
    dropped: int = 0
    lost_at_step: int | None = None
    nonfinite_refused: int = 0
    first_nonfinite_step: int | None = None


def refuse_nonfinite(msg: P.Message, stats: LinkStats | None, who: str) -> bool:
    """True (and counted, logged at the 1st, 10th, 100th, …) when ``msg`` is a STATE holding
    a NaN/inf: it must not be sent."""
    if not isinstance(msg, P.State) or P.state_is_finite(msg):
        return False
    if stats is not None:
        stats.nonfinite_refused += 1
        if stats.first_nonfinite_step is None:
            stats.first_nonfinite_step = msg.step
        n = stats.nonfinite_refused
    else:
        n = 1
    if math.log10(n).is_integer():
        log.warning(
            "%s: STATE of step %d holds a NaN/inf: not sent (%d so far); the session goes on",
            who,
            msg.step,
            n,
        )
    return True


class RealLink:
    """The real side's link: publishing never blocks the control loop.

    A frame is written straight from the control loop with a non-blocking send when nothing
    is waiting before it (no thread hand-off on the real robot's critical path).  Whatever
    the kernel does not take at once goes to a bounded backlog that a sender thread writes
    out in order (whole frames are dropped, oldest first, when the network cannot keep up;
    the rest of a frame already begun is never dropped, so the stream stays well-formed).
    A receiver thread collects START, observer COMMANDs (the reflex) and ESTIMATEs.  If the
    synchronizer goes away the real side carries on.
    """

    def __init__(
        self, host: str, port: int, extras: tuple[str, ...], token: str = "", queue_size: int = 1000
    ) -> None:
        self.conn = Connection(host, port, P.Hello(P.Role.REAL, "a1", token, extras))
        # A second handle on the same socket that never waits: a Python socket with a
        # timeout polls before sending, this one (non-blocking, MSG_DONTWAIT) does not.
        self._tx = socket.socket(fileno=os.dup(self.conn.sock.fileno()))
        self._tx.setblocking(False)
        self.stats = LinkStats()
        self._queue_size = queue_size
        # Backlog of (bytes, is a whole frame); guarded by _tx_lock, as is _sender_busy.
        self._backlog: collections.deque[tuple[bytes, bool]] = collections.deque()
        self._tx_lock = threading.Condition()
        self._droppable = 0  # whole frames in the backlog
        self._sender_busy = False  # the sender thread is writing an item it took
        self._stop_sender = False
        self._started = threading.Event()  # START received, or the link was lost
        self._got_start = False
        self._closed = threading.Event()
        self._lock = threading.Lock()
        self._commands: list[P.CommandMsg] = []
        self._estimates: list[P.Estimate] = []
        #: The synchronizer said the double left (at its step ``double_left_step``).
        self.double_left_step: int | None = None
        self.error: str = ""
        self._step = 0
        self._sender = threading.Thread(target=self._send_loop, daemon=True)
        self._receiver = threading.Thread(target=self._recv_loop, daemon=True)
        self._sender.start()
        self._receiver.start()

    @property
    def alive(self) -> bool:
        return not self._closed.is_set()

    def wait_start(self, timeout_s: float = 30.0) -> bool:
        """Block (before the control loop) until START; False on timeout.

        Raises:
            ConnectionError: the synchronizer refused this side or went away before START.
        """
        started = self._started.wait(timeout_s)
        if started and not self._got_start:
            raise ConnectionError(self.error or "synchronizer went away before START")
        return started

    def publish(self, msg: P.Message, step: int) -> None:
        """Send a frame now if the socket takes it, else queue it; never blocks."""
        self._step = step
        if self._closed.is_set() or refuse_nonfinite(msg, self.stats, "real side"):
            return
        data = P.encode(msg)
        with self._tx_lock:
            if not self._backlog and not self._sender_busy:
                try:
                    sent = self._tx.send(data, socket.MSG_DONTWAIT)
                except (BlockingIOError, InterruptedError):
                    sent = 0
                except OSError as exc:
                    self._lost(f"send failed: {exc}")
                    return
                if sent == len(data):
                    self.stats.sent += 1
                    return
                if sent:  # the rest of a frame already begun: must follow, whole
                    self._backlog.append((data[sent:], False))
                    self._tx_lock.notify()
                    return
            if self._droppable >= self._queue_size:
                # The oldest whole frame: first or second (after a frame's rest).
                i = next(i for i, (_, whole) in enumerate(self._backlog) if whole)
                del self._backlog[i]
                self._droppable -= 1
                self.stats.dropped += 1
            self._backlog.append((data, True))
            self._droppable += 1
            self._tx_lock.notify()

    def take_estimates(self) -> list[P.Estimate]:
        """ESTIMATEs received from observers since the last call."""
        with self._lock:
            out, self._estimates = self._estimates, []
        return out

    def take_commands(self) -> list[P.CommandMsg]:
        """COMMANDs received from observers since the last call."""
        with self._lock:
            out, self._commands = self._commands, []
        return out

    def _send_loop(self) -> None:
        while True:
            with self._tx_lock:
                while not self._backlog and not self._stop_sender:
                    self._tx_lock.wait()
                if not self._backlog:
                    return
                data, whole = self._backlog.popleft()
                self._droppable -= whole
                self._sender_busy = True
            try:
                with self.conn._send_lock:
                    self.conn.sock.sendall(data)
                self.stats.sent += 1  # every item ends a frame (whole, or the rest of one)
            except OSError as exc:
                self._lost(f"send failed: {exc}")
                return
            finally:
                with self._tx_lock:
                    self._sender_busy = False

    def _recv_loop(self) -> None:
        while not self._closed.is_set():
            try:
                msg = self.conn.recv(timeout_s=0.5)
            except ConnectionError as exc:
                self._lost(str(exc))
                return
            if isinstance(msg, P.Start):
                self._got_start = True
                self._started.set()
            elif isinstance(msg, P.CommandMsg):
                with self._lock:
                    self._commands.append(msg)
            elif isinstance(msg, P.Estimate):
                with self._lock:
                    self._estimates.append(msg)
            elif isinstance(msg, P.Event) and msg.text == P.DOUBLE_LEFT:
                self.double_left_step = msg.step
            elif isinstance(msg, P.Bye):
                self._lost("synchronizer said BYE")
                return

    def _lost(self, reason: str) -> None:
        if not self._closed.is_set():
            self.error = reason
            self.stats.lost_at_step = self._step
            self._closed.set()
            self._started.set()

    def close(self, timeout_s: float = 2.0) -> None:
        """Flush queued frames (bounded wait), say BYE, close."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.alive:
            with self._tx_lock:
                if not self._backlog and not self._sender_busy:
                    break
            time.sleep(0.002)
        with self._tx_lock:
            self._stop_sender = True
            self._tx_lock.notify()
        self._sender.join(timeout=1.0)
        self._closed.set()
        self.conn.close()
        with contextlib.suppress(OSError):
            self._tx.close()


class DoubleLink:
    """The double's link: asks for steps and waits to be granted them.

    Args:
        host, port, token: the synchronizer.
        extras: names of the extra state values the double sends.
        period_s: nominal control period (s): the first guess of the grants' pace.
        wait: how to wait for a grant (default: block; see :mod:`ddouble.sync.grant_wait`).
    """

    def __init__(
        self,
        host: str,
        port: int,
        extras: tuple[str, ...],
        token: str = "",
        period_s: float = 0.002,
        wait: GrantWait = BLOCK,
    ) -> None:
        self.conn = Connection(host, port, P.Hello(P.Role.DOUBLE, "a1", token, extras))
        self.commands = CommandHistory()
        self.start_step = 0
        self.wait_s_total = 0.0
        self.spin_s_total = 0.0
        self.wait = wait
        self.clock = GrantClock(period_s)
        self.stats = LinkStats()

    def wait_start(self, timeout_s: float = 30.0) -> int | None:
        """Block until START; return the start step (None on timeout)."""
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            msg = self.conn.recv(remaining)
            if isinstance(msg, P.Start):
                self.start_step = msg.step
                return msg.step
            self._absorb(msg)
        return None

    def request(
        self, step: int, timeout_s: float = 5.0, state: P.State | None = None
    ) -> int | None:
        """Say READY(step); wait for a GRANT ≥ step; return it (None: real side gone).

        ``state`` (the double's STATE of the step before) goes out in the same write.
        While the grant is due (see :class:`GrantWait`) the socket is polled, otherwise
        the wait blocks.
        """
        if state is not None and refuse_nonfinite(state, self.stats, "double"):
            state = None
        msgs = (P.Ready(step),) if state is None else (state, P.Ready(step))
        self.conn.send(*msgs)
        t0 = time.monotonic()
        deadline = t0 + timeout_s
        due = self.clock.due(step) if self.wait.spins else None
        spin_from = spin_until = t0  # no prediction: block at once
        if due is not None:  # (a prediction past the deadline does not stretch the wait)
            spin_from = min(due - self.wait.spin_before_s, deadline)
            spin_until = min(due + self.wait.spin_after_s, deadline)
        try:
            while (now := time.monotonic()) < deadline:
                if now < spin_from:  # not due yet: sleep, unless it comes early
                    if not self.conn.wait_readable(spin_from - now):
                        continue
                    msg = self.conn.recv(0.0)
                elif now < spin_until:
                    msg = self.conn.spin(spin_until)
                    self.spin_s_total += time.monotonic() - now
                else:
                    msg = self.conn.recv(deadline - now)
                if isinstance(msg, P.Grant) and msg.step >= step:
                    self.clock.observe(msg.step, time.monotonic())
                    return msg.step
                if isinstance(msg, P.Bye):
                    return None
                self._absorb(msg)
            return None
        finally:
            self.wait_s_total += time.monotonic() - t0

    def poll(self) -> None:
        """Absorb whatever has arrived (used when running without sync)."""
        while (msg := self.conn.recv(0.0)) is not None:
            self._absorb(msg)

    def _absorb(self, msg: P.Message | None) -> None:
        if isinstance(msg, P.CommandMsg):
            self.commands.add(msg)

    def command_at(self, step: int) -> P.CommandMsg | None:
        """The latest forwarded command in force at ``step``."""
        return self.commands.at(step)

    def send_state(self, state: P.State) -> None:
        if not refuse_nonfinite(state, self.stats, "double"):
            self.conn.send(state)

    def close(self) -> None:
        self.conn.close()


class ObserverLink:
    """An observer: receives PAIRs, COMMANDs and EVENTs.

    ``role`` is ``OBSERVER`` (read-only: whatever it sends is dropped), ``ESTIMATOR`` (its
    ESTIMATEs reach the real side) or ``OPERATOR`` (its COMMANDs do); the last two need the
    session token.
    """

    def __init__(
        self, host: str, port: int, token: str = "", role: P.Role = P.Role.OBSERVER
    ) -> None:
        if role not in P.OBSERVER_ROLES:
            raise ValueError(f"an observer link cannot say it is a {role.name.lower()}")
        self.role = role
        self.conn = Connection(host, port, P.Hello(role, "a1", token))

    def recv(self, timeout_s: float | None = 1.0) -> P.Message | None:
        return self.conn.recv(timeout_s)

    def send_command(self, cmd: P.CommandMsg) -> None:
        self.conn.send(cmd)

    def send_estimate(self, estimate: P.Estimate) -> None:
        self.conn.send(estimate)

    def close(self) -> None:
        self.conn.close()
