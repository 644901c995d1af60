"""Training (determinism, learning), checkpoints (round trip, no pickle, clear errors)."""

from __future__ import annotations

import hashlib
import json
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from ddouble.data.datasets import DatasetError, load_dataset
from ddouble.perception.checkpoint import (
    ModelLoadError,
    ModelNotFoundError,
    checkpoint_paths,
    load_model,
)
from ddouble.perception.models import build_model
from ddouble.perception.train import TrainConfig, train
from ddouble.perception.windows import build_windows, features, load_trials
from ddouble.report.markdown import write_model_card_markdown
from perception_fakes import make_dataset


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("syn") / "data", n_per_kind=5, rows=100)


@pytest.fixture(scope="module")
def cnn_checkpoint(data_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt") / "cnn.safetensors"
    est, path = train(TrainConfig(model="cnn", data=str(data_dir), out=str(out), epochs=2, lr=1e-3))
    write_model_card_markdown(path)  # as `ddouble train` does
    return est, path


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return load_file(str(path))


@pytest.mark.slow
def test_training_is_deterministic_for_a_seed(data_dir, tmp_path) -> None:
    runs = []
    for k, seed in enumerate((7, 7, 8)):
        cfg = TrainConfig(
            model="cnn", data=str(data_dir), out=str(tmp_path / f"m{k}"), epochs=2, seed=seed
        )
        _, path = train(cfg)
        runs.append(_weights(path))
    assert runs[0].keys() == runs[1].keys()
    for name in runs[0]:
        assert torch.equal(runs[0][name], runs[1][name]), name
    assert any(not torch.equal(runs[0][n], runs[2][n]) for n in runs[0])


@pytest.mark.parametrize("name", ["cnn", "tcn"])
@pytest.mark.slow
def test_short_training_learns_the_synthetic_task(data_dir, tmp_path, name: str) -> None:
    cfg = TrainConfig(
        model=name, data=str(data_dir), out=str(tmp_path / name), epochs=8, lr=1e-3, batch_size=32
    )
    est, _ = train(cfg)
    m = est.card["metrics"]
    assert m["final_train_loss"] < 0.5 * m["first_train_loss"]
    # better on the held-out trials than the best constant (predicting 0 everywhere)
    ds = load_dataset(data_dir)
    test = load_trials(ds, est.card["datasets"][0]["test_trials"])
    w = build_windows(test, est.spec, stride=1)
    mae = np.abs(est.predict(w.x) - w.y).mean()
    assert mae < 0.5 * np.abs(w.y).mean()


@pytest.mark.slow
def test_the_paper_cnn_overfits_one_batch() -> None:
    torch.manual_seed(0)
    model = build_model("cnn", 9, 26, 1)
    x = torch.randn(32, 9, 26)
    y = torch.rand(32, 1)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(150):
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(model(x), y)
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 1e-3


@pytest.mark.slow
def test_save_load_round_trip_gives_identical_predictions(cnn_checkpoint, data_dir) -> None:
    est, path = cnn_checkpoint
    loaded = load_model(path)
    assert loaded.spec == est.spec and loaded.name == "cnn"
    trials = load_trials(load_dataset(data_dir))
    w = build_windows(trials[:3], est.spec, stride=1)
    np.testing.assert_array_equal(loaded.predict(w.x), est.predict(w.x))
    assert loaded.card["parameters"] == 243_641
    # the online API: the latest window of per-sample features → (4,) Ĉ, as estimate_trial
    trial = trials[0]
    feats = features(trial, loaded.spec)
    end = 60
    c_hat = loaded.estimate(loaded.latest_window(feats, end))
    assert c_hat.shape == (4,)
    assert np.all((c_hat >= 0) & (c_hat <= 1))
    np.testing.assert_allclose(c_hat, loaded.estimate_trial(trial)[end], rtol=1e-6, atol=1e-7)


@pytest.mark.slow
def test_checkpoint_is_safetensors_and_loads_without_pickle(cnn_checkpoint, monkeypatch) -> None:
    _, path = cnn_checkpoint
    weights, card, md = checkpoint_paths(path)
    assert weights.suffix == ".safetensors" and card.is_file() and md.is_file()
    with safe_open(str(weights), framework="pt") as f:
        assert "conv1.weight" in set(f.keys())
    raw = weights.read_bytes()
    header_len = int.from_bytes(raw[:8], "little")
    assert raw[8:9] == b"{" and json.loads(raw[8 : 8 + header_len])

    def forbidden(*args, **kwargs):
        raise AssertionError("pickle used")

    monkeypatch.setattr(pickle, "load", forbidden)
    monkeypatch.setattr(pickle, "loads", forbidden)
    monkeypatch.setattr(torch, "load", forbidden)
    assert load_model(path).name == "cnn"


@pytest.mark.slow
def test_model_card_records_split_normaliser_and_dataset(cnn_checkpoint, data_dir) -> None:
    _, path = cnn_checkpoint
    card = json.loads(checkpoint_paths(path)[1].read_text())
    d = card["datasets"][0]
    assert d["checksum"] == load_dataset(data_dir).checksum
    assert not set(d["train_trials"]) & set(d["test_trials"])
    assert len(card["normalization"]["mean"]) == 9
    assert card["parameters"] == 243_641
    md = checkpoint_paths(path)[2].read_text()
    assert "243,641" in md and d["checksum"] in md
    # Config and one checksum over the training data, in the card as in the weights file.
    assert card["config"]["model_class"] == "PaperCNN"
    assert card["config"]["normalization"] == card["normalization"]
    assert card["data_checksum"] == hashlib.sha256(d["checksum"].encode()).hexdigest()
    assert card["data_checksum"] in md


def test_missing_model_is_a_clear_error(tmp_path) -> None:
    missing = tmp_path / "nope.safetensors"
    with pytest.raises(ModelNotFoundError, match=r"nope\.safetensors"):
        load_model(missing)
    with pytest.raises(FileNotFoundError):  # also a FileNotFoundError for callers
        load_model(tmp_path / "folder")


def _copy_checkpoint(path: Path, dest: Path) -> Path:
    dest.mkdir()
    out = []
    for src in checkpoint_paths(path):
        target = dest / src.name
        target.write_bytes(src.read_bytes())
        out.append(target)
    return out[0]


@pytest.mark.slow
def test_truncated_weights_are_refused_with_the_path(cnn_checkpoint, tmp_path) -> None:
    weights = _copy_checkpoint(cnn_checkpoint[1], tmp_path / "c")
    raw = weights.read_bytes()
    weights.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ModelLoadError, match=re.escape(str(weights))):
        load_model(weights)
    weights.write_bytes(raw[:5])
    with pytest.raises(ModelLoadError, match="corrupt"):
        load_model(weights)


@pytest.mark.slow
def test_modified_weights_fail_the_checksum(cnn_checkpoint, tmp_path) -> None:
    weights = _copy_checkpoint(cnn_checkpoint[1], tmp_path / "c")
    state = load_file(str(weights))
    state["fc2.bias"] = state["fc2.bias"] + 1.0
    save_file(state, str(weights))
    with pytest.raises(ModelLoadError, match="SHA-256"):
        load_model(weights)


@pytest.mark.slow
def test_shape_mismatched_weights_are_refused(cnn_checkpoint, tmp_path) -> None:
    weights = _copy_checkpoint(cnn_checkpoint[1], tmp_path / "c")
    other = build_model("cnn", 12, 26, 1)  # 12 input channels instead of 9
    save_file({k: v.contiguous() for k, v in other.state_dict().items()}, str(weights))
    card_path = checkpoint_paths(weights)[1]
    card = json.loads(card_path.read_text())
    card.pop("weights_sha256")
    card_path.write_text(json.dumps(card))
    with pytest.raises(ModelLoadError, match=r"shape mismatch conv1\.weight") as exc:
        load_model(weights)
    assert str(weights) in str(exc.value)


@pytest.mark.slow
def test_corrupt_card_is_refused(cnn_checkpoint, tmp_path) -> None:
    weights = _copy_checkpoint(cnn_checkpoint[1], tmp_path / "c")
    card_path = checkpoint_paths(weights)[1]
    card_path.write_text("{not json")
    with pytest.raises(ModelLoadError, match=re.escape(str(card_path))):
        load_model(weights)
    card_path.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ModelLoadError, match="not a ddouble model card"):
        load_model(weights)


@pytest.mark.slow
def test_two_datasets_are_split_separately_and_pooled(data_dir, tmp_path) -> None:
    other = make_dataset(tmp_path / "other", n_per_kind=4, rows=80, seed=1, prefix="oth")
    cfg = TrainConfig(
        model="gru", data=[str(data_dir), str(other)], out=str(tmp_path / "g"), epochs=3, patience=2
    )
    est, _ = train(cfg)
    a, b = est.card["datasets"]
    assert a["root"] == str(data_dir) and b["root"] == str(other)
    for d in (a, b):
        assert d["test_trials"] and d["val_trials"] and d["train_trials"]
        groups = [set(d["train_trials"]), set(d["val_trials"]), set(d["test_trials"])]
        assert sum(len(g) for g in groups) == len(set.union(*groups)) == d["n_trials"]
    assert all(t.startswith("oth_") for t in b["test_trials"])
    assert est.card["metrics"]["n_val_windows"] > 0


def test_the_same_dataset_twice_or_a_corrupt_one_is_refused(data_dir, tmp_path) -> None:
    with pytest.raises(ValueError, match="twice"):
        train(
            TrainConfig(
                model="cnn", data=[str(data_dir), str(data_dir)], out=str(tmp_path / "x"), epochs=1
            )
        )
    bad = make_dataset(tmp_path / "bad", n_per_kind=2, rows=60)
    f = next((bad / "trials").glob("*.parquet"))
    f.write_bytes(f.read_bytes()[:100])
    with pytest.raises(DatasetError, match="checksum"):
        train(TrainConfig(model="cnn", data=str(bad), out=str(tmp_path / "y"), epochs=1))


@pytest.mark.slow
def test_a_model_with_nan_weights_is_refused_at_load(cnn_checkpoint, tmp_path) -> None:
    weights = _copy_checkpoint(cnn_checkpoint[1], tmp_path / "n")
    state = _weights(weights)
    name = next(k for k, v in state.items() if v.is_floating_point())
    state[name] = state[name].clone()
    state[name].view(-1)[0] = float("nan")
    save_file({k: v.contiguous() for k, v in state.items()}, str(weights))
    card_path = checkpoint_paths(weights)[1]
    card = json.loads(card_path.read_text())
    card.pop("weights_sha256")  # as if the card had been rewritten for the bad weights
    card_path.write_text(json.dumps(card))
    with pytest.raises(ModelLoadError, match=rf"non-finite tensors \['{re.escape(name)}'\]"):
        load_model(weights)


def test_rigid_trials_in_which_the_robot_fell_are_left_out_of_training(tmp_path) -> None:
    fell = (*(f"syn_rigid_{r}" for r in range(5)), "syn_collapsible_0")
    data = make_dataset(tmp_path / "data", n_per_kind=5, rows=100, fell=fell)
    with pytest.warns(UserWarning, match="rigid trials left out"):
        est, _ = train(TrainConfig(model="cnn", data=str(data), out=str(tmp_path / "m"), epochs=1))
    card = est.card["datasets"][0]
    used = set(card["train_trials"]) | set(card["val_trials"])
    assert not used & {f"syn_rigid_{r}" for r in range(5)}
    assert card["fell_rigid_trials_left_out"]  # the ones the split had put there, named
    assert set(card["fell_rigid_trials_left_out"]) <= set(fell)
    # A collapse that ends in a fall is what perception is for: it stays.
    assert "syn_collapsible_0" not in card["fell_rigid_trials_left_out"]


@pytest.mark.slow
def test_train_extras_widen_the_window_and_the_card_reproduces_them(data_dir, tmp_path, capsys):
    from ddouble.cli import main

    out = tmp_path / "force.safetensors"
    argv = ["train", "--data", str(data_dir), "--epochs", "1", "--json", "--out", str(out)]
    assert main([*argv, "--extras", "force", "contact"]) == 0
    est = load_model(out)
    assert est.spec.extras == ("force", "contact")
    assert est.spec.channels[-2:] == ("foot_force", "contact")
    assert est.card["model_args"]["in_channels"] == 11  # the paper's 9 and the two extras
    assert "--extras force contact" in out.with_suffix(".md").read_text()
    capsys.readouterr()
    assert main([*argv, "--extras", "forces"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown extras ['forces']" in err[0]
