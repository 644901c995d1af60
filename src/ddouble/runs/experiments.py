"""``ddouble experiments``: the paper's experiment suite through the real synchronizer path.

Each experiment is a shipped scenario run with the online estimator and the reflex
(:func:`ddouble.runs.perceive.run_perceive`: separate processes over sockets), repeated
over seeds; those marked ``compare_reflex`` are also run without the reflex, to count
falls with and without it.  With ``support_reflex`` every experiment is also run with the
full reflex: the real robot's controller runs the support-loss reflex
(:mod:`ddouble.control.support`) below the velocity reflex.  A run's ``condition`` is
``full``, ``velocity`` (the velocity reflex only) or ``none``.  Every run keeps its own
folder (log, plots, report.html); the suite writes a results table laid out like the
paper's section 3 (``results.md``, ``summary.json``) and one ``report.html`` with the table
and links to the runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ddouble.control.support import SUPPORT_FIGURES
from ddouble.io.config import check, positive, positive_int
from ddouble.io.summary import write_summary
from ddouble.robot import a1_constants as a1
from ddouble.runs.perceive import PerceiveConfig, run_perceive, write_run_folder
from ddouble.runs.session import SessionConfig


@dataclass(frozen=True)
class Experiment:
    """One experiment of the suite.

    Attributes:
        name: experiment name (``--only``).
        scenario: shipped scenario it runs.
        title: what the paper calls it.
        compare_reflex: also run without the reflex (falls with vs without).
    """

    name: str
    scenario: str
    title: str
    compare_reflex: bool = False


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("flat_semi", "semi_fr", "flat ground, semi-collapsible tile (FR)"),
    Experiment("flat_collapsible", "collapsible_fr", "flat ground, collapsible tile (FR)", True),
    Experiment("incline_semi", "incline7_semi_front", "7° incline, semi-collapsible mat (front)"),
    Experiment("step_rigid", "step6cm", "30 × 30 × 6 cm rigid step"),
    Experiment("step_semi", "soft_step6cm", "30 × 30 × 6 cm semi-collapsible step"),
    Experiment("pitfall_deep", "pitfall_grass", "pit under grass, 30 cm (collapsible)", True),
    Experiment("pitfall_shallow", "pitfall_grass_shallow", "hollow under grass, 6 cm (semi)"),
    Experiment("reflex_front", "reflex_front", "reflex: soft area entered walking forward", True),
    Experiment("reflex_side", "reflex_side", "reflex: soft area entered walking sideways", True),
    Experiment("pit_reflex", "demo", "reflex: soft edge of a covered pit (the demo)", True),
)


_PAPER = {e.name: e for e in EXPERIMENTS}
#: The withstand suite (``--only withstand``): the hidden-pit and collapse cases the
#: support-loss reflex is measured on (``docs/withstand.md``), all compared with and without
#: the reflex (and, with ``--support-reflex``, with the full reflex).  Not in the default
#: run (the paper's suite).
WITHSTAND_EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("tile_soft", "collapsible_fr_soft", "collapsible tile, 150 N/m (FR)", True),
    _PAPER["flat_collapsible"],  # 400 N/m
    Experiment("tile_firm", "collapsible_fr_firm", "collapsible tile, 600 N/m (FR)", True),
    Experiment("pit_10cm", "pitfall_grass_10cm", "hollow under grass, 10 cm, 0.5 m/s", True),
    Experiment("pit_20cm", "pitfall_grass_20cm", "pit under grass, 20 cm, 0.5 m/s", True),
    _PAPER["pitfall_deep"],  # 30 cm, 0.5 m/s
    Experiment("pit_40cm_slow", "pitfall_grass_40cm_slow", "pit under grass, 40 cm, 0.3 m/s", True),
    Experiment("pit_fast", "pitfall_grass_fast", "pit under grass, 30 cm, 1.0 m/s", True),
    Experiment(
        "pit_rear", "pitfall_grass_rear", "pit under grass, 30 cm, backwards (rear feet)", True
    ),
    Experiment(
        "pit_side", "pitfall_grass_side", "pit under grass, 30 cm, sideways (right feet)", True
    ),
    Experiment("stone_missing", "stepping_stone_missing", "a missing stepping stone (FR)", True),
)
#: Group names ``--only`` also takes.
GROUPS: dict[str, tuple[Experiment, ...]] = {
    "paper": EXPERIMENTS,
    "withstand": WITHSTAND_EXPERIMENTS,
}


def select(only: list[str] | None) -> list[Experiment]:
    """The experiments named in ``only`` (the paper's suite when None; a group name stands
    for its experiments), in order, each once, with a clear error."""
    if not only:
        return list(EXPERIMENTS)
    known = {e.name: e for group in GROUPS.values() for e in group}
    unknown = [n for n in only if n not in known and n not in GROUPS]
    if unknown:
        choices = ", ".join([*GROUPS, *known])
        raise ValueError(f"unknown experiments {unknown} (choose from {choices})")
    out: dict[str, Experiment] = {}
    for n in only:
        for e in GROUPS.get(n, (known.get(n),)):
            out.setdefault(e.name, e)
    return list(out.values())


@dataclass(frozen=True, kw_only=True)
class SuiteConfig:
    """The suite.

    Attributes:
        out: output folder.
        only: experiment or group names (None: the paper's suite).
        repeats: seeds per experiment and condition.
        reals: real-robot backends to run (``sim``, ``mujoco``: the reality-gap column).
        model: collapsibility model (None: shipped).
        estimator_effect: also measure the real robot's loop with and without the
            estimator (flat ground, one run each).
        support_reflex: also run every experiment with the full reflex (the support-loss
            reflex in the real robot's controller, under the velocity reflex).
        reflex_gain: the velocity reflex's speed as a multiple of the motion it reverses
            (None: the multiplexer's default).
        real_loop_ms: wall-clock loop period of the simulated real robot (None: the
            nominal 2 ms).  On a machine that cannot keep the 2 ms pace with five
            processes, the estimates come late and the perception watchdog stops the robot
            (the table's "safe stops" column): a slower pace keeps the simulated run the
            same (the controllers step by the nominal period) and the estimates in time.
    """

    out: str
    only: list[str] | None = None
    repeats: int = 2
    reals: tuple[str, ...] = ("sim",)
    model: str | None = None
    estimator_effect: bool = True
    real_loop_ms: float | None = None
    support_reflex: bool = False
    reflex_gain: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.only, list):
            object.__setattr__(self, "only", tuple(self.only))
        positive_int(self, "repeats")
        positive(self, "real_loop_ms", optional=True)
        positive(self, "reflex_gain", optional=True)
        check(bool(self.reals), self, "reals", "at least one backend", self.reals)


def run_suite(
    cfg: SuiteConfig, on_run: Callable[[str, int, int], None] | None = None
) -> dict[str, Any]:
    """Run the suite; return its summary (also written to ``out``).

    ``on_run(label, index, total)`` is called before each run (progress)."""
    exps = select(cfg.only)
    plan = [
        (exp, real, seed, condition)
        for exp in exps
        for real in cfg.reals
        for condition in conditions(exp, cfg.support_reflex)
        for seed in range(cfg.repeats)
    ]
    out = Path(cfg.out)
    runs: list[dict[str, Any]] = []
    for i, (exp, real, seed, condition) in enumerate(plan):
        label = f"{exp.name}/{real}/seed{seed}{_SUFFIX[condition]}"
        if on_run is not None:
            on_run(label, i, len(plan))
        reflex = condition != "none"
        pc = PerceiveConfig(
            session=SessionConfig(
                scenario=exp.scenario,
                real=real,
                model=cfg.model,
                reflex=reflex,
                seed=seed,
                real_loop_period_ms=cfg.real_loop_ms,
                support_reflex=condition == "full",
                reflex_gain=cfg.reflex_gain,
            )
        )
        try:
            result = run_perceive(pc)
            write_run_folder(result, pc, out / label)
            s = result.summary
            write_summary(out / label, s)
            error = None
        except (RuntimeError, OSError, ValueError) as exc:  # a failed run is reported, not hidden
            s, error = {}, str(exc)
        runs.append(
            {
                "experiment": exp.name,
                "real": real,
                "seed": seed,
                "reflex": reflex,
                "condition": condition,
                "folder": label,
                "error": error,
                **{k: s.get(k) for k in _RUN_KEYS},
            }
        )
    table = results_table(runs, exps, cfg.reals)
    summary = {
        "runs": runs,
        "table": table,
        "repeats": cfg.repeats,
        "reals": list(cfg.reals),
        "reflex_gain": cfg.reflex_gain,
    }
    if cfg.estimator_effect:
        if on_run is not None:
            on_run("estimator_effect (flat, with and without the estimator)", len(plan), len(plan))
        summary["estimator_effect"] = estimator_effect(cfg.model)
    write_summary(out, summary)
    (out / "results.md").write_text(
        table_markdown(table) + effect_markdown(summary.get("estimator_effect"))
    )
    write_suite_report(out, table, runs, summary.get("estimator_effect"))
    return summary


#: Run folder suffix per condition.
_SUFFIX = {"velocity": "", "none": "_noreflex", "full": "_full"}


def conditions(exp: Experiment, support_reflex: bool) -> tuple[str, ...]:
    """The conditions ``exp`` runs in: the velocity reflex; without any reflex when it
    compares; with the full reflex when the suite has ``support_reflex``."""
    out = ("velocity", "none") if exp.compare_reflex else ("velocity",)
    return (*out, "full") if support_reflex else out


def _condition(run: dict[str, Any]) -> str:
    """A run's condition (older summaries have only ``reflex``)."""
    return run.get("condition") or ("velocity" if run["reflex"] else "none")


def _loop_figures(log, figures: dict[str, Any]) -> dict[str, Any]:
    dt = log.column("real_loop_dt_ms")[1:]
    compute = log.column("real_compute_ms")
    return {
        "real_loop_median_ms": float(np.median(dt)),
        "real_loop_p99_ms": float(np.percentile(dt, 99)),
        "real_compute_median_ms": float(np.median(compute)),
        "real_compute_p99_ms": float(np.percentile(compute, 99)),
        "real_overruns": figures.get("overruns"),
        "real_steps": figures.get("steps"),
    }


def estimator_effect(model: str | None, duration_s: float = 6.0) -> dict[str, Any]:
    """The real robot's loop times on flat ground with and without the online estimator
    (same scenario, seed and the nominal 2 ms loop period; the estimator's only link to the
    real side is the ESTIMATE frames it sends)."""
    from ddouble.perception.online import default_model_path
    from ddouble.runs.session import run_session

    results = {}
    for name, m in (("without", None), ("with", model or str(default_model_path()))):
        session = run_session(SessionConfig(scenario="flat", duration_s=duration_s, model=m))
        results[name] = _loop_figures(session.log, session.side_figures.get("real", {}))
        results[name]["estimates_received"] = session.side_figures.get("real", {}).get(
            "estimates_received"
        )
    results["loop_p99_ratio_with_vs_without"] = (
        results["with"]["real_loop_p99_ms"] / results["without"]["real_loop_p99_ms"]
    )
    results["compute_median_ratio_with_vs_without"] = (
        results["with"]["real_compute_median_ms"] / results["without"]["real_compute_median_ms"]
    )
    return results


def effect_markdown(effect: dict[str, Any] | None) -> str:
    """The estimator-effect table (Markdown), empty when not measured."""
    if not effect:
        return ""
    keys = [k for k in effect["with"] if k != "estimates_received"]
    lines = [
        "",
        "Real robot's control loop on flat ground, without and with the online estimator:",
        "",
        "| figure | without estimator | with estimator |",
        "|---|---|---|",
    ]
    lines += [f"| {k} | {_f(effect['without'][k])} | {_f(effect['with'][k])} |" for k in keys]
    return "\n".join(lines) + "\n"


_RUN_KEYS = (
    *(f"mae_percent_{p}" for p in a1.PAPER_LEG_NAMES),
    "mae_percent_mean",
    "stiffness_mae_percent_mean",
    "detection_latency_s",
    "false_alarms",
    "fell",
    "went_down",
    "entered_collapse",
    "reflex_count",
    "estimator_latency_median_ms",
    "fr_hip_q_pearson_run",
    "perception_lost_s",
    "safe_stop_reason",
    "real_loop_overrun_pct",
    *SUPPORT_FIGURES,
)


def _mean(values: list) -> float | None:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.mean(v)) if v else None


def results_table(
    runs: list[dict[str, Any]], exps: list[Experiment], reals: tuple[str, ...]
) -> list[dict[str, Any]]:
    """One row per experiment and backend: means over seeds, counts out of N ("down": the
    robot fell or its trunk sank under 0.20 m, see :mod:`ddouble.runs.perceive`)."""
    rows = []
    for exp in exps:
        for real in reals:
            ok = [
                r
                for r in runs
                if r["experiment"] == exp.name and r["real"] == real and not r["error"]
            ]
            on = [r for r in ok if _condition(r) == "velocity"]
            off = [r for r in ok if _condition(r) == "none"]
            full = [r for r in ok if _condition(r) == "full"]
            failed = [
                r for r in runs if r["experiment"] == exp.name and r["real"] == real and r["error"]
            ]
            row: dict[str, Any] = {
                "experiment": exp.name,
                "title": exp.title,
                "real": real,
                "n": len(on),
                "failed_runs": len(failed),
            }
            for p in a1.PAPER_LEG_NAMES:
                row[f"mae_percent_{p}"] = _mean([r[f"mae_percent_{p}"] for r in on])
            row["stiffness_mae_percent"] = _mean([r["stiffness_mae_percent_mean"] for r in on])
            row["detection_latency_s"] = _mean([r["detection_latency_s"] for r in on])
            row["false_alarms"] = int(sum(r["false_alarms"] or 0 for r in on))
            row["reflex_fired"] = int(sum(1 for r in on if r["reflex_count"]))
            row["falls_with_reflex"] = int(sum(1 for r in on if r["went_down"]))
            # Runs the perception watchdog stopped (late estimates: see real_loop_ms).
            row["safe_stops"] = int(
                sum(1 for r in on + off + full if r.get("perception_lost_s") is not None)
            )
            row["n_runs"] = len(on) + len(off) + len(full)
            row["n_without_reflex"] = len(off)
            row["falls_without_reflex"] = (
                int(sum(1 for r in off if r["went_down"])) if off else None
            )
            row["n_full_reflex"] = len(full)
            row["falls_with_full_reflex"] = (
                int(sum(1 for r in full if r["went_down"])) if full else None
            )
            # The full reflex on rigid ground must not act: runs where it fired at all.
            row["full_reflex_fired"] = (
                int(sum(1 for r in full if r.get("reflex_count") or r.get("support_braces")))
                if full
                else None
            )
            rows.append(row)
    return rows


def _f(x: Any, digits: int = 2) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def table_markdown(table: list[dict[str, Any]]) -> str:
    """The results table (Markdown)."""
    head = (
        "| experiment | real | N | MAE % FL | FR | BL | BR | k̂ MAE % | detection s | "
        "false alarms | reflex fired | down with reflex | down without reflex | "
        "down with full reflex | safe stops |"
    )
    lines = [head, "|" + "---|" * 15]
    for r in table:
        without = (
            f"{r['falls_without_reflex']}/{r['n_without_reflex']}" if r["n_without_reflex"] else "–"
        )
        n_full = r.get("n_full_reflex") or 0
        full = f"{r['falls_with_full_reflex']}/{n_full}" if n_full else "–"
        lines.append(
            f"| {r['title']} | {r['real']} | {r['n']} | "
            + " | ".join(_f(r[f"mae_percent_{p}"]) for p in a1.PAPER_LEG_NAMES)
            + f" | {_f(r['stiffness_mae_percent'])} | {_f(r['detection_latency_s'])} | "
            f"{r['false_alarms']} | {r['reflex_fired']}/{r['n']} | "
            f"{r['falls_with_reflex']}/{r['n']} | {without} | {full} | "
            f"{r.get('safe_stops', 0)}/{r.get('n_runs', r['n'])} |"
        )
    return "\n".join(lines) + "\n"


def write_suite_report(
    out: Path,
    table: list[dict[str, Any]],
    runs: list[dict[str, Any]],
    effect: dict[str, Any] | None = None,
) -> Path:
    """``report.html`` of the suite: the table and a link to every run's report."""
    import html

    from ddouble.report.html import grid_table, write_report

    header = [
        "experiment",
        "real",
        "N",
        *a1.PAPER_LEG_NAMES,
        "k̂ MAE %",
        "detection s",
        "false alarms",
        "reflex fired",
        "down (reflex)",
        "down (no reflex)",
        "down (full reflex)",
        "safe stops",
    ]
    rows = [
        [
            r["title"],
            r["real"],
            r["n"],
            *(r[f"mae_percent_{p}"] for p in a1.PAPER_LEG_NAMES),
            r["stiffness_mae_percent"],
            r["detection_latency_s"],
            r["false_alarms"],
            f"{r['reflex_fired']}/{r['n']}",
            f"{r['falls_with_reflex']}/{r['n']}",
            f"{r['falls_without_reflex']}/{r['n_without_reflex']}"
            if r["n_without_reflex"]
            else "–",
            f"{r['falls_with_full_reflex']}/{r['n_full_reflex']}"
            if r.get("n_full_reflex")
            else "–",
            f"{r.get('safe_stops', 0)}/{r.get('n_runs', r['n'])}",
        ]
        for r in table
    ]
    links = "".join(
        f"<li><a href='{html.escape(r['folder'])}/report.html'>{html.escape(r['folder'])}</a>"
        + (f" — failed: {html.escape(r['error'])}" if r["error"] else "")
        + "</li>"
        for r in runs
    )
    return write_report(
        out / "report.html",
        "ddouble — experiment suite",
        [
            ("Results (MAE % of Ĉ per foot; counts out of N seeds)", grid_table(header, rows)),
            *(
                [
                    (
                        "The real robot's loop without and with the estimator (flat ground)",
                        grid_table(
                            ["figure", "without estimator", "with estimator"],
                            [[k, effect["without"][k], effect["with"][k]] for k in effect["with"]],
                        ),
                    )
                ]
                if effect
                else []
            ),
            ("Runs", f"<ul>{links}</ul>"),
        ],
        intro="Each run: simulated real robot on the scenario's true terrain, the double on its "
        "ideal world, the time synchronizer, the online estimator and the reflex, as separate "
        "processes over localhost sockets.",
    )
