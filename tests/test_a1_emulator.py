"""The emulated A1 on UDP, and the unchanged controller driving it through ``A1Robot``."""

from __future__ import annotations

import json
import struct
import threading

import numpy as np
import pytest

from ddouble import cli
from ddouble.control.controller import Controller
from ddouble.double.sides import REAL_EXTRAS, Side
from ddouble.hardware import a1_packets as W
from ddouble.hardware.a1_link import A1LinkConfig, A1Robot
from ddouble.hardware.emulator import A1Emulator, EmulatorConfig
from ddouble.robot import a1_constants as a1
from ddouble.robot.types import Command, JointCommand, quat_to_rpy

CLIENT = ("127.0.0.1", 1)  # replies to this address go nowhere (handle() returns them)
OTHER = ("127.0.0.1", 2)
HOLD = JointCommand(
    q_des_rad=a1.STAND_JOINT_ANGLES_RAD.copy(),
    kp_nm_per_rad=np.full(12, 60.0),
    kd_nm_s_per_rad=np.full(12, 3.0),
)


@pytest.fixture
def standing():
    emu = A1Emulator(EmulatorConfig(port=0, start_pose="standing"))
    yield emu
    emu.close()


def _packet(cmd: JointCommand, mode: int = W.MODE_SERVO) -> bytes:
    return W.encode_low_cmd(W.joint_command_to_low_cmd(cmd, mode))


def test_each_valid_command_steps_one_control_period_and_is_answered(standing):
    emu = standing
    reply = emu.handle(_packet(JointCommand(), W.MODE_IDLE), CLIENT)
    assert reply is not None and emu.stats.steps == 1
    low = W.decode_low_state(reply)
    assert low.tick_us == 2000
    assert emu.world.time_s == pytest.approx(1 / 500)
    state = W.low_state_to_robot_state(low, W.FootForceCalibration(), time_s=0, step=0)
    assert np.allclose(state.q_rad, emu.state.q_rad, atol=1e-6)
    for _ in range(48):
        emu.handle(_packet(HOLD), CLIENT)
    low = W.decode_low_state(emu.handle(_packet(HOLD), CLIENT))
    assert low.tick_us == 50 * 2000 and emu.stats.steps == 50
    state = W.low_state_to_robot_state(low, W.FootForceCalibration(), time_s=0, step=0)
    assert state.foot_contact.all()  # standing on four feet, forces sent as counts
    assert state.foot_force_n.sum() == pytest.approx(a1.TOTAL_MASS_KG * a1.GRAVITY_M_S2, rel=0.3)


def test_malformed_commands_are_refused_counted_and_do_not_step(standing):
    emu = standing
    good = bytearray(_packet(HOLD))
    bad_crc = bytearray(good)
    bad_crc[20] ^= 0xFF
    nan = bytearray(good)
    struct.pack_into("<f", nan, 10 + 1, float("nan"))
    nan[606:610] = W.crc32_words(bytes(nan), 151).to_bytes(4, "little")
    for packet in (bytes(good[:300]), bytes(good) + b"\0", bytes(bad_crc), bytes(nan)):
        assert emu.handle(packet, CLIENT) is None
    assert emu.stats.steps == 0
    assert emu.stats.packets.refused == {"length": 2, "crc": 1, "nonfinite": 1}


def test_one_client_owns_the_link(standing):
    emu = standing
    assert emu.handle(_packet(HOLD), CLIENT) is not None
    assert emu.handle(_packet(HOLD), OTHER) is None
    assert emu.stats.foreign_packets == 1 and emu.stats.steps == 1


def test_motors_execute_pd_plus_feedforward_clipped(standing):
    emu = standing
    q0 = emu.state.q_rad.copy()
    knee = 2  # FL knee, our order (wire motor 5)
    cmd = JointCommand(q_des_rad=q0.copy(), kp_nm_per_rad=np.full(12, 60.0))
    cmd.q_des_rad[knee] += 0.05
    cmd.tau_ff_nm[knee] = 1.0
    low = W.decode_low_state(emu.handle(_packet(cmd), CLIENT))
    tau = low.tau_est_nm[W.WIRE_JOINT_OF_OURS]
    # τ = Kp (q_des − q) + τ_ff on the last physics step, with q having moved a little.
    assert 2.0 < tau[knee] < 60.0 * 0.05 + 1.0 + 0.01
    cmd = JointCommand(tau_ff_nm=np.full(12, 100.0))
    low = W.decode_low_state(emu.handle(_packet(cmd), CLIENT))
    assert np.allclose(low.tau_est_nm[:12], a1.TORQUE_LIMIT_NM, atol=1 / 256)


def _link(emu: A1Emulator, **kw) -> A1Robot:
    base = dict(ramp_duration_s=0.5, reply_timeout_s=0.05, handle_sigint=False)
    base.update(kw)
    return A1Robot(A1LinkConfig.from_address(emu.address_text, **base))


@pytest.mark.slow
def test_controller_stands_and_trots_the_emulated_a1_over_udp():
    """Lying A1 → start-up ramp → the unchanged Controller stands 0.3 s, trots 0.7 s."""
    true_pose: list[np.ndarray] = []

    def record(e: A1Emulator) -> None:
        b = e.world.true_base_state()
        true_pose.append(np.concatenate([b.position_world_m, quat_to_rpy(b.quat_xyzw)]))

    emu = A1Emulator(EmulatorConfig(port=0), on_step=record).start()
    # The watchdog's 20 ms is tested elsewhere; here the shared CI machine must not trip it.
    robot = _link(emu, state_timeout_s=0.25, controller_timeout_s=0.5)
    side = Side(robot, REAL_EXTRAS, Controller())
    try:
        side.reset()
        lying_z = true_pose[0][2]
        n_startup = len(true_pose)
        damping, gaits = [], []
        for n in range(500):
            command = Command(vx_m_s=0.4 if n >= 150 else 0.0)
            side.step(n, command)
            damping.append(side.controller.fault != "")
            gaits.append(side.controller.telemetry.gait if side.controller.telemetry else "")
        assert robot.fault == ""
        assert robot.stats.refused_total == 0 and emu.stats.packets.refused_total == 0
    finally:
        side.close()
        emu.close()
    pose = np.array(true_pose)
    run = pose[n_startup:]
    assert lying_z < 0.15  # it really started on the ground
    assert run[:, 2].min() > 0.22, "trunk sagged or fell"
    assert np.abs(run[:, 3:5]).max() < 0.3, "rolled or pitched over"
    assert not any(damping)
    assert "trot" in gaits[150:] and gaits[0] == "stand"
    assert run[-1, 0] - run[150, 0] > 0.05  # walked forward


def test_stopping_the_emulator_mid_run_puts_the_link_in_damping():
    emu = A1Emulator(EmulatorConfig(port=0)).start()
    # A state timeout well above a loaded machine's stalls (a CI run once saw 33 ms during
    # the start-up ramp against the default 20 ms); 500 silent steps last over 1 s.
    robot = _link(
        emu, ramp_duration_s=0.2, reply_timeout_s=0.002, state_timeout_s=0.25, guard_thread=False
    )
    try:
        robot.reset()
        for _ in range(20):
            robot.step(HOLD)
        assert not robot.in_damping
        emu.stop()  # the robot goes silent
        for _ in range(500):
            robot.step(HOLD)
            if robot.in_damping:
                break
        assert "no valid state" in robot.fault
    finally:
        robot.close()
        emu.close()


def test_guard_thread_trips_damping_when_the_emulator_stops_during_the_hold():
    emu = A1Emulator(EmulatorConfig(port=0)).start()
    robot = _link(emu, ramp_duration_s=0.2)
    try:
        robot.reset()  # now holding the stand from the guard thread
        emu.stop()
        done = threading.Event()
        for _ in range(400):
            if robot.in_damping:
                break
            done.wait(0.005)
        assert "no valid state" in robot.fault
    finally:
        robot.close()
        emu.close()


def test_corrupt_replies_from_the_emulator_trip_damping():
    emu = A1Emulator(EmulatorConfig(port=0)).start()
    robot = _link(
        emu, ramp_duration_s=0.1, reply_timeout_s=0.02, state_timeout_s=1.0, guard_thread=False
    )
    try:
        robot.reset()
        robot.step(HOLD)
        emu.corrupt_replies = 5
        for _ in range(5):
            robot.step(HOLD)
        assert "corrupt" in robot.fault
        assert robot.stats.refused["crc"] >= 5
    finally:
        robot.close()
        emu.close()


def test_a1_emulator_command_serves_and_reports(tmp_path, capsys):
    port_file = tmp_path / "port"
    code = cli.main(
        ["a1-emulator", "--port", "0", "--duration", "0.3", "--port-file", str(port_file)]
    )
    assert code == 0 and int(port_file.read_text()) > 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["steps"] == 0 and figures["commands_refused"]["crc"] == 0


def test_run_with_a1_needs_an_address(capsys):
    assert cli.main(["run", "--real", "a1", "--scenario", "flat"]) == 2
    assert "--a1-address" in capsys.readouterr().err


def test_a1_emulator_binds_loopback_by_default():
    emu = A1Emulator(EmulatorConfig(port=0))
    try:
        assert emu.address[0] == "127.0.0.1"
    finally:
        emu.close()


def test_an_out_of_range_emulator_port_is_refused_not_wrapped():
    from ddouble.hardware.emulator import EmulatorConfig

    with pytest.raises(ValueError, match="1–65535"):
        EmulatorConfig(port=70000)
    EmulatorConfig(port=0)  # any free port
