"""``ddouble bench a1-link``: the A1 low-level link's round trip on loopback.

Timed per control step, from building the LowCmd to having the RobotState:
encode (JointCommand → LowCmd → 610 bytes + CRC) → ``sendto`` → the peer answers →
``recvfrom`` → decode (771 bytes, CRC, NaN check → LowState → RobotState).

1. ``roundtrip_*``: against an *echo peer* (its own process) that validates each LowCmd
   and answers with a prebuilt LowState — the link's own cost, as with a real robot whose
   board answers at once.
2. ``emulator_roundtrip_*``: against ``ddouble a1-emulator`` (its own process), which also
   steps PyBullet by one control period (2 physics steps) per command.
3. ``link_step_*``: ``A1Robot.step`` against the emulator (adds the limits, watchdog checks
   and the drain of late packets) after the start-up sequence.
4. ``encode_us`` / ``decode_us``: the codec alone, in process.

The budget is the control period (2 ms at 500 Hz), shared with the controller.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ddouble.hardware import a1_packets as W
from ddouble.robot import a1_constants as a1
from ddouble.robot.types import JointCommand, RobotState

CONTROL_PERIOD_MS = 2.0


def _stand_command() -> JointCommand:
    return JointCommand(
        q_des_rad=a1.STAND_JOINT_ANGLES_RAD.copy(),
        kp_nm_per_rad=np.full(a1.N_JOINTS, 60.0),
        kd_nm_s_per_rad=np.full(a1.N_JOINTS, 3.0),
    )


def run_echo_peer(port_file: str) -> None:
    """Answer every valid LowCmd with one prebuilt LowState (runs until killed)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    reply = W.encode_low_state(
        W.robot_state_to_low_state(
            RobotState(q_rad=a1.STAND_JOINT_ANGLES_RAD.copy()), W.FootForceCalibration(), 0
        )
    )
    Path(port_file).write_text(str(sock.getsockname()[1]))
    while True:
        data, addr = sock.recvfrom(4096)
        with contextlib.suppress(W.PacketError):
            W.decode_low_cmd(data)
            sock.sendto(reply, addr)


def _spawn(args: list[str], port_file: Path) -> tuple[subprocess.Popen, int]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, *args], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 60
    while not (port_file.exists() and port_file.read_text().strip()):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"peer did not start: {proc.stderr.read().decode()[-2000:]}")
        time.sleep(0.02)
    return proc, int(port_file.read_text())


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()


def _raw_round_trips(port: int, steps: int, warmup: int) -> np.ndarray:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    peer = ("127.0.0.1", port)
    cmd = _stand_command()
    calib = W.FootForceCalibration()
    out = np.zeros(warmup + steps)
    try:
        for n in range(warmup + steps):
            t0 = time.perf_counter()
            sock.sendto(W.encode_low_cmd(W.joint_command_to_low_cmd(cmd)), peer)
            data, _ = sock.recvfrom(4096)
            low = W.decode_low_state(data)
            W.low_state_to_robot_state(low, calib, time_s=0.0, step=n)
            out[n] = time.perf_counter() - t0
    finally:
        sock.close()
    return out[warmup:]


def _link_steps(port: int, steps: int, warmup: int) -> tuple[np.ndarray, dict[str, Any]]:
    from ddouble.hardware.a1_link import A1LinkConfig, A1Robot

    robot = A1Robot(
        A1LinkConfig(
            host="127.0.0.1",
            port=port,
            ramp_duration_s=0.2,
            reply_timeout_s=0.05,
            guard_thread=False,
            handle_sigint=False,
        )
    )
    out = np.zeros(warmup + steps)
    try:
        robot.reset()
        cmd = _stand_command()
        for n in range(warmup + steps):
            t0 = time.perf_counter()
            robot.step(cmd)
            out[n] = time.perf_counter() - t0
        figures = {"link_fault": robot.fault, "link_refused": robot.stats.refused_total}
    finally:
        robot.close()
    return out[warmup:], figures


def _codec_us(repeats: int) -> dict[str, float]:
    cmd = _stand_command()
    calib = W.FootForceCalibration()
    packet = W.encode_low_state(
        W.robot_state_to_low_state(RobotState(q_rad=cmd.q_des_rad), calib, 0)
    )
    t0 = time.perf_counter()
    for _ in range(repeats):
        W.encode_low_cmd(W.joint_command_to_low_cmd(cmd))
    t1 = time.perf_counter()
    for n in range(repeats):
        W.low_state_to_robot_state(W.decode_low_state(packet), calib, time_s=0.0, step=n)
    t2 = time.perf_counter()
    return {"encode_us": (t1 - t0) / repeats * 1e6, "decode_us": (t2 - t1) / repeats * 1e6}


def _percentiles_ms(t_s: np.ndarray, prefix: str) -> dict[str, float]:
    ms = np.asarray(t_s) * 1e3
    return {
        f"{prefix}_median_ms": float(np.median(ms)),
        f"{prefix}_p99_ms": float(np.percentile(ms, 99)),
        f"{prefix}_max_ms": float(ms.max()),
    }


def run_a1_link_bench(steps: int = 3000, warmup: int = 200) -> dict[str, Any]:
    """Measure the round trips (see the module docstring); unit-suffixed figures."""
    out: dict[str, Any] = {"steps": steps}
    out.update(_codec_us(2000))
    with tempfile.TemporaryDirectory(prefix="ddouble-a1bench-") as tmp:
        echo_file = Path(tmp) / "echo_port"
        proc, port = _spawn(
            ["-m", "ddouble.bench.a1_link_bench", "--echo-peer", str(echo_file)], echo_file
        )
        try:
            out.update(_percentiles_ms(_raw_round_trips(port, steps, warmup), "roundtrip"))
        finally:
            _stop(proc)
        emu_file = Path(tmp) / "emu_port"
        emu_args = ["-m", "ddouble.cli", "a1-emulator", "--port", "0", "--port-file"]
        proc, port = _spawn([*emu_args, str(emu_file)], emu_file)  # lying, as the robot
        try:
            raw = _raw_round_trips(port, steps, warmup)
            out.update(_percentiles_ms(raw, "emulator_roundtrip"))
            time.sleep(1.2)  # the emulator admits a new client after 1 s of silence
            link, figures = _link_steps(port, steps, warmup)
            out.update(_percentiles_ms(link, "link_step"))
            out.update(figures)
        finally:
            _stop(proc)
    out["control_period_ms"] = CONTROL_PERIOD_MS
    out["roundtrip_fraction_of_period"] = out["roundtrip_median_ms"] / CONTROL_PERIOD_MS
    out["roundtrip_p99_fits_period"] = out["roundtrip_p99_ms"] < CONTROL_PERIOD_MS
    out["cpu_count"] = os.cpu_count()
    return out


if __name__ == "__main__":  # the echo peer's process
    if len(sys.argv) == 3 and sys.argv[1] == "--echo-peer":
        run_echo_peer(sys.argv[2])
    else:
        print("usage: python -m ddouble.bench.a1_link_bench --echo-peer PORT_FILE")
        sys.exit(2)
