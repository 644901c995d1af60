"""Figures of a paired run (sync quality, discrepancy, ground truth)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ddouble.double.record import mean_period_ms
from ddouble.io.table_log import TableLog
from ddouble.robot import a1_constants as a1


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation (NaN when either signal is constant)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.size < 3 or a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def summarize_run(log: TableLog, events: list, sync: bool, lockstep: bool) -> dict[str, Any]:
    """Sync and discrepancy figures of a paired log."""
    if len(log) == 0:
        return {"pairs": 0, "error": "no paired states were recorded"}
    t = log.column("time_s")
    steps = log.column("step")
    lag = steps - log.column("double_step")
    out: dict[str, Any] = {
        "mode": "lockstep" if lockstep else ("sync" if sync else "no-sync"),
        "pairs": len(log),
        "simulated_s": float(t[-1]),
        "step_lag_p99": float(np.percentile(lag, 99)),
        "step_lag_max": int(lag.max()),
        "double_ahead_pairs": int((lag < 0).sum()),
        "gaps": int(np.sum(log.column("gap_before"))) if "gap_before" in log.columns() else 0,
    }
    for side in ("real", "double"):
        out[f"{side}_loop_mean_ms"] = mean_period_ms(log, side, 0.5)
        out[f"{side}_compute_median_ms"] = float(np.median(log.column(f"{side}_compute_ms")))
    hip_q = ("real_q_FR_upper_rad", "double_q_FR_upper_rad")
    hip_dq = ("real_dq_FR_upper_rad_s", "double_dq_FR_upper_rad_s")
    walking = t >= 1.0
    one_s = walking & (t < 2.0)
    out["fr_hip_q_pearson_1s"] = pearson(log.column(hip_q[0])[one_s], log.column(hip_q[1])[one_s])
    out["fr_hip_dq_pearson_1s"] = pearson(
        log.column(hip_dq[0])[one_s], log.column(hip_dq[1])[one_s]
    )
    out["fr_hip_q_pearson_run"] = pearson(
        log.column(hip_q[0])[walking], log.column(hip_q[1])[walking]
    )
    out["fr_hip_dq_pearson_run"] = pearson(
        log.column(hip_dq[0])[walking], log.column(hip_dq[1])[walking]
    )
    out["yaw_discrepancy_final_rad"] = float(log.column("disc_yaw_rad")[-1])
    out.update(position_gaps(log))
    for i, leg in enumerate(a1.LEGS):
        col = f"real_c_gt_{leg}"
        if col in log.columns():
            out[f"c_gt_max_{a1.PAPER_LEG_NAMES[i]}"] = float(log.column(col).max())
    out["events"] = [e[2] for e in events]
    return out


#: Half the length of the stretch around a step's centre counted as crossing it, m.
STEP_WINDOW_M = 0.6


def crossing(log: TableLog, step_x_m: float) -> np.ndarray:
    """Rows where the real robot's trunk is within :data:`STEP_WINDOW_M` of the step."""
    return np.abs(log.column("real_true_x_m") - step_x_m) <= STEP_WINDOW_M


def xy_gap(log: TableLog, kind: str) -> np.ndarray:
    """Horizontal distance (m) between real robot and double per row, from their ``true``
    or ``est`` (estimated) positions."""
    return np.hypot(
        log.column(f"real_{kind}_x_m") - log.column(f"double_{kind}_x_m"),
        log.column(f"real_{kind}_y_m") - log.column(f"double_{kind}_y_m"),
    )


def position_gaps(log: TableLog) -> dict[str, float]:
    """How far apart real robot and double are horizontally (m): between their position
    estimates (known on every real side), and between their true positions where the real
    side knows its own (a simulated real robot; a real A1 reports zeros).  Empty for a
    log without those columns."""
    out: dict[str, float] = {}
    columns = set(log.columns())
    for kind in ("est", "true"):
        names = [f"{side}_{kind}_{axis}_m" for side in ("real", "double") for axis in "xy"]
        if not columns.issuperset(names):
            continue  # a log without positions (older recordings, synthetic logs)
        real = log.column(f"real_{kind}_x_m"), log.column(f"real_{kind}_y_m")
        if kind == "true" and not (np.any(real[0]) or np.any(real[1])):
            continue
        gap = xy_gap(log, kind)
        out[f"{kind}_xy_gap_end_m"] = float(gap[-1])
        out[f"{kind}_xy_gap_max_m"] = float(gap.max())
    return out


def anchor_figures(double_figures: dict[str, Any]) -> dict[str, Any]:
    """The re-anchoring figures among those the double reported (none when it was off)."""
    return {k: v for k, v in double_figures.items() if k.startswith("anchor")}


#: A loop this much slower than its target (%) is reported as overrunning.
LOOP_OVERRUN_PCT = 10.0


def loop_overrun(summary: dict[str, Any], target_ms: float) -> dict[str, Any]:
    """The real loop's pace against its target: ``real_loop_target_ms``,
    ``real_loop_overrun_pct`` and, past :data:`LOOP_OVERRUN_PCT`, a ``warnings`` line
    (the machine could not keep the pace: timings and latencies are not representative)."""
    mean = summary.get("real_loop_mean_ms")
    out: dict[str, Any] = {"real_loop_target_ms": target_ms}
    if not isinstance(mean, int | float) or not np.isfinite(mean) or target_ms <= 0:
        return out
    pct = 100.0 * (mean / target_ms - 1.0)
    out["real_loop_overrun_pct"] = pct
    if pct > LOOP_OVERRUN_PCT:
        lines = [
            f"the real loop ran at {mean:.2f} ms against its {target_ms:.2f} ms target "
            f"(+{pct:.0f} %): this machine could not keep the pace, so timings and "
            "latencies are not representative"
        ]
        if summary.get("perception_lost_s") is not None and str(
            summary.get("safe_stop_reason", "")
        ).startswith("newest estimate"):
            # Measured: semi_fr on 2 shared cores stopped at 1.8 s with the 2 ms pace
            # (loop 5.5 ms, estimates 102 ms old) and ran to the end at --real-loop-ms 6.
            lines.append(
                "the safe stop for a late estimate is most likely this load, not a dead "
                f"piece: re-run on an idle machine, or slow the run to a pace it keeps "
                f"(--real-loop-ms {math.ceil(mean * 1.1)})"
            )
        out["warnings"] = [*summary.get("warnings", []), *lines]
    return out
