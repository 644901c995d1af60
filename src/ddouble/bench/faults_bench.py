"""``ddouble bench faults``: kill each piece of a run in turn and measure what the robot does.

Each fault is one real ``ddouble run --model default`` (processes over sockets, the demo-like
``semi_fr`` scenario) with a piece killed (SIGKILL) once the recorder has written rows:

* ``estimator``, ``double``, ``server`` (the synchronizer): the real side's watchdog should
  stop and stand within its 100 ms bound; the run exits non-zero;
* ``run`` (``ddouble run`` itself): the children should be gone within a second, and the
  partial log should keep all but the last second.

For each: when the piece was killed (simulated time of the newest recorded row), when the
safe stop began (``perception_lost_s``), the difference (detection, ms of simulated time),
the stop's reason, the exit code, the rows kept, and whether any child outlived the run.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

FAULTS = ("estimator", "double", "server", "run")


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def _child_named(pid: int, name: str) -> int | None:
    for child in _children(pid):
        with contextlib.suppress(OSError):
            cmd = Path(f"/proc/{child}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            if f"/{name}.json" in cmd:
                return child
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    return Path(f"/proc/{pid}").exists() and "Z" not in _proc_state(pid)


def _proc_state(pid: int) -> str:
    with contextlib.suppress(OSError):
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    return ""


def _rows_and_last_time(out: Path) -> tuple[int, float | None]:
    from ddouble.io.table_log import PARTIAL_LOG_NAME, read_log

    for name in ("log.parquet", PARTIAL_LOG_NAME):
        path = out / name
        if path.is_file():
            try:
                table = read_log(path)
            except (OSError, ValueError):
                continue
            if table.num_rows:
                return table.num_rows, float(table.column("time_s")[-1].as_py())
    return 0, None


def _last_estimate_s(out: Path, before_s: float) -> float | None:
    """Time of the newest row with an estimate at or before ``before_s`` (the log's view)."""
    import numpy as np

    from ddouble.io.table_log import read_log

    path = out / "log.parquet"
    if not path.is_file():
        return None
    table = read_log(path)
    if "c_hat_FR" not in table.column_names:
        return None
    t = np.asarray(table.column("time_s"), float)
    ok = np.isfinite(np.asarray(table.column("c_hat_FR"), float)) & (t <= before_s + 1e-9)
    return float(t[ok][-1]) if ok.any() else None


def run_fault(
    fault: str,
    work: Path,
    duration_s: float = 8.0,
    timeout_s: float = 300.0,
    *,
    with_model: bool = True,
    real_loop_ms: float | None = None,
):
    """One fault (see the module docstring); its figures.  ``with_model=False`` runs
    without an estimator (not for the ``estimator`` fault): the double and the synchronizer
    are then the only pieces the real side watches.  ``real_loop_ms``: the real robot's
    wall-clock pace (None: the nominal 2 ms; a machine that cannot keep it has late
    estimates, and the robot stops before the fault)."""
    from ddouble.io.table_log import PARTIAL_LOG_NAME

    if fault == "estimator" and not with_model:
        raise ValueError("the estimator fault needs the run's model")
    out = work / fault
    extra = ["--model", "default"] if with_model else []
    if real_loop_ms is not None:
        extra += ["--real-loop-ms", str(real_loop_ms)]
    cmd = [sys.executable, "-m", "ddouble.cli", "run", "--scenario", "semi_fr", *extra,
           "--duration", str(duration_s), "--json", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    figures: dict[str, Any] = {"fault": fault}
    try:
        deadline = time.monotonic() + timeout_s
        partial = out / PARTIAL_LOG_NAME
        while time.monotonic() < deadline and proc.poll() is None:
            _, last = _rows_and_last_time(out) if partial.is_file() else (0, None)
            if last is not None and last >= 2.0:  # walking, estimates flowing
                break
            time.sleep(0.2)
        kids = _children(proc.pid)
        victim = proc.pid if fault == "run" else _child_named(proc.pid, fault)
        if victim is None or proc.poll() is not None:
            raise RuntimeError(f"{fault}: the run ended before the fault could be injected")
        _, killed_at = _rows_and_last_time(out)
        os.kill(victim, signal.SIGKILL)
        t_kill = time.monotonic()
        if fault == "run":
            while any(_alive(k) for k in kids) and time.monotonic() - t_kill < 10:
                time.sleep(0.02)
            figures["children_gone_after_s"] = time.monotonic() - t_kill
            proc.wait(timeout=10)
            rows, last = _rows_and_last_time(out)
            figures.update(
                killed_at_s=killed_at,
                rows_kept=rows,
                last_row_s=last,
                exit_code=proc.returncode,
                children_outlived=any(_alive(k) for k in kids),
            )
            return figures
        proc.communicate(timeout=timeout_s)
        summary = json.loads((out / "summary.json").read_text())
        lost = summary.get("perception_lost_s")
        rows, _ = _rows_and_last_time(out)
        last_estimate = _last_estimate_s(out, lost) if lost is not None else None
        figures.update(
            killed_at_s=killed_at,
            safe_stop_at_s=lost,
            # From the newest row recorded when the piece was killed (the recorder trails
            # the real side, so this over-states the delay) and from the newest estimate the
            # real side acted on (what the watchdog's bound is about).
            detected_after_ms=(lost - killed_at) * 1e3 if lost is not None and killed_at else None,
            stopped_after_last_estimate_ms=(lost - last_estimate) * 1e3
            if lost is not None and last_estimate is not None
            else None,
            safe_stop_reason=summary.get("safe_stop_reason", ""),
            robot_state=(
                "walked on"
                if lost is None
                else "stopped before the fault (perception late: machine overloaded)"
                if killed_at is not None and lost < killed_at
                else f"stopped, stood {summary['safe_damping_s'] - lost:.1f} s, then damped "
                "(the operator's link was gone too)"
                if summary.get("safe_damping_s") is not None
                else "stopped and standing"
            ),
            safe_damping_at_s=summary.get("safe_damping_s"),
            stopped_before_fault=lost is not None and killed_at is not None and lost < killed_at,
            fell=summary.get("fell"),
            exit_code=proc.returncode,
            rows_kept=rows,
            children_outlived=any(_alive(k) for k in kids),
            errors=summary.get("errors", {}),
        )
        return figures
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def run_faults_bench(
    faults: tuple[str, ...] = FAULTS, duration_s: float = 8.0, real_loop_ms: float | None = None
) -> dict[str, Any]:
    """Every fault of ``faults`` in turn; the figures, one entry per fault."""
    with tempfile.TemporaryDirectory(prefix="ddouble-faults-") as tmp:
        results = [run_fault(f, Path(tmp), duration_s, real_loop_ms=real_loop_ms) for f in faults]
    return {
        "faults": results,
        "real_loop_ms": real_loop_ms if real_loop_ms is not None else 2.0,
        "bound_ms": 100.0,
        # The bound plus one estimate period (20 ms): the watchdog looks at every step.
        "all_stopped_within_bound": all(
            r.get("safe_stop_at_s") is not None
            and not r.get("stopped_before_fault")
            and (r.get("stopped_after_last_estimate_ms") or 0.0) <= 120.0
            for r in results
            if r["fault"] != "run"
        ),
        "no_orphans": not any(r.get("children_outlived") for r in results),
    }
