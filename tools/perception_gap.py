"""Compare reality-gap approaches: choose on the selection sets, then judge on the benchmark.

Usage (``make perception-gap`` runs it on the recipes of the Makefile)::

    python tools/perception_gap.py --model NAME=CHECKPOINT ... \\
        --select data/select/randomized data/select/rigid ... --out runs/perception_gap

1. **Selection** (validation data only).  Every model is scored on the selection datasets
   (collected from the training protocols with seeds no training set uses; no model trains
   on them, which is checked against each card's seen trial hashes) for each reflex
   confirmation time of ``--confirm-ms``.  The rule, fixed before any figure was seen:
   fewest *safety errors* — reflexes fired on rigid ground plus soft trials where no reflex
   fires — then the lowest mean Table-1 MAE over the soft trials, then the shorter
   confirmation.  That picks one confirmation time per model and one model overall.
2. **Judgement**: every model, at its chosen confirmation time, on the frozen held-out
   benchmark (both engines), printed side by side.  The benchmark chooses nothing.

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

from ddouble.data.datasets import entry_trial_hash, load_dataset
from ddouble.io.summary import write_summary
from ddouble.perception.checkpoint import load_model
from ddouble.perception.evaluate import format_figure
from ddouble.perception.windows import load_trials
from ddouble.runs.perception_benchmark import (
    BenchmarkConfig,
    benchmark_figures,
    run_benchmark,
)

RULE = (
    "fewest safety errors on the selection sets (reflexes on rigid ground + soft trials "
    "without a reflex), then the lowest mean soft MAE %, then the shorter confirmation"
)


def _soft_mae(fig: dict[str, Any]) -> float:
    cells = [fig["mae_pct"][k]["all"] for k in ("collapsible", "semi") if k in fig["mae_pct"]]
    return float(np.mean(cells)) if cells else math.nan


def select_figures(est, datasets: list[str], confirm_s: float) -> dict[str, Any]:
    """One model's figures on the union of the selection datasets."""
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
    fig = benchmark_figures(trials, estimates, est.spec.first_index, confirm_s=confirm_s)
    soft = fig["soft_reflex"]
    return {
        "confirm_s": confirm_s,
        "rigid_reflexes": fig["rigid"]["reflexes"],
        "rigid_false_alarm_pct": fig["rigid"]["false_alarm_pct"],
        "soft_trials_without_reflex": len(soft["without_reflex"]),
        "soft_trials": soft["trials"],
        "safety_errors": fig["rigid"]["reflexes"] + len(soft["without_reflex"]),
        "soft_mae_pct": _soft_mae(fig),
        "reflex_latency_ms": soft["median_latency_ms"],
        "trials": len(trials),
    }


def _key(row: dict[str, Any]) -> tuple[float, float, float]:
    return (row["safety_errors"], row["soft_mae_pct"], row["confirm_s"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", action="append", required=True, metavar="NAME=CHECKPOINT")
    ap.add_argument("--select", nargs="+", required=True, metavar="DIR")
    ap.add_argument("--confirm-ms", default="0,20,40,60,80", help="confirmation times, ms")
    ap.add_argument("--benchmark-data", default="data/benchmark")
    ap.add_argument("--out", default="runs/perception_gap")
    args = ap.parse_args(argv)
    models = dict(m.split("=", 1) for m in args.model)
    grid = [float(x) / 1e3 for x in args.confirm_ms.split(",")]
    console = Console()

    selection: dict[str, list[dict[str, Any]]] = {}
    for name, path in models.items():
        est = load_model(path)
        selection[name] = [select_figures(est, args.select, c) for c in grid]
        console.print(f"selection: scored {name}", style="dim")
    chosen = {name: min(rows, key=_key) for name, rows in selection.items()}
    best = min(chosen, key=lambda n: _key(chosen[n]))

    t = Table(title="Selection sets (validation only): each model at its chosen confirmation")
    for col in (
        "model",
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
            f"{r['confirm_s'] * 1e3:.0f}",
            str(r["rigid_reflexes"]),
            format_figure(r["rigid_false_alarm_pct"], 2),
            f"{r['soft_trials_without_reflex']}/{r['soft_trials']}",
            str(r["safety_errors"]),
            format_figure(r["soft_mae_pct"], 2),
            format_figure(r["reflex_latency_ms"], 0),
        )
    console.print(t)

    bench: dict[str, Any] = {}
    for name, path in models.items():
        cfg = BenchmarkConfig(
            model=path,
            out=str(Path(args.out) / "benchmark" / name),
            data=args.benchmark_data,
            collect=False,
            reflex_confirm_s=chosen[name]["confirm_s"],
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
    write_summary(
        args.out,
        {
            "rule": RULE,
            "selection_sets": args.select,
            "confirm_grid_s": grid,
            "selection": selection,
            "chosen_confirm_s": {n: r["confirm_s"] for n, r in chosen.items()},
            "chosen_model": best,
            "models": models,
            "benchmark": {
                n: {k: s[k] for k in ("engines", "reflex_confirm_s", "provenance")}
                for n, s in bench.items()
            },
        },
    )
    console.print(f"chosen on the selection sets: {best}; wrote {args.out}/summary.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
