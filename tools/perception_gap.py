"""Compare reality-gap approaches: choose on the selection sets, then judge on the benchmark.

Usage (``make perception-gap`` runs it on the recipes of the Makefile)::

    python tools/perception_gap.py --model NAME=CHECKPOINT ... \\
        --select data/select/randomized data/select/rigid ... --out runs/perception_gap

1. **Selection** (validation data only).  Every model is scored on the selection datasets
   (collected from the training protocols with seeds no training set uses; no model trains
   on them, which is checked against each card's seen trial hashes) for each reflex
   confirmation time of ``--confirm-ms`` and each reflex threshold on Ĉ of
   ``--reflex-thresholds`` (by default the shipped one only; the soft events, detections
   and false alarms stay at C, Ĉ ≥ 0.2).  The rule, fixed before any figure was seen:
   fewest *safety errors* — reflexes fired on rigid ground plus soft trials where no
   reflex fires — then the lowest mean Table-1 MAE over the soft trials, then the shorter
   confirmation, then the higher threshold.  That picks one setting per model and one
   model overall.
2. **Judgement**: every model, at its chosen setting, on the frozen held-out
   benchmark (both engines), printed side by side.  The benchmark chooses nothing.

**Recipes trained with several seeds.**  A model named ``RECIPE@SEED`` (e.g.
``rigid_wide_more@1``) is one training seed of ``RECIPE``; a name without ``@`` is a recipe of
one seed.  One seed's figures are one draw from a spread as large as the differences between
recipes, so the rule is applied to each recipe's *mean over its seeds*: per recipe, the
confirmation time with the fewest mean safety errors, then the lowest mean soft MAE, then the
shorter time; the recipe by the same key; and, within the chosen recipe at its confirmation,
the seed with the fewest safety errors, then the lowest soft MAE (the model to ship).  With
one seed per recipe this is the per-model rule above.  The seeds' range is printed beside
each mean, and the summary says whether the chosen recipe's range overlaps the runner-up's
(``separated``: it does not).  The benchmark is judged per model and as each recipe's mean.

Writes ``<out>/summary.json`` (both stages, the choice and the rule) and prints both tables.
"""

from __future__ import annotations

import ddouble.numerics  # noqa: F401  (first: it pins the numerical kernels)

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from ddouble.control.command_mux import MuxConfig
from ddouble.data.datasets import DatasetError, entry_trial_hash, load_dataset
from ddouble.io.summary import write_summary
from ddouble.perception.checkpoint import ModelLoadError, load_model
from ddouble.perception.detection import EVENT_THRESHOLD
from ddouble.perception.evaluate import format_figure
from ddouble.perception.windows import load_trials
from ddouble.runs.perception_benchmark import (
    BenchmarkConfig,
    benchmark_figures,
    reflex_figures,
    run_benchmark,
)

RULE = (
    "fewest safety errors on the selection sets (reflexes on rigid ground + soft trials "
    "without a reflex), then the lowest mean soft MAE %, then the shorter confirmation, "
    "then the higher reflex threshold; "
    "for a recipe of several seeds (models named RECIPE@SEED) the same rule on the means "
    "over its seeds, and within the chosen recipe the seed with the fewest safety errors, "
    "then the lowest soft MAE"
)


def _soft_mae(fig: dict[str, Any]) -> float:
    cells = [fig["mae_pct"][k]["all"] for k in ("collapsible", "semi") if k in fig["mae_pct"]]
    return float(np.mean(cells)) if cells else math.nan


def selection_rows(
    est, datasets: list[str], grid: list[float], thresholds: tuple[float, ...]
) -> list[dict[str, Any]]:
    """One model's figures on the union of the selection datasets, one row per reflex
    threshold of ``thresholds`` and confirmation time of ``grid`` (s), in that order; the
    estimates are made once."""
    trials, seen = [], est.card.get("seen_trial_hashes") or {}
    seen_hashes = set(seen.get("train", [])) | set(seen.get("val", []))
    for root in datasets:
        ds = load_dataset(root)
        overlap = [e["trial_id"] for e in ds.trials if entry_trial_hash(e) in seen_hashes]
        if overlap:
            raise SystemExit(f"{root}: {len(overlap)} trials were seen in training ({overlap[:3]})")
        # Trial ids repeat across protocols (rand_00000 …): name them by their dataset.
        trials += [dataclasses.replace(t, trial_id=f"{root}:{t.trial_id}") for t in load_trials(ds)]
    estimates = {t.trial_id: est.estimate_trial(t) for t in trials}
    start = est.spec.first_index
    # Soft MAE and false alarms do not depend on the trigger: figured once.
    fig = benchmark_figures(trials, estimates, start)
    rows = []
    for threshold, confirm_s in [(h, c) for h in thresholds for c in grid]:
        reflex = reflex_figures(
            trials,
            estimates,
            start,
            threshold=EVENT_THRESHOLD,
            onset=BenchmarkConfig.onset,
            hold_s=fig["rigid"]["reflex_hold_s"],
            confirm_s=confirm_s,
            trigger=threshold,
        )
        rigid, soft = reflex["rigid"], reflex["soft_reflex"]
        rows.append(
            {
                "confirm_s": confirm_s,
                "reflex_threshold": threshold,
                "rigid_reflexes": rigid["reflexes"],
                "rigid_false_alarm_pct": fig["rigid"]["false_alarm_pct"],
                "soft_trials_without_reflex": len(soft["without_reflex"]),
                "soft_trials": soft["trials"],
                "safety_errors": rigid["reflexes"] + len(soft["without_reflex"]),
                "soft_mae_pct": _soft_mae(fig),
                "reflex_latency_ms": soft["median_latency_ms"],
                "trials": len(trials),
            }
        )
    return rows


def _key(row: dict[str, Any]) -> tuple[float, float, float, float]:
    # Last, of two settings alike in everything else, the higher reflex threshold (the
    # nearer the specification's 0.2).
    return (row["safety_errors"], row["soft_mae_pct"], row["confirm_s"], -row["reflex_threshold"])


def recipe_of(name: str) -> str:
    """``RECIPE@SEED`` → ``RECIPE``; a name without ``@`` is its own recipe."""
    return name.split("@", 1)[0]


def choose(selection: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Apply the rule to each model's rows (one per setting: reflex threshold and
    confirmation time, the same settings for every model, in the same order).

    Returns ``setting`` (model → its recipe's setting: ``confirm_s`` and
    ``reflex_threshold``), ``recipes`` (recipe → its seeds' names, the chosen setting, the
    means and ranges of safety errors and soft MAE there), ``recipe`` (the chosen recipe),
    ``model`` (its chosen seed) and ``separated`` (the chosen recipe's safety-error range
    lies below the runner-up's; None with one recipe).
    """
    settings = {
        n: [(r["reflex_threshold"], r["confirm_s"]) for r in rows] for n, rows in selection.items()
    }
    first = next(iter(settings.values()), [])
    odd = [n for n, s in settings.items() if s != first]
    if odd:
        raise ValueError(f"models scored on other settings than the rest: {', '.join(odd)}")
    groups: dict[str, list[str]] = {}
    for name in selection:
        groups.setdefault(recipe_of(name), []).append(name)
    recipes: dict[str, dict[str, Any]] = {}
    best_rows: dict[str, dict[str, Any]] = {}  # recipe → its mean row at its chosen setting
    for recipe, names in groups.items():
        means = []
        for j, row in enumerate(selection[names[0]]):
            rows = [selection[n][j] for n in names]
            means.append(
                {
                    "confirm_s": row["confirm_s"],
                    "reflex_threshold": row["reflex_threshold"],
                    "safety_errors": float(np.mean([r["safety_errors"] for r in rows])),
                    "soft_mae_pct": float(np.mean([r["soft_mae_pct"] for r in rows])),
                    "per_seed": dict(zip(names, rows, strict=True)),
                }
            )
        best = best_rows[recipe] = min(means, key=_key)
        errors = [r["safety_errors"] for r in best["per_seed"].values()]
        maes = [r["soft_mae_pct"] for r in best["per_seed"].values()]
        recipes[recipe] = {
            "seeds": names,
            "confirm_s": best["confirm_s"],
            "reflex_threshold": best["reflex_threshold"],
            "mean_safety_errors": best["safety_errors"],
            "safety_errors_range": [min(errors), max(errors)],
            "mean_soft_mae_pct": best["soft_mae_pct"],
            "soft_mae_pct_range": [min(maes), max(maes)],
        }
    ranked = sorted(recipes, key=lambda r: _key(best_rows[r]))
    chosen = ranked[0]
    per_seed = best_rows[chosen]["per_seed"]
    model = min(per_seed, key=lambda n: _key(per_seed[n]))
    separated = None
    if len(ranked) > 1:
        separated = (
            recipes[chosen]["safety_errors_range"][1] < recipes[ranked[1]]["safety_errors_range"][0]
        )
    setting = {
        n: {k: recipes[recipe_of(n)][k] for k in ("confirm_s", "reflex_threshold")}
        for n in selection
    }
    return {
        "setting": setting,
        "recipes": recipes,
        "recipe": chosen,
        "model": model,
        "separated": separated,
    }


def _at(rows: list[dict[str, Any]], setting: dict[str, float]) -> dict[str, Any]:
    return next(r for r in rows if all(r[k] == v for k, v in setting.items()))


#: The benchmark figures averaged over a recipe's seeds (per engine): name → its path in an
#: engine's figures.
_MEAN_FIGURES = {
    **{
        f"{leg}_{kind}_mae_pct": ("mae_pct", kind, leg)
        for leg in ("FR", "BR")
        for kind in ("collapsible", "semi")
    },
    "rigid_false_alarm_pct": ("rigid", "false_alarm_pct"),
    "rigid_reflexes": ("rigid", "reflexes"),
    "missed": ("detection", "missed"),
}


def _mean_benchmark(engines: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per engine, the mean over the seeds' benchmark figures of ``_MEAN_FIGURES``."""
    out: dict[str, dict[str, float]] = {}
    for engine in engines[0]:
        out[engine] = {}
        for name, path in _MEAN_FIGURES.items():
            values = []
            for e in engines:
                v: Any = e[engine]
                for k in path:
                    v = v[k]
                values.append(float(v))
            out[engine][name] = float(np.mean(values))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", action="append", required=True, metavar="NAME=CHECKPOINT")
    ap.add_argument("--select", nargs="+", required=True, metavar="DIR")
    ap.add_argument("--confirm-ms", default="0,20,40,60,80", help="confirmation times, ms")
    ap.add_argument(
        "--reflex-thresholds",
        default=f"{MuxConfig().reflex_threshold:g}",
        help="reflex thresholds on Ĉ to choose from (default: the shipped one, "
        "MuxConfig.reflex_threshold; the events stay C ≥ 0.2)",
    )
    ap.add_argument("--benchmark-data", default="data/benchmark")
    ap.add_argument("--out", default="runs/perception_gap")
    args = ap.parse_args(argv)
    bad = [m for m in args.model if "=" not in m]
    if bad:
        ap.error(f"--model takes NAME=CHECKPOINT, got {bad[0]!r}")
    models = dict(m.split("=", 1) for m in args.model)
    try:
        grid = [float(x) / 1e3 for x in args.confirm_ms.split(",")]
        thresholds = tuple(float(x) for x in args.reflex_thresholds.split(","))
    except ValueError:
        ap.error("--confirm-ms and --reflex-thresholds take comma-separated numbers")
    # Written to a log (make's, or a pipe), rich would cut the tables to 80 columns and
    # the model names with them.
    console = Console() if sys.stdout.isatty() else Console(width=150)

    selection: dict[str, list[dict[str, Any]]] = {}
    for name, path in models.items():
        est = load_model(path)
        selection[name] = selection_rows(est, args.select, grid, thresholds)
        console.print(f"selection: scored {name}", style="dim")
    choice = choose(selection)
    chosen = {n: _at(rows, choice["setting"][n]) for n, rows in selection.items()}
    best = choice["model"]

    t = Table(title="Selection sets (validation only): each model at its recipe's confirmation")
    for col in (
        "model",
        "reflex Ĉ ≥",
        "confirm ms",
        "rigid reflexes",
        "FA % rigid",
        "soft w/o reflex",
        "safety errors",
        "soft MAE %",
        "reflex latency ms",
    ):
        t.add_column(col, justify="left" if col == "model" else "right")
    for name, r in chosen.items():
        t.add_row(
            name + (" ← chosen" if name == best else ""),
            f"{r['reflex_threshold']:g}",
            f"{r['confirm_s'] * 1e3:.0f}",
            str(r["rigid_reflexes"]),
            format_figure(r["rigid_false_alarm_pct"], 2),
            f"{r['soft_trials_without_reflex']}/{r['soft_trials']}",
            str(r["safety_errors"]),
            format_figure(r["soft_mae_pct"], 2),
            format_figure(r["reflex_latency_ms"], 0),
        )
    console.print(t)
    several = any(len(g["seeds"]) > 1 for g in choice["recipes"].values())
    if several:
        rt = Table(title="Recipes: means over their seeds (range), selection sets")
        for col in ("recipe", "seeds", "reflex Ĉ ≥", "confirm ms", "safety errors", "soft MAE %"):
            rt.add_column(col, justify="left" if col == "recipe" else "right")
        for recipe, g in choice["recipes"].items():
            lo, hi = g["safety_errors_range"]
            mlo, mhi = g["soft_mae_pct_range"]
            rt.add_row(
                recipe + (" ← chosen" if recipe == choice["recipe"] else ""),
                str(len(g["seeds"])),
                f"{g['reflex_threshold']:g}",
                f"{g['confirm_s'] * 1e3:.0f}",
                f"{g['mean_safety_errors']:.2f} ({lo}–{hi})",
                f"{g['mean_soft_mae_pct']:.2f} ({mlo:.2f}–{mhi:.2f})",
            )
        console.print(rt)
        if choice["separated"] is False:
            console.print(
                "the chosen recipe's seeds overlap the runner-up's in safety errors: "
                "the difference is within the seed spread",
                style="yellow",
            )

    bench: dict[str, Any] = {}
    for name, path in models.items():
        cfg = BenchmarkConfig(
            model=path,
            out=str(Path(args.out) / "benchmark" / name),
            data=args.benchmark_data,
            collect=False,
            reflex_confirm_s=chosen[name]["confirm_s"],
            reflex_threshold=chosen[name]["reflex_threshold"],
        )
        bench[name] = run_benchmark(cfg)
    b = Table(title="Held-out benchmark (judges, chooses nothing): PyBullet | MuJoCo")
    for col in (
        "model",
        "FR col.",
        "FR semi",
        "BR col.",
        "BR semi",
        "FA % rigid",
        "rigid reflexes",
        "missed",
        "det. ms",
        "soft w/o reflex",
    ):
        b.add_column(col, justify="left" if col == "model" else "right")
    for name, s in bench.items():
        e = s["engines"]

        def both(f, e=e) -> str:
            return " | ".join(f(e[k]) for k in ("pybullet", "mujoco") if k in e)

        b.add_row(
            name,
            *(
                both(lambda r, kind=kind, leg=leg: format_figure(r["mae_pct"][kind][leg], 2))
                for leg, kind in (
                    ("FR", "collapsible"),
                    ("FR", "semi"),
                    ("BR", "collapsible"),
                    ("BR", "semi"),
                )
            ),
            both(lambda r: format_figure(r["rigid"]["false_alarm_pct"], 2)),
            both(lambda r: str(r["rigid"]["reflexes"])),
            both(lambda r: str(r["detection"]["missed"])),
            both(lambda r: format_figure(r["detection"]["median_latency_ms"], 0)),
            both(lambda r: str(len(r["soft_reflex"]["without_reflex"]))),
        )
    console.print(b)
    recipe_bench = {
        recipe: _mean_benchmark([bench[n]["engines"] for n in g["seeds"]])
        for recipe, g in choice["recipes"].items()
    }
    if several:
        mb = Table(title="Held-out benchmark, recipes' means over their seeds: PyBullet | MuJoCo")
        for col in ("recipe", "FR col.", "BR col.", "FA % rigid", "rigid reflexes", "missed"):
            mb.add_column(col, justify="left" if col == "recipe" else "right")
        for recipe, m in recipe_bench.items():

            def mean_of(key: str, m=m) -> str:
                return " | ".join(
                    format_figure(m[e][key], 2) for e in ("pybullet", "mujoco") if e in m
                )

            mb.add_row(
                recipe,
                mean_of("FR_collapsible_mae_pct"),
                mean_of("BR_collapsible_mae_pct"),
                mean_of("rigid_false_alarm_pct"),
                mean_of("rigid_reflexes"),
                mean_of("missed"),
            )
        console.print(mb)
    write_summary(
        args.out,
        {
            "rule": RULE,
            "selection_sets": args.select,
            "confirm_grid_s": grid,
            "selection": selection,
            "reflex_threshold_grid": list(thresholds),
            "chosen_confirm_s": {n: v["confirm_s"] for n, v in choice["setting"].items()},
            "chosen_reflex_threshold": {
                n: v["reflex_threshold"] for n, v in choice["setting"].items()
            },
            "chosen_model": best,
            "chosen_recipe": choice["recipe"],
            "recipes": choice["recipes"],
            "recipe_separated": choice["separated"],
            "benchmark_recipe_means": recipe_bench,
            "models": models,
            "benchmark": {
                n: {
                    k: s[k]
                    for k in ("engines", "reflex_confirm_s", "reflex_threshold", "provenance")
                }
                for n, s in bench.items()
            },
        },
    )
    console.print(f"chosen on the selection sets: {best}; wrote {args.out}/summary.json")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except (ModelLoadError, DatasetError) as exc:
        # A missing or unreadable checkpoint or dataset: its own message, in one line.
        sys.exit(f"perception_gap.py: error: {exc}")
