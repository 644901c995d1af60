"""``A1Robot`` safety: confirmation, start-up, limits, watchdog → damping, e-stop, close.

A fake A1 (a UDP peer on loopback, no physics: a perfect servo that reports the last
position target) answers the link; timeouts are decided by a fake clock the test advances,
so nothing asserts on wall-clock time.
"""

from __future__ import annotations

import signal
import socket
import threading

import numpy as np
import pytest
from numpy.testing import assert_allclose

from ddouble.double.sides import SideSpec, make_robot
from ddouble.hardware import a1_packets as W
from ddouble.hardware.a1_link import (
    A1LinkConfig,
    A1LinkError,
    A1Robot,
    A1SafetyError,
    parse_a1_address,
)
from ddouble.hardware.udp_transport import is_loopback
from ddouble.robot import a1_constants as a1
from ddouble.robot.types import JointCommand
from ddouble.sim.scenario import load_scenario

LYING = np.tile([0.0, 1.2, -2.6], 4)


#: A control period of the fake clock, s: 1/512 s is exact in binary floating point.
DT = 1.0 / 512


class FakeClock:
    """Monotonic seconds that move only when told to (``sleep`` advances them)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += dt_s

    sleep = advance


class FakeA1:
    """A UDP peer answering each valid LowCmd with a LowState (perfect servo, no physics).

    Switches: ``silent`` (receive, never answer), ``corrupt`` (answer with a bad CRC),
    ``nan_replies`` (the next n answers carry NaN).  ``received`` holds every decoded
    command as a JointCommand (our order).
    """

    def __init__(self, q0: np.ndarray = LYING, dq: float = 0.0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.q = np.array(q0, float)
        self.dq = dq
        self.silent = False
        self.corrupt = False
        self.nan_replies = 0
        self.remote = bytes(40)  # the handheld remote's 40 bytes in every LowState
        self.frozen_tick = False  # answer with the same tick every time (a replay)
        self.received: list[JointCommand] = []
        self.refused = 0
        self.tick = 0
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.sock.getsockname()[1]}"

    def _serve(self) -> None:
        while not self._halt.is_set():
            try:
                data, addr = self.sock.recvfrom(4096)
            except (TimeoutError, OSError):
                continue
            try:
                cmd = W.low_cmd_to_joint_command(W.decode_low_cmd(data))
            except W.PacketError:
                self.refused += 1
                continue
            self.received.append(cmd)
            if cmd.kp_nm_per_rad.any():
                self.q = cmd.q_des_rad.copy()
            if self.silent:
                continue
            if not self.frozen_tick:
                self.tick += 2000
            low = W.robot_state_to_low_state(
                _state(self.q, self.dq), W.FootForceCalibration(), self.tick
            )
            low.wireless_remote = self.remote
            if self.nan_replies > 0:
                self.nan_replies -= 1
                low.dq_rad_s[4] = np.nan
            reply = bytearray(W.encode_low_state(low))
            if self.corrupt:
                reply[200] ^= 0x10
            self.sock.sendto(bytes(reply), addr)

    def wait_for(self, robot: A1Robot, timeout_s: float = 2.0) -> list[JointCommand]:
        """Every command the robot has sent so far, once they have all arrived."""
        done = threading.Event()
        for _ in range(int(timeout_s / 0.005)):
            if len(self.received) + self.refused >= robot.stats.sent:
                break
            done.wait(0.005)
        return self.received

    def close(self) -> None:
        self._halt.set()
        self._thread.join(timeout=1)
        self.sock.close()


def _state(q: np.ndarray, dq: float):
    from ddouble.robot.types import RobotState

    return RobotState(q_rad=np.array(q, float), dq_rad_s=np.full(12, dq))


@pytest.fixture
def peer():
    p = FakeA1()
    yield p
    p.close()


def _config(address: str, **kw) -> A1LinkConfig:
    base = dict(
        ramp_duration_s=0.1,
        reply_timeout_s=0.2,  # generous: the fake peer is a Python thread
        guard_thread=False,
        handle_sigint=False,
    )
    base.update(kw)
    return A1LinkConfig.from_address(address, **base)


def _started(peer: FakeA1, clock: FakeClock, **kw) -> A1Robot:
    robot = A1Robot(_config(peer.address, **kw), clock=clock, sleep=clock.sleep)
    robot.reset()
    return robot


def _is_damping(cmd: JointCommand, kd: float = 2.0) -> bool:
    return (
        not cmd.kp_nm_per_rad.any()
        and not cmd.tau_ff_nm.any()
        and np.allclose(cmd.kd_nm_s_per_rad, kd)
    )


HOLD = JointCommand(
    q_des_rad=a1.STAND_JOINT_ANGLES_RAD.copy(),
    kp_nm_per_rad=np.full(12, 50.0),
    kd_nm_s_per_rad=np.full(12, 2.5),
)


# -- confirmation ------------------------------------------------------------------------------
def test_loopback_detection_and_address_parsing():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("192.168.123.10") and not is_loopback("192.0.2.1")
    assert parse_a1_address("192.168.123.10") == ("192.168.123.10", 8007)
    assert parse_a1_address("127.0.0.1:9000") == ("127.0.0.1", 9000)
    with pytest.raises(ValueError):
        parse_a1_address("host:notaport")


def test_non_loopback_address_needs_the_confirmation_flag():
    robot = A1Robot(_config("192.0.2.1:8007", local_port=0))  # TEST-NET-1: never a robot
    with pytest.raises(A1SafetyError, match="confirmation"):
        robot.reset()
    assert robot.stats.sent == 0  # refused before anything went out
    robot.close()
    # Even below reset, no torque-producing packet leaves for a non-loopback peer.
    robot = A1Robot(_config("192.0.2.1:8007", local_port=0))
    robot._open_socket()
    with pytest.raises(A1SafetyError):
        robot._send(HOLD)
    robot._send(W.passive_low_cmd())  # torque-free packets are allowed
    assert robot.stats.sent == 1
    robot.close()


def test_make_robot_builds_the_a1_link_and_refuses_without_an_address():
    scenario = load_scenario("flat")
    with pytest.raises(ValueError, match="a1-address"):
        make_robot(SideSpec(scenario=scenario, backend="a1"))
    robot = make_robot(
        SideSpec(scenario=scenario, backend="a1", options={"address": "192.0.2.1:8007"})
    )
    assert isinstance(robot, A1Robot) and not robot.config.confirm_hardware
    with pytest.raises(A1SafetyError):
        robot.reset()
    robot.close()
    robot = make_robot(
        SideSpec(
            scenario=scenario, backend="a1", options={"address": "192.0.2.1:8007", "confirm": True}
        )
    )
    assert robot.config.confirm_hardware
    robot.close()


# -- start-up --------------------------------------------------------------------------------------
def test_startup_reads_torque_free_ramps_smoothly_and_holds_the_stand(peer):
    clock = FakeClock()
    robot = _started(peer, clock)
    cfg = robot.config
    reads = peer.wait_for(robot)[: cfg.startup_reads]
    assert all(not c.kp_nm_per_rad.any() and not c.kd_nm_s_per_rad.any() for c in reads)
    ramp = peer.received[cfg.startup_reads :]
    assert len(ramp) == round(cfg.ramp_duration_s * cfg.control_rate_hz)
    targets = np.array([c.q_des_rad for c in ramp])
    assert_allclose(targets[-1], a1.STAND_JOINT_ANGLES_RAD, atol=1e-6)
    # Smooth: monotonic from the lying pose to the stand, small steps.
    steps = np.diff(np.vstack([LYING, targets]), axis=0)
    direction = np.sign(a1.STAND_JOINT_ANGLES_RAD - LYING)
    assert np.all(steps * direction >= -1e-7)
    assert np.abs(steps).max() < 0.05
    assert robot.mode == "hold"
    # Holding: the guard re-sends the stand PD each period until the controller steps.
    n = len(peer.received)
    for _ in range(5):
        clock.advance(DT * 1.5)
        robot.poll_guard()
    held = peer.wait_for(robot)[n:]
    assert len(held) == 5
    assert all(np.allclose(c.q_des_rad, a1.STAND_JOINT_ANGLES_RAD) for c in held)
    assert all(np.allclose(c.kp_nm_per_rad, cfg.stand_kp_nm_per_rad) for c in held)
    clock.advance(1.0)  # long wait before the first step is not a controller timeout ...
    robot.poll_guard()
    assert not robot.in_damping
    robot.step(HOLD)
    assert robot.mode == "running"
    robot.close()


def test_startup_refuses_joints_outside_their_limits():
    bad = LYING.copy()
    bad[2] = -3.2  # FL knee far beyond its −2.70 rad limit
    peer = FakeA1(q0=bad)
    try:
        robot = A1Robot(_config(peer.address), clock=FakeClock(), sleep=FakeClock().sleep)
        with pytest.raises(A1SafetyError, match="FL_lower_joint"):
            robot.reset()
        assert robot.in_damping
        assert all(not c.kp_nm_per_rad.any() for c in peer.wait_for(robot))  # never ramped
        robot.close()
    finally:
        peer.close()


def test_startup_refuses_a_moving_robot():
    peer = FakeA1(dq=3.0)
    try:
        robot = A1Robot(_config(peer.address), clock=FakeClock(), sleep=FakeClock().sleep)
        with pytest.raises(A1SafetyError, match="moving"):
            robot.reset()
        robot.close()
    finally:
        peer.close()


def test_startup_without_an_answering_robot_fails_cleanly(peer):
    peer.silent = True
    robot = A1Robot(_config(peer.address, startup_timeout_s=0.05, reply_timeout_s=0.01))
    with pytest.raises(A1LinkError, match="no valid LowState"):
        robot.reset()
    assert robot.in_damping
    robot.close()


# -- limits --------------------------------------------------------------------------------------
def test_commands_are_clipped_to_torque_position_velocity_and_gain_limits(peer):
    robot = _started(peer, FakeClock())
    wild = JointCommand(
        tau_ff_nm=np.full(12, 100.0),
        q_des_rad=np.full(12, 5.0),
        dq_des_rad_s=np.full(12, -100.0),
        kp_nm_per_rad=np.full(12, -5.0),
        kd_nm_s_per_rad=np.full(12, 50.0),
    )
    robot.step(wild)
    sent = peer.wait_for(robot)[-1]
    assert_allclose(sent.tau_ff_nm, a1.TORQUE_LIMIT_NM, atol=1 / 256)
    assert_allclose(sent.q_des_rad, a1.JOINT_UPPER_RAD, atol=1e-6)
    assert_allclose(sent.dq_des_rad_s, -a1.JOINT_VELOCITY_LIMIT_RAD_S, atol=1e-4)
    assert not sent.kp_nm_per_rad.any()
    assert_allclose(sent.kd_nm_s_per_rad, robot.config.kd_max_nm_s_per_rad)
    assert robot.limit_events == 1 and not robot.in_damping
    robot.close()


# -- watchdog ------------------------------------------------------------------------------------
def test_no_valid_state_for_20_ms_trips_damping_and_damping_is_sent(peer):
    clock = FakeClock()
    robot = _started(peer, clock, reply_timeout_s=0.005)
    robot.step(HOLD)
    peer.silent = True  # the robot stops answering
    t_base = clock()
    tripped_at = None
    for k in range(1, 30):
        clock.advance(DT)
        robot.step(HOLD)
        if robot.in_damping:
            tripped_at = k
            break
    assert tripped_at is not None and "no valid state" in robot.fault
    # Step 1's command is the first unanswered one; 20 ms later is step 1 + 11 (21.5 ms).
    assert tripped_at == 12
    assert robot.trips[0][0] - t_base == pytest.approx(12 * DT)
    assert "21.5 ms" in robot.fault
    # From then on every packet is the damping command, whatever the controller asks.
    n = len(peer.wait_for(robot))
    robot.step(HOLD)
    clock.advance(2 * DT)
    robot.poll_guard()  # the guard keeps the damping alive too
    after = peer.wait_for(robot)[n - 1 :]
    assert len(after) >= 3 and all(_is_damping(c) for c in after)
    robot.close()


def test_a_burst_of_corrupt_packets_trips_damping(peer):
    robot = _started(peer, FakeClock(), reply_timeout_s=0.02)
    peer.corrupt = True
    for _ in range(robot.config.corrupt_burst - 1):
        robot.step(HOLD)
    assert not robot.in_damping  # below the burst length: counted, refused, no trip
    robot.step(HOLD)
    assert robot.in_damping and "burst of 5 corrupt packets (crc)" in robot.fault
    assert robot.stats.refused["crc"] >= robot.config.corrupt_burst  # + the damping's reply
    assert _is_damping(peer.wait_for(robot)[-1])
    robot.close()


def test_isolated_corrupt_packets_are_counted_but_do_not_trip(peer):
    robot = _started(peer, FakeClock(), reply_timeout_s=0.02)
    for _ in range(3):
        peer.corrupt = True
        robot.step(HOLD)
        robot.step(HOLD)
        peer.corrupt = False
        robot.step(HOLD)
    assert not robot.in_damping
    assert robot.stats.refused["crc"] == 6
    robot.close()


def test_a_nan_state_trips_damping_at_once(peer):
    robot = _started(peer, FakeClock())
    before = robot.step(HOLD)
    peer.nan_replies = 1
    after = robot.step(HOLD)
    assert robot.in_damping and "non-finite" in robot.fault
    assert robot.stats.refused["nonfinite"] == 1
    assert after.is_finite()  # the refused packet never became the state
    assert_allclose(after.q_rad, before.q_rad)
    robot.close()


def test_a_nan_command_is_never_sent_and_trips_damping(peer):
    robot = _started(peer, FakeClock())
    bad = JointCommand(tau_ff_nm=np.full(12, np.nan))
    robot.step(bad)
    assert robot.in_damping and "non-finite joint command" in robot.fault
    assert _is_damping(peer.wait_for(robot)[-1]) and peer.refused == 0
    robot.close()


def test_controller_timeout_trips_damping(peer):
    clock = FakeClock()
    robot = _started(peer, clock)
    robot.step(HOLD)
    clock.advance(0.04)
    robot.poll_guard()
    assert not robot.in_damping
    clock.advance(0.02)  # 60 ms since the last step > 50 ms
    robot.poll_guard()
    assert robot.in_damping and "controller timeout" in robot.fault
    assert _is_damping(peer.wait_for(robot)[-1])
    robot.close()


def test_controller_damping_command_latches_damping(peer):
    robot = _started(peer, FakeClock())
    robot.step(JointCommand.damping_command(reason="estimator diverged"))
    assert "estimator diverged" in robot.fault
    assert _is_damping(peer.wait_for(robot)[-1])
    robot.close()


def test_estop_latches_damping_until_the_next_start_up(peer):
    robot = _started(peer, FakeClock())
    robot.estop("operator e-stop")
    assert robot.fault == "operator e-stop" and _is_damping(peer.wait_for(robot)[-1])
    robot.step(HOLD)  # latched: the controller's command is ignored
    assert _is_damping(peer.wait_for(robot)[-1])
    robot.reset()  # only a new start-up clears it
    assert not robot.in_damping
    robot.close()


def test_measured_joint_beyond_its_limit_trips_damping(peer):
    robot = _started(peer, FakeClock())
    robot.step(HOLD)
    peer.dq = 40.0  # faster than any joint's velocity limit
    robot.step(HOLD)
    assert robot.in_damping and "velocity limit" in robot.fault
    robot.close()


def test_ctrl_c_puts_the_robot_in_damping(peer):
    # Python's own Ctrl-C handler first, whatever this process inherited (a job started in
    # the background of a shell starts with SIGINT ignored).
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        robot = _started(peer, FakeClock(), handle_sigint=True)
        robot.step(HOLD)
        with pytest.raises(KeyboardInterrupt):  # the previous handler still runs
            signal.raise_signal(signal.SIGINT)
        assert robot.fault == "Ctrl-C (SIGINT)"
        assert _is_damping(peer.wait_for(robot)[-1])
        robot.close()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, inherited)


def test_close_leaves_the_robot_in_damping(peer):
    robot = _started(peer, FakeClock())
    robot.step(HOLD)
    n = len(peer.wait_for(robot))
    robot.close()
    sent = peer.wait_for(robot)[n:]
    assert len(sent) == robot.config.close_damping_packets
    assert all(_is_damping(c) for c in sent)
    assert robot.mode == "closed"
    with pytest.raises(RuntimeError):
        robot.step(HOLD)


# -- the socket, stale states, figures, ports --------------------------------------------------
def test_junk_udp_from_another_port_is_dropped_by_the_kernel_and_does_not_force_damping(peer):
    """A flood from another port of the robot's host (more than one receive processes) must
    neither reach Python nor crowd out the robot's replies: the socket is connected."""
    clock = FakeClock()
    robot = _started(peer, clock, reply_timeout_s=0.05)
    local = robot._link._sock.getsockname()
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk.bind(("127.0.0.1", 0))
    received_before = robot.stats.received
    try:
        for _ in range(15):
            for _ in range(300):
                junk.sendto(b"\xfe" * 64, local)
            clock.advance(DT)
            robot.step(HOLD)
    finally:
        junk.close()
    assert not robot.in_damping, robot.fault
    assert robot.foreign_packets == 0  # never reached Python
    assert robot.stats.refused_total == 0
    assert robot.stats.received - received_before == 15  # the replies, nothing else
    robot.close()


def test_a_replayed_lowstate_tick_counts_as_silence_and_ends_in_damping(peer):
    clock = FakeClock()
    robot = _started(peer, clock, reply_timeout_s=0.005)
    robot.step(HOLD)
    peer.frozen_tick = True  # every answer now repeats the last tick
    t_base = clock()
    for _ in range(30):
        clock.advance(DT)
        robot.step(HOLD)
        if robot.in_damping:
            break
    assert robot.in_damping and "no valid state" in robot.fault
    assert robot.stats.refused["stale"] >= 10
    assert robot.trips[0][0] - t_base == pytest.approx(12 * DT)  # 23.4 ms: as silence
    robot.close()


def test_a_damping_fault_is_in_the_link_figures(peer):
    robot = _started(peer, FakeClock())
    robot.step(HOLD)
    assert robot.figures()["robot_fault"] == ""
    robot.estop("test e-stop")
    figures = robot.figures()
    assert figures["robot_fault"] == "test e-stop"
    assert figures["robot_trips"][0]["reason"] == "test e-stop"
    assert figures["robot_packets"]["accepted"] > 0
    robot.close()


@pytest.mark.parametrize("port", [70000, -1, 65536])
def test_out_of_range_a1_ports_are_refused(port):
    with pytest.raises(ValueError, match="port number"):
        A1LinkConfig(host="127.0.0.1", port=port).validate()
    with pytest.raises(ValueError, match="port number"):
        A1LinkConfig(host="127.0.0.1", port=8007, local_port=port).validate()
    with pytest.raises(ValueError):
        parse_a1_address(f"127.0.0.1:{port}")
    with pytest.raises(ValueError, match="1–65535"):
        A1LinkConfig(host="127.0.0.1", port=0).validate()


def test_the_handheld_remote_drives_the_robot_only_when_asked(peer):
    from ddouble.hardware.a1_remote import RemoteState, encode_remote
    from ddouble.robot.interface import OperatorInput

    peer.remote = encode_remote(RemoteState(frozenset(), lx=0.0, rx=0.5, ry=0.0, l2=0.0, ly=0.8))
    robot = _started(peer, FakeClock(), use_remote=True)
    assert isinstance(robot, OperatorInput)
    cmd = robot.operator_command()
    assert cmd.vx_m_s == pytest.approx(0.8) and cmd.yaw_rate_rad_s == pytest.approx(-0.5)
    robot.close()
    off = _started(peer, FakeClock())  # the default: the remote is ignored
    assert off.operator_command() is None
    off.close()
    peer.remote = b"\0\0\0\0" + np.array([9.0, 0, 0, 0, 0], "<f4").tobytes() + bytes(16)
    bad = _started(peer, FakeClock(), use_remote=True)
    assert bad.operator_command() is None and bad.stats.refused["remote_refused"] == 1
    bad.close()
