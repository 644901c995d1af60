"""Markdown for a person: the model card (``model.md``) and the evaluation's Table 1
(``table.md``).

The report layer renders what perception computed: :func:`model_card_markdown` a JSON model
card (:mod:`ddouble.perception.card`, as the checkpoint wrote it), :func:`table1_markdown`
the summary of :func:`ddouble.perception.evaluate.evaluate`.  The ``write_*`` functions put
them next to their source (the CLI calls them after ``train`` and ``evaluate``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ddouble.perception.checkpoint import checkpoint_paths, read_card
from ddouble.perception.evaluate import PAPER_LEGS, PAPER_TABLE1, table1_mae_cells
from ddouble.perception.evaluate import format_figure as _f

#: The file :func:`write_table1_markdown` writes into the evaluation's output folder.
TABLE1_FILE = "table.md"


def write_model_card_markdown(checkpoint: str | Path) -> Path:
    """Write the Markdown card of a checkpoint (folder or ``STEM.safetensors``) from its
    JSON card; return its path (``model.md`` / ``STEM.md``)."""
    md_path = checkpoint_paths(checkpoint)[2]
    md_path.write_text(model_card_markdown(read_card(checkpoint)))
    return md_path


def write_table1_markdown(summary: dict[str, Any], out: str | Path) -> Path:
    """Write :func:`table1_markdown` of an evaluation summary into the folder ``out``;
    return its path."""
    path = Path(out) / TABLE1_FILE
    path.write_text(table1_markdown(summary))
    return path


def model_card_markdown(card: dict[str, Any]) -> str:
    """The Markdown model card."""
    w, t = card["window"], card["training"]
    norm = card["normalization"]
    lines = [
        f"# Model card — `{card['model']}` ({card['model_class']})",
        "",
        "Estimates per-foot terrain collapsibility Ĉ ∈ [0, 1] (ground sinking / 10 cm) of a",
        "Unitree A1 from the discrepancy between the real robot and its digital double.",
        "",
        "## Model",
        "",
        f"- class `{card['model_class']}`, arguments `{json.dumps(card['model_args'])}`",
        f"- trainable parameters: **{card['parameters']:,}**",
        f"- output: {card['output']}",
        f"- weights: `{card.get('weights_file', '')}` (safetensors), "
        f"SHA-256 `{card.get('weights_sha256', '')}`",
        "- config (model class and arguments, window, normalisation, training settings): "
        "`config` in the JSON card and in the weights file's metadata",
        "",
        "## Input window",
        "",
        f"- layout `{w['layout']}`, {w['length']} samples ({w['length'] / w['rate_hz']:.2f} s"
        f" at {w['rate_hz']:g} Hz), causal (ends at the estimated sample), training stride "
        f"{w['stride']} ({w['stride'] / w['rate_hz']:.2f} s), first window end index "
        f"{w['first_index']}",
        f"- extras: {', '.join(w['extras']) or 'none'}",
        *(
            [
                f"- standing calibration: each trial's (online: each session's) mean "
                f"discrepancy over {w['calibration_s'][0]:g} ≤ t < {w['calibration_s'][1]:g} s, "
                "while the robot stands before walking, is subtracted first (the statistics "
                "below are of what is left)"
            ]
            if w.get("calibration_s")
            else []
        ),
        "",
        "| channel | mean | std |",
        "|---|---:|---:|",
    ]
    for name, mu, sd in zip(w["channels"], norm["mean"], norm["std"], strict=True):
        lines.append(f"| {name} | {mu:.5g} | {sd:.5g} |")
    lines += [
        "",
        "Normalisation statistics come from the training trials only.",
        "",
        "## Data",
        "",
        f"Each dataset is split by trial (seed {t['split_seed']}, test fraction "
        f"{t['test_fraction']}, stratified by trial kind)"
        + (
            f"; validation trials ({t['val_fraction']} of the training trials) select the "
            "early-stopping epoch"
            if t["patience"]
            else ""
        )
        + ".",
        "",
    ]
    for d in card["datasets"]:
        lines += [
            f"- dataset `{d['root']}` (protocol {d['protocol']}, {d['n_trials']} trials), "
            f"manifest checksum `{d['checksum']}`: {len(d['train_trials'])} train, "
            f"{len(d.get('val_trials', []))} validation, {len(d['test_trials'])} test trials",
            f"  - test trials: {', '.join(d['test_trials']) or 'none'}",
        ]
    if "data_checksum" in card:
        lines += [
            "",
            f"Data checksum (SHA-256 over the manifest checksums above, in this order, one per "
            f"line): `{card['data_checksum']}`.",
        ]
    lines += _ensemble_lines(card) if "members" in card else _training_lines(card)
    lines += [
        "",
        "## Reproduce",
        "",
        f"`{card.get('command', '(command not recorded)')}`",
        "",
        "Table-1 figures (per trial kind and foot, false alarms, detection latency, inference",
        "time) come from `ddouble evaluate`.",
        "",
        f"Created {card['created_utc']} with torch {card['versions']['torch']}.",
        "",
    ]
    return "\n".join(lines)


def _ensemble_lines(card: dict[str, Any]) -> list[str]:
    """The members of an ensemble card (:mod:`ddouble.perception.ensemble`)."""
    lines = [
        "",
        "## Members",
        "",
        f"Ĉ is the mean of {len(card['members'])} members' Ĉ: one recipe trained with several "
        "seeds (same data, trial split and settings).",
        "",
        "| seed | epochs run | weights of epoch | validation MAE % | reproduce |",
        "|---:|---:|---:|---:|---|",
    ]
    for m in card["members"]:
        mm = m["metrics"]
        lines.append(
            f"| {m['seed']} | {mm.get('epochs_run', '')} | {mm.get('weights_from_epoch', '')} "
            f"| {mm.get('val_window_mae_pct', float('nan')):.3f} | `{m.get('command', '')}` |"
        )
    return lines


def _training_lines(card: dict[str, Any]) -> list[str]:
    """The training section of a trained model's card."""
    m, t = card["metrics"], card["training"]
    return [
        "",
        "## Training",
        "",
        f"- Adam, lr {t['lr']:g} (constant), batch {t['batch_size']}, loss {t['loss']}, "
        f"weight decay {t['weight_decay']:g}, seed {t['seed']}, {t['threads']} CPU thread(s), "
        "deterministic algorithms",
        f"- epochs: {m['epochs_run']} run of {t['epochs']}"
        + (
            f" (early stopping, patience {t['patience']}, weights of epoch "
            f"{m['weights_from_epoch']})"
            if t["patience"]
            else ""
        ),
        f"- windows: {m['n_train_windows']:,} train, {m.get('n_val_windows', 0):,} validation"
        + (
            f", {m['n_test_windows']:,} test"
            if "n_test_windows" in m
            else f"; {m.get('n_test_trials', 0)} test trials held out (not scored by training)"
        ),
        f"- training time: {m['train_time_s']:.1f} s",
        "",
        "## Metrics (window level)",
        "",
        f"- train loss: {m['first_train_loss']:.5g} (epoch 1) → {m['final_train_loss']:.5g}",
        (
            f"- test loss {m['test_loss']:.5g}, test MAE {m['test_window_mae_pct']:.3f} % "
            "(an old card: training scored the test split)"
            if "test_window_mae_pct" in m
            else f"- validation MAE {m.get('val_window_mae_pct', float('nan')):.3f} % "
            "(training never scores the test split; `ddouble evaluate` does)"
        ),
    ]


def table1_markdown(summary: dict[str, Any]) -> str:
    """Table 1 and the extra figures as Markdown."""
    models = summary["models"]
    lines = [
        "# Collapsibility estimation — Table 1",
        "",
        f"Dataset `{summary['dataset']}` (checksum `{summary['dataset_checksum'][:16]}…`), "
        f"{len(summary['trials'])} evaluation trials ({summary['trial_selection']}); samples "
        f"from index {summary['scored_from_sample']} (0.5 s) on.",
        "",
        "MAE % = 100 · mean |C_gt − Ĉ| over every sample of the trials of that kind. "
        "Inference: one thread, all four feet, median.",
        "",
        "| model | params | FR col. | FR semi | BR col. | BR semi | inference ms |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for label, r in models.items():
        cells = [*table1_mae_cells(r["mae_pct"]), _f(r["inference"]["median_ms"], 3)]
        lines.append(f"| {label} | {r['parameters']:,} | " + " | ".join(cells) + " |")
    for name, p in PAPER_TABLE1.items():
        lines.append(
            f"| paper {name.upper()} | | {p['FR_col']:.2f} | {p['FR_semi']:.2f} | "
            f"{p['BR_col']:.2f} | {p['BR_semi']:.2f} | {p['ms']:.2f} |"
        )
    lines += [
        "",
        "## All four feet (MAE %)",
        "",
        "| model | kind | FL | FR | BL | BR | all |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for label, r in models.items():
        for kind, m in r["mae_pct"].items():
            lines.append(
                f"| {label} | {kind} | " + " | ".join(_f(m[k]) for k in (*PAPER_LEGS, "all")) + " |"
            )
    if any(r["mae_pct_fr_lead_trials"] for r in models.values()):
        lines += [
            "",
            "## FR-lead trials only (the paper's Fig. 7 setting, MAE %)",
            "",
            "| model | FR col. | FR semi | BR col. | BR semi |",
            "|---|---:|---:|---:|---:|",
        ]
        for label, r in models.items():
            cells = table1_mae_cells(r["mae_pct_fr_lead_trials"])
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"## Reflex figures (threshold Ĉ ≥ {summary['threshold']})",
        "",
        "| model | false alarms % | median latency ms | col. | semi | events | missed | "
        "forward ms | p90 ms |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, r in models.items():
        d = r["detection"]
        bk = d["median_latency_ms_by_kind"]
        lines.append(
            f"| {label} | {_f(r['false_alarm_pct'], 3)} | {_f(d['median_latency_ms'], 0)} | "
            f"{_f(bk.get('collapsible'), 0)} | {_f(bk.get('semi'), 0)} | {d['events']} | "
            f"{d['missed']} | {_f(r['inference']['forward_median_ms'], 3)} | "
            f"{_f(r['inference']['p90_ms'], 3)} |"
        )
    lines += [
        "",
        "False alarms: share of samples with Ĉ ≥ threshold where C_gt = 0 (all feet). "
        f"Latency: from the first sample with C_gt > {summary['onset']} to the first with "
        "Ĉ ≥ threshold, for each (trial, foot) whose C_gt reaches the threshold; median.",
        "",
    ]
    return "\n".join(lines)
