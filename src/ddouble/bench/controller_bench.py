"""``ddouble bench controller``: controller step time, physics step time, real-time factor.

One run of the A1 trotting in PyBullet (one process, one core).  Reference figures: the
paper's real-robot loop took 2.5 ms and the double's 2.0 ms (2.3 ms with the synchronizer);
the public Python MPC anchors take ~10 ms per MPC solve.

The robot's own computer is slower than a workstation and shares its core with other
work.  ``competing_load`` stands in for it: the run is pinned to one CPU with that many
busy processes pinned beside it (the scheduler gives the controller 1/(n+1) of the core,
in slices of milliseconds), after an unloaded run on the same CPU; the figures of both and
their ratios are reported.  A shared core is not a slower core: the median step barely
moves, while steps that straddle a slice given to the load wait for it (the p99 and the
share of steps over the control period).

The benchmark loop never sleeps by default (it measures cost).  ``paced`` runs it as the
robot's loop does instead: each tick waits for its time (every 2 ms), so the scheduler
sees a process that sleeps and wakes; the figures are then how late each tick woke and
how long after its due time the joint command was ready (``command_latency_*``), and the
share of ticks whose command came after the next tick was due.  ``realtime_priority``
runs the measured loop in the ``SCHED_FIFO`` class at that priority (Linux; root or
``CAP_SYS_NICE``), the busy processes staying in the normal class: what a real-time
control loop on a shared core would get.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ddouble.control.controller import Controller, ControllerConfig
from ddouble.io import realtime
from ddouble.io.config import check, positive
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
#: The first second (standing up, accelerating) is left out of the statistics, s.
_SKIP_S = 1.0


@dataclass(frozen=True, kw_only=True)
class ControllerBenchConfig:
    """Benchmark settings.

    Attributes:
        duration_s: simulated time (the first second, standing and accelerating, is
            excluded from the statistics).
        vx_m_s: trotting speed.
        physics_rate_hz, control_rate_hz: rates.
        cpu: pin the run to this CPU (None: wherever the OS puts it; with a competing load,
            the last CPU this process may use).
        competing_load: busy processes pinned to the run's CPU beside it (0: none).
        paced: wait for each tick's time (every 1 / control_rate_hz s) instead of running
            the ticks back to back.
        realtime_priority: run the measured loop as ``SCHED_FIFO`` at this priority
            (1-99; None: the normal class).  Paced runs only: a real-time loop that never
            sleeps would take its CPU from everything else.
    """

    duration_s: float = 8.0
    vx_m_s: float = 1.0
    physics_rate_hz: float = 1000.0
    control_rate_hz: float = 500.0
    cpu: int | None = None
    competing_load: int = 0
    paced: bool = False
    realtime_priority: int | None = None

    def __post_init__(self) -> None:
        positive(self, "duration_s")
        ok = self.duration_s > _SKIP_S
        why = "longer than the 1 s the statistics leave out"
        check(ok, self, "duration_s", why, self.duration_s)
        positive(self, "physics_rate_hz")
        positive(self, "control_rate_hz")
        ok = type(self.competing_load) is int and 0 <= self.competing_load <= 8
        check(ok, self, "competing_load", "an integer from 0 to 8", self.competing_load)
        prio = self.realtime_priority
        if prio is not None:
            ok = realtime.valid_priority(prio)
            check(ok, self, "realtime_priority", "an integer from 1 to 99", prio)
            check(self.paced, self, "realtime_priority", "set on a paced run only", prio)
            ok = realtime.supported()
            check(ok, self, "realtime_priority", "unset on a platform without it", prio)
        if self.cpu is None and self.competing_load == 0:
            return
        pinnable = hasattr(os, "sched_getaffinity")
        check(pinnable, self, "cpu", "unset on a platform without CPU affinity", self.cpu)
        allowed = sorted(os.sched_getaffinity(0))
        ok = self.cpu is None or (type(self.cpu) is int and self.cpu in allowed)
        check(ok, self, "cpu", f"one of the CPUs this process may use {allowed}", self.cpu)


def _stats(x: np.ndarray) -> dict[str, float]:
    ms = np.asarray(x) * 1e3
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99))}


def run_controller_bench(cfg: ControllerBenchConfig) -> dict[str, Any]:
    """Measure and return the figures (times in ms, ratios against targets/references).

    With a competing load: the loaded run's figures, the unloaded run's as ``unloaded_*``
    and ``ratio_*_vs_unloaded`` (loaded / unloaded).

    Raises:
        ddouble.io.realtime.RealtimeUnavailable: the OS refused the real-time class
            (checked before any run).
    """
    realtime.check(cfg.realtime_priority)  # refused here, before the engine loads
    if cfg.competing_load == 0:
        if cfg.cpu is None:
            return _measure(cfg)
        with _pinned(cfg.cpu):
            return {**_measure(cfg), "cpu": cfg.cpu, "competing_load": 0}
    cpu = cfg.cpu if cfg.cpu is not None else max(os.sched_getaffinity(0))
    with _pinned(cpu):
        alone = _measure(cfg)
        with _busy(cpu, cfg.competing_load):
            loaded = _measure(cfg)
    out: dict[str, Any] = {**loaded, "cpu": cpu, "competing_load": cfg.competing_load}
    ratio_keys = _RATIO_KEYS + (_PACED_RATIO_KEYS if cfg.paced else ())
    for key in (
        *ratio_keys,
        "steps_over_period_pct",
        "physics_step_median_ms",
        "fell",
        "steps_measured",
        *(("ticks_missed_pct",) if cfg.paced else ()),
    ):
        out[f"unloaded_{key}"] = alone[key]
    for key in ratio_keys:
        out[f"ratio_{key}_vs_unloaded"] = loaded[key] / alone[key]
    return out


#: Figures given as loaded / unloaded ratios (all positive in a finished run).
_RATIO_KEYS = ("controller_step_median_ms", "controller_step_p99_ms", "real_time_factor")
#: The same for a paced run.
_PACED_RATIO_KEYS = ("command_latency_median_ms", "command_latency_p99_ms")


class BenchFailed(RuntimeError):
    """The run produced no figures (one line for the user)."""


class _pinned:
    """Context: this process runs on ``cpu`` only (its affinity restored on exit)."""

    def __init__(self, cpu: int) -> None:
        self.cpu = cpu

    def __enter__(self) -> None:
        self._before = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {self.cpu})

    def __exit__(self, *exc: object) -> None:
        os.sched_setaffinity(0, self._before)


class _busy:
    """Context: ``n`` processes spinning on ``cpu`` (killed on exit, whatever happens)."""

    def __init__(self, cpu: int, n: int) -> None:
        self.cpu, self.n = cpu, n
        self._procs: list[subprocess.Popen] = []

    def __enter__(self) -> None:
        # Each spins only while its parent lives (a killed benchmark leaves none behind).
        code = (
            f"import os\nos.sched_setaffinity(0, {{{self.cpu}}})\nparent = os.getppid()\n"
            "while os.getppid() == parent:\n    pass\n"
        )
        try:
            for _ in range(self.n):
                self._procs.append(subprocess.Popen([sys.executable, "-c", code]))
            time.sleep(0.2)  # let them start spinning before the run
        except BaseException:
            self.__exit__()
            raise

    def __exit__(self, *exc: object) -> None:
        for proc in self._procs:
            proc.kill()
        for proc in self._procs:
            proc.wait()
        self._procs = []


def _measure(cfg: ControllerBenchConfig) -> dict[str, Any]:
    sim = PyBulletA1(
        SimConfig(physics_rate_hz=cfg.physics_rate_hz, control_rate_hz=cfg.control_rate_hz)
    )
    ctl = Controller(ControllerConfig(control_rate_hz=cfg.control_rate_hz), timer=time.perf_counter)
    n = int(cfg.duration_s * cfg.control_rate_hz)
    skip = int(_SKIP_S * cfg.control_rate_hz)
    ctrl_t, phys_t = np.zeros(n), np.zeros(n)
    parts: dict[str, list[float]] = {"estimator": [], "mpc": [], "swing": [], "wbc": []}
    mpc_solve_t: list[float] = []
    fell = False
    period = 1.0 / cfg.control_rate_hz
    # Paced: when each tick woke and when its command was ready, after its due time.
    wake_late, cmd_latency = np.zeros(n), np.zeros(n)
    try:
        state = sim.reset()
        with realtime.RealtimePriority(cfg.realtime_priority):
            t_start = time.perf_counter()
            for k in range(n):
                t = k / cfg.control_rate_hz
                if cfg.paced:
                    due = t_start + k * period
                    wait = due - time.perf_counter()
                    if wait > 0.0:
                        time.sleep(wait)
                command = Command() if t < 0.3 else Command(vx_m_s=cfg.vx_m_s)
                a = time.perf_counter()
                joint_cmd = ctl.step(state, command, t)
                b = time.perf_counter()
                state = sim.step(joint_cmd)
                c = time.perf_counter()
                ctrl_t[k], phys_t[k] = b - a, c - b
                if cfg.paced:
                    wake_late[k], cmd_latency[k] = a - due, b - due
                tel = ctl.telemetry
                if k >= skip:
                    for name in parts:
                        parts[name].append(tel.timings_s[name])
                    if tel.mpc_solved:
                        mpc_solve_t.append(tel.timings_s["mpc"])
                if sim.true_base_state().position_world_m[2] < 0.15:
                    fell = True
                    break
            loop_wall_s = time.perf_counter() - t_start
    finally:
        sim.close()
    if k < skip:
        raise BenchFailed(
            f"the robot fell {k / cfg.control_rate_hz:.2f} s into the run, before the "
            f"statistics start at {_SKIP_S:.0f} s: the controller is not walking"
        )
    ctrl, phys = ctrl_t[skip : k + 1], phys_t[skip : k + 1]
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
        "steps_over_period_pct": float(100.0 * np.mean(ctrl > period)),
        "steps_measured": int(loop.size),
        "fell": fell,
        "control_rate_hz": cfg.control_rate_hz,
        "physics_rate_hz": cfg.physics_rate_hz,
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
    }
    result.update(paced=cfg.paced, realtime_priority=cfg.realtime_priority)
    if cfg.paced:
        late, latency = wake_late[skip : k + 1], cmd_latency[skip : k + 1]
        behind = late > period
        result.update(
            # The whole loop, first tick due to last done: a paced run cannot be shorter
            # than its ticks.
            loop_wall_s=loop_wall_s,
            # Stalls: runs of ticks that woke more than a period after their time (the
            # loop behind its schedule, catching up tick by tick).
            stalls=int(behind[0]) + int(np.count_nonzero(behind[1:] & ~behind[:-1])),
            tick_wake_late_median_ms=_stats(late)["median_ms"],
            tick_wake_late_p99_ms=_stats(late)["p99_ms"],
            tick_wake_late_max_ms=float(late.max() * 1e3),
            command_latency_median_ms=_stats(latency)["median_ms"],
            command_latency_p99_ms=_stats(latency)["p99_ms"],
            # A command ready after the next tick was due missed its tick.
            ticks_missed_pct=float(100.0 * np.mean(latency > period)),
        )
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
