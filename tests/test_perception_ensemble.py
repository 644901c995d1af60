"""Ensembles: seeds of one recipe combined into one checkpoint that loads like any other."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ddouble.cli import main
from ddouble.data.datasets import load_dataset
from ddouble.perception.checkpoint import checkpoint_paths, load_model
from ddouble.perception.ensemble import EnsembleError, combine
from ddouble.perception.train import TrainConfig, train
from ddouble.perception.windows import build_windows, load_trials
from perception_fakes import make_dataset


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("syn") / "data", n_per_kind=4, rows=80)


@pytest.fixture(scope="module")
def members(data_dir, tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp("members")
    paths = []
    for seed in (0, 1):
        cfg = TrainConfig(
            model="cnn",
            data=str(data_dir),
            out=str(root / f"s{seed}.safetensors"),
            epochs=1,
            lr=1e-3,
            seed=seed,
        )
        paths.append(train(cfg)[1])
    return paths


def _windows(data_dir: Path, spec) -> np.ndarray:
    return build_windows(load_trials(load_dataset(data_dir)), spec).x[:64]


def test_an_ensemble_estimates_the_mean_of_its_members_clamped_estimates(
    members, data_dir, tmp_path
) -> None:
    path = combine(members, tmp_path / "ens.safetensors")
    ens = load_model(path)
    singles = [load_model(p) for p in members]
    x = _windows(data_dir, ens.spec)
    expected = np.mean([s.predict(x) for s in singles], axis=0)
    np.testing.assert_allclose(ens.predict(x), expected, rtol=0, atol=1e-6)
    assert ens.card["model"] == "ensemble" and ens.card["training"]["seed"] == [0, 1]
    assert ens.card["seen_trial_hashes"] == singles[0].card["seen_trial_hashes"]
    assert ens.card["parameters"] == 2 * singles[0].card["parameters"]


def test_combining_the_same_members_twice_gives_the_same_weights_file(members, tmp_path) -> None:
    out = tmp_path / "a.safetensors"
    first = combine(members, out).read_bytes()
    assert combine(members, out).read_bytes() == first


def test_members_of_different_recipes_or_one_seed_twice_are_refused(
    members, data_dir, tmp_path
) -> None:
    with pytest.raises(EnsembleError, match="the same weights are listed twice"):
        combine([members[0], members[0]], tmp_path / "x.safetensors")
    with pytest.raises(EnsembleError, match="at least 2 members"):
        combine([members[0]], tmp_path / "x.safetensors")
    other = train(
        TrainConfig(
            model="cnn",
            data=str(data_dir),
            out=str(tmp_path / "lr.safetensors"),
            epochs=1,
            lr=1e-2,
            seed=5,
        )
    )[1]
    with pytest.raises(EnsembleError, match=r"other settings .*\(lr\)"):
        combine([members[0], other], tmp_path / "x.safetensors")
    ens = combine(members, tmp_path / "ens.safetensors")
    with pytest.raises(EnsembleError, match="cannot be a member"):
        combine([ens, members[0]], tmp_path / "x.safetensors")


def test_the_ensemble_command_writes_a_card_and_refuses_a_bad_member_in_one_line(
    members, tmp_path, capsys
) -> None:
    out = tmp_path / "cli.safetensors"
    args = ["ensemble", "--member", str(members[0]), "--member", str(members[1])]
    assert main([*args, "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["members"] == 2 and summary["seeds"] == [0, 1]
    card_md = checkpoint_paths(out)[2].read_text()
    assert "## Members" in card_md and "ddouble train --model cnn" in card_md
    assert (
        main(
            [
                "ensemble",
                "--member",
                str(members[0]),
                "--member",
                str(tmp_path / "nope"),
                "--out",
                str(tmp_path / "y.safetensors"),
            ]
        )
        != 0
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not found" in err[0]


def test_the_online_estimator_streams_an_ensemble_of_paper_cnns_as_its_batch_path(
    members, data_dir, tmp_path
) -> None:
    import torch

    from ddouble.perception.online import OnlineEstimator
    from ddouble.perception.streaming import StreamingMean

    ens = load_model(combine(members, tmp_path / "ens.safetensors"))
    # One member pushed above 1 (clamped before the mean: a mean of the raw outputs,
    # clamped afterwards, would differ).
    with torch.no_grad():
        ens.model.members[1].fc2.bias += 2.0
    streaming, batch = OnlineEstimator(ens), OnlineEstimator(ens, streaming=False)
    assert isinstance(streaming.streaming, StreamingMean) and batch.streaming is None
    trial = load_trials(load_dataset(data_dir))[0]
    got, want = [], []
    for i in range(len(trial)):
        args = (trial.disc[i], trial.contact[i], trial.real_force[i])
        a, b = streaming.push(*args), batch.push(*args)
        assert (a is None) == (b is None)
        if a is not None:
            got.append(a)
            want.append(b)
    assert len(got) > 20
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-5)
    # Not all clamped: the members' mean lies inside (0, 1) somewhere, and at least 0.5
    # (the raised member counts 1).
    got = np.array(got)
    assert ((got > 0.5) & (got < 1)).any() and (got >= 0.5 - 1e-6).all()
