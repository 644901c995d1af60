"""The A1's handheld remote: its 40 bytes decoded and turned into an operator command."""

from __future__ import annotations

import struct

import pytest

from ddouble.hardware.a1_remote import (
    BUTTONS,
    RemoteError,
    RemoteMapping,
    RemoteState,
    decode_remote,
    encode_remote,
    remote_command,
)


def test_the_layout_round_trips_and_matches_the_documented_offsets() -> None:
    state = RemoteState(frozenset({"L1", "A", "left"}), lx=-0.5, rx=0.25, ry=0.0, l2=1.0, ly=0.75)
    raw = encode_remote(state)
    assert len(raw) == 40 and decode_remote(raw) == state
    bits = int.from_bytes(raw[2:4], "little")
    assert bits == (1 << BUTTONS.index("L1")) | (1 << BUTTONS.index("A")) | (1 << 15)
    assert struct.unpack_from("<5f", raw, 4) == (-0.5, 0.25, 0.0, 1.0, 0.75)  # lx rx ry L2 ly
    assert raw[24:] == bytes(16)


def test_a_bad_frame_is_refused() -> None:
    with pytest.raises(RemoteError, match="40 bytes"):
        decode_remote(bytes(39))
    nan = bytearray(40)
    struct.pack_into("<f", nan, 4, float("nan"))
    with pytest.raises(RemoteError, match="out of"):
        decode_remote(bytes(nan))


def test_sticks_walk_and_turn_centred_sticks_ask_nothing_and_select_stops() -> None:
    m = RemoteMapping(max_vx_m_s=1.0, max_vy_m_s=0.5, max_yaw_rate_rad_s=1.0, deadband=0.1)
    walk = remote_command(RemoteState(frozenset(), lx=0.5, rx=-1.0, ry=0, l2=0, ly=0.6), m)
    assert (walk.vx_m_s, walk.vy_m_s, walk.yaw_rate_rad_s) == pytest.approx((0.6, -0.25, 1.0))
    assert remote_command(RemoteState(frozenset(), lx=0.05, rx=0, ry=0, l2=0, ly=-0.09), m) is None
    stop = remote_command(RemoteState(frozenset({"select"}), lx=0, rx=0, ry=0, l2=0, ly=1.0), m)
    assert (stop.vx_m_s, stop.vy_m_s, stop.yaw_rate_rad_s) == (0.0, 0.0, 0.0)
