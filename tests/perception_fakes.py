"""Tiny synthetic datasets for the perception tests (no simulation needed).

Each trial has 50 Hz rows with every ``disc_*`` column, ``real_c_gt_*``, contacts and foot
forces, written as Parquet with a manifest exactly like ``ddouble collect`` writes one.  The
task is learnable: a foot's knee position discrepancy follows its C_gt (plus noise), so a
model that reads the knee channel can estimate C_gt.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ddouble.data.datasets import (
    FORMAT_VERSION,
    MANIFEST,
    content_checksum_file,
    sha256_file,
    trial_hash,
)
from ddouble.double.discrepancy import STATE_NAMES
from ddouble.robot import a1_constants as a1

RATE_HZ = 50.0


def synthetic_columns(kind: str, lead: int, n: int, rng: np.random.Generator) -> dict:
    """Columns of one synthetic trial of ``n`` rows: C_gt of the lead foot ramps up from the
    middle (to 1 for collapsible, 0.3 for semi, 0 for rigid); knee discrepancies follow."""
    t = np.arange(n) / RATE_HZ
    c_gt = np.zeros((n, a1.N_LEGS))
    peak = {"collapsible": 1.0, "semi": 0.3, "rigid": 0.0}[kind]
    onset = n // 2
    c_gt[onset:, lead] = peak * np.clip((np.arange(n - onset) + 1) / 10.0, 0.0, 1.0)
    cols: dict[str, np.ndarray] = {"time_s": t}
    disc = 0.01 * rng.standard_normal((n, len(STATE_NAMES)))
    for leg, name in enumerate(a1.LEGS):
        disc[:, STATE_NAMES.index(f"q_{name}_lower_rad")] += 0.2 * c_gt[:, leg]
    for j, name in enumerate(STATE_NAMES):
        cols[f"disc_{name}"] = disc[:, j]
    for leg, name in enumerate(a1.LEGS):
        cols[f"real_c_gt_{name}"] = c_gt[:, leg]
        cols[f"real_contact_{name}"] = ((np.arange(n) // 10 + leg) % 2).astype(np.float64)
        cols[f"real_foot_force_{name}_n"] = 40.0 + rng.standard_normal(n)
    return cols


def make_dataset(
    root: str | Path,
    n_per_kind: int = 5,
    rows: int = 120,
    seed: int = 0,
    prefix: str = "syn",
    kinds: tuple[str, ...] = ("collapsible", "semi", "rigid"),
    fell: tuple[str, ...] = (),
) -> Path:
    """Write a synthetic dataset (``n_per_kind`` trials per kind) and return its folder;
    the trials named in ``fell`` say that the real robot fell in them."""
    root = Path(root)
    (root / "trials").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    entries = []
    for kind in kinds:
        for r in range(n_per_kind):
            lead = r % a1.N_LEGS
            tid = f"{prefix}_{kind}_{r}"
            path = root / "trials" / f"{tid}.parquet"
            pq.write_table(pa.table(synthetic_columns(kind, lead, rows, rng)), path)
            spec = {
                "protocol": "synthetic",
                "kind": kind,
                "lead": "" if kind == "rigid" else a1.PAPER_LEG_NAMES[lead],
                "family": "tile" if kind != "rigid" else "rigid",
                # What defines the trial (its trial hash): dataset seed, kind, repetition.
                "seed": [seed, kind, r],
                "rows": rows,
            }
            entries.append(
                {
                    "trial_id": tid,
                    "file": f"trials/{tid}.parquet",
                    "sha256": sha256_file(path),
                    "trial_hash": trial_hash(spec),
                    "content_sha256": content_checksum_file(path),
                    "rows": rows,
                    "status": "ok",
                    "real_fell": tid in fell,
                    "spec": spec,
                }
            )
    manifest = {
        "format_version": FORMAT_VERSION,
        "config": {"protocol": "synthetic", "trials": len(entries), "seed": seed},
        "complete": True,
        "failed": [],
        "trials": entries,
    }
    (root / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return root
