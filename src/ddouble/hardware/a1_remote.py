"""The A1's handheld wireless remote, as carried in every LowState (40 bytes at offset 723).

Layout (from the vendor's examples, **not yet checked against a capture of a physical
A1**: opt in with ``--a1-remote`` and verify first): 2 header bytes; a 16-bit button field,
little-endian, bits from 0: R1, L1, start, select, R2, L2, F1, F2, A, B, X, Y, up, right,
down, left; then five little-endian float32 sticks in the order lx, rx, ry, L2, ly, each in
[−1, 1]; then 16 idle bytes.

:func:`remote_command` turns it into the multiplexer's *operator* command: the left stick
walks (ly forward, lx sideways), the right stick's x turns; ``select`` or ``B`` is a stop.
Sticks inside the dead band, with no stop pressed, give no command at all, so that the
scenario's script keeps the robot (the operator times out 0.5 s after its last command).
A frame with a non-finite or out-of-range stick is refused (no command).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from ddouble.robot.types import Command

REMOTE_BYTES = 40
BUTTONS = (
    "R1", "L1", "start", "select", "R2", "L2", "F1", "F2",
    "A", "B", "X", "Y", "up", "right", "down", "left",
)  # fmt: skip
_STICKS = struct.Struct("<5f")


@dataclass(frozen=True)
class RemoteState:
    """One decoded remote frame: pressed buttons and stick values in [−1, 1]."""

    buttons: frozenset[str]
    lx: float
    rx: float
    ry: float
    l2: float
    ly: float


class RemoteError(ValueError):
    """A remote frame of the wrong length or with a non-finite / out-of-range stick."""


def decode_remote(raw: bytes) -> RemoteState:
    """Decode the 40 remote bytes of a LowState (see the module docstring)."""
    if len(raw) != REMOTE_BYTES:
        raise RemoteError(f"a remote frame has {REMOTE_BYTES} bytes, got {len(raw)}")
    bits = int.from_bytes(raw[2:4], "little")
    sticks = _STICKS.unpack_from(raw, 4)
    if not all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in sticks):
        raise RemoteError(f"remote sticks out of [-1, 1]: {sticks}")
    lx, rx, ry, l2, ly = sticks
    pressed = frozenset(name for i, name in enumerate(BUTTONS) if bits >> i & 1)
    return RemoteState(pressed, lx, rx, ry, l2, ly)


def encode_remote(state: RemoteState) -> bytes:
    """The 40 bytes of ``state`` (for the emulator and tests)."""
    bits = sum(1 << i for i, name in enumerate(BUTTONS) if name in state.buttons)
    sticks = _STICKS.pack(state.lx, state.rx, state.ry, state.l2, state.ly)
    return (b"\0\0" + bits.to_bytes(2, "little") + sticks).ljust(REMOTE_BYTES, b"\0")


@dataclass(frozen=True, kw_only=True)
class RemoteMapping:
    """Stick to command scaling.

    Attributes:
        max_vx_m_s, max_vy_m_s, max_yaw_rate_rad_s: command at full deflection.
        deadband: stick values within ±deadband count as centred.
        body_height_m: the body height commanded.
    """

    max_vx_m_s: float = 1.0
    max_vy_m_s: float = 0.5
    max_yaw_rate_rad_s: float = 1.0
    deadband: float = 0.08
    body_height_m: float = 0.28


def remote_command(state: RemoteState, mapping: RemoteMapping | None = None) -> Command | None:
    """The operator command of a remote frame, or None (sticks centred, no stop)."""
    m = mapping or RemoteMapping()

    def axis(v: float) -> float:
        return 0.0 if abs(v) <= m.deadband else v

    if state.buttons & {"select", "B"}:
        return Command(0.0, 0.0, 0.0, m.body_height_m)
    lx, ly, rx = axis(state.lx), axis(state.ly), axis(state.rx)
    if lx == ly == rx == 0.0:
        return None
    return Command(
        ly * m.max_vx_m_s, -lx * m.max_vy_m_s, -rx * m.max_yaw_rate_rad_s, m.body_height_m
    )
