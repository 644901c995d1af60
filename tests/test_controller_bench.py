"""`ddouble bench controller`'s summary: its figures and the targets it is judged against."""

from __future__ import annotations

import math

from ddouble.bench.controller_bench import (
    TARGETS,
    ControllerBenchConfig,
    run_controller_bench,
)


def test_summary_reports_figures_against_targets() -> None:
    # A short run (the first second is excluded from the statistics).
    s = run_controller_bench(ControllerBenchConfig(duration_s=1.5))
    assert not s["fell"]
    assert s["steps_measured"] == 250
    for stage in ("estimator", "mpc", "swing", "wbc"):
        assert 0.0 < s[f"{stage}_median_ms"] <= s[f"{stage}_p99_ms"]
    assert 0.0 < s["controller_step_median_ms"] <= s["controller_step_p99_ms"]
    assert s["mpc_tick_median_ms"] > 0.0
    assert math.isfinite(s["real_time_factor"]) and s["real_time_factor"] > 0.0
    assert s["target_step_median_ms"] == TARGETS["step_median_ms"]
    assert s["target_step_p99_ms"] == TARGETS["step_p99_ms"]
    assert s["target_real_time_factor"] == TARGETS["real_time_factor"]
    assert s["meets_step_median"] == (s["controller_step_median_ms"] <= 0.25)
    assert s["meets_step_p99"] == (s["controller_step_p99_ms"] <= 0.6)
    assert s["meets_real_time_factor"] == (s["real_time_factor"] >= 5.0)


def test_a_competing_load_reports_the_loaded_and_unloaded_runs_and_cleans_up() -> None:
    import os

    before = os.sched_getaffinity(0)
    cpu = max(before)
    s = run_controller_bench(ControllerBenchConfig(duration_s=1.2, competing_load=1))
    assert (s["cpu"], s["competing_load"]) == (cpu, 1)
    assert not s["fell"] and s["steps_measured"] == 100
    for key in ("controller_step_median_ms", "controller_step_p99_ms", "real_time_factor"):
        assert s[f"unloaded_{key}"] > 0.0
        assert s[f"ratio_{key}_vs_unloaded"] == s[key] / s[f"unloaded_{key}"]
    assert 0.0 <= s["steps_over_period_pct"] <= 100.0
    assert s["unloaded_fell"] is False and s["unloaded_steps_measured"] == 100
    # The run's own affinity is given back.
    assert os.sched_getaffinity(0) == before


def test_the_busy_processes_end_with_the_run_even_when_it_is_interrupted(monkeypatch) -> None:
    import os
    import subprocess

    import pytest

    import ddouble.bench.controller_bench as cb

    started: list[subprocess.Popen] = []

    class Recording(subprocess.Popen):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            started.append(self)

    calls = []

    def measure(cfg):
        calls.append(cfg)
        if len(calls) == 2:  # the loaded run
            assert all(p.poll() is None for p in started)  # spinning while it runs
            raise KeyboardInterrupt
        return {}

    monkeypatch.setattr(cb.subprocess, "Popen", Recording)
    monkeypatch.setattr(cb, "_measure", measure)
    before = os.sched_getaffinity(0)
    with pytest.raises(KeyboardInterrupt):
        cb.run_controller_bench(cb.ControllerBenchConfig(competing_load=2))
    assert len(started) == 2 and all(p.poll() is not None for p in started)
    assert os.sched_getaffinity(0) == before


def test_a_cpu_the_process_may_not_use_is_named() -> None:
    import os

    import pytest

    from ddouble.io.config import ConfigError

    bad = max(os.sched_getaffinity(0)) + 64
    with pytest.raises(ConfigError, match=r"ControllerBenchConfig\.cpu must be one of the CPUs"):
        ControllerBenchConfig(cpu=bad)
    with pytest.raises(ConfigError, match="competing_load"):
        ControllerBenchConfig(competing_load=-1)


def test_a_paced_run_waits_for_every_tick_and_reports_when_commands_were_ready() -> None:
    s = run_controller_bench(ControllerBenchConfig(duration_s=1.2, paced=True))
    # 600 ticks of 2 ms: the loop cannot be over before its last tick was due (back to
    # back, this controller and engine take under half of that).
    assert s["loop_wall_s"] >= 599 * 0.002
    assert s["paced"] is True and s["realtime_priority"] is None
    assert s["stalls"] >= 0
    assert not s["fell"] and s["steps_measured"] == 100
    assert 0.0 <= s["tick_wake_late_median_ms"] <= s["tick_wake_late_p99_ms"]
    assert s["tick_wake_late_p99_ms"] <= s["tick_wake_late_max_ms"]
    # A command is ready a controller step after its tick woke, at the earliest.
    assert s["command_latency_median_ms"] >= s["controller_step_median_ms"]
    assert s["command_latency_p99_ms"] >= s["command_latency_median_ms"]
    assert 0.0 <= s["ticks_missed_pct"] <= 100.0
    # Unpaced runs say so and carry none of these figures.
    unpaced = run_controller_bench(ControllerBenchConfig(duration_s=1.1))
    assert unpaced["paced"] is False and unpaced["realtime_priority"] is None
    assert "command_latency_median_ms" not in unpaced and "loop_wall_s" not in unpaced


def test_a_paced_run_on_a_shared_cpu_reports_its_ticks_against_the_unloaded_run(
    monkeypatch,
) -> None:
    import ddouble.bench.controller_bench as cb

    figures = iter(
        [
            {"command_latency_median_ms": 0.5, "command_latency_p99_ms": 1.0, "x": 1},
            {"command_latency_median_ms": 0.6, "command_latency_p99_ms": 4.0, "x": 2},
        ]
    )
    common = {
        "controller_step_median_ms": 0.4,
        "controller_step_p99_ms": 1.0,
        "real_time_factor": 2.0,
        "steps_over_period_pct": 0.0,
        "physics_step_median_ms": 0.2,
        "fell": False,
        "steps_measured": 10,
    }

    missed = iter([2.0, 3.0])

    def measure(cfg):
        return {**common, "ticks_missed_pct": next(missed), **next(figures)}

    monkeypatch.setattr(cb, "_measure", measure)
    s = cb.run_controller_bench(cb.ControllerBenchConfig(paced=True, competing_load=1))
    assert s["x"] == 2  # the loaded run's own figures
    assert s["unloaded_ticks_missed_pct"] == 2.0 and s["ticks_missed_pct"] == 3.0
    assert s["unloaded_command_latency_p99_ms"] == 1.0
    assert s["ratio_command_latency_p99_ms_vs_unloaded"] == 4.0
    assert s["ratio_command_latency_median_ms_vs_unloaded"] == 0.6 / 0.5


def test_a_real_time_priority_is_for_paced_runs_and_is_refused_before_any_run(monkeypatch) -> None:

    import pytest

    import ddouble.bench.controller_bench as cb
    from ddouble.io.config import ConfigError
    from ddouble.io.realtime import RealtimeUnavailable

    with pytest.raises(ConfigError, match="realtime_priority must be set on a paced run only"):
        ControllerBenchConfig(realtime_priority=10)
    with pytest.raises(ConfigError, match="realtime_priority must be an integer from 1 to 99"):
        ControllerBenchConfig(paced=True, realtime_priority=0)

    def refuse(*args) -> None:
        raise PermissionError(1, "Operation not permitted")

    measured = []
    monkeypatch.setattr(cb.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(cb, "_measure", lambda cfg: measured.append(cfg) or {})
    with pytest.raises(RealtimeUnavailable, match="needs root, CAP_SYS_NICE or an RLIMIT"):
        run_controller_bench(ControllerBenchConfig(duration_s=1.1, paced=True, realtime_priority=5))
    assert measured == []  # refused before any run


def test_the_cli_turns_a_refused_real_time_priority_into_one_line(monkeypatch, capsys) -> None:
    import ddouble.bench.controller_bench as cb
    from ddouble.cli import main

    def refuse(*args) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(cb.os, "sched_setscheduler", refuse)
    assert main(["bench", "controller", "--paced", "--rt-priority", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "refused SCHED_FIFO at priority 5" in err and len(err.splitlines()) == 1


def test_a_real_time_run_gives_its_scheduling_class_back() -> None:
    import os

    import pytest

    from ddouble.io.realtime import RealtimeUnavailable

    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    try:
        s = run_controller_bench(
            ControllerBenchConfig(duration_s=1.1, paced=True, realtime_priority=5)
        )
    except RealtimeUnavailable as exc:  # a machine that refuses the class
        pytest.skip(str(exc))
    assert s["realtime_priority"] == 5 and not s["fell"]
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
