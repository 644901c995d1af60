"""Kill a piece of a real ``ddouble run`` (processes over sockets) and check that the robot
fails safe: it stops, the run says why and exits non-zero, and no child outlives it.

These are the ``ddouble bench faults`` runs (:mod:`ddouble.bench.faults_bench`) as tests:
behaviour only — the bound in milliseconds is the benchmark's to report, not a test's to
assert on a shared machine.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from ddouble.bench.faults_bench import run_fault
from ddouble.io.table_log import read_log

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc: Linux only"),
]


@pytest.mark.parametrize(
    ("piece", "with_model", "reason"),
    [
        ("estimator", True, "estimate"),
        ("server", False, "synchronizer"),
        ("double", False, "double"),
    ],
    ids=["killing_the_estimator", "killing_the_synchronizer", "killing_the_double"],
)
def test_killing_a_piece_of_a_run_stops_the_robot_and_ends_the_run_non_zero(
    tmp_path: Path, piece: str, with_model: bool, reason: str
) -> None:
    # Without an estimator where the fault is not the estimator's: on a loaded machine a
    # late estimate could stop the robot before the fault, for another reason.
    figures = run_fault(piece, tmp_path, duration_s=5.0, with_model=with_model)
    if figures["stopped_before_fault"]:  # a loaded machine: estimates late before the kill
        pytest.skip(f"the robot stopped before the fault ({figures['safe_stop_reason']})")
    assert figures["safe_stop_at_s"] is not None, figures  # the real side stopped
    assert reason in figures["safe_stop_reason"], figures
    assert figures["exit_code"] not in (0, None), figures
    assert figures["fell"] is False, figures
    assert figures["children_outlived"] is False, figures
    log = read_log(tmp_path / piece / "log.parquet")
    if with_model:  # the log holds the estimates the real side acted on
        assert "c_hat_FR" in log.column_names
