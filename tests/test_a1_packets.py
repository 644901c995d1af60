"""The A1 wire format: offsets and scalings from A1_LINK.md, the CRC, conversions, refusals.

The byte buffers here are built by hand with ``struct`` at the documented offsets, not with
the codec's table, so a wrong table entry fails a test.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from ddouble.hardware import a1_packets as W
from ddouble.robot import a1_constants as a1
from ddouble.robot.types import JointCommand, RobotState

POLY = 0x04C11DB7


# -- an independent reference of the documented CRC ----------------------------------------
def reference_crc(data: bytes, n_words: int) -> int:
    """A1_LINK.md, literally: CRC-32, poly 0x04C11DB7, init 0xFFFFFFFF, no reflection, no
    final XOR, fed 32-bit little-endian words most significant bit first."""
    crc = 0xFFFFFFFF
    for i in range(n_words):
        word = int.from_bytes(data[4 * i : 4 * i + 4], "little")
        for bit in range(31, -1, -1):
            feedback = ((crc >> 31) ^ (word >> bit)) & 1
            crc = (crc << 1) & 0xFFFFFFFF
            if feedback:
                crc ^= POLY
    return crc


def reference_crc_bytes(data: bytes) -> int:
    """The same register fed byte by byte, MSB first (the CRC-32/MPEG-2 catalogue entry)."""
    crc = 0xFFFFFFFF
    for byte in data:
        for bit in range(7, -1, -1):
            feedback = ((crc >> 31) ^ (byte >> bit)) & 1
            crc = (crc << 1) & 0xFFFFFFFF
            if feedback:
                crc ^= POLY
    return crc


def test_reference_crc_matches_the_published_check_value():
    # CRC-32/MPEG-2 (same polynomial, init, no reflection, no XOR out): check = 0x0376E6E7.
    assert reference_crc_bytes(b"123456789") == 0x0376E6E7


def test_crc_equals_the_reference_on_known_and_random_buffers():
    # Word-wise MSB-first feeding equals feeding each word's bytes in big-endian order.
    words = b"1234" + b"5678"
    swapped = b"4321" + b"8765"
    assert reference_crc(words, 2) == reference_crc_bytes(swapped)
    assert W.crc32_words(words, 2) == reference_crc(words, 2)
    assert W.crc32_words(bytes(4), 1) == reference_crc(bytes(4), 1)
    assert W.crc32_words(b"\xff" * 8, 2) == reference_crc(b"\xff" * 8, 2)
    rng = np.random.default_rng(7)
    for size in (610, 771):
        data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        n = size // 4 - 1
        assert W.crc32_words(data, n) == reference_crc(data, n)


def test_packet_crc_covers_the_documented_words_and_sits_at_its_offset():
    assert W.crc_words(W.LOW_CMD) == 151  # 610 // 4 − 1
    assert W.crc_words(W.LOW_STATE) == 191  # 771 // 4 − 1
    packet = W.encode_low_cmd(W.joint_command_to_low_cmd(JointCommand()))
    assert struct.unpack_from("<I", packet, 606)[0] == reference_crc(packet, 151)
    state = W.encode_low_state(W.LowState(tick_us=12345))
    assert struct.unpack_from("<I", state, 767)[0] == reference_crc(state, 191)


# -- layouts -------------------------------------------------------------------------------------
def test_layout_sizes_and_offsets_are_the_documented_ones():
    assert W.LOW_CMD_DTYPE.itemsize == 610
    assert W.LOW_STATE_DTYPE.itemsize == 771
    assert W.MOTOR_CMD.numpy_dtype().itemsize == 27
    assert W.MOTOR_STATE.numpy_dtype().itemsize == 32
    cmd = {f.name: f.offset for f in W.LOW_CMD.fields}
    assert cmd == {
        "level_flag": 0,
        "comm_version": 1,
        "robot_id": 3,
        "sn": 5,
        "bandwidth": 9,
        "motor": 10,
        "led": 550,
        "wireless_remote": 562,
        "reserve": 602,
        "crc": 606,
    }
    state = {f.name: f.offset for f in W.LOW_STATE.fields}
    assert state["motor"] == 63 and state["foot_force"] == 703 and state["tick"] == 719
    assert state["wireless_remote"] == 723 and state["crc"] == 767


def _hand_built_low_state() -> bytes:
    """A LowState written field by field at A1_LINK.md's offsets (wire order FR, FL, RR, RL)."""
    buf = bytearray(771)
    buf[0] = 0xFF
    struct.pack_into("<4f", buf, 10, 0.9, 0.1, -0.2, 0.3)  # quaternion w, x, y, z
    struct.pack_into("<3f", buf, 26, 0.01, -0.02, 0.03)  # gyroscope
    struct.pack_into("<3f", buf, 38, 0.5, -0.25, 9.75)  # accelerometer
    struct.pack_into("<3f", buf, 50, 0.11, -0.12, 0.13)  # rpy
    struct.pack_into("<b", buf, 62, 41)  # IMU temperature
    for m in range(20):
        base = 63 + 32 * m
        buf[base] = 0x0A
        struct.pack_into("<f", buf, base + 1, 0.1 * m - 1.0)  # q
        struct.pack_into("<f", buf, base + 5, 0.5 * m)  # dq
        struct.pack_into("<h", buf, base + 11, round((m - 10) * 256 * 0.75))  # tauEst·256
        struct.pack_into("<b", buf, base + 23, 30 + m)  # temperature
    struct.pack_into("<4h", buf, 703, 110, 220, 330, 440)  # footForce FR, FL, RR, RL
    struct.pack_into("<I", buf, 719, 4_000_000_123)  # tick
    struct.pack_into("<I", buf, 767, reference_crc(bytes(buf), 191))
    return bytes(buf)


def test_low_state_decodes_a_hand_built_buffer():
    low = W.decode_low_state(_hand_built_low_state())
    assert_allclose(low.quaternion_wxyz, [0.9, 0.1, -0.2, 0.3], rtol=1e-6)
    assert_allclose(low.gyro_rad_s, [0.01, -0.02, 0.03], rtol=1e-6)
    assert_allclose(low.accel_m_s2, [0.5, -0.25, 9.75], rtol=1e-6)
    assert_allclose(low.rpy_rad, [0.11, -0.12, 0.13], rtol=1e-6)
    assert low.imu_temperature_c == 41
    m = np.arange(20)
    assert_allclose(low.q_rad, 0.1 * m - 1.0, atol=1e-6)
    assert_allclose(low.dq_rad_s, 0.5 * m, atol=1e-6)
    assert_allclose(low.tau_est_nm, (m - 10) * 0.75, atol=1 / 256)
    assert_array_equal(low.motor_temperature_c, 30 + m)
    assert_array_equal(low.foot_force_counts, [110, 220, 330, 440])
    assert low.tick_us == 4_000_000_123


def test_low_state_to_robot_state_maps_order_quaternion_and_feet():
    low = W.decode_low_state(_hand_built_low_state())
    calib = W.FootForceCalibration(zero_counts=(20.0, 10.0, 40.0, 30.0))
    state = W.low_state_to_robot_state(low, calib, time_s=1.5, step=7, contact_threshold_n=250)
    assert_allclose(state.base_quat_xyzw, [0.1, -0.2, 0.3, 0.9], rtol=1e-6)
    # Our FL = wire motors 3..5, FR = 0..2, RL = 9..11, RR = 6..8.
    wire_of_ours = [3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8]
    assert_allclose(state.q_rad, 0.1 * np.array(wire_of_ours) - 1.0, atol=1e-6)
    assert_allclose(state.dq_rad_s, 0.5 * np.array(wire_of_ours), atol=1e-6)
    # Feet: ours FL, FR, RL, RR = wire FL 220, FR 110, RL 440, RR 330, minus the zeros.
    assert_allclose(state.foot_force_n, [200.0, 100.0, 400.0, 300.0])
    assert_array_equal(state.foot_contact, [False, False, True, True])
    assert state.time_s == 1.5 and state.step == 7


def test_low_cmd_bytes_sit_at_the_documented_offsets_with_their_scalings():
    q = np.linspace(-0.5, 0.6, 12)
    cmd = JointCommand(
        tau_ff_nm=np.linspace(-3.0, 2.5, 12),
        q_des_rad=q,
        dq_des_rad_s=np.linspace(0.1, 1.2, 12),
        kp_nm_per_rad=np.full(12, 40.0),
        kd_nm_s_per_rad=np.full(12, 1.5),
    )
    packet = W.encode_low_cmd(W.joint_command_to_low_cmd(cmd))
    assert len(packet) == 610
    assert packet[0] == 0xFF
    for ours in range(12):
        leg, part = divmod(ours, 3)
        wire = 3 * (1, 0, 3, 2)[leg] + part
        base = 10 + 27 * wire
        mode, qw, dqw, tau, kp, kd = struct.unpack_from("<Bffhhh", packet, base)
        assert mode == 0x0A
        assert qw == pytest.approx(q[ours], abs=1e-6)
        assert dqw == pytest.approx(cmd.dq_des_rad_s[ours], abs=1e-6)
        assert tau == round(cmd.tau_ff_nm[ours] * 256)
        assert kp == 40 * 32 and kd == 24  # 1.5 · 16
    for wire in range(12, 20):  # the unused motor slots are idle and zero
        assert packet[10 + 27 * wire : 10 + 27 * (wire + 1)] == bytes(27)


def test_integer_fields_saturate_instead_of_wrapping():
    low = W.LowCmd()
    low.mode[:] = W.MODE_SERVO
    low.tau_nm[0], low.tau_nm[1] = 1000.0, -1000.0  # beyond ±128 N·m
    low.kp_nm_per_rad[0] = 5000.0
    back = W.decode_low_cmd(W.encode_low_cmd(low))
    assert back.tau_nm[0] == pytest.approx(32767 / 256)
    assert back.tau_nm[1] == pytest.approx(-32768 / 256)
    assert back.kp_nm_per_rad[0] == pytest.approx(32767 / 32)


# -- round trips ------------------------------------------------------------------------------
def test_joint_command_round_trip_through_the_wire():
    rng = np.random.default_rng(3)
    cmd = JointCommand(
        tau_ff_nm=rng.uniform(-30, 30, 12),
        q_des_rad=rng.uniform(-1, 1, 12),
        dq_des_rad_s=rng.uniform(-5, 5, 12),
        kp_nm_per_rad=rng.uniform(0, 100, 12),
        kd_nm_s_per_rad=rng.uniform(0, 5, 12),
    )
    back = W.low_cmd_to_joint_command(
        W.decode_low_cmd(W.encode_low_cmd(W.joint_command_to_low_cmd(cmd)))
    )
    assert_allclose(back.tau_ff_nm, cmd.tau_ff_nm, atol=0.5 / 256)
    assert_allclose(back.kp_nm_per_rad, cmd.kp_nm_per_rad, atol=0.5 / 32)
    assert_allclose(back.kd_nm_s_per_rad, cmd.kd_nm_s_per_rad, atol=0.5 / 16)
    assert_allclose(back.q_des_rad, cmd.q_des_rad, atol=1e-6)
    assert_allclose(back.dq_des_rad_s, cmd.dq_des_rad_s, atol=1e-5)


def test_idle_motors_execute_no_torque():
    low = W.joint_command_to_low_cmd(
        JointCommand(tau_ff_nm=np.ones(12), kp_nm_per_rad=np.ones(12)), mode=W.MODE_IDLE
    )
    exec_cmd = W.low_cmd_to_joint_command(W.decode_low_cmd(W.encode_low_cmd(low)))
    assert not exec_cmd.tau_ff_nm.any() and not exec_cmd.kp_nm_per_rad.any()
    assert not W.low_cmd_applies_torque(W.passive_low_cmd())
    assert W.low_cmd_applies_torque(W.joint_command_to_low_cmd(JointCommand.damping_command()))


def test_robot_state_round_trip_through_the_wire():
    rng = np.random.default_rng(5)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    state = RobotState(
        base_quat_xyzw=quat,
        base_rpy_rad=rng.uniform(-1, 1, 3),
        gyro_rad_s=rng.normal(size=3),
        accel_m_s2=rng.normal(size=3) + np.array([0, 0, 9.81]),
        q_rad=rng.uniform(-2, 2, 12),
        dq_rad_s=rng.normal(size=12),
        tau_measured_nm=rng.uniform(-20, 20, 12),
        foot_force_n=np.array([0.0, 35.0, 80.0, 12.0]),
    )
    calib = W.FootForceCalibration(zero_counts=(5, -3, 8, 0), newtons_per_count=(0.5,) * 4)
    packet = W.encode_low_state(W.robot_state_to_low_state(state, calib, tick_us=2000))
    back = W.low_state_to_robot_state(W.decode_low_state(packet), calib, time_s=0.0, step=0)
    assert_allclose(back.base_quat_xyzw, quat, atol=1e-6)
    assert_allclose(back.gyro_rad_s, state.gyro_rad_s, atol=1e-6)
    assert_allclose(back.q_rad, state.q_rad, atol=1e-6)
    assert_allclose(back.dq_rad_s, state.dq_rad_s, atol=1e-5)
    assert_allclose(back.tau_measured_nm, state.tau_measured_nm, atol=0.5 / 256)
    # Counts are integers: forces come back to within half a count (0.25 N here).
    assert_allclose(back.foot_force_n, state.foot_force_n, atol=0.25 + 1e-9)
    assert_array_equal(back.foot_contact, [False, True, True, False])


def test_foot_force_zeroing_and_weight_scaling():
    rng = np.random.default_rng(1)
    offsets = np.array([12.0, -7.0, 30.0, 4.0])
    unloaded = offsets + rng.normal(0, 0.5, (400, 4))
    calib = W.FootForceCalibration().zeroed(unloaded)
    assert_allclose(calib.zero_counts, offsets, atol=0.1)
    # Standing still: 3 counts per newton of a 122 N robot shared unevenly.
    weight = a1.TOTAL_MASS_KG * a1.GRAVITY_M_S2
    share = np.array([0.3, 0.2, 0.25, 0.25]) * weight
    standing = offsets + 3.0 * share + rng.normal(0, 0.5, (400, 4))
    scaled = calib.scaled_to_weight(standing, weight)
    assert_allclose(scaled.newtons_per_count, 1 / 3.0, rtol=0.01)
    assert_allclose(scaled.to_newtons(offsets + 3.0 * share), share, rtol=0.01)
    with pytest.raises(ValueError, match="no load"):
        calib.scaled_to_weight(unloaded)


# -- refusals ------------------------------------------------------------------------------
def _valid_state_packet() -> bytes:
    return W.encode_low_state(W.LowState(tick_us=1))


@pytest.mark.parametrize("size", [0, 1, 770, 772, 891])
def test_wrong_length_is_refused(size):
    packet = (_valid_state_packet() * 2)[:size]
    with pytest.raises(W.PacketError) as err:
        W.decode_low_state(packet)
    assert err.value.reason == "length"


@pytest.mark.parametrize("offset", [0, 63, 400, 703, 763])
def test_flipped_covered_byte_fails_the_crc(offset):
    packet = bytearray(_valid_state_packet())
    packet[offset] ^= 0x01
    with pytest.raises(W.PacketError) as err:
        W.decode_low_state(bytes(packet))
    assert err.value.reason == "crc"
    packet = bytearray(_valid_state_packet())
    packet[767] ^= 0x80  # the CRC field itself
    with pytest.raises(W.PacketError):
        W.decode_low_state(bytes(packet))


@pytest.mark.parametrize("offset", [10, 26, 63 + 1, 63 + 32 * 11 + 5])
def test_nan_in_a_used_float_is_refused_even_with_a_valid_crc(offset):
    buf = bytearray(_valid_state_packet())
    struct.pack_into("<f", buf, offset, math.nan)
    struct.pack_into("<I", buf, 767, reference_crc(bytes(buf), 191))
    with pytest.raises(W.PacketError) as err:
        W.decode_low_state(bytes(buf))
    assert err.value.reason == "nonfinite"


def test_nan_commands_are_never_encoded_and_nan_cmd_packets_are_refused():
    with pytest.raises(W.PacketError) as err:
        W.encode_low_cmd(W.joint_command_to_low_cmd(JointCommand(tau_ff_nm=np.full(12, np.nan))))
    assert err.value.reason == "nonfinite"
    buf = bytearray(W.encode_low_cmd(W.passive_low_cmd()))
    struct.pack_into("<f", buf, 10 + 1, math.inf)
    struct.pack_into("<I", buf, 606, reference_crc(bytes(buf), 151))
    with pytest.raises(W.PacketError) as err:
        W.decode_low_cmd(bytes(buf))
    assert err.value.reason == "nonfinite"
    with pytest.raises(W.PacketError) as err:
        W.decode_low_cmd(bytes(buf[:609]))
    assert err.value.reason == "length"


def test_packet_stats_count_refusals_by_reason():
    stats = W.PacketStats()
    for reason in ("crc", "crc", "length", "nonfinite"):
        stats.refuse(reason)
    assert stats.refused == {"length": 1, "crc": 2, "nonfinite": 1}
    assert stats.refused_total == 4
