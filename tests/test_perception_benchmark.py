"""The frozen held-out perception benchmark: suite, isolation from training, collection
cache, scoring (``ddouble.data.benchmark_suite``, ``ddouble.runs.perception_benchmark``)."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from ddouble.data import benchmark_suite as B
from ddouble.data.datasets import MANIFEST, load_dataset, trial_hash
from ddouble.data.protocols import make_protocol, paper_protocol, randomized_protocol
from ddouble.perception.windows import load_trials
from ddouble.runs.collect import CollectConfig, collect, protocol_specs
from ddouble.runs.perception_benchmark import (
    BenchmarkConfig,
    benchmark_figures,
    reflex_times,
    run_benchmark,
)
from ddouble.sim.terrain import ideal_terrain
from perception_fakes import make_dataset

REPO = Path(__file__).resolve().parents[1]
SUITE = {engine: B.benchmark_protocol(engine) for engine in B.ENGINES}
SUITE_HASHES = {trial_hash(s.to_dict()) for specs in SUITE.values() for s in specs}


def _training_trials():
    for seed in (0, 1, 2, 7, 42):
        yield from paper_protocol(seed)
    for n, seed in ((200, 0), (160, 0), (40, 1), (25, 2), (25, 3), (10, 123)):
        yield from randomized_protocol(n, seed)
    # The robust recipe's sets (rigid negatives, randomized dynamics) and the selection sets.
    for name, n, seed, dynamics in (
        ("rigid", 60, 0, False),
        ("randomized", 40, 1, True),
        ("randomized", 12, 101, False),
        ("randomized", 12, 102, True),
        ("rigid", 12, 101, False),
        ("rigid", 8, 102, True),
    ):
        yield from make_protocol(name, n, seed, dynamics=dynamics)


def test_the_suite_is_frozen_and_covers_the_asked_ranges() -> None:
    assert B.suite_sha256() == B.SUITE_SHA256, "the benchmark suite changed: bump NAMESPACE"
    for engine, specs in SUITE.items():
        assert len(specs) == B.N_TRIALS == 32
        assert {s.protocol for s in specs} == {B.PROTOCOLS[engine]}
        kinds = [s.kind for s in specs]
        assert (kinds.count("collapsible"), kinds.count("semi"), kinds.count("rigid")) == (
            6,
            10,
            16,
        )
        assert len({trial_hash(s.to_dict()) for s in specs}) == len(specs)
        for s in specs:
            s.build()  # every scenario is valid
    specs = SUITE["pybullet"]
    els = [(s, e) for s in specs for e in s.scenario["terrain"]["elements"]]
    k = {
        kind: [e["stiffness_n_m"] for s, e in els if e["type"] == "soft_tile" and s.kind == kind]
        for kind in ("semi", "collapsible")
    }
    assert 1500 <= min(k["semi"]) < 2500 and 8000 < max(k["semi"]) <= 10000
    assert 150 <= min(k["collapsible"]) < 250 and 450 < max(k["collapsible"]) <= 600
    speeds = [
        abs(c.get(a, 0.0))
        for s in specs
        for c in s.scenario["commands"]
        for a in ("vx_m_s", "vy_m_s")
    ]
    moving = [v for v in speeds if v > 0]
    assert 0.3 <= min(moving) < 0.4 and 1.3 < max(moving) <= 1.5
    cmds = [c for s in specs for c in s.scenario["commands"]]
    assert any(c.get("vx_m_s", 0) < 0 for c in cmds)  # backwards (hind leads)
    assert any(c.get("vy_m_s", 0) != 0 for c in cmds)  # sideways
    assert any(c.get("yaw_rate_rad_s", 0) != 0 for c in cmds)  # turning
    families = {s.family for s in specs if s.kind == "rigid"}
    assert families == {"step_up", "step_down", "slope", "stairs", "rough"}
    steps = [e["size_m"][2] for s, e in els if s.family.startswith("step")]
    assert 0.03 <= min(steps) < 0.05 and 0.08 < max(steps) <= 0.10
    angles = [e["angle_deg"] for s, e in els if s.family == "slope"]
    assert 3 <= min(angles) < 5 and 10 < max(angles) <= 12
    # The rigid negatives are absent from the double's world: its contact differs.
    for s in specs:
        if s.kind == "rigid":
            assert s.build().terrain.elements and not ideal_terrain(s.build().terrain).elements
    assert 120 < sum(s.duration_s for s in specs) < 180  # ~2.5 min simulated per engine


def test_benchmark_trials_never_appear_in_a_training_protocol() -> None:
    training = list(_training_trials())
    hashes = {trial_hash(t.to_dict()) for t in training}
    assert not SUITE_HASHES & hashes
    assert not {s.trial_id for v in SUITE.values() for s in v} & {t.trial_id for t in training}
    assert not B.benchmark_seeds() & {t.seed for t in training}
    assert not any(B.is_benchmark_protocol(t.protocol) for t in training)


def test_benchmark_trials_never_appear_in_a_training_manifest_of_the_repo() -> None:
    cards = sorted((REPO / "models").glob("*.json"))
    assert cards, "the shipped model card is missing"
    for card_path in cards:
        card = json.loads(card_path.read_text())
        seen = card.get("seen_trial_hashes") or {}
        for part in ("train", "val"):
            assert not SUITE_HASHES & set(seen.get(part, [])), card_path
        assert not SUITE_HASHES & set(card.get("test_trial_hashes", []))
        for d in card.get("datasets", []):
            assert not B.is_benchmark_protocol(d.get("protocol"))
            for part in ("train_trials", "val_trials", "test_trials"):
                assert not any(i.startswith("bench_") for i in d.get(part, []))
    # Any collected training dataset in the repo (data/ is not committed; checked if there).
    for manifest in REPO.glob("data/*/manifest.json"):
        m = json.loads(manifest.read_text())
        if B.benchmark_dataset_reason(m) is None:
            assert not SUITE_HASHES & {e.get("trial_hash") for e in m.get("trials", [])}


def test_training_protocols_and_collection_refuse_the_benchmark(tmp_path) -> None:
    for name in ("benchmark", "benchmark-mujoco", "benchmark-pybullet"):
        with pytest.raises(ValueError, match="held-out benchmark"):
            make_protocol(name)
    with pytest.raises(ValueError, match="benchmark seed"):
        make_protocol("randomized", 5, seed=B.benchmark_seed(3))
    out = tmp_path / "rand"
    cfg = CollectConfig(protocol="randomized", out_dir=str(out), trials=2, real_backend="mujoco")
    with pytest.raises(ValueError) as exc:
        collect(cfg)
    assert "\n" not in str(exc.value) and "held out for the benchmark" in str(exc.value)
    assert not out.exists()
    # The benchmark protocol gives its own trials, on the engine asked for.
    specs = protocol_specs(CollectConfig(protocol="benchmark", real_backend="mujoco", trials=2))
    assert [s.protocol for s in specs] == ["benchmark-mujoco"] * 2
    assert B.real_backend_of("benchmark-mujoco") == "mujoco"
    assert B.real_backend_of("benchmark-pybullet") == B.real_backend_of("randomized") == "sim"


@pytest.mark.parametrize(
    "edit",
    [
        lambda m: m["config"].update(protocol="benchmark-mujoco"),
        lambda m: m["config"].update(real_backend="mujoco"),
        lambda m: m["trials"][0]["spec"].update(protocol="benchmark-pybullet"),
    ],
)
def test_training_refuses_a_benchmark_dataset(tmp_path, edit) -> None:
    from ddouble.perception.train import TrainConfig, train

    root = make_dataset(tmp_path / "bench", n_per_kind=2, rows=60)
    manifest = json.loads((root / MANIFEST).read_text())
    edit(manifest)
    (root / MANIFEST).write_text(json.dumps(manifest))
    assert B.benchmark_dataset_reason(manifest)
    with pytest.raises(ValueError, match="held-out benchmark data"):
        train(TrainConfig(model="cnn", data=str(root), out=str(tmp_path / "m"), epochs=1))


def test_reflex_times_count_one_episode_per_hold() -> None:
    t = np.arange(200) / 50.0
    c = np.zeros((200, 4))
    c[10:15, 2] = 0.3  # fires at 0.2 s
    c[40:45, 0] = 0.9  # 0.8 s: within the 1.2 s hold, same episode
    c[70, 1] = 0.2  # 1.4 s: a new episode (≥ threshold)
    c[100:, 3] = 0.5  # 2.0 s … 3.98 s, held: fires at 2.6 s? no: 1.4 + 1.2 = 2.6, 3.8
    c[:5] = np.nan
    assert reflex_times(c, t, 0.2, 1.2) == pytest.approx([0.2, 1.4, 2.6, 3.8])
    assert reflex_times(c, t, 0.2, 1.2, start=50) == pytest.approx([1.4, 2.6, 3.8])
    assert reflex_times(np.zeros((50, 4)), t[:50], 0.2, 1.2) == []


def test_scoring_on_hand_made_estimates(tmp_path) -> None:
    """Figures of a fake dataset against values computed by hand."""
    ds = load_dataset(make_dataset(tmp_path / "d", n_per_kind=2, rows=120))
    trials = {t.trial_id: t for t in load_trials(ds)}
    est = {i: np.zeros((120, 4)) for i in trials}
    # collapsible_0 (FL; C_gt > 0.02 from sample 60): detected at 65 → 100 ms.
    est["syn_collapsible_0"][65:, 0] = 0.5
    # collapsible_1 (FR): never detected → missed.
    # semi_0 (FL): already ≥ 0.2 from sample 50, before its onset → early alarm.
    est["syn_semi_0"][50:, 0] = 0.25
    # semi_1 (FR): Ĉ = C_gt = 0.3·min((k+1)/10, 1) → crosses 0.2 at k = 6 → 120 ms.
    est["syn_semi_1"] = trials["syn_semi_1"].c_gt.copy()
    # rigid_0: bursts on RR at 0.6 s (10 samples), 1.0 s (3, same episode), 2.0 s (1).
    est["syn_rigid_0"][30:40, 3] = 0.3
    est["syn_rigid_0"][50:53, 3] = 0.25
    est["syn_rigid_0"][100, 3] = 0.9
    for e in est.values():
        e[:25] = np.nan  # no estimate before the first full window (as estimate_trial)
    r = benchmark_figures(list(trials.values()), est, 25, 0.2, 0.02, 1.2)
    rigid = r["rigid"]
    assert rigid["trials"] == 2 and rigid["samples"] == 2 * 95 * 4
    assert rigid["false_alarm_pct"] == pytest.approx(100 * 14 / 760)
    assert rigid["reflexes"] == 2 and rigid["trials_with_reflex"] == 1
    assert rigid["reflexes_by_trial"] == {"syn_rigid_0": 2, "syn_rigid_1": 0}
    # Every C_gt = 0 sample: 10 early ones of semi_0 and the 14 rigid ones, of 2040.
    assert r["false_alarm_pct"] == pytest.approx(100 * 24 / (6 * 380 - 4 * 60))
    d = r["detection"]
    assert (d["events"], d["early_alarms"], d["missed"]) == (4, 1, 1)
    assert d["median_latency_ms"] == pytest.approx(120.0)  # of 100, 120, inf
    lat = {(e["trial"], e["foot"]): e["latency_ms"] for e in d["per_event"]}
    assert lat[("syn_collapsible_0", "FL")] == pytest.approx(100.0)
    assert math.isinf(lat[("syn_collapsible_1", "FR")])
    assert r["missed_events"] == [
        {"trial": "syn_collapsible_1", "kind": "collapsible", "foot": "FR"}
    ]
    assert r["mae_pct"]["rigid"]["all"] == pytest.approx(100 * 4.65 / 760)
    assert r["mae_pct"]["rigid"]["BR"] == pytest.approx(100 * 4.65 / 190)
    assert r["mae_pct"]["semi"]["FR"] == pytest.approx(0.0)
    assert r["mae_pct_by_group"]["rigid"]["rigid"]["trials"] == 2
    # The reflex's trigger at Ĉ ≥ 0.35: only the 0.9 sample of rigid_0 fires it, and no
    # soft trial gets a reflex but collapsible_0 (Ĉ 0.5); the events, detections and false
    # alarms stay those of C, Ĉ ≥ 0.2.
    high = benchmark_figures(
        list(trials.values()), est, 25, 0.2, 0.02, 1.2, 0.0, trigger_threshold=0.35
    )
    assert high["rigid"]["reflexes_by_trial"] == {"syn_rigid_0": 1, "syn_rigid_1": 0}
    assert sorted(high["soft_reflex"]["without_reflex"]) == [
        "syn_collapsible_1",
        "syn_semi_0",
        "syn_semi_1",
    ]
    assert high["rigid"]["false_alarm_pct"] == rigid["false_alarm_pct"]
    assert high["detection"] == d and high["soft_reflex"]["trials"] == 4


@pytest.mark.slow
def test_collecting_a_tiny_benchmark_subset_writes_a_manifest_and_caches(tmp_path) -> None:
    engines = ("pybullet", "mujoco") if importlib.util.find_spec("mujoco") else ("pybullet",)
    cfg = BenchmarkConfig(
        model=str(REPO / "models" / "default.safetensors"),
        out=str(tmp_path / "out"),
        data=str(tmp_path / "data"),
        engines=engines,
        workers=1,
        trials=1,
        max_duration_s=1.0,
    )
    first = run_benchmark(cfg)
    assert not first["frozen_suite"]
    files = {}
    for engine in engines:
        m = json.loads((tmp_path / "data" / engine / MANIFEST).read_text())
        assert m["complete"] and m["config"]["protocol"] == B.PROTOCOLS[engine]
        assert m["config"]["real_backend"] == B.ENGINES[engine]
        (entry,) = m["trials"]
        spec = B.benchmark_protocol(engine, 1, 1.0)[0]
        assert entry["trial_hash"] == trial_hash(spec.to_dict()) and entry["rows"] == 50
        assert first["engines"][engine]["cached_trials"] == 0
        path = tmp_path / "data" / engine / entry["file"]
        files[engine] = (path, path.stat().st_mtime_ns)
    assert (tmp_path / "out" / "summary.json").is_file()
    second = run_benchmark(cfg)
    for engine in engines:
        assert second["engines"][engine]["cached_trials"] == 1  # a cache hit: not re-run
        path, mtime = files[engine]
        assert path.stat().st_mtime_ns == mtime
        a, b = first["engines"][engine], second["engines"][engine]
        assert a["dataset_checksum"] == b["dataset_checksum"]
        assert a["mae_pct"] == b["mae_pct"]


def test_the_benchmark_command_reports_a_missing_cache_or_engine_in_one_line(tmp_path, capsys):
    from ddouble.cli import main

    argv = ["benchmark", "perception", "--score-only", "--json", "--out", str(tmp_path / "o")]
    assert main([*argv, "--data", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a dataset" in err[0] and "Traceback" not in err[0]
    assert main([*argv, "--engines", "ode"]) == 2
    assert "unknown benchmark engines ['ode']" in capsys.readouterr().err
