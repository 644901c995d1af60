"""The synchronizer's wire protocol: versioned, length-prefixed binary frames (no pickle).

Frame: header ``magic "DD" (2 bytes) | version u8 | type u8 | payload length u32`` (little
endian) followed by the payload.  Every frame is validated: magic, version, known type,
payload length (exact for fixed-size types, bounded otherwise), finite numbers.  A bad
frame raises :class:`ProtocolError` naming the problem.

Messages:

* HELLO (client → server): role (real | double | observer | estimator | operator), protocol
  version, robot model, auth token, names of the extra values its STATE frames carry.
  Roles that can change the robot's behaviour (:data:`STEERING_ROLES`: the real side, the
  double whose states feed the estimator, the estimator whose ESTIMATEs fire the reflex, the
  operator whose COMMANDs the real side executes) must carry the session token; a plain
  observer only reads (PAIRs, COMMANDs, EVENTs, ESTIMATEs).
* READY (double → server): the next step it wants to compute.  (A real side's STATE frame
  is its READY: the real robot never waits for an answer.)
* START (server → real and double): start both at step 0.
* GRANT (server → double): the double may compute every step up to this one (the real
  robot's latest step): the double is never ahead of the real robot.
* STATE (real/double → server): step n, timestamps, the state vector
  Θ (roll, pitch, yaw), q (12), q̇ (12), f (4), contact flags, and extra values.
* COMMAND: velocity command in force from step n (real → server → double, observers; an
  observer such as the reflex sends one to the real side, whose multiplexer decides).
* PAIR (server → observers): the real and double STATE of the same step.
* EVENT (server → observers): a sync event (a side joined or left, frames dropped); the
  real side gets one too when its double leaves (:data:`DOUBLE_LEFT`).
* ESTIMATE (observer → server → real side and observers): per-foot collapsibility computed
  from a pair, for the real side's command multiplexer (the reflex) and the logs.
* ERROR (reason) and BYE.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

MAGIC = b"DD"
VERSION = 1
HEADER = struct.Struct("<2sBBI")
MAX_PAYLOAD = 1 << 16
MAX_EXTRAS = 256
MAX_TEXT = 1024
STATE_DIM = 31  # rpy 3 + q 12 + dq 12 + foot force 4
#: The EVENT text the real side gets when its double leaves the session.
DOUBLE_LEFT = "double left"


class ProtocolError(ValueError):
    """A frame is malformed; the message says how."""


class MsgType(IntEnum):
    HELLO = 1
    READY = 2
    START = 3
    GRANT = 4
    STATE = 5
    COMMAND = 6
    PAIR = 7
    EVENT = 8
    ERROR = 9
    BYE = 10
    ESTIMATE = 11


class Role(IntEnum):
    REAL = 0
    DOUBLE = 1
    OBSERVER = 2  # read-only
    ESTIMATOR = 3  # an observer that may send ESTIMATEs (the reflex's input)
    OPERATOR = 4  # an observer that may send operator COMMANDs to the real side


#: Roles whose frames change what the robot does: each needs the session token.
STEERING_ROLES = frozenset({Role.REAL, Role.DOUBLE, Role.ESTIMATOR, Role.OPERATOR})
#: Roles served as observers (they receive PAIRs, COMMANDs, EVENTs and ESTIMATEs).
OBSERVER_ROLES = frozenset({Role.OBSERVER, Role.ESTIMATOR, Role.OPERATOR})


class CommandSource(IntEnum):
    SCRIPT = 0
    OPERATOR = 1
    REFLEX = 2
    SAFE = 3  # the real side's perception watchdog: stop and stand


@dataclass(frozen=True)
class Hello:
    role: Role
    model: str = "a1"
    token: str = ""
    extras: tuple[str, ...] = ()
    version: int = VERSION


@dataclass(frozen=True)
class Ready:
    step: int


@dataclass(frozen=True)
class Start:
    step: int = 0


@dataclass(frozen=True)
class Grant:
    step: int


@dataclass(frozen=True)
class State:
    """One side's state at control step ``step``.

    Attributes:
        step: control step count.
        time_s: the sender's control time (step × period).
        wall_time_s: the sender's wall clock when the state was measured.
        loop_dt_s: wall time since the sender's previous control step.
        compute_s: wall time the sender spent on this step (controller + physics/IO).
        vector: (31,) rpy (3), q (12), dq (12), foot force (4).
        contact: (4,) contact flags.
        extras: named extra values (meaning announced in HELLO).
    """

    step: int
    time_s: float
    wall_time_s: float
    loop_dt_s: float
    compute_s: float
    vector: np.ndarray
    contact: np.ndarray
    extras: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class CommandMsg:
    step: int
    vx_m_s: float
    vy_m_s: float
    yaw_rate_rad_s: float
    body_height_m: float
    source: CommandSource = CommandSource.SCRIPT


@dataclass(frozen=True)
class Estimate:
    """Per-foot collapsibility estimated from the pair of step ``step`` (observer → real).

    Attributes:
        step: the paired step the estimate was computed from.
        c_hat: (4,) Ĉ per foot, code leg order.
        latency_s: wall time from the real state's measurement to the estimate.
    """

    step: int
    c_hat: np.ndarray
    latency_s: float


@dataclass(frozen=True)
class Pair:
    real: State
    double: State

    @property
    def step(self) -> int:
        return self.real.step


@dataclass(frozen=True)
class Event:
    step: int
    text: str


@dataclass(frozen=True)
class Error:
    reason: str


@dataclass(frozen=True)
class Bye:
    pass


Message = Hello | Ready | Start | Grant | State | CommandMsg | Pair | Event | Error | Bye | Estimate

_STATE_HEAD = struct.Struct("<QddddBH")  # step, time, wall, loop_dt, compute, contact, n_extra
_VEC = struct.Struct(f"<{STATE_DIM}d")
_CMD = struct.Struct("<QddddB")
_STEP = struct.Struct("<Q")
_ESTIMATE = struct.Struct("<Q4dd")
_GRANT_HEADER = HEADER.pack(MAGIC, VERSION, int(MsgType.GRANT), _STEP.size)


def _text(s: str) -> bytes:
    b = s.encode("utf-8")
    if len(b) > MAX_TEXT:
        raise ProtocolError(f"text field longer than {MAX_TEXT} bytes")
    return struct.pack("<H", len(b)) + b


def _read_text(buf: memoryview, pos: int) -> tuple[str, int]:
    if pos + 2 > len(buf):
        raise ProtocolError("truncated text field")
    (n,) = struct.unpack_from("<H", buf, pos)
    pos += 2
    if n > MAX_TEXT or pos + n > len(buf):
        raise ProtocolError("text field length exceeds the payload")
    try:
        return bytes(buf[pos : pos + n]).decode("utf-8"), pos + n
    except UnicodeDecodeError:
        raise ProtocolError("text field is not UTF-8") from None


def _encode_state(m: State) -> bytes:
    vec = np.asarray(m.vector, dtype=np.float64)
    if vec.shape != (STATE_DIM,):
        raise ProtocolError(f"state vector must have {STATE_DIM} values, got {vec.shape}")
    extras = np.asarray(m.extras, dtype=np.float64).ravel()
    if extras.size > MAX_EXTRAS:
        raise ProtocolError(f"at most {MAX_EXTRAS} extras")
    if not state_is_finite(m):
        # Never on the wire: the synchronizer would refuse the frame and close the session.
        raise ProtocolError(f"STATE of step {m.step} contains a non-finite number")
    bits = 0
    for i, c in enumerate(np.asarray(m.contact, dtype=bool)[:4].tolist()):
        bits |= c << i
    head = _STATE_HEAD.pack(
        m.step, m.time_s, m.wall_time_s, m.loop_dt_s, m.compute_s, bits, extras.size
    )
    return head + vec.tobytes() + extras.tobytes()


def state_is_finite(m: State) -> bool:
    """True when every number of ``m`` (timestamps, vector, extras) is finite."""
    isfinite = math.isfinite
    if not (isfinite(m.time_s) and isfinite(m.wall_time_s)):
        return False
    if not (isfinite(m.loop_dt_s) and isfinite(m.compute_s)):
        return False
    vec = np.asarray(m.vector, dtype=np.float64)
    extras = np.asarray(m.extras, dtype=np.float64)
    return bool(np.isfinite(vec).all() and np.isfinite(extras).all())


_CONTACTS = tuple(np.array([(bits >> i) & 1 for i in range(4)], dtype=bool) for bits in range(16))
for _c in _CONTACTS:
    _c.setflags(write=False)  # shared by every decoded STATE


def _check_state(buf: memoryview, pos: int) -> tuple[tuple, np.ndarray, int]:
    """Validate the STATE at ``pos`` (lengths, finite numbers) without building it.

    Returns the header fields, a read-only view of the vector and extras, and the end
    position.
    """
    if pos + _STATE_HEAD.size + _VEC.size > len(buf):
        raise ProtocolError("truncated STATE")
    head = _STATE_HEAD.unpack_from(buf, pos)
    n_extra = head[6]
    if n_extra > MAX_EXTRAS:
        raise ProtocolError(f"STATE declares {n_extra} extras (max {MAX_EXTRAS})")
    start = pos + _STATE_HEAD.size
    end = start + 8 * (STATE_DIM + n_extra)
    if end > len(buf):
        raise ProtocolError("STATE extras exceed the payload")
    values = np.frombuffer(buf, dtype="<f8", count=STATE_DIM + n_extra, offset=start)
    isfinite = math.isfinite
    scalars_ok = isfinite(head[1]) and isfinite(head[2]) and isfinite(head[3])
    # One reduction over vector and extras: the common case pays for one check.
    if not (scalars_ok and isfinite(head[4]) and np.isfinite(values).all()):
        if isfinite(head[4]) and scalars_ok and np.isfinite(values[:STATE_DIM]).all():
            raise ProtocolError("STATE extras contain a non-finite number")
        raise ProtocolError("STATE contains a non-finite number")
    return head, values, end


def state_step(payload: bytes | memoryview) -> int:
    """Validate a whole STATE payload as :func:`decode_payload` would; return its step.

    The synchronizer's fast path: it needs the step to pace and pair, and forwards the
    validated bytes as they are (see :func:`encode_pair`).
    """
    buf = memoryview(payload)
    head, _values, end = _check_state(buf, 0)
    _exact(buf, end, "STATE")
    return head[0]


def encode_grant(step: int) -> bytes:
    """A GRANT frame (the synchronizer's hot path: no message object)."""
    return _GRANT_HEADER + _STEP.pack(step)


def encode_pair(real_payload: bytes, double_payload: bytes) -> bytes:
    """A PAIR frame from two validated STATE payloads (no re-encoding)."""
    length = len(real_payload) + len(double_payload)
    return HEADER.pack(MAGIC, VERSION, int(MsgType.PAIR), length) + real_payload + double_payload


def _decode_state(buf: memoryview, pos: int = 0) -> tuple[State, int]:
    head, values, end = _check_state(buf, pos)
    step, t, wall, loop_dt, compute, bits, _ = head
    values = values.copy()  # own the numbers: the receive buffer is reused
    vec, extras = values[:STATE_DIM], values[STATE_DIM:]
    return State(step, t, wall, loop_dt, compute, vec, _CONTACTS[bits & 15], extras), end


def encode(msg: Message) -> bytes:
    """Serialize a message into one frame."""
    if isinstance(msg, Hello):
        payload = struct.pack("<BB", int(msg.role), msg.version) + _text(msg.model)
        payload += _text(msg.token) + struct.pack("<H", len(msg.extras))
        payload += b"".join(_text(x) for x in msg.extras)
        kind = MsgType.HELLO
    elif isinstance(msg, Ready):
        payload, kind = _STEP.pack(msg.step), MsgType.READY
    elif isinstance(msg, Start):
        payload, kind = _STEP.pack(msg.step), MsgType.START
    elif isinstance(msg, Grant):
        payload, kind = _STEP.pack(msg.step), MsgType.GRANT
    elif isinstance(msg, State):
        payload, kind = _encode_state(msg), MsgType.STATE
    elif isinstance(msg, CommandMsg):
        values = (msg.vx_m_s, msg.vy_m_s, msg.yaw_rate_rad_s, msg.body_height_m)
        if not all(math.isfinite(v) for v in values):
            raise ProtocolError("COMMAND contains a non-finite number")
        payload = _CMD.pack(msg.step, *values, int(msg.source))
        kind = MsgType.COMMAND
    elif isinstance(msg, Pair):
        payload, kind = _encode_state(msg.real) + _encode_state(msg.double), MsgType.PAIR
    elif isinstance(msg, Event):
        payload, kind = _STEP.pack(msg.step) + _text(msg.text), MsgType.EVENT
    elif isinstance(msg, Error):
        # An error must always get through: cut its reason to the limit (in UTF-8 bytes,
        # never inside a character) rather than refuse it.
        reason = msg.reason.encode("utf-8")[:MAX_TEXT].decode("utf-8", errors="ignore")
        payload, kind = _text(reason), MsgType.ERROR
    elif isinstance(msg, Bye):
        payload, kind = b"", MsgType.BYE
    elif isinstance(msg, Estimate):
        c = np.asarray(msg.c_hat, dtype=float).ravel()
        if c.shape != (4,) or not (np.isfinite(c).all() and math.isfinite(msg.latency_s)):
            raise ProtocolError("ESTIMATE needs 4 finite values and a finite latency")
        payload, kind = _ESTIMATE.pack(msg.step, *c, msg.latency_s), MsgType.ESTIMATE
    else:
        raise ProtocolError(f"cannot encode {type(msg).__name__}")
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError("payload too large")
    return HEADER.pack(MAGIC, VERSION, int(kind), len(payload)) + payload


def parse_header(data: bytes | bytearray | memoryview, offset: int = 0) -> tuple[MsgType, int]:
    """Validate the frame header at ``offset``; return (type, payload length)."""
    if len(data) - offset < HEADER.size:
        raise ProtocolError(f"truncated header: {len(data) - offset} of {HEADER.size} bytes")
    magic, version, kind, length = HEADER.unpack_from(data, offset)
    if magic != MAGIC:
        raise ProtocolError(f"bad magic {bytes(magic)!r} (not a ddouble sync frame)")
    if version != VERSION:
        raise ProtocolError(
            f"protocol version {version} not supported (this side speaks {VERSION})"
        )
    msg_type = _MSG_TYPES.get(kind)  # (a dict lookup: MsgType(kind) costs several times more)
    if msg_type is None:
        raise ProtocolError(f"unknown message type {kind}")
    if length > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {length} bytes exceeds the {MAX_PAYLOAD}-byte limit")
    return msg_type, length


_MSG_TYPES = {int(t): t for t in MsgType}
_STEP_MESSAGES = {MsgType.READY: Ready, MsgType.START: Start, MsgType.GRANT: Grant}


def decode_payload(kind: MsgType, payload: bytes | memoryview) -> Message:
    """Decode and validate one payload of a known type."""
    step_message = _STEP_MESSAGES.get(kind)
    if step_message is not None:  # the synchronizer's most frequent frames first
        _exact(payload, _STEP.size, kind.name)
        return step_message(_STEP.unpack_from(payload, 0)[0])
    buf = memoryview(payload)
    try:
        if kind == MsgType.HELLO:
            if len(buf) < 2:
                raise ProtocolError("truncated HELLO")
            role, version = struct.unpack_from("<BB", buf, 0)
            try:
                role = Role(role)
            except ValueError:
                raise ProtocolError(f"unknown role {role}") from None
            model, pos = _read_text(buf, 2)
            token, pos = _read_text(buf, pos)
            if pos + 2 > len(buf):
                raise ProtocolError("truncated HELLO")
            (n,) = struct.unpack_from("<H", buf, pos)
            pos += 2
            if n > MAX_EXTRAS:
                raise ProtocolError(f"HELLO declares {n} extras (max {MAX_EXTRAS})")
            extras = []
            for _ in range(n):
                name, pos = _read_text(buf, pos)
                extras.append(name)
            _exact(buf, pos, "HELLO")
            return Hello(role, model, token, tuple(extras), version)
        if kind == MsgType.STATE:
            state, pos = _decode_state(buf)
            _exact(buf, pos, "STATE")
            return state
        if kind == MsgType.COMMAND:
            _exact(buf, _CMD.size, "COMMAND")
            step, vx, vy, wz, h, src = _CMD.unpack_from(buf, 0)
            if not all(math.isfinite(v) for v in (vx, vy, wz, h)):
                raise ProtocolError("COMMAND contains a non-finite number")
            try:
                source = CommandSource(src)
            except ValueError:
                raise ProtocolError(f"unknown command source {src}") from None
            return CommandMsg(step, vx, vy, wz, h, source)
        if kind == MsgType.PAIR:
            real, pos = _decode_state(buf)
            double, pos = _decode_state(buf, pos)
            _exact(buf, pos, "PAIR")
            return Pair(real, double)
        if kind == MsgType.EVENT:
            if len(buf) < 8:
                raise ProtocolError("truncated EVENT")
            (step,) = _STEP.unpack_from(buf, 0)
            text, pos = _read_text(buf, 8)
            _exact(buf, pos, "EVENT")
            return Event(step, text)
        if kind == MsgType.ERROR:
            reason, pos = _read_text(buf, 0)
            _exact(buf, pos, "ERROR")
            return Error(reason)
        if kind == MsgType.BYE:
            _exact(buf, 0, "BYE")
            return Bye()
        if kind == MsgType.ESTIMATE:
            _exact(buf, _ESTIMATE.size, "ESTIMATE")
            step, c0, c1, c2, c3, latency = _ESTIMATE.unpack_from(buf, 0)
            values = (c0, c1, c2, c3, latency)
            if not all(math.isfinite(v) for v in values):
                raise ProtocolError("ESTIMATE contains a non-finite number")
            return Estimate(step, np.array([c0, c1, c2, c3]), latency)
    except struct.error as exc:
        raise ProtocolError(f"truncated {kind.name}: {exc}") from None
    raise ProtocolError(f"unknown message type {kind}")


def _exact(buf: bytes | memoryview, expected: int, name: str) -> None:
    if len(buf) != expected:
        raise ProtocolError(f"{name} payload is {len(buf)} bytes, expected {expected}")


class FrameReader:
    """Incremental decoder for a byte stream: feed bytes, get whole messages."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed_frames(self, data: bytes) -> list[tuple[MsgType, bytes]]:
        """Append received bytes; return the complete frames as (type, payload), with
        their headers validated but not their payloads (raises ProtocolError)."""
        buf = self._buf
        buf += data
        out: list[tuple[MsgType, bytes]] = []
        pos, size = 0, len(buf)
        while size - pos >= HEADER.size:
            kind, length = parse_header(buf, pos)
            end = pos + HEADER.size + length
            if size < end:
                break
            out.append((kind, bytes(buf[pos + HEADER.size : end])))
            pos = end
        if pos:
            del buf[:pos]
        return out

    def feed(self, data: bytes) -> list[Message]:
        """Append received bytes; return the complete messages (raises ProtocolError)."""
        return [decode_payload(kind, payload) for kind, payload in self.feed_frames(data)]
