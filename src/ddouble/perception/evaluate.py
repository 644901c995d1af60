"""Evaluation (``ddouble evaluate``): the paper's Table 1 and more, Figs. 4 and 7.

For every model, on the evaluation trials (by default every trial of the dataset that none
of the models saw in training or validation: the test split of the dataset they were trained
on, every trial of another one):

* **MAE %** ``100 · mean |C_gt − Ĉ|`` per trial kind (collapsible / semi) and foot, pooled
  over every sample of those trials from sample 25 on (the first with a full 0.5 s window;
  all models are scored on the same samples).  Table 1 reports FR and BR (code RR).
* **inference time** per estimate of all four feet, one thread: normalisation, the forward
  pass(es) and the clamp from a raw window (4 per-foot windows in one batch for the paper
  models, one whole-robot window for ours); median over repeats, ms.
* **false-alarm rate**: share of samples (all feet) with Ĉ ≥ 0.2 where C_gt = 0.
* **detection latency**: for each (trial, foot) whose C_gt exceeds 0.02 (the first contact
  with soft ground: onset) and later reaches the 0.2 threshold (ground that *should*
  trigger the reflex), time from the onset to the first upward crossing of Ĉ ≥ 0.2 at or
  after it (:mod:`ddouble.perception.detection`); median over those events (a missed
  detection counts as infinitely late).  An estimate already ≥ 0.2 before the onset is an
  *early alarm*: counted (``early_alarms``), not timed, never a 0 ms detection.

Trials are recognised by their trial hash (:func:`ddouble.data.datasets.trial_hash`: what
defines them, not the dataset's checksum) against the card's ``seen_trial_hashes``: a trial
a model saw in training or validation is never scored silently.  ``--split auto`` leaves
them out (``trials_seen_excluded`` in the summary); any other selection that holds one is
refused unless ``exclude_seen`` (``--exclude-seen``) scores only the unseen ones.  A card
without trial hashes (trained before they existed) cannot be checked: its training and
validation trial ids are matched by name on a dataset of the same protocol, and the summary
says its provenance is unknown (``provenance_unknown``).

Outputs ``summary.json``, ``fig7_estimates.png`` and ``fig4_discrepancy.png``; the Markdown
Table 1 (``table.md``) is rendered from the summary by
:func:`ddouble.report.markdown.write_table1_markdown`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ddouble.data.datasets import entry_trial_hash
from ddouble.io.config import check, positive_int
from ddouble.io.summary import write_summary
from ddouble.perception.checkpoint import load_model
from ddouble.perception.detection import EVENT_THRESHOLD, first_upward_crossing
from ddouble.perception.estimator import Estimator
from ddouble.perception.windows import Trial, features, load_trials
from ddouble.robot import a1_constants as a1

PAPER_TABLE1 = {
    "cnn": {"FR_col": 7.06, "FR_semi": 2.65, "BR_col": 0.10, "BR_semi": 2.95, "ms": 2.51},
    "gru": {"FR_col": 14.42, "FR_semi": 3.27, "BR_col": 5.29, "BR_semi": 4.72, "ms": 20.1},
    "rnn": {"FR_col": 6.40, "FR_semi": 4.08, "BR_col": 0.16, "BR_semi": 2.88, "ms": 7.18},
}
#: The paper's real-world MAE % (CNN) per experiment and foot (the rigid step's foot is not
#: given: ``any``).
PAPER_REAL_WORLD = {
    "flat_collapsible": {"FR": 6.9},
    "flat_semi": {"FR": 2.87, "BR": 1.03},
    "incline_semi": {"FR": 2.5, "BR": 4.88},
    "semi_step": {"FR": 3.76, "BR": 3.08},
    "rigid_step": {"any": 0.34},
}
PAPER_LEGS = a1.PAPER_LEG_NAMES  # FL, FR, BL, BR in code order
KINDS = ("collapsible", "semi", "rigid")


@dataclass(frozen=True, kw_only=True)
class EvalConfig:
    """Evaluation settings.

    Attributes:
        models: checkpoint paths.
        data: dataset folder.
        out: output folder.
        split: ``auto`` (the models' test trials if the dataset is theirs, else all),
            ``test`` (require the models' test trials) or ``all``.
        threshold: detection / false-alarm threshold on Ĉ.
        onset: C_gt above which a foot is on soft ground.
        timing_repeats: timed estimates per model.
        figures: write the PNG figures.
        split_from: a checkpoint whose test trials of this dataset are scored (overrides
            ``split``), so that models trained elsewhere are scored on the same trials.
        exclude_seen: score only the selected trials no model saw in training or validation
            (instead of refusing a selection that holds one).
    """

    models: list[str]
    data: str
    out: str
    split: str = "auto"
    threshold: float = EVENT_THRESHOLD
    onset: float = 0.02
    timing_repeats: int = 2000
    figures: bool = True
    split_from: str | None = None
    exclude_seen: bool = False

    def __post_init__(self) -> None:
        check(bool(self.models), self, "models", "at least one checkpoint", self.models)
        check(self.split in ("auto", "test", "all"), self, "split", "auto, test or all", self.split)
        positive_int(self, "timing_repeats")
        check(0.0 < self.threshold <= 1.0, self, "threshold", "in (0, 1]", self.threshold)
        check(0.0 <= self.onset < 1.0, self, "onset", "in [0, 1)", self.onset)


class EvaluationError(ValueError):
    """Models and dataset cannot be evaluated together; the message says why."""


def _labels(estimators: list[Estimator], paths: list[str]) -> list[str]:
    names = [e.name for e in estimators]
    if len(set(names)) == len(names):
        return names
    return [f"{e.name} ({Path(p).name})" for e, p in zip(estimators, paths, strict=True)]


def dataset_card(est: Estimator, checksum: str) -> dict[str, Any] | None:
    """The entry of a model card's ``datasets`` whose manifest checksum is ``checksum``."""
    for d in est.card.get("datasets", []):
        if d.get("checksum") == checksum:
            return d
    return None


#: The provenance of a card with trial hashes, and of one without.
PROVENANCE_HASHES = "trial hashes"
PROVENANCE_UNKNOWN = (
    "unknown: the card has no trial hashes; its training and validation trials are matched "
    "by trial id only, on datasets of the same protocol"
)


def seen_trials(est: Estimator, dataset) -> tuple[set[str], str]:
    """The ids of ``dataset``'s trials that ``est`` saw in training or validation, and how
    that is known (:data:`PROVENANCE_HASHES` or :data:`PROVENANCE_UNKNOWN`)."""
    seen = est.card.get("seen_trial_hashes")
    if isinstance(seen, dict):
        hashes = set(seen.get("train", [])) | set(seen.get("val", []))
        ids = {e["trial_id"] for e in dataset.trials if entry_trial_hash(e) in hashes}
        return ids, PROVENANCE_HASHES
    protocol = dataset.manifest.get("config", {}).get("protocol")
    named: set[str] = set()
    for d in est.card.get("datasets", []):
        if d.get("checksum") == dataset.checksum or d.get("protocol") == protocol:
            named |= set(d.get("train_trials", [])) | set(d.get("val_trials", []))
    return {e["trial_id"] for e in dataset.trials if e["trial_id"] in named}, PROVENANCE_UNKNOWN


def _test_trials(est: Estimator, dataset) -> set[str] | None:
    """The ids of ``dataset``'s trials in ``est``'s test split (None: not its dataset)."""
    if "test_trial_hashes" in est.card:
        hashes = set(est.card["test_trial_hashes"])
        ids = {e["trial_id"] for e in dataset.trials if entry_trial_hash(e) in hashes}
        return ids or None
    card = dataset_card(est, dataset.checksum)
    return set(card["test_trials"]) if card is not None else None


def select_trials(estimators: list[Estimator], dataset, split: str) -> tuple[list[str], str]:
    """The evaluation trial ids and a note on how they were chosen.

    ``auto``: every trial none of the models saw in training or validation
    (:func:`seen_trials`; on the models' dataset, their test split); ``test``: the models'
    test trials of this dataset (intersection if their splits differ), required;
    ``all``: every trial.  :func:`evaluate` then refuses any seen trial left in the selection.

    Raises:
        EvaluationError: ``test`` for a model not trained on the dataset, a bad ``split``, or
            models without a common test trial; ``auto`` when every trial was seen.
    """
    ids_all = [e["trial_id"] for e in dataset.trials]
    if split == "all":
        return ids_all, "all trials of the dataset"
    if split not in ("auto", "test"):
        raise EvaluationError(f"split must be auto, test or all, got {split!r}")
    if split == "auto":
        seen = set().union(*(seen_trials(e, dataset)[0] for e in estimators))
        unseen = [i for i in ids_all if i not in seen]
        if not unseen:
            raise EvaluationError(
                f"every trial of {dataset.root} was seen by the models in training or validation"
            )
        if not seen:
            return ids_all, "all trials (a dataset the models were not trained on)"
        return unseen, (
            f"the trials none of the models saw in training or validation "
            f"({len(unseen)} of {len(ids_all)})"
        )
    tests = [_test_trials(e, dataset) for e in estimators]
    same = [t is not None for t in tests]
    if not all(same):
        if split == "test":
            bad = [e.name for e, s in zip(estimators, same, strict=True) if not s]
            raise EvaluationError(
                f"models {bad} were trained on another dataset (manifest checksum differs "
                f"from {dataset.root}); their test split does not apply (use --split all)"
            )
        return ids_all, "all trials (a dataset the models were not trained on)"
    common = set.intersection(*(t for t in tests if t is not None))
    if not common:
        raise EvaluationError("the models share no test trial (different split seeds?)")
    note = "the models' test split"
    if any(t != common for t in tests if t is not None):
        note += " (intersection: the models' splits differ)"
    return [i for i in ids_all if i in common], note


def estimate_times_s(est: Estimator, window: np.ndarray, repeats: int, warmup: int) -> np.ndarray:
    """Wall times (s) of ``repeats`` four-foot :meth:`Estimator.estimate` calls on one
    thread, after ``warmup`` untimed calls (the one timing loop of evaluate and bench)."""
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for _ in range(warmup):
            est.estimate(window)
        ts = np.empty(repeats)
        for k in range(repeats):
            t0 = time.perf_counter()
            est.estimate(window)
            ts[k] = time.perf_counter() - t0
    finally:
        torch.set_num_threads(prev)
    return ts


def time_inference(est: Estimator, window: np.ndarray, repeats: int = 2000) -> dict[str, float]:
    """Wall time of one four-foot estimate (ms), one thread: median, p90 and forward only."""
    ts = estimate_times_s(est, window, repeats, max(20, repeats // 20))
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        xb = torch.from_numpy(est.normalizer.apply(window if window.ndim == 3 else window[None]))
        tf = np.empty(repeats)
        with torch.inference_mode():
            for k in range(repeats):
                t0 = time.perf_counter()
                est.model(xb)
                tf[k] = time.perf_counter() - t0
    finally:
        torch.set_num_threads(prev)
    return {
        "median_ms": float(np.median(ts) * 1e3),
        "p90_ms": float(np.percentile(ts, 90) * 1e3),
        "forward_median_ms": float(np.median(tf) * 1e3),
    }


def mae_pct(c_gt: np.ndarray, c_hat: np.ndarray) -> float:
    """Mean absolute error of Ĉ against C_gt, % (NaN for no samples)."""
    return float(100.0 * np.mean(np.abs(c_gt - c_hat))) if c_gt.size else float("nan")


def score_model(
    trials: list[Trial],
    estimates: dict[str, np.ndarray],
    start: int,
    threshold: float = EVENT_THRESHOLD,
    onset: float = 0.02,
) -> dict[str, Any]:
    """Accuracy figures of one model's estimates (``estimates[trial_id]``: (T, 4) Ĉ)."""
    mae: dict[str, dict[str, float]] = {}
    mae_fr_lead: dict[str, dict[str, float]] = {}
    for kind in KINDS:
        sel = [t for t in trials if t.kind == kind]
        if not sel:
            continue
        gt = [t.c_gt[start:] for t in sel]
        est = [estimates[t.trial_id][start:] for t in sel]
        g, e = np.concatenate(gt), np.concatenate(est)
        mae[kind] = {leg: mae_pct(g[:, i], e[:, i]) for i, leg in enumerate(PAPER_LEGS)}
        mae[kind]["all"] = mae_pct(g, e)
        fr = [k for k, t in enumerate(sel) if t.lead == "FR"]
        if fr:
            g2 = np.concatenate([gt[k] for k in fr])
            e2 = np.concatenate([est[k] for k in fr])
            mae_fr_lead[kind] = {
                leg: mae_pct(g2[:, i], e2[:, i]) for i, leg in enumerate(PAPER_LEGS)
            }
    g = np.concatenate([t.c_gt[start:] for t in trials])
    e = np.concatenate([estimates[t.trial_id][start:] for t in trials])
    rigid = g <= 0.0
    false_alarm = float(100.0 * np.mean(e[rigid] >= threshold)) if rigid.any() else float("nan")
    events = []
    for t in trials:
        c, chat = t.c_gt, estimates[t.trial_id]
        for i in range(a1.N_LEGS):
            on = np.flatnonzero(c[:, i] > onset)
            on = on[on >= start]
            if not len(on) or c[on[0] :, i].max() < threshold:
                continue
            hit, early = first_upward_crossing(chat[:, i] >= threshold, int(on[0]))
            latency: float | None = math.inf  # missed
            if early:
                latency = None
            elif hit is not None:
                latency = float(t.time_s[hit] - t.time_s[on[0]]) * 1e3
            events.append(
                {
                    "trial": t.trial_id,
                    "kind": t.kind,
                    "foot": PAPER_LEGS[i],
                    "latency_ms": latency,
                    "early_alarm": early,
                }
            )
    timed = [ev for ev in events if not ev["early_alarm"]]
    lat = np.array([ev["latency_ms"] for ev in timed])
    by_kind = {}
    for kind in KINDS:
        lk = np.array([ev["latency_ms"] for ev in timed if ev["kind"] == kind])
        if len(lk):
            by_kind[kind] = float(np.median(lk))
    return {
        "mae_pct": mae,
        "mae_pct_fr_lead_trials": mae_fr_lead,
        "false_alarm_pct": false_alarm,
        "rigid_samples": int(rigid.sum()),
        "detection": {
            "median_latency_ms": float(np.median(lat)) if len(lat) else float("nan"),
            "median_latency_ms_by_kind": by_kind,
            "events": len(events),
            "early_alarms": len(events) - len(timed),
            "missed": int(np.sum(~np.isfinite(lat))),
            "per_event": events,
        },
    }


def _pick(trials: list[Trial], kind: str) -> Trial | None:
    sel = [t for t in trials if t.kind == kind]
    fr = [t for t in sel if t.lead == "FR"]
    return (fr or sel or [None])[0]


def _before_soft_ground(trial: Trial) -> Trial | None:
    """The part of a trial before any foot touches soft ground (a rigid-ground stand-in for
    Fig. 4 when a dataset, like the paper's, has no rigid-only trial)."""
    soft = np.flatnonzero((trial.c_gt > 0).any(axis=1))
    end = int(soft[0]) if len(soft) else len(trial)
    if end < 2:
        return None
    return Trial(
        f"{trial.trial_id}[0:{trial.time_s[end - 1]:.2f} s]",
        "rigid",
        "",
        trial.family,
        trial.time_s[:end],
        trial.disc[:end],
        trial.c_gt[:end],
    )


def evaluate(cfg: EvalConfig) -> dict[str, Any]:
    """Evaluate checkpoints on a dataset; write the summary and figures, return the summary."""
    from ddouble.data.datasets import load_dataset

    if not cfg.models:
        raise EvaluationError("no model to evaluate")
    estimators = [load_model(p) for p in cfg.models]
    labels = _labels(estimators, cfg.models)
    ds = load_dataset(cfg.data)
    if cfg.split_from:
        ref = _test_trials(load_model(cfg.split_from), ds)
        if ref is None:
            raise EvaluationError(f"{cfg.split_from} was not trained on {cfg.data}")
        ids = [e["trial_id"] for e in ds.trials if e["trial_id"] in ref]
        note = f"the test split of {cfg.split_from}"
    else:
        ids, note = select_trials(estimators, ds, cfg.split)
    seen = {label: seen_trials(est, ds) for label, est in zip(labels, estimators, strict=True)}
    all_seen = set().union(*(s for s, _ in seen.values()))
    excluded = [i for i in ids if i in all_seen]
    if excluded:
        if not cfg.exclude_seen:
            shown = ", ".join(excluded[:6]) + (", …" if len(excluded) > 6 else "")
            raise EvaluationError(
                f"{len(excluded)} of the {len(ids)} trials to score were seen by the model(s) "
                f"in training or validation ({shown}); refusing to score them "
                "(--exclude-seen scores only the unseen ones)"
            )
        ids = [i for i in ids if i not in all_seen]
        if not ids:
            raise EvaluationError("every selected trial was seen in training or validation")
        note += f"; {len(excluded)} trials seen in training or validation excluded"
    if cfg.split == "auto" and not cfg.split_from:
        excluded = [e["trial_id"] for e in ds.trials if e["trial_id"] in all_seen]
    trials = load_trials(ds, ids)
    start = max(e.spec.first_index for e in estimators)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    all_estimates: dict[str, dict[str, np.ndarray]] = {}
    for label, est in zip(labels, estimators, strict=True):
        estimates = {t.trial_id: est.estimate_trial(t) for t in trials}
        all_estimates[label] = estimates
        scores = score_model(trials, estimates, start, cfg.threshold, cfg.onset)
        ref = trials[0]
        window = est.latest_window(features(ref, est.spec), len(ref) - 1)
        scores["inference"] = time_inference(est, window, cfg.timing_repeats)
        scores["parameters"] = est.card.get("parameters")
        scores["checkpoint"] = str(cfg.models[labels.index(label)])
        scores["epochs_run"] = est.card.get("metrics", {}).get("epochs_run")
        scores["train_time_s"] = est.card.get("metrics", {}).get("train_time_s")
        scores["trained_on_this_dataset"] = bool(seen[label][0]) or (
            dataset_card(est, ds.checksum) is not None
        )
        scores["provenance"] = seen[label][1]
        results[label] = scores
    summary = {
        "dataset": str(cfg.data),
        "dataset_checksum": ds.checksum,
        "trials": ids,
        "trial_selection": note,
        "trials_seen_excluded": excluded,
        "provenance_unknown": [k for k, (_, how) in seen.items() if how != PROVENANCE_HASHES],
        "scored_from_sample": start,
        "threshold": cfg.threshold,
        "onset": cfg.onset,
        "models": results,
        "paper_table1": PAPER_TABLE1,
    }
    write_summary(out, summary)
    if cfg.figures:
        from ddouble.perception import figures

        col, semi = _pick(trials, "collapsible"), _pick(trials, "semi")
        chosen = [t for t in (col, semi) if t is not None]
        if chosen:
            shown = {
                k: {t.trial_id: v[t.trial_id] for t in chosen} for k, v in all_estimates.items()
            }
            figures.plot_estimates(chosen, shown, out / "fig7_estimates.png")
            summary["fig7_trials"] = [t.trial_id for t in chosen]
        every = load_trials(ds)
        picks = {
            "rigid": _pick(every, "rigid"),
            "semi": _pick(every, "semi"),
            "collapsible": _pick(every, "collapsible"),
        }
        if picks["rigid"] is None and picks["semi"] is not None:
            picks["rigid"] = _before_soft_ground(picks["semi"])
        figures.plot_discrepancy_image(picks, out / "fig4_discrepancy.png")
        summary["fig4_trials"] = {k: (v.trial_id if v else None) for k, v in picks.items()}
        write_summary(out, summary)
    return summary


def format_figure(x: float | None, digits: int = 2) -> str:
    """A figure of Table 1 with ``digits`` decimals: "–" for none/NaN, "missed" for inf."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if isinstance(x, float) and math.isinf(x):
        return "missed"
    return f"{x:.{digits}f}"


def table1_mae_cells(mae_pct: dict[str, dict[str, float]]) -> list[str]:
    """Table 1's four MAE % cells of one model (:func:`score_model`'s ``mae_pct``): FR
    collapsible, FR semi, BR collapsible, BR semi, formatted by :func:`format_figure`."""
    cells = (("collapsible", "FR"), ("semi", "FR"), ("collapsible", "BR"), ("semi", "BR"))
    return [format_figure(mae_pct.get(kind, {}).get(leg)) for kind, leg in cells]


def print_report(summary: dict[str, Any]) -> None:
    """Print Table 1 and the reflex figures (rich)."""
    from rich.console import Console
    from rich.table import Table

    console = Console()
    t = Table(title="Table 1 — MAE % (test trials), inference ms (1 thread, 4 feet)")
    for col in ("model", "params", "FR col.", "FR semi", "BR col.", "BR semi", "ms"):
        t.add_column(col, justify="left" if col == "model" else "right")
    for label, r in summary["models"].items():
        t.add_row(
            label,
            f"{r['parameters']:,}",
            *table1_mae_cells(r["mae_pct"]),
            format_figure(r["inference"]["median_ms"], 3),
        )
    for name, p in PAPER_TABLE1.items():
        t.add_row(
            f"paper {name.upper()}",
            "",
            f"{p['FR_col']:.2f}",
            f"{p['FR_semi']:.2f}",
            f"{p['BR_col']:.2f}",
            f"{p['BR_semi']:.2f}",
            f"{p['ms']:.2f}",
        )
    console.print(t)
    r2 = Table(title=f"Reflex figures (Ĉ ≥ {summary['threshold']})")
    cols = ("model", "false alarms %", "median latency ms", "events", "early", "missed")
    for col in (*cols, "all-feet MAE"):
        r2.add_column(col, justify="left" if col == "model" else "right")
    for label, r in summary["models"].items():
        d = r["detection"]
        allm = ", ".join(f"{k[:4]} {format_figure(v['all'])}" for k, v in r["mae_pct"].items())
        r2.add_row(
            label,
            format_figure(r["false_alarm_pct"], 3),
            format_figure(d["median_latency_ms"], 0),
            str(d["events"]),
            str(d.get("early_alarms", "–")),
            str(d["missed"]),
            allm,
        )
    console.print(r2)
    console.print(f"trials: {summary['trial_selection']}")
    if summary.get("trials_seen_excluded"):
        console.print(
            f"{len(summary['trials_seen_excluded'])} trials seen in training or validation "
            "were not scored"
        )
    for label in summary.get("provenance_unknown", []):
        console.print(
            f"[yellow]{label}: provenance cannot be checked (card without trial hashes; "
            "seen trials matched by trial id only)[/yellow]"
        )
