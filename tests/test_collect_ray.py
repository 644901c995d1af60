"""``ddouble collect --ray auto``: a local Ray cluster writes the same dataset as the pool path.

A tiny protocol (two paper trials cut to 0.4 s, plus one whose scenario cannot be built) is
collected once without Ray and once on a private local Ray cluster; lockstep is
deterministic for a seed, so both datasets must hold the same rows (all but the wall-clock
timing columns identical), and the broken trial must be reported as failed (after its
retry) by both, never dropped.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="needs the ray extra: pip install 'ddouble[ray]'")

from ddouble.data.datasets import load_dataset  # noqa: E402
from ddouble.data.protocols import TrialSpec, paper_protocol  # noqa: E402
from ddouble.runs import collect as collect_mod  # noqa: E402
from ddouble.runs.collect import CollectConfig, collect  # noqa: E402

#: Simulated time of each tiny trial, s.
TINY_S = 0.4
GOOD = ("paper_FL_semi_0", "paper_FL_collapsible_0")
BROKEN = "paper_broken"
#: Columns that time the run on the wall clock: the only ones two runs of a trial may differ
#: in (so trial files, and their checksums, differ between any two collections).
WALL_CLOCK_COLUMNS = {
    "real_loop_dt_ms",
    "real_compute_ms",
    "double_loop_dt_ms",
    "double_compute_ms",
    "double_minus_real_wall_ms",
    "real_wall_s",
    "double_wall_s",
}


def tiny_protocol(
    name: str, n_trials: int | None = None, seed: int = 0, *, dynamics: bool = False
) -> list[TrialSpec]:
    """Stand-in for ``make_protocol``: two short paper trials and one unbuildable trial."""
    assert name == "paper" and not dynamics
    good = [replace(s, duration_s=TINY_S) for s in paper_protocol(seed) if s.trial_id in GOOD]
    broken = TrialSpec(
        trial_id=BROKEN,
        protocol="paper",
        family="tile",
        kind="semi",
        lead="FL",
        duration_s=TINY_S,
        seed=seed,
        scenario={"name": BROKEN, "terrain": {"elements": [{"type": "no_such_element"}]}},
    )
    return [*good, broken]


@pytest.fixture
def tiny(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``collect`` run the tiny protocol (specs reach the workers as plain dicts)."""
    monkeypatch.setattr(collect_mod, "make_protocol", tiny_protocol)


@pytest.mark.slow
def test_ray_auto_writes_the_same_dataset_as_the_pool_path(tiny: None, tmp_path: Path) -> None:
    assert not ray.is_initialized()
    pool_manifest = collect(
        CollectConfig(protocol="paper", out_dir=str(tmp_path / "pool"), workers=1)
    )

    progress: list[tuple[int, int, str]] = []
    ray_manifest = collect(
        CollectConfig(
            protocol="paper", out_dir=str(tmp_path / "ray"), workers=2, ray_address="auto"
        ),
        lambda done, total, text: progress.append((done, total, text)),
    )
    assert not ray.is_initialized(), "the local cluster started for 'auto' must be stopped"

    # Progress is reported as with the pool: once at the start, then once per trial.
    assert [(d, t) for d, t, _ in progress] == [(0, 3), (1, 3), (2, 3), (3, 3)]
    assert sorted(text for _, _, text in progress[1:]) == sorted(
        [f"{BROKEN}: failed", *(f"{g}: ok" for g in GOOD)]
    )

    # The broken trial is retried, then reported (not dropped) by both paths.
    for manifest in (pool_manifest, ray_manifest):
        assert manifest["failed"] == [BROKEN]
        assert manifest["complete"] is False
        failed = next(e for e in manifest["trials"] if e["trial_id"] == BROKEN)
        assert failed["attempts"] == 2
        assert "no_such_element" in failed["error"]

    # The Ray dataset verifies its checksums on load and holds the pool one's rows.
    pool = load_dataset(tmp_path / "pool")
    on_ray = load_dataset(tmp_path / "ray")
    assert [e["trial_id"] for e in on_ray.trials] == list(GOOD)
    assert [e["trial_id"] for e in pool.trials] == list(GOOD)
    for a, b in zip(pool.trials, on_ray.trials, strict=True):
        assert a["rows"] == b["rows"] > 0
        assert a["spec"] == b["spec"]
        ta, tb = pool.table(a["trial_id"]), on_ray.table(b["trial_id"])
        assert ta.schema.equals(tb.schema, check_metadata=True)
        assert WALL_CLOCK_COLUMNS <= set(ta.column_names)
        same = [c for c in ta.column_names if c not in WALL_CLOCK_COLUMNS]
        assert ta.select(same).equals(tb.select(same)), a["trial_id"]
    # Nothing but the trial files was left in the dataset (no scratch or partial files).
    assert sorted(p.name for p in (tmp_path / "ray" / "trials").iterdir()) == sorted(
        f"{g}.parquet" for g in GOOD
    )
