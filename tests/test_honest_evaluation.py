"""Honest evaluation: trials identified by what defines them, no twins, content checksums
without wall-clock columns, no test figures in training, seen trials refused, and latency
measured to upward crossings with early alarms counted as such."""

from __future__ import annotations

import copy
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from ddouble.data.datasets import (
    content_checksum,
    is_timing_column,
    trial_hash,
)
from ddouble.data.protocols import paper_protocol, randomized_protocol
from ddouble.perception.detection import first_upward_crossing
from ddouble.perception.evaluate import score_model
from ddouble.perception.windows import Trial


# -- trials and their fingerprints ---------------------------------------------------------------
def test_no_two_paper_trials_share_a_seed_or_a_trial_hash() -> None:
    for seed in (0, 1):
        trials = paper_protocol(seed)
        assert len(trials) == 40
        assert len({t.seed for t in trials}) == 40, "two paper trials share a seed (twins)"
        assert len({trial_hash(t.to_dict()) for t in trials}) == 40
    # The FL and FR repetitions that used to share seed + r no longer do.
    by_id = {t.trial_id: t for t in paper_protocol(0)}
    for kind in ("semi", "collapsible"):
        for r in range(5):
            seeds = {by_id[f"paper_{lead}_{kind}_{r}"].seed for lead in ("FL", "FR", "BL", "BR")}
            assert len(seeds) == 4
    # Another protocol seed gives other trial seeds, reproducibly.
    assert {t.seed for t in paper_protocol(0)}.isdisjoint({t.seed for t in paper_protocol(1)})
    assert [t.seed for t in paper_protocol(3)] == [t.seed for t in paper_protocol(3)]


def test_randomized_trials_have_no_twins() -> None:
    trials = randomized_protocol(300, seed=0)
    assert len({t.seed for t in trials}) == len(trials)
    assert len({trial_hash(t.to_dict()) for t in trials}) == len(trials)


def test_trial_hash_is_stable_across_re_collection_and_differs_for_other_parameters() -> None:
    spec = paper_protocol(0)[12]
    h = trial_hash(spec.to_dict())
    assert len(h) == 64
    # The same trial built again, or read back from a manifest (JSON round trip): same hash.
    assert trial_hash(paper_protocol(0)[12].to_dict()) == h
    assert trial_hash(json.loads(json.dumps(spec.to_dict()))) == h
    # Its name is not what defines it.
    renamed = replace(
        spec,
        trial_id="other_name",
        scenario={**spec.scenario, "name": "other_name", "description": "x"},
    )
    assert trial_hash(renamed.to_dict()) == h
    # Any parameter that changes the run changes the hash.
    assert trial_hash(replace(spec, seed=spec.seed + 1).to_dict()) != h
    assert trial_hash(replace(spec, duration_s=spec.duration_s + 1).to_dict()) != h
    assert trial_hash(replace(spec, protocol="randomized").to_dict()) != h
    stiffer = copy.deepcopy(spec.to_dict())
    stiffer["scenario"]["terrain"]["elements"][0]["stiffness_n_m"] += 1.0
    assert trial_hash(stiffer) != h


def _trial_table(compute_ms: float, knee: float = 0.1) -> pa.Table:
    n = 20
    return pa.table(
        {
            "step": np.arange(n),
            "time_s": np.arange(n) / 50.0,
            "real_contact_FL": np.arange(n) % 2 == 0,
            "disc_q_FL_lower_rad": np.full(n, knee),
            "real_loop_dt_ms": np.full(n, 2.0 + compute_ms),
            "real_compute_ms": np.full(n, compute_ms),
            "double_compute_ms": np.full(n, compute_ms / 2),
            "double_minus_real_wall_ms": np.full(n, compute_ms * 3),
            "real_wall_s": 1000.0 + compute_ms + np.arange(n) / 50.0,
            "double_wall_s": 2000.0 + compute_ms + np.arange(n) / 50.0,
        }
    )


def test_content_checksum_ignores_timing_columns_but_catches_a_changed_value() -> None:
    timing = {"real_loop_dt_ms", "real_compute_ms", "double_loop_dt_ms", "double_compute_ms"}
    timing |= {"double_minus_real_wall_ms", "real_wall_s", "double_wall_s"}
    assert all(is_timing_column(c) for c in timing)
    for c in ("time_s", "step", "disc_q_FL_lower_rad", "real_c_gt_FL", "cmd_vx_m_s"):
        assert not is_timing_column(c)
    a, b = _trial_table(0.31), _trial_table(0.57)
    assert content_checksum(a) == content_checksum(b)
    assert content_checksum(a) != content_checksum(_trial_table(0.31, knee=0.1000001))
    flipped = a.set_column(2, "real_contact_FL", pa.array(~a.column(2).to_numpy()))
    assert content_checksum(flipped) != content_checksum(a)
    assert content_checksum(a.drop(["step"])) != content_checksum(a)


# -- detection latency ---------------------------------------------------------------------------
def test_upward_crossing_and_early_alarm_definitions() -> None:
    above = np.array([0, 0, 0, 1, 1, 0, 1], bool)
    assert first_upward_crossing(above, 1) == (3, False)
    assert first_upward_crossing(above, 3) == (3, False)  # crosses at the onset: 0 samples
    assert first_upward_crossing(above, 4) == (None, True)  # already high: early alarm
    assert first_upward_crossing(above, 5) == (6, False)
    assert first_upward_crossing(np.ones(4, bool), 0) == (None, True)
    assert first_upward_crossing(np.zeros(4, bool), 1) == (None, False)  # missed


def _trial(tid: str, c_gt: np.ndarray) -> Trial:
    n = len(c_gt)
    return Trial(tid, "semi", "FR", "tile", np.arange(n) / 50.0, np.zeros((n, 31)), c_gt)


def test_latency_counts_early_alarms_and_measures_upward_crossings() -> None:
    n = 60
    c = np.zeros((n, 4))
    c[30:, 1] = 0.5  # FR on soft ground from sample 30
    late = np.zeros((n, 4))
    late[33:, 1] = 0.4  # crosses upward 3 samples (60 ms) after the onset
    early = np.zeros((n, 4))
    early[20:, 1] = 0.4  # already high before the onset: an early alarm, not 0 ms
    s = score_model(
        [_trial("late", c), _trial("early", c)], {"late": late, "early": early}, start=10
    )
    d = s["detection"]
    assert d["events"] == 2 and d["early_alarms"] == 1 and d["missed"] == 0
    assert d["median_latency_ms"] == pytest.approx(60.0)  # the early alarm is not timed
    per = {ev["trial"]: ev for ev in d["per_event"]}
    assert per["early"]["early_alarm"] and per["early"]["latency_ms"] is None
    assert not per["late"]["early_alarm"] and per["late"]["latency_ms"] == pytest.approx(60.0)
    # Only early alarms: no latency figure at all (never a 0 ms median).
    only = score_model([_trial("early", c)], {"early": early}, start=10)["detection"]
    assert only["early_alarms"] == 1 and np.isnan(only["median_latency_ms"])


# -- training ------------------------------------------------------------------------------------
def _numbers(obj, path=""):
    """(key path, value) of every number in a nested dict/list."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _numbers(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v, path)
    elif isinstance(obj, int | float) and not isinstance(obj, bool):
        yield path, obj


@pytest.mark.slow
def test_training_computes_prints_and_records_no_test_metric(tmp_path) -> None:
    from dataclasses import asdict

    from ddouble.data.datasets import load_dataset
    from ddouble.perception.train import TrainConfig, train, train_summary
    from perception_fakes import make_dataset

    data = make_dataset(tmp_path / "data", n_per_kind=5, rows=100)
    infos = []
    cfg = TrainConfig(
        model="cnn", data=str(data), out=str(tmp_path / "m"), epochs=3, lr=1e-3, patience=2
    )
    est, path = train(cfg, infos.append)
    printed = [asdict(i) for i in infos]
    card = est.card
    # No test figure anywhere: progress, history, metrics, the printed summary.
    for where, obj in (
        ("progress", printed),
        ("history", card["history"]),
        ("metrics", card["metrics"]),
        ("summary", train_summary(est, path)),
    ):
        bad = [
            k for k, _ in _numbers(obj) if "test" in k and not k.endswith(("_trials", "held_out"))
        ]
        assert not bad, f"{where} holds test figures {bad}"
    # The card names what the model saw (train, val) and what it held out (test), by hash.
    ds = load_dataset(data)
    by_id = {e["trial_id"]: e["trial_hash"] for e in ds.trials}
    d = card["datasets"][0]
    assert card["seen_trial_hashes"]["train"] == [by_id[i] for i in d["train_trials"]]
    assert card["seen_trial_hashes"]["val"] == [by_id[i] for i in d["val_trials"]]
    assert d["val_trials"], "early stopping holds out validation trials"
    assert card["test_trial_hashes"] == [by_id[i] for i in d["test_trials"]]
    # Validation picked the weights: the best epoch is the one with the lowest val MAE.
    val = [h["val_mae_pct"] for h in card["history"]]
    assert card["metrics"]["weights_from_epoch"] == 1 + int(np.argmin(val))


@pytest.mark.slow
def test_retraining_reproduces_the_weights_file_byte_for_byte(tmp_path) -> None:
    import hashlib

    from ddouble.perception.train import TrainConfig, train
    from perception_fakes import make_dataset

    data = make_dataset(tmp_path / "data", n_per_kind=3, rows=80)
    digests = []
    for _ in range(2):
        _, path = train(TrainConfig(model="cnn", data=str(data), out=str(tmp_path / "m"), epochs=1))
        digests.append(hashlib.sha256(path.read_bytes()).hexdigest())
    assert digests[0] == digests[1]


# -- evaluation refuses what a model saw ---------------------------------------------------------
@pytest.fixture(scope="module")
def trained_cnn(tmp_path_factory):
    from ddouble.perception.train import TrainConfig, train
    from perception_fakes import make_dataset

    root = tmp_path_factory.mktemp("honest")
    data = make_dataset(root / "data", n_per_kind=5, rows=100)
    cfg = TrainConfig(
        model="cnn", data=str(data), out=str(root / "cnn"), epochs=1, lr=1e-3, patience=1
    )
    _, path = train(cfg)
    return root, data, path


def _recollected(root, data):
    """The same trials under a different dataset checksum (the manifest's trials re-ordered),
    as a re-collection with an old, wall-clock-dependent checksum would be."""
    import shutil

    from ddouble.data.datasets import MANIFEST, load_dataset

    copy_root = root / "recollected"
    if copy_root.exists():
        shutil.rmtree(copy_root)
    shutil.copytree(data, copy_root)
    manifest = json.loads((copy_root / MANIFEST).read_text())
    manifest["trials"] = manifest["trials"][::-1]
    (copy_root / MANIFEST).write_text(json.dumps(manifest))
    assert load_dataset(copy_root).checksum != load_dataset(data).checksum
    return copy_root


@pytest.mark.slow
def test_evaluate_refuses_trials_seen_in_training_even_when_the_dataset_checksum_differs(
    trained_cnn,
) -> None:
    from ddouble.perception.checkpoint import load_model
    from ddouble.perception.evaluate import EvalConfig, EvaluationError, evaluate

    root, data, path = trained_cnn
    other = _recollected(root, data)
    card = load_model(path).card
    d = card["datasets"][0]
    seen = set(d["train_trials"]) | set(d["val_trials"])
    # --split all would score trials the model trained on: refused, with how many.
    with pytest.raises(EvaluationError, match=rf"{len(seen)} of the 15 trials to score were seen"):
        evaluate(
            EvalConfig(
                models=[str(path)],
                data=str(other),
                out=str(root / "e1"),
                split="all",
                figures=False,
            )
        )
    # --exclude-seen scores only the unseen ones and says so.
    s = evaluate(
        EvalConfig(
            models=[str(path)],
            data=str(other),
            out=str(root / "e2"),
            split="all",
            figures=False,
            timing_repeats=5,
            exclude_seen=True,
        )
    )
    assert set(s["trials"]) == set(d["test_trials"])
    assert set(s["trials_seen_excluded"]) == seen
    assert s["provenance_unknown"] == []
    assert s["models"]["cnn"]["provenance"] == "trial hashes"
    # --split auto no longer trusts the checksum: it scores the unseen (test) trials only.
    s = evaluate(
        EvalConfig(
            models=[str(path)],
            data=str(other),
            out=str(root / "e3"),
            figures=False,
            timing_repeats=5,
        )
    )
    assert set(s["trials"]) == set(d["test_trials"]) and set(s["trials_seen_excluded"]) == seen
    assert "not trained on" not in s["trial_selection"]


@pytest.mark.slow
def test_a_card_without_trial_hashes_is_flagged_and_the_shipped_one_has_them(tmp_path) -> None:
    import shutil

    from ddouble.perception.evaluate import PROVENANCE_UNKNOWN, EvalConfig, evaluate
    from ddouble.perception.online import default_model_path
    from perception_fakes import make_dataset

    shipped = default_model_path()
    old = tmp_path / "old"
    old.mkdir()
    for suffix in (".safetensors", ".json", ".md"):
        shutil.copy(shipped.with_suffix(suffix), old / f"cnn{suffix}")
    card = json.loads((old / "cnn.json").read_text())
    card.pop("seen_trial_hashes", None)  # as the cards written before trial hashes existed
    (old / "cnn.json").write_text(json.dumps(card))
    data = make_dataset(tmp_path / "data", n_per_kind=1, rows=60)

    def run(model: Path, name: str) -> dict:
        return evaluate(
            EvalConfig(
                models=[str(model)],
                data=str(data),
                out=str(tmp_path / name),
                figures=False,
                timing_repeats=5,
            )
        )

    s = run(old / "cnn.safetensors", "e_old")
    assert s["provenance_unknown"] == ["cnn"]
    assert s["models"]["cnn"]["provenance"] == PROVENANCE_UNKNOWN
    assert len(s["trials"]) == 3 and s["trials_seen_excluded"] == []
    s = run(shipped, "e_shipped")
    assert s["provenance_unknown"] == [] and len(s["trials"]) == 3
