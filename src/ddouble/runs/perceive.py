"""The main job: a networked run with the online estimator and the reflex, and its figures.

:func:`run_perceive` starts the synchronizer, the double, the (simulated or emulated)
real robot and the online estimator as separate processes on localhost
(:func:`ddouble.runs.session.run_session`), and :func:`perception_summary` turns the
recorded log into what a person wants to know: how well Ĉ tracked C_gt per foot (MAE %),
how fast the collapse was detected, whether the reflex fired and kept the robot out,
false alarms, the stiffness baseline on the same run, and the sync figures.

Definitions (all on the 50 Hz log):

* MAE % per foot: 100 · mean |Ĉ − C_gt| over the samples that have an estimate.
* onset: the first sample where any foot's C_gt reaches the threshold (0.2);
  detection latency: time from the onset to the first upward crossing of Ĉ ≥ threshold
  at or after it (:mod:`ddouble.perception.detection`); an estimate already at or above
  the threshold before the onset is an ``early_alarm`` (no detection, no latency);
  touchdown to detection: time from the first contact of a foot with soft ground
  (k_gt < 10,000 N/m) to the first Ĉ ≥ threshold on that foot.
* a false alarm: a rising edge of max Ĉ ≥ threshold at a sample where no foot's C_gt has
  reached half the threshold within the preceding 0.5 s.
* ``fell``: the real robot fell (trunk under 0.15 m above the nominal ground or roll/pitch
  over 1 rad; sitting down under the damping command is not a fall, ``sat_down_damped``);
  ``went_down``: it fell or its trunk sank under 0.20 m above the nominal
  ground (stance height 0.28 m: stuck in a pit or a collapsed area counts);
  ``entered_collapse``: a foot sank a full x_max (C_gt = 1) at some point;
  ``reflex_kept_out``: the reflex fired and the robot did not go down.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ddouble.control.support import SUPPORT_FIGURES
from ddouble.double.discrepancy import STATE_NAMES
from ddouble.double.summary import anchor_figures, loop_overrun, summarize_run
from ddouble.io.config import check
from ddouble.io.table_log import TableLog
from ddouble.perception.detection import EVENT_THRESHOLD, first_upward_crossing
from ddouble.perception.stiffness import StiffnessEstimator, stiffness_mae_percent
from ddouble.robot import a1_constants as a1
from ddouble.runs.session import SessionConfig, SessionResult, run_session
from ddouble.sim.terrain import RIGID_STIFFNESS_N_M

#: Trunk height above the nominal ground under which the robot counts as gone down, m.
DOWN_HEIGHT_M = 0.20

#: Where the demo's scenario lives (``src/ddouble/scenarios/demo.toml``).
DEMO_SCENARIO = "demo"


@dataclass(frozen=True, kw_only=True)
class PerceiveConfig:
    """A run of the main job: a networked session with the estimator and the reflex.

    Attributes:
        session: the networked run (scenario, real side, seed, loop, ...); its ``model``
            is the collapsibility model (None here: the shipped model), its ``reflex``
            lets the real side act on the estimates; it must be synchronized.
        threshold: Ĉ at which a foot counts as on collapsing ground (the reflex's).

    Raises:
        ConfigError: a field with a value it cannot have (the message names it).
    """

    session: SessionConfig = field(default_factory=lambda: SessionConfig(scenario=DEMO_SCENARIO))
    threshold: float = EVENT_THRESHOLD

    def __post_init__(self) -> None:
        check(
            isinstance(self.session, SessionConfig),
            self,
            "session",
            "a SessionConfig",
            self.session,
        )
        check(
            self.session.sync,
            self,
            "session.sync",
            "True (the main job runs over the synchronizer)",
            self.session.sync,
        )
        check(
            isinstance(self.threshold, int | float) and 0.0 < self.threshold <= 1.0,
            self,
            "threshold",
            "in (0, 1]",
            self.threshold,
        )


@dataclass
class PerceiveResult:
    """A finished run: the log (with Ĉ and k̂ columns), its figures, the session."""

    log: TableLog
    summary: dict[str, Any]
    session: SessionResult


def check_model(cfg: PerceiveConfig) -> None:
    """Refuse, before any process starts, a model that is missing or does not load.

    Raises:
        ModelLoadError, FileNotFoundError: with what to do (``make model`` or ``--model``).
    """
    from ddouble.perception.checkpoint import ModelLoadError, load_model
    from ddouble.perception.online import default_model_path

    if cfg.session.model is None and not default_model_path().is_file():
        raise ModelLoadError(
            f"the shipped model {default_model_path()} is missing: run `make model` "
            "(collects the data and trains it) or pass --model PATH"
        )
    load_model(cfg.session.model or default_model_path())


def run_perceive(
    cfg: PerceiveConfig,
    on_progress: Callable[[dict[str, Any]], None] | None = None,
    listeners: tuple[Any, ...] = (),
) -> PerceiveResult:
    """Run the whole system once; return the log and its figures (``listeners``: see
    :func:`~ddouble.runs.session.run_session`)."""
    from ddouble.perception.online import default_model_path

    sc = cfg.session
    model = sc.model or str(default_model_path())
    session = run_session(replace(sc, model=model), on_progress, listeners)
    log = session.log
    add_stiffness_columns(log)
    add_trunk_height_column(log, sc.scenario, list(sc.overrides))
    summary = perception_summary(log, session, cfg.threshold)
    summary.update(
        {
            "scenario": sc.scenario,
            "overrides": list(sc.overrides),
            "real": sc.real,
            "model": model,
            "reflex_enabled": sc.reflex,
            "seed": sc.seed,
            "wall_s": session.wall_s,
            "exit_codes": dict(session.exit_codes),
            "errors": dict(session.errors),
        }
    )
    summary.update(loop_overrun(summary, sc.real_loop_target_ms))
    if session.interrupted:
        summary.update(interrupted=True, interrupted_at_s=session.interrupted_at_s)
    return PerceiveResult(log, summary, session)


def add_trunk_height_column(log: TableLog, scenario: str, overrides: list[str]) -> None:
    """Add ``real_trunk_height_m``: the real trunk's height above the nominal ground."""
    from ddouble.sim.scenario import load_scenario

    if len(log) == 0 or "real_true_z_m" not in log.columns():
        return
    if not np.any(log.column("real_true_z_m")):
        return  # a real side without ground truth (the A1 link) reports zeros
    terrain = load_scenario(scenario, overrides).terrain
    x, y, z = (log.column(f"real_true_{a}_m") for a in "xyz")
    ground = np.array(
        [terrain.nominal_height(float(a), float(b)) for a, b in zip(x, y, strict=True)]
    )
    log.add_column("real_trunk_height_m", z - ground)


def add_stiffness_columns(log: TableLog) -> None:
    """Run the stiffness baseline over the real robot's rows; add ``k_hat_{leg}_n_m``."""
    if len(log) == 0 or "real_est_z_m" not in log.columns():
        return
    est = StiffnessEstimator()
    legs = a1.LEGS
    q = np.stack([log.column(f"real_{n}") for n in STATE_NAMES[3:15]], axis=1)
    tau = np.stack(
        [log.column(f"real_tau_{n.removesuffix('_joint')}_nm") for n in a1.JOINT_NAMES], axis=1
    )
    rpy = np.stack([log.column(f"real_{n}") for n in STATE_NAMES[0:3]], axis=1)
    pos = np.stack([log.column(f"real_est_{a}_m") for a in "xyz"], axis=1)
    stance = np.stack([log.column(f"real_stance_{leg}") > 0.5 for leg in legs], axis=1)
    k_hat = np.array([est.update(q[i], tau[i], rpy[i], pos[i], stance[i]) for i in range(len(q))])
    for i, leg in enumerate(legs):
        log.add_column(f"k_hat_{leg}_n_m", k_hat[:, i])


def _touchdown_to_detection(
    log: TableLog, c_hat: np.ndarray, valid: np.ndarray, threshold: float
) -> float | None:
    """Seconds from the first touchdown on soft ground to Ĉ ≥ threshold on that foot."""
    cols = log.columns()
    if "real_gt_contact_FL" not in cols:
        return None
    t = log.column("time_s")
    first: tuple[int, int] | None = None
    for i, leg in enumerate(a1.LEGS):
        soft = (log.column(f"real_k_gt_{leg}_n_m") < RIGID_STIFFNESS_N_M) & (
            log.column(f"real_gt_contact_{leg}") > 0.5
        )
        idx = np.flatnonzero(soft)
        if idx.size and (first is None or idx[0] < first[0]):
            first = (int(idx[0]), i)
    if first is None:
        return None
    start, leg = first
    hit = np.flatnonzero(valid[start:] & (np.nan_to_num(c_hat[start:, leg]) >= threshold))
    return float(t[start + hit[0]] - t[start]) if hit.size else None


def _edges(mask: np.ndarray) -> np.ndarray:
    """Indices where ``mask`` turns True."""
    m = np.asarray(mask, bool)
    return np.flatnonzero(m & ~np.concatenate([[False], m[:-1]]))


def perception_summary(
    log: TableLog, session: SessionResult | None, threshold: float = EVENT_THRESHOLD
) -> dict[str, Any]:
    """Figures of a run with the estimator (see the module docstring for definitions)."""
    events = session.events if session is not None else []
    out = summarize_run(log, events, sync=True, lockstep=False)
    if session is not None:
        out.update(anchor_figures(session.side_figures.get("double", {})))
    if len(log) == 0:
        return out
    t = log.column("time_s")
    cols = log.columns()
    c_gt = np.stack([log.column(f"real_c_gt_{leg}") for leg in a1.LEGS], axis=1)
    has_hat = "c_hat_FL" in cols
    c_hat = (
        np.stack([log.column(f"c_hat_{leg}") for leg in a1.LEGS], axis=1)
        if has_hat
        else np.full_like(c_gt, np.nan)
    )
    valid = np.isfinite(c_hat).all(axis=1)
    out["estimates_logged"] = int(valid.sum())
    for i, (leg, paper) in enumerate(zip(a1.LEGS, a1.PAPER_LEG_NAMES, strict=True)):
        out[f"mae_percent_{paper}"] = (
            float(100 * np.mean(np.abs(c_hat[valid, i] - c_gt[valid, i]))) if valid.any() else None
        )
        out[f"c_hat_max_{paper}"] = float(np.nanmax(c_hat[:, i])) if valid.any() else None
        k_col = f"k_hat_{leg}_n_m"
        if k_col in cols:
            k_gt = np.minimum(log.column(f"real_k_gt_{leg}_n_m"), RIGID_STIFFNESS_N_M)
            out[f"stiffness_mae_percent_{paper}"] = stiffness_mae_percent(k_gt, log.column(k_col))
    maes = [out[f"mae_percent_{p}"] for p in a1.PAPER_LEG_NAMES]
    out["mae_percent_mean"] = float(np.mean(maes)) if all(m is not None for m in maes) else None
    if "k_hat_FL_n_m" in cols:
        out["stiffness_mae_percent_mean"] = float(
            np.mean([out[f"stiffness_mae_percent_{p}"] for p in a1.PAPER_LEG_NAMES])
        )
    gt_hit = c_gt.max(axis=1) >= threshold
    hat_hit = np.where(valid, np.nan_to_num(c_hat).max(axis=1) >= threshold, False)
    onset = int(np.argmax(gt_hit)) if gt_hit.any() else None
    out["collapse_onset_s"] = float(t[onset]) if onset is not None else None
    detected, early = None, False
    if onset is not None:
        detected, early = first_upward_crossing(hat_hit, onset)
    out["early_alarm"] = early
    out["detected"] = detected is not None
    out["detection_time_s"] = float(t[detected]) if detected is not None else None
    out["detection_latency_s"] = (
        float(t[detected] - t[onset]) if detected is not None and onset is not None else None
    )
    out["touchdown_to_detection_s"] = _touchdown_to_detection(log, c_hat, valid, threshold)
    # The first estimate at or above the threshold, whatever the ground truth said.
    first_alarm = np.flatnonzero(hat_hit)
    out["first_alarm_s"] = float(t[first_alarm[0]]) if first_alarm.size else None
    recent = np.zeros(len(t), bool)
    near = c_gt.max(axis=1) >= threshold / 2
    for i in np.flatnonzero(near):
        recent[i : np.searchsorted(t, t[i] + 0.5, side="right")] = True
    alarms = _edges(hat_hit)
    out["alarms"] = int(alarms.size)
    out["false_alarms"] = int(np.sum(~recent[alarms]))
    sinking = c_gt.max(axis=1) >= 1.0
    real_figs = session.side_figures.get("real", {}) if session is not None else {}
    fell = bool(real_figs.get("fell", False))
    out["fell"] = fell
    out["entered_collapse"] = bool(sinking.any() or fell)
    # The perception watchdog (None: never lost): the exit code of the run follows it.
    out["perception_lost_s"] = real_figs.get("perception_lost_s")
    for key in SUPPORT_FIGURES:  # (with --support-reflex)
        if key in real_figs:
            out[key] = real_figs[key]
    out["safe_stop_reason"] = real_figs.get("safe_stop_reason", "")
    out["safe_s"] = real_figs.get("safe_s", 0.0)
    out["safe_damping_s"] = real_figs.get("safe_damping_s")
    reflexes = real_figs.get("reflexes", [])
    out["reflex_count"] = len(reflexes)
    steps = log.column("step")
    rate = float(steps[-1] / t[-1]) if t[-1] > 0 else 500.0  # control rate, Hz
    out["first_reflex_s"] = reflexes[0]["step"] / rate if reflexes else None
    if "real_trunk_height_m" in cols:
        out["trunk_height_min_m"] = float(np.min(log.column("real_trunk_height_m")))
        out["went_down"] = bool(fell or out["trunk_height_min_m"] < DOWN_HEIGHT_M)
    else:
        out["went_down"] = fell
    out["reflex_kept_out"] = bool(reflexes) and not out["went_down"]
    est_figs = session.side_figures.get("estimator", {}) if session is not None else {}
    for key in ("latency_median_ms", "latency_p99_ms", "compute_median_ms", "compute_p99_ms"):
        out[f"estimator_{key}"] = est_figs.get(key)
    if "double_minus_real_wall_ms" in cols:
        behind = log.column("double_minus_real_wall_ms")
        out["double_behind_real_median_ms"] = float(np.median(behind))
        out["double_behind_real_p99_ms"] = float(np.percentile(behind, 99))
    if "cmd_source" in cols:
        out["reflex_command_s"] = float(np.sum(log.column("cmd_source") == 2) / 50.0)
    return out


#: The figures a report shows first, in order.
HEADLINE_KEYS = [
    "scenario",
    "real",
    "reflex_enabled",
    "simulated_s",
    "fell",
    "went_down",
    "trunk_height_min_m",
    "entered_collapse",
    "reflex_count",
    "first_reflex_s",
    "reflex_kept_out",
    "perception_lost_s",
    "safe_stop_reason",
    "collapse_onset_s",
    "detection_latency_s",
    "early_alarm",
    "touchdown_to_detection_s",
    "alarms",
    "false_alarms",
    *(f"mae_percent_{p}" for p in a1.PAPER_LEG_NAMES),
    "mae_percent_mean",
    "stiffness_mae_percent_mean",
    "estimator_latency_median_ms",
    "estimator_latency_p99_ms",
    "estimator_compute_median_ms",
    "double_behind_real_median_ms",
    "step_lag_p99",
    "double_ahead_pairs",
    "real_loop_mean_ms",
    "double_loop_mean_ms",
    "fr_hip_q_pearson_run",
    "fr_hip_dq_pearson_run",
]


#: What each headline figure is, in one line (the third column of the report's table).
HEADLINE_NOTES = {
    "scenario": "the scenario the run walked",
    "real": "what played the real robot (sim: PyBullet, mujoco, a1, replay:…)",
    "reflex_enabled": "whether the reflex could take over",
    "simulated_s": "simulated time the run lasted, s",
    "fell": "the trunk came within 0.15 m of the ground (not while damped) or tilted past 1 rad",
    "went_down": "fell, or the trunk dropped below 0.20 m",
    "trunk_height_min_m": "lowest trunk height above the nominal ground, m",
    "entered_collapse": "a foot sank its full 10 cm (C_gt = 1), or the robot fell",
    "reflex_count": "how many times the reflex fired",
    "first_reflex_s": "when it first fired, s of run time",
    "reflex_kept_out": "the reflex fired and the robot did not go down",
    "perception_lost_s": "when the real side stopped safely for lack of fresh estimates, s",
    "safe_stop_reason": "why it stopped",
    "collapse_onset_s": "when a foot's ground first started to give way (C_gt ≥ 0.2), s",
    "detection_latency_s": "from that onset to Ĉ's first upward crossing of 0.2, s",
    "early_alarm": "Ĉ was already ≥ 0.2 at the onset (counted apart, not as 0 s)",
    "touchdown_to_detection_s": "from the foot's touchdown on that ground to the detection, s",
    "alarms": "upward crossings of 0.2 by any foot's Ĉ",
    "false_alarms": "of those, on rigid ground (C_gt 0)",
    "mae_percent_mean": "mean |Ĉ − C_gt| over the four feet, % of the 0–1 range",
    "stiffness_mae_percent_mean": "the same for the stiffness baseline k̂ = F/Δx, %",
    "estimator_latency_median_ms": "from a pair's step to its estimate at the real side, ms",
    "estimator_latency_p99_ms": "its 99th percentile, ms",
    "estimator_compute_median_ms": "model time per estimate, ms",
    "double_behind_real_median_ms": "how far the double trails the real robot, ms",
    "step_lag_p99": "the double's lag in control steps, 99th percentile",
    "double_ahead_pairs": "pairs where the double was ahead of the real robot (must be 0)",
    "real_loop_mean_ms": "the real side's control loop period, ms (target 2)",
    "double_loop_mean_ms": "the double's loop period, ms",
    "fr_hip_q_pearson_run": "correlation of the front-right hip angle, real vs double",
    "fr_hip_dq_pearson_run": "the same for its velocity",
    **{f"mae_percent_{p}": f"mean |Ĉ − C_gt| of the {p} foot, %" for p in a1.PAPER_LEG_NAMES},
}

#: Captions of the run's plots, by file name.
CAPTIONS = {
    "collapsibility.png": "Estimated collapsibility Ĉ (line) against the true C_gt (shaded) per "
    "foot; the dashed line is the reflex threshold 0.2",
    "reflex.png": "The commanded forward speed: the scenario's script against what the real "
    "robot executed (the reflex reverses it)",
    "stiffness_vs_collapsibility.png": "A stiffness baseline's estimate against the learned "
    "model's, per foot",
    "discrepancy.png": "The discrepancy (real minus double) of every state over time",
    "fr_hip_real_vs_double.png": "The front-right hip joint: the real robot and its double",
    "loop_times.png": "The control loops' periods, real side and double (the target is 2 ms)",
    "ground_truth.png": "The ground's true sinking and collapsibility under each foot",
}
#: Terms of a run's report.
GLOSSARY = {
    "double": "a simulated copy of the robot, on ideal rigid ground, running the same "
    "controller and the same commands, kept in step with the real robot",
    "discrepancy": "the real robot's state minus the double's, step by step",
    "C_gt": "the ground's true collapsibility under a foot: its sinking over 10 cm, 0 to 1",
    "Ĉ": "the estimated collapsibility of a foot, from the discrepancy (the learned model)",
    "MAE": "mean absolute error of Ĉ against C_gt, in % of the 0–1 range",
    "false alarm": "an estimate Ĉ ≥ 0.2 where the true C_gt is 0 (rigid ground)",
    "reflex": "when Ĉ ≥ 0.2 on a foot, the robot reverses its motion for a hold time",
    "detection latency": "from the moment a foot's ground starts to give way to the "
    "estimate first crossing 0.2",
}


def _caption(path) -> str:
    from pathlib import Path

    return CAPTIONS.get(Path(path).name, "")


def run_checks(s: dict) -> list[tuple[str, str, bool | None, str]]:
    """The pass/fail card of a run's summary (see :func:`ddouble.report.html.check_card`)."""

    def num(key: str) -> float | None:
        v = s.get(key)
        return float(v) if isinstance(v, int | float) and np.isfinite(v) else None

    checks: list[tuple[str, str, bool | None, str]] = []
    trunk = num("trunk_height_min_m")
    checks.append(
        (
            "kept out of the pit",
            f"lowest trunk {trunk:.3f} m" if trunk is not None else "no trunk height",
            not s.get("went_down"),
            "the robot did not fall and its trunk stayed above 0.20 m",
        )
    )
    latency = num("detection_latency_s")
    if s.get("collapse_onset_s") is None:
        checks.append(("collapse detected", "no collapse in this run", None, "nothing to detect"))
    else:
        ok = bool(s.get("detected")) and latency is not None and latency <= 0.06
        text = f"{latency * 1e3:.0f} ms after the onset" if latency is not None else "missed"
        checks.append(("collapse detected", text, ok, "Ĉ crossed 0.2 within 60 ms of the onset"))
    fa = s.get("false_alarms")
    checks.append(
        (
            "no false alarm",
            f"{fa} estimates ≥ 0.2 on rigid ground" if fa is not None else "no estimates",
            fa == 0 if fa is not None else None,
            "no foot on rigid ground was taken for collapsible",
        )
    )
    mae = num("mae_percent_mean")
    checks.append(
        (
            "estimate accuracy",
            f"MAE {mae:.2f} %" if mae is not None else "no estimates",
            mae <= 5.0 if mae is not None else None,
            "mean |Ĉ − C_gt| over the four feet ≤ 5 % (the paper's simulation level)",
        )
    )
    lag, ahead = num("step_lag_p99"), s.get("double_ahead_pairs")
    checks.append(
        (
            "double in step",
            f"lag p99 {lag:.0f} steps, {ahead} pairs ahead" if lag is not None else "no pairs",
            (lag <= 5 and ahead == 0) if lag is not None else None,
            "the double trailed the real robot by ≤ 5 control steps and was never ahead",
        )
    )
    lost = s.get("perception_lost_s")
    checks.append(
        (
            "perception alive",
            "no safe stop"
            if lost is None
            else f"safe stop at {lost:.2f} s: {s.get('safe_stop_reason')}",
            lost is None,
            "the real side always had a fresh estimate (else it stops and stands)",
        )
    )
    over = num("real_loop_overrun_pct")
    checks.append(
        (
            "loop pace",
            f"{num('real_loop_mean_ms') or float('nan'):.2f} ms per step ({over:+.0f} %)"
            if over is not None
            else "not measured",
            over <= 10.0 if over is not None else None,
            "the real control loop kept within 10 % of its 2 ms target",
        )
    )
    return checks


def script_vx(log: TableLog, scenario: str, overrides: list[str]) -> np.ndarray | None:
    """The scenario's scripted forward command at each log row (what the operator asked)."""
    from ddouble.sim.scenario import ScenarioError, load_scenario

    try:
        sc = load_scenario(scenario, overrides)
    except (ScenarioError, FileNotFoundError):
        return None
    return np.array([sc.command_at(float(t)).vx_m_s for t in log.column("time_s")])


def write_run_folder(result: PerceiveResult, cfg: PerceiveConfig, out) -> list:
    """Write the log, the plots and ``report.html`` of a run into ``out``; return paths."""
    import json
    from pathlib import Path

    from ddouble.io.table_log import remove_partial_log
    from ddouble.report.html import check_card, glossary, image_tag, summary_table, write_report
    from ddouble.report.perception_plots import plot_perception
    from ddouble.report.run_plots import plot_run

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log = result.log
    paths = [
        log.write(
            out / "log.parquet",
            {
                "summary": json.dumps(result.summary, default=str),
                "events": json.dumps(result.session.events),
            },
        )
    ]
    remove_partial_log(out)  # log.parquet holds all its rows
    sc = cfg.session
    vx = script_vx(log, sc.scenario, list(sc.overrides))
    percep = plot_perception(log, out, cfg.threshold, vx)
    sync = plot_run(log, out)
    pictures = _copy_snapshots(result.session, out)
    s = result.summary
    if s.get("reflex_kept_out"):
        verdict = "the reflex backed the robot away and it did not go down"
    elif s.get("went_down"):
        verdict = "the robot went down (fell, or its trunk sank under 0.20 m)"
    else:
        verdict = "the robot did not go down" + (
            "" if s.get("reflex_count") else " (the reflex never fired)"
        )
    others = [k for k in s if k not in HEADLINE_KEYS]
    sections = [
        ("At a glance", check_card(run_checks(s))),
        ("Headline figures", summary_table(s, HEADLINE_KEYS, HEADLINE_NOTES)),
        ("Collapsibility and reflex", "".join(image_tag(p, _caption(p)) for p in percep)),
        ("Real robot and double at the same instants", _snapshot_html(pictures)),
        ("Synchronisation and discrepancy", "".join(image_tag(p, _caption(p)) for p in sync)),
        ("Other figures", summary_table(s, others)),
        ("Glossary", glossary(GLOSSARY)),
    ]
    if s.get("interrupted"):
        banner = (
            f"<p class='banner'>This run was interrupted at {s.get('interrupted_at_s', 0):.2f} s"
            " (Ctrl-C or SIGTERM): the figures cover what was recorded until then.</p>"
        )
        sections.insert(0, ("Interrupted", banner))
    paths.append(
        write_report(
            out / "report.html",
            f"ddouble — {sc.scenario} ({sc.real})",
            sections,
            intro=f"Real robot: {sc.real}; reflex {'on' if sc.reflex else 'off'}; {verdict}.",
        )
    )
    return paths + percep + sync + [p for pair in pictures for p in pair[1:] if p]


def _copy_snapshots(session: SessionResult, out) -> list[tuple[str, Any, Any]]:
    """Write the sides' pictures into ``out``; return (time label, real, double) paths."""
    found: dict[str, dict[str, Any]] = {}
    for side in ("real", "double"):
        for name in sorted(session.snapshots):
            if not (name.startswith(f"{side}_") and name.endswith("s.png")):
                continue
            dst = out / f"snapshot_{name}"
            dst.write_bytes(session.snapshots[name])
            found.setdefault(name.removesuffix(".png").removeprefix(f"{side}_"), {})[side] = dst
    return [(t, d.get("real"), d.get("double")) for t, d in sorted(found.items())]


def _snapshot_html(pictures: list[tuple[str, Any, Any]]) -> str:
    from ddouble.report.html import image_tag

    if not pictures:
        return "<p>No pictures (pass snapshot times; PyBullet sides only).</p>"
    rows = []
    for t, real, double in pictures:
        cells = [
            f"<td>{image_tag(p, f'{side} at {t}') if p else '–'}</td>"
            for side, p in (("real robot", real), ("double", double))
        ]
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return "<table><tr><th>real robot (true terrain)</th><th>double (ideal world)</th></tr>" + (
        "".join(rows) + "</table>"
    )
