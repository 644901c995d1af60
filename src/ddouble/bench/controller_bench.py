"""``ddouble bench controller``: controller step time, physics step time, real-time factor.

One run of the A1 trotting in PyBullet (one process, one core).  Reference figures: the
paper's real-robot loop took 2.5 ms and the double's 2.0 ms (2.3 ms with the synchronizer);
the public Python MPC anchors take ~10 ms per MPC solve.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ddouble.control.controller import Controller, ControllerConfig
from ddouble.io.config import positive
from ddouble.robot.types import Command
from ddouble.sim.pybullet_world import PyBulletA1, SimConfig

REFERENCE = {
    "paper_real_loop_ms": 2.5,
    "paper_double_loop_ms": 2.0,
    "paper_double_with_sync_loop_ms": 2.3,
    "anchor_python_mpc_solve_ms": 10.0,
}
#: The project's targets for one run on one core: controller step median and p99, and
#: simulation + controller at least 5× faster than real time.
TARGETS = {"step_median_ms": 0.25, "step_p99_ms": 0.6, "real_time_factor": 5.0}


@dataclass(frozen=True, kw_only=True)
class ControllerBenchConfig:
    """Benchmark settings.

    Attributes:
        duration_s: simulated time (the first second, standing and accelerating, is
            excluded from the statistics).
        vx_m_s: trotting speed.
        physics_rate_hz, control_rate_hz: rates.
    """

    duration_s: float = 8.0
    vx_m_s: float = 1.0
    physics_rate_hz: float = 1000.0
    control_rate_hz: float = 500.0

    def __post_init__(self) -> None:
        positive(self, "duration_s")
        positive(self, "physics_rate_hz")
        positive(self, "control_rate_hz")


def _stats(x: np.ndarray) -> dict[str, float]:
    ms = np.asarray(x) * 1e3
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99))}


def run_controller_bench(cfg: ControllerBenchConfig) -> dict[str, Any]:
    """Measure and return the figures (times in ms, ratios against targets/references)."""
    sim = PyBulletA1(
        SimConfig(physics_rate_hz=cfg.physics_rate_hz, control_rate_hz=cfg.control_rate_hz)
    )
    ctl = Controller(ControllerConfig(control_rate_hz=cfg.control_rate_hz), timer=time.perf_counter)
    n = int(cfg.duration_s * cfg.control_rate_hz)
    skip = int(1.0 * cfg.control_rate_hz)
    ctrl_t, phys_t = np.zeros(n), np.zeros(n)
    parts: dict[str, list[float]] = {"estimator": [], "mpc": [], "swing": [], "wbc": []}
    mpc_solve_t: list[float] = []
    fell = False
    try:
        state = sim.reset()
        for k in range(n):
            t = k / cfg.control_rate_hz
            command = Command() if t < 0.3 else Command(vx_m_s=cfg.vx_m_s)
            a = time.perf_counter()
            joint_cmd = ctl.step(state, command, t)
            b = time.perf_counter()
            state = sim.step(joint_cmd)
            c = time.perf_counter()
            ctrl_t[k], phys_t[k] = b - a, c - b
            tel = ctl.telemetry
            if k >= skip:
                for name in parts:
                    parts[name].append(tel.timings_s[name])
                if tel.mpc_solved:
                    mpc_solve_t.append(tel.timings_s["mpc"])
            if sim.true_base_state().position_world_m[2] < 0.15:
                fell = True
                break
    finally:
        sim.close()
    ctrl, phys = ctrl_t[skip : k + 1], phys_t[skip : k + 1]
    period = 1.0 / cfg.control_rate_hz
    loop = ctrl + phys
    rtf = period * loop.size / float(loop.sum())
    step = _stats(ctrl)
    result: dict[str, Any] = {
        "controller_step_median_ms": step["median_ms"],
        "controller_step_p99_ms": step["p99_ms"],
        **{f"{name}_median_ms": _stats(v)["median_ms"] for name, v in parts.items()},
        **{f"{name}_p99_ms": _stats(v)["p99_ms"] for name, v in parts.items()},
        "mpc_tick_median_ms": _stats(mpc_solve_t)["median_ms"] if mpc_solve_t else None,
        "physics_step_median_ms": _stats(phys)["median_ms"],
        "loop_median_ms": _stats(loop)["median_ms"],
        "real_time_factor": rtf,
        "steps_measured": int(loop.size),
        "fell": fell,
        "control_rate_hz": cfg.control_rate_hz,
        "physics_rate_hz": cfg.physics_rate_hz,
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
    }
    result["target_step_median_ms"] = TARGETS["step_median_ms"]
    result["target_step_p99_ms"] = TARGETS["step_p99_ms"]
    result["target_real_time_factor"] = TARGETS["real_time_factor"]
    result["meets_step_median"] = step["median_ms"] <= TARGETS["step_median_ms"]
    result["meets_step_p99"] = step["p99_ms"] <= TARGETS["step_p99_ms"]
    result["meets_real_time_factor"] = rtf >= TARGETS["real_time_factor"]
    result["ratio_loop_vs_paper_double"] = (
        REFERENCE["paper_double_loop_ms"] / result["loop_median_ms"]
    )
    if result["mpc_tick_median_ms"]:
        result["ratio_mpc_vs_anchor"] = (
            REFERENCE["anchor_python_mpc_solve_ms"] / result["mpc_tick_median_ms"]
        )
    result.update({f"reference_{k}": v for k, v in REFERENCE.items()})
    return result
