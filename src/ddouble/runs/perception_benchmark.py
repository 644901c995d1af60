"""The frozen held-out perception benchmark: collect the suite once, score a model many times.

The suite is :mod:`ddouble.data.benchmark_suite` (both real sides: PyBullet with the real
robot's imperfections, and MuJoCo, never used for training).  :func:`run_benchmark`

1. collects each engine's trials with :func:`ddouble.runs.collect.collect` into
   ``<data>/<engine>/`` (manifest, trial hashes, content checksums): a trial already there
   with the right trial hash and checksum is a cache hit, so only the first run simulates;
2. refuses a model that saw any benchmark trial (its card's ``seen_trial_hashes``);
3. scores the model on every trial of each engine (:func:`benchmark_figures`): Table 1 (MAE %
   per kind and foot, :func:`ddouble.perception.evaluate.score_model`), MAE per layout family,
   false alarms as a % of the rigid trials' samples, reflexes fired on rigid ground (the
   reflex's hold counted: one episode once), missed events, detection latency (first upward
   crossing after the onset, early alarms apart: :mod:`ddouble.perception.detection`), with
   the paper's simulation and real-world figures beside them;
4. writes ``<out>/summary.json`` and prints the tables (:func:`print_benchmark`).

CLI wiring (``ddouble benchmark perception``)::

    from ddouble.runs.perception_benchmark import BenchmarkConfig, print_benchmark, run_benchmark
    cfg = BenchmarkConfig(model=args.model, out=args.out, data=args.data,
                          engines=tuple(args.engines.split(",")), workers=args.workers,
                          collect=not args.score_only)
    summary = run_benchmark(cfg, on_progress=update)  # update(done, total, text)
    print_benchmark(summary)                         # or print summary_text(summary) (--json)

with ``--model`` (default ``models/default.safetensors``), ``--out`` (default
``runs/benchmark/perception``), ``--data`` (default ``data/benchmark``), ``--engines``
(default ``pybullet,mujoco``), ``--workers`` (0: all cores), ``--score-only`` (never
simulate: refuse a missing trial); errors are ``ValueError`` / ``DatasetError`` (one line).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ddouble.control.command_mux import MuxConfig, ReflexTrigger
from ddouble.data.benchmark_suite import (
    ENGINES,
    N_TRIALS,
    NAMESPACE,
    PROTOCOLS,
    SUITE_SHA256,
    suite_sha256,
)
from ddouble.data.datasets import DatasetError, entry_trial_hash, load_dataset
from ddouble.io.summary import write_summary
from ddouble.perception.detection import EVENT_THRESHOLD
from ddouble.perception.evaluate import (
    PAPER_LEGS,
    PAPER_REAL_WORLD,
    PAPER_TABLE1,
    format_figure,
    mae_pct,
    score_model,
    table1_mae_cells,
)
from ddouble.perception.windows import Trial, load_trials
from ddouble.runs.collect import CollectConfig, collect, protocol_specs

_MUX = MuxConfig()
#: Layout families grouped as the paper's real-world rows (family → row group).
FAMILY_GROUPS = {"step_up": "step", "step_down": "step"}
#: The paper's real-world rows: label → (group, kind) of this suite.
REAL_WORLD_ROWS = {
    "flat_collapsible": ("tile", "collapsible"),
    "flat_semi": ("tile", "semi"),
    "incline_semi": ("mat", "semi"),
    "semi_step": ("soft_step", "semi"),
    "rigid_step": ("step", "rigid"),
}


@dataclass(frozen=True, kw_only=True)
class BenchmarkConfig:
    """Benchmark settings.

    Attributes:
        model: checkpoint to score.
        out: output folder (``summary.json``).
        data: cache folder of the collected suite (``<data>/<engine>/``).
        engines: real sides to score (``pybullet``, ``mujoco``).
        workers: collection worker processes (0: all cores).
        collect: collect missing trials (False: score only; a missing trial is an error).
        threshold: C of a soft event and Ĉ of a detection and a false alarm (the 0.2
            of the reflex's specification).
        reflex_threshold: Ĉ at or above which the reflex's trigger counts a foot (the
            multiplexer's :attr:`~ddouble.control.command_mux.MuxConfig.reflex_threshold`):
            the reflexes on rigid ground and on soft trials.
        onset: C_gt above which a foot is on soft ground (latency onset).
        reflex_hold_s: the reflex's hold: a second reflex cannot fire within it.
        reflex_confirm_s: the reflex's confirmation time (:class:`ReflexTrigger`).
        trials: only the first ``trials`` of each engine (a test subset, not the suite).
        max_duration_s: cut every trial to this long (a test subset, not the suite).
    """

    model: str = "models/default.safetensors"
    out: str = "runs/benchmark/perception"
    data: str = "data/benchmark"
    engines: tuple[str, ...] = tuple(ENGINES)
    workers: int = 0
    collect: bool = True
    threshold: float = EVENT_THRESHOLD
    reflex_threshold: float = _MUX.reflex_threshold
    onset: float = 0.02
    reflex_hold_s: float = max(_MUX.reflex_hold_s, _MUX.reflex_cooldown_s)
    reflex_confirm_s: float = _MUX.reflex_confirm_s
    trials: int | None = None
    max_duration_s: float | None = None

    @property
    def is_suite(self) -> bool:
        """Whether this is the frozen suite (not a subset)."""
        return self.trials is None and self.max_duration_s is None


def reflex_times(
    c_hat: np.ndarray,
    time_s: np.ndarray,
    threshold: float,
    hold_s: float,
    start: int = 0,
    confirm_s: float = 0.0,
) -> list[float]:
    """When the reflex would fire on a trial's estimates (offline, without running it).

    Like :class:`ddouble.control.command_mux.CommandMux`: it fires at a sample where the
    :class:`~ddouble.control.command_mux.ReflexTrigger` is confirmed (a foot's Ĉ ≥
    ``threshold`` for ``confirm_s``) unless an earlier firing is less than ``hold_s`` ago
    (then it is the same episode).  Samples before ``start`` are ignored; NaN estimates are
    below the threshold.
    """
    trigger = ReflexTrigger(threshold, confirm_s)
    fired: list[float] = []
    until = -math.inf
    for k in range(start, len(c_hat)):
        t = float(time_s[k])
        if trigger.update(c_hat[k], t) and t >= until:
            fired.append(t)
            until = t + hold_s
    return fired


def benchmark_figures(
    trials: list[Trial],
    estimates: dict[str, np.ndarray],
    start: int,
    threshold: float = EVENT_THRESHOLD,
    onset: float = 0.02,
    hold_s: float = 1.2,
    confirm_s: float = 0.0,
    *,
    trigger_threshold: float | None = None,
) -> dict[str, Any]:
    """One engine's figures of one model (``estimates[trial_id]``: (T, 4) Ĉ).

    :func:`~ddouble.perception.evaluate.score_model`'s (Table 1 MAE per kind and foot, false
    alarms over every C_gt = 0 sample, detection events, latency, early alarms, missed) plus:

    * ``mae_pct_by_group``: MAE % per layout group (families, steps up/down together),
      kind and foot;
    * ``rigid``: false alarms as a % of the rigid trials' samples (all feet), the reflexes
      those trials would fire (:func:`reflex_times`), per family and per trial, and the
      rigid trials with at least one;
    * ``missed_events``: the soft events (C_gt reaching the threshold) never detected;
    * ``soft_reflex``: on the soft trials with an event, the reflex's own latency (from the
      trial's first onset to the first reflex at or after it, with the confirmation time
      ``confirm_s``) and the trials where none fires.

    ``threshold`` defines the soft events, detections and false alarms; the reflex's
    trigger counts a foot at ``trigger_threshold`` (None: ``threshold``).
    """
    base = score_model(trials, estimates, start, threshold, onset)
    groups: dict[str, dict[str, dict[str, float]]] = {}
    keys = sorted({(FAMILY_GROUPS.get(t.family, t.family), t.kind) for t in trials})
    for group, kind in keys:
        sel = [t for t in trials if FAMILY_GROUPS.get(t.family, t.family) == group]
        sel = [t for t in sel if t.kind == kind]
        g = np.concatenate([t.c_gt[start:] for t in sel])
        e = np.concatenate([estimates[t.trial_id][start:] for t in sel])
        cell = {leg: mae_pct(g[:, i], e[:, i]) for i, leg in enumerate(PAPER_LEGS)}
        cell["all"] = mae_pct(g, e)
        cell["trials"] = len(sel)
        groups.setdefault(group, {})[kind] = cell
    rigid = [t for t in trials if t.kind == "rigid"]
    alarms = samples = 0
    for t in rigid:
        e = estimates[t.trial_id][start:]
        valid = np.isfinite(e)
        alarms += int(np.sum(e[valid] >= threshold))
        samples += int(valid.sum())
    missed = [
        {k: ev[k] for k in ("trial", "kind", "foot")}
        for ev in base["detection"]["per_event"]
        if ev["latency_ms"] is not None and math.isinf(ev["latency_ms"])
    ]
    reflex = reflex_figures(
        trials,
        estimates,
        start,
        threshold=threshold,
        onset=onset,
        hold_s=hold_s,
        confirm_s=confirm_s,
        trigger=threshold if trigger_threshold is None else trigger_threshold,
    )
    base["mae_pct_by_group"] = groups
    base["rigid"] = {
        "trials": len(rigid),
        "samples": samples,
        "false_alarm_pct": 100.0 * alarms / samples if samples else float("nan"),
        **reflex["rigid"],
    }
    base["missed_events"] = missed
    base["soft_reflex"] = reflex["soft_reflex"]
    return base


def reflex_figures(
    trials: list[Trial],
    estimates: dict[str, np.ndarray],
    start: int,
    *,
    threshold: float,
    onset: float,
    hold_s: float,
    confirm_s: float,
    trigger: float,
) -> dict[str, Any]:
    """The reflex's part of :func:`benchmark_figures`, the only part that depends on the
    trigger (``trigger``, ``confirm_s``, ``hold_s``): ``rigid`` (the reflexes on the rigid
    trials, in all, per family and per trial, and the trials with one) and ``soft_reflex``
    (on the soft trials with an event, C_gt ≥ ``threshold``: the latency from the first
    onset to the first reflex at or after it, and the trials where none fires)."""
    per_trial: dict[str, int] = {}
    per_family: dict[str, int] = {}
    latencies: dict[str, float] = {}
    for t in trials:
        if t.kind == "rigid":
            n = len(
                reflex_times(estimates[t.trial_id], t.time_s, trigger, hold_s, start, confirm_s)
            )
            per_trial[t.trial_id] = n
            per_family[t.family] = per_family.get(t.family, 0) + n
            continue
        g = t.c_gt[start:]
        feet = np.flatnonzero(np.nanmax(g, axis=0) >= threshold)
        if feet.size == 0:
            continue
        first = min(int(np.flatnonzero(g[:, i] > onset)[0]) for i in feet) + start
        t_onset = float(t.time_s[first])
        # Hold 0: every confirmed sample is a firing time, so the first at or after the
        # onset is found whatever fired before it.
        times = reflex_times(estimates[t.trial_id], t.time_s, trigger, 0.0, start, confirm_s)
        after = [x for x in times if x >= t_onset - ReflexTrigger.EPS_S]
        latencies[t.trial_id] = (after[0] - t_onset) * 1e3 if after else math.inf
    values = np.array(list(latencies.values()))
    return {
        "rigid": {
            "reflexes": sum(per_trial.values()),
            "trials_with_reflex": sum(1 for n in per_trial.values() if n),
            "reflexes_by_family": per_family,
            "reflexes_by_trial": per_trial,
            "reflex_hold_s": hold_s,
        },
        "soft_reflex": {
            "trials": len(latencies),
            "without_reflex": [k for k, v in latencies.items() if math.isinf(v)],
            "median_latency_ms": float(np.median(values)) if values.size else float("nan"),
            "latency_ms_by_trial": latencies,
            "confirm_s": confirm_s,
        },
    }


def _collect_engine(
    cfg: BenchmarkConfig, engine: str, on_progress: Callable[[int, int, str], None] | None
) -> dict[str, Any]:
    """Collect (or find in the cache) one engine's trials; return the manifest and timing."""
    ccfg = CollectConfig(
        protocol=PROTOCOLS[engine],
        out_dir=str(Path(cfg.data) / engine),
        trials=cfg.trials,
        workers=cfg.workers,
        max_duration_s=cfg.max_duration_s,
    )
    specs = protocol_specs(ccfg)
    cached: list[int] = []

    def progress(done: int, total: int, text: str) -> None:
        if not cached:
            cached.append(done)
        if on_progress:
            on_progress(done, total, f"{engine}: {text}")

    t0 = time.monotonic()
    if cfg.collect:
        manifest = collect(ccfg, progress)
    else:
        manifest = load_dataset(ccfg.out_dir, verify=False).manifest
        cached.append(len(manifest["trials"]))
    have = {e["trial_id"]: entry_trial_hash(e) for e in manifest["trials"] if e["status"] == "ok"}
    wrong = [s.trial_id for s in specs if have.get(s.trial_id) != _hash(s)]
    if wrong:
        raise DatasetError(
            f"{ccfg.out_dir}: {len(wrong)} benchmark trials missing, failed or not the suite's "
            f"({', '.join(wrong[:4])}{', …' if len(wrong) > 4 else ''})"
            + ("" if cfg.collect else "; run without --score-only to collect them")
        )
    return {
        "manifest": manifest,
        "cached_trials": cached[0] if cached else 0,
        "wall_s": time.monotonic() - t0,
        "ids": [s.trial_id for s in specs],
    }


def _hash(spec) -> str:
    from ddouble.data.datasets import trial_hash

    return trial_hash(spec.to_dict())


def _check_unseen(est, hashes: set[str], model: str) -> str:
    """Refuse a model that saw a benchmark trial; return how that is known."""
    seen = est.card.get("seen_trial_hashes")
    if isinstance(seen, dict):
        overlap = hashes & (set(seen.get("train", [])) | set(seen.get("val", [])))
        if overlap:
            raise ValueError(
                f"{model} saw {len(overlap)} benchmark trials in training or validation; "
                "its benchmark figures would not be held out"
            )
        return "trial hashes: no benchmark trial seen"
    names = set()
    for d in est.card.get("datasets", []):
        names |= set(d.get("train_trials", [])) | set(d.get("val_trials", []))
        if str(d.get("protocol", "")).startswith("benchmark"):
            raise ValueError(f"{model} was trained on a benchmark dataset ({d.get('root')})")
    if any(n.startswith("bench_") for n in names):
        raise ValueError(f"{model} lists benchmark trial ids among its training trials")
    return "card without trial hashes: checked by dataset protocol and trial id"


def run_benchmark(
    config: BenchmarkConfig, on_progress: Callable[[int, int, str], None] | None = None
) -> dict[str, Any]:
    """Collect (once; cached by trial hash) and score the benchmark; write and return the
    summary (see the module docstring).

    Raises:
        ValueError: an unknown engine, or a model that saw benchmark trials.
        ModelLoadError: a missing or corrupt model (before anything is collected).
        DatasetError: a corrupt cache, or (``collect=False``) missing trials.
    """
    from ddouble.perception.checkpoint import load_model

    unknown = [e for e in config.engines if e not in ENGINES]
    if unknown or not config.engines:
        raise ValueError(f"unknown benchmark engines {unknown} (choose from {', '.join(ENGINES)})")
    load_model(config.model)  # a missing or corrupt model: refused before collecting
    collected = {e: _collect_engine(config, e, on_progress) for e in config.engines}
    t0 = time.monotonic()
    est = load_model(config.model)
    all_hashes = {entry_trial_hash(e) for c in collected.values() for e in c["manifest"]["trials"]}
    provenance = _check_unseen(est, all_hashes, config.model)
    start = est.spec.first_index
    engines: dict[str, Any] = {}
    for engine, c in collected.items():
        t1 = time.monotonic()
        ds = load_dataset(Path(config.data) / engine)
        trials = load_trials(ds, c["ids"])
        estimates = {t.trial_id: est.estimate_trial(t) for t in trials}
        scores = benchmark_figures(
            trials,
            estimates,
            start,
            config.threshold,
            config.onset,
            config.reflex_hold_s,
            config.reflex_confirm_s,
            trigger_threshold=config.reflex_threshold,
        )
        entries = {e["trial_id"]: e for e in ds.trials}
        scores["trials"] = len(trials)
        scores["trials_by_kind"] = {
            k: sum(1 for t in trials if t.kind == k) for k in ("collapsible", "semi", "rigid")
        }
        scores["real_fell"] = [i for i in c["ids"] if entries[i].get("real_fell")]
        scores["dataset"] = str(ds.root)
        scores["dataset_checksum"] = ds.checksum
        scores["collect_wall_s"] = c["wall_s"]
        scores["cached_trials"] = c["cached_trials"]
        scores["score_wall_s"] = time.monotonic() - t1
        engines[engine] = scores
    summary = {
        "benchmark": NAMESPACE,
        "frozen_suite": config.is_suite and suite_sha256() == SUITE_SHA256,
        "suite_sha256": SUITE_SHA256,
        "trials_per_engine": N_TRIALS
        if config.is_suite
        else len(collected[config.engines[0]]["ids"]),
        "model": str(config.model),
        "model_label": est.name,
        "provenance": provenance,
        "scored_from_sample": start,
        "threshold": config.threshold,
        "reflex_threshold": config.reflex_threshold,
        "onset": config.onset,
        "reflex_hold_s": config.reflex_hold_s,
        "reflex_confirm_s": config.reflex_confirm_s,
        "engines": engines,
        "paper": {"sim_table1": PAPER_TABLE1, "real_world": PAPER_REAL_WORLD},
        "wall_s": {
            "collect": sum(c["wall_s"] for c in collected.values()),
            "score": time.monotonic() - t0,
        },
    }
    write_summary(config.out, summary)
    return summary


def _paper_cell(row: str) -> str:
    p = PAPER_REAL_WORLD.get(row, {})
    return " / ".join(f"{v:.2f}" for v in p.values()) if p else "–"


def print_benchmark(summary: dict[str, Any]) -> None:
    """Print the benchmark's tables (rich): Table 1 per engine with the paper's figures,
    the real-world rows, and the reflex figures."""
    from rich.console import Console
    from rich.table import Table

    console = Console()
    engines = summary["engines"]
    paper = summary["paper"]["sim_table1"]["cnn"]
    t = Table(title=f"Perception benchmark ({summary['benchmark']}) — Table 1, MAE %")
    for col in ("", "FR col.", "FR semi", "BR col.", "BR semi", "rigid all"):
        t.add_column(col, justify="left" if not col else "right")
    for engine, r in engines.items():
        rigid = r["mae_pct"].get("rigid", {}).get("all")
        t.add_row(
            f"{summary['model_label']} on {engine}",
            *table1_mae_cells(r["mae_pct"]),
            format_figure(rigid),
        )
    t.add_row(
        "paper CNN (sim)",
        *(f"{paper[k]:.2f}" for k in ("FR_col", "FR_semi", "BR_col", "BR_semi")),
        "–",
    )
    console.print(t)
    w = Table(title="Real-world rows: MAE % FR / BR (paper: real robot)")
    w.add_column("row", justify="left")
    for engine in engines:
        w.add_column(engine, justify="right")
    w.add_column("paper", justify="right")
    for row, (group, kind) in REAL_WORLD_ROWS.items():
        cells = []
        for r in engines.values():
            m = r["mae_pct_by_group"].get(group, {}).get(kind)
            cells.append(f"{format_figure(m['FR'])} / {format_figure(m['BR'])}" if m else "–")
        w.add_row(row.replace("_", " "), *cells, _paper_cell(row))
    console.print(w)
    f = Table(
        title=f"Reflex figures (reflex at Ĉ ≥ {summary['reflex_threshold']}, confirmed "
        f"{summary.get('reflex_confirm_s', 0.0) * 1e3:.0f} ms, hold {summary['reflex_hold_s']} s)"
    )
    f.add_column("figure")
    for engine in engines:
        f.add_column(engine, justify="right")

    def row(label: str, cell) -> None:
        f.add_row(label, *(cell(r) for r in engines.values()))

    row("trials", lambda r: str(r["trials"]))
    row(
        "false alarms, % of rigid samples",
        lambda r: format_figure(r["rigid"]["false_alarm_pct"], 3),
    )
    row("false alarms, % of C_gt = 0 samples", lambda r: format_figure(r["false_alarm_pct"], 3))
    row("reflexes on rigid ground", lambda r: str(r["rigid"]["reflexes"]))
    row(
        "rigid trials with a reflex",
        lambda r: f"{r['rigid']['trials_with_reflex']}/{r['rigid']['trials']}",
    )
    row("soft events (foot, C_gt ≥ threshold)", lambda r: str(r["detection"]["events"]))
    row("missed events", lambda r: str(r["detection"]["missed"]))
    row("early alarms", lambda r: str(r["detection"]["early_alarms"]))
    row(
        "detection latency, median ms",
        lambda r: format_figure(r["detection"]["median_latency_ms"], 0),
    )
    row(
        "soft trials without a reflex",
        lambda r: (
            f"{len(r['soft_reflex']['without_reflex'])}/{r['soft_reflex']['trials']}"
            if "soft_reflex" in r
            else "–"
        ),
    )
    row(
        "reflex latency, median ms",
        lambda r: (
            format_figure(r["soft_reflex"]["median_latency_ms"], 0) if "soft_reflex" in r else "–"
        ),
    )
    row("real robot fell (trials)", lambda r: str(len(r["real_fell"])))
    console.print(f)
    console.print(
        "false alarms: samples with Ĉ ≥ threshold; detection latency: from the onset to the "
        "first upward crossing (a missed event counts as infinitely late); reflex latency: "
        "from a soft trial's first onset to its first (confirmed) reflex"
    )
    for engine, r in engines.items():
        by = ", ".join(f"{k} {v}" for k, v in r["rigid"]["reflexes_by_family"].items() if v)
        if by:
            console.print(f"{engine}: rigid reflexes by family: {by}")
    if not summary["frozen_suite"]:
        console.print("[yellow]a subset of the suite (not the frozen benchmark)[/yellow]")
    wall = summary["wall_s"]
    console.print(f"collection {wall['collect']:.0f} s, scoring {wall['score']:.1f} s")
