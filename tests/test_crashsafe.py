"""A run loses no data: its temporary folder goes, its children die with it, a killed
run keeps its rows up to the last second, Ctrl-C writes what was recorded."""

from __future__ import annotations

import glob
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pyarrow as pa
import pytest

from ddouble.io.table_log import (
    PARTIAL_LOG_NAME,
    PartialLogWriter,
    TableLog,
    read_log,
    remove_partial_log,
)
from ddouble.report.foxglove_io import log_path
from ddouble.runs.session import SessionConfig, run_session

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
TMP_PATTERN = os.path.join(tempfile.gettempdir(), "ddouble-run-*")
LINUX = sys.platform.startswith("linux")


def rows(n: int, start: int = 0) -> list[dict]:
    return [{"step": i, "time_s": i * 0.02, "gap_before": False} for i in range(start, n)]


def children_of(pid: int) -> set[int]:
    """The direct children of ``pid`` (every thread's, from /proc)."""
    out: set[int] = set()
    for f in glob.glob(f"/proc/{pid}/task/*/children"):
        try:
            out |= {int(p) for p in Path(f).read_text().split()}
        except OSError:
            pass
    return out


def alive(pid: int) -> bool:
    """Running (a zombie that no one reaps counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_for_rows(path: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        if path.exists():
            try:
                if read_log(path).num_rows > 0:
                    return
            except ValueError:
                pass
        time.sleep(0.1)
    raise AssertionError(f"no rows in {path} after {timeout} s")


def wait_gone(pids: set[int], timeout: float = 10.0) -> float:
    t0 = time.monotonic()
    while any(alive(p) for p in pids):
        assert time.monotonic() - t0 < timeout, f"children still alive: {pids}"
        time.sleep(0.02)
    return time.monotonic() - t0


# -- the partial log (no processes) -----------------------------------------------------------
def test_a_partial_log_holds_the_rows_it_was_given_once_closed(tmp_path: Path) -> None:
    path = tmp_path / PARTIAL_LOG_NAME
    writer = PartialLogWriter(path, every_s=0.0)
    log = TableLog()
    for row in rows(7):
        writer.append(row)
        log.append(row)
    writer.close()
    assert read_log(path).equals(log.to_arrow())


def test_a_truncated_partial_log_reads_up_to_its_last_complete_batch(tmp_path: Path) -> None:
    path = tmp_path / PARTIAL_LOG_NAME
    writer = PartialLogWriter(path, every_s=3600.0)
    for row in rows(5):
        writer.append(row)
    writer.flush()
    for row in rows(9, 5):
        writer.append(row)
    writer.flush()
    size = path.stat().st_size  # never closed: as SIGKILL leaves it (no end-of-stream)
    whole = read_log(path)
    assert whole.num_rows == 9
    path.write_bytes(path.read_bytes()[: size - 10])  # the second batch half written
    assert read_log(path).column("step").to_pylist() == list(range(5))


def test_a_partial_log_keeps_the_estimates_and_events_that_arrived_apart_from_its_rows(
    tmp_path: Path,
) -> None:
    path = tmp_path / PARTIAL_LOG_NAME
    writer = PartialLogWriter(path, every_s=3600.0)
    for row in rows(4):
        writer.append(row)
    writer.add_columns(1, {"c_hat_FR": 0.25, "estimate_latency_ms": 12.0})
    writer.add_columns(3, {"c_hat_FR": float("nan"), "estimate_latency_ms": 9.0})
    writer.add_event((2, 123.5, "double left"))
    writer.flush()  # never closed, as SIGKILL leaves it
    side = path.with_suffix(".jsonl")
    side.write_text(side.read_text() + '{"step": 2, "colu')  # a line cut short by the kill
    table = read_log(path)
    c_hat = table.column("c_hat_FR").to_pylist()
    assert c_hat[1] == 0.25 and all(math.isnan(v) for v in (c_hat[0], c_hat[2], c_hat[3]))
    assert table.column("estimate_latency_ms").to_pylist()[3] == 9.0
    assert json.loads(table.schema.metadata[b"events"]) == [[2, 123.5, "double left"]]
    # Once log.parquet is written, both files go.
    remove_partial_log(tmp_path)
    assert not path.exists() and not side.exists()


def test_a_partial_log_casts_later_batches_to_the_first_batchs_types(tmp_path: Path) -> None:
    path = tmp_path / PARTIAL_LOG_NAME
    writer = PartialLogWriter(path, every_s=0.0)
    writer.append({"step": 0, "x": 1.5})
    writer.append({"step": 1, "x": 2})  # an int where the first batch had a float
    writer.close()
    assert read_log(path).schema.field("x").type == pa.float64()


def test_export_falls_back_to_the_partial_log_of_a_killed_run(tmp_path: Path) -> None:
    (tmp_path / PARTIAL_LOG_NAME).write_bytes(b"")
    assert log_path(tmp_path) == tmp_path / PARTIAL_LOG_NAME
    (tmp_path / "log.parquet").write_bytes(b"")
    assert log_path(tmp_path) == tmp_path / "log.parquet"


# -- sessions ---------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_session_removes_its_temporary_folder_and_streams_every_row(tmp_path: Path) -> None:
    before = set(glob.glob(TMP_PATTERN))
    res = run_session(SessionConfig(scenario="flat", duration_s=1.5, partial_log_dir=str(tmp_path)))
    assert set(glob.glob(TMP_PATTERN)) - before == set()
    assert len(res.log) > 0 and not res.interrupted
    assert read_log(tmp_path / PARTIAL_LOG_NAME).equals(res.log.to_arrow())


@pytest.mark.slow
def test_a_session_that_fails_to_start_removes_its_temporary_folder() -> None:
    before = set(glob.glob(TMP_PATTERN))
    with pytest.raises(RuntimeError):
        run_session(SessionConfig(scenario="no-such-scenario", duration_s=1.0))
    assert set(glob.glob(TMP_PATTERN)) - before == set()


KILLED_SESSION = textwrap.dedent(
    """
    import sys
    from ddouble.runs.session import SessionConfig, run_session

    def progress(p):
        print(p["pairs"], flush=True)

    run_session(SessionConfig(scenario="flat", duration_s=60.0, partial_log_dir=sys.argv[1]),
                progress)
    """
)


@pytest.mark.slow
@pytest.mark.skipif(not LINUX, reason="parent-death signal and /proc: Linux only")
def test_a_killed_session_keeps_its_rows_but_the_last_second_and_leaves_no_children(
    tmp_path: Path,
) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_SESSION, str(tmp_path)],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        partial = tmp_path / PARTIAL_LOG_NAME
        wait_for_rows(partial, proc)
        time.sleep(2.5)
        kids = children_of(proc.pid)
        assert len(kids) == 3  # synchronizer, double, real side
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
        exit_s = wait_gone(kids, timeout=5.0)
        recorded = int(proc.stdout.read().split()[-1])  # the recorder's count ≤ 0.1 s ago
    finally:
        if proc.poll() is None:
            proc.kill()
    kept = read_log(partial).num_rows
    print(f"SIGKILL: kept {kept} of {recorded} rows; children gone after {exit_s:.3f} s")
    assert exit_s < 2.0
    assert 0 < kept <= recorded + 10  # the count is a progress tick old
    assert recorded - kept <= 60  # one second at 50 rows/s, and a tick


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl_c", "sigterm"])
def test_ctrl_c_or_sigterm_writes_the_run_marked_interrupted_and_exits_130(
    tmp_path: Path, sig: int
) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, *("-m ddouble.cli run --duration 60 --json --out".split()), str(out)],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for_rows(out / PARTIAL_LOG_NAME, proc)
        time.sleep(1.0)
        kids = children_of(proc.pid)
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert 0 < summary["interrupted_at_s"] < 60
    assert read_log(out / "log.parquet").num_rows > 0
    assert not (out / PARTIAL_LOG_NAME).exists()
    assert not any(alive(p) for p in kids)
