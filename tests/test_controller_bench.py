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
