"""The shipped default model (``make model``) loads and is sane on a freshly simulated trial.

The trial is demo-like and not in any training set (its own seed and speed): the A1 trots at
0.8 m/s with the FR foot entering a collapsible tile.  One lockstep run of 4 s.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from ddouble.data.protocols import _tile_trial
from ddouble.perception.checkpoint import load_model
from ddouble.perception.windows import trial_from_table

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "default.safetensors"

pytestmark = pytest.mark.skipif(
    not DEFAULT_MODEL.is_file(), reason="no shipped model (run `make model`)"
)


@pytest.fixture(scope="module")
def fresh_trial():
    from ddouble.double.lockstep import LockstepConfig, run_lockstep

    spec = _tile_trial("fresh_FR_col", "test", "collapsible", "FR", 300.0, 30.0, 4.0, 12345, 0.8)
    result = run_lockstep(
        LockstepConfig(
            scenario=spec.build(),
            real_backend="sim",
            imperfect=True,
            seed=spec.seed,
            duration_s=spec.duration_s,
        )
    )
    entry = {"trial_id": spec.trial_id, "spec": spec.to_dict()}
    return trial_from_table(result.log.to_arrow(), entry)


def test_shipped_model_loads_with_its_card() -> None:
    est = load_model(DEFAULT_MODEL)
    assert est.card["parameters"] > 0
    assert {d["protocol"] for d in est.card["datasets"]} >= {"randomized"}
    assert est.estimate(np.zeros(_window_shape(est), np.float32)).shape == (4,)


def _window_shape(est) -> tuple[int, ...]:
    s = est.spec
    return (4, s.n_channels, s.length) if s.layout == "foot" else (s.n_channels, s.length)


@pytest.mark.slow
def test_shipped_model_is_sane_on_a_fresh_collapsible_trial(fresh_trial) -> None:
    est = load_model(DEFAULT_MODEL)
    c_hat = est.estimate_trial(fresh_trial)
    start = est.spec.first_index
    gt, e = fresh_trial.c_gt[start:], c_hat[start:]
    assert gt[:, 1].max() >= 0.5, "the FR foot should sink into the collapsible tile"
    mae = 100.0 * np.abs(gt - e).mean()
    # Sanity bounds (a broken model is far beyond them), not figures of merit: those are
    # the benchmark's.  Widened from 10 % and 3 % when the rigid_wide recipe was shipped:
    # on this one trial it gives 10.4 % (BR foot 30.8 %) and 3.1 % false alarms, against
    # 8.1 % (BR 23.2 %) and 1.9 % for the recipe before it, which it beat on the selection
    # sets by the fixed rule (fewer safety errors) and on the benchmark's false alarms.
    # (The bounds were kept when rigid_wide_more was shipped after it.)
    assert mae < 12.0
    onset = int(np.flatnonzero(fresh_trial.c_gt[:, 1] > 0.02)[0])
    hits = np.flatnonzero(c_hat[onset:, 1] >= 0.2)
    assert len(hits) and hits[0] <= 10, "FR collapse detected within 0.2 s of its onset"
    rigid = gt == 0
    assert np.mean(e[rigid] >= 0.2) < 0.05


def test_shipped_weights_carry_their_card():
    """The weights file itself names its config, data checksums, metrics and command."""
    from safetensors import safe_open

    from ddouble.perception.online import default_model_path

    path = default_model_path()
    with safe_open(str(path), "np") as f:
        meta = f.metadata()
    assert meta["format"] == "ddouble-collapsibility-model"
    training, metrics = json.loads(meta["training"]), json.loads(meta["metrics"])
    assert training["loss"] == "l1" and training["seed"] == 0
    # Chosen on validation only: the card holds no test figure, and says what it saw.
    assert metrics["val_window_mae_pct"] > 0
    assert not any(k.startswith("test_") for k in metrics)
    datasets = json.loads(meta["datasets"])
    assert (
        {"paper", "randomized"}
        <= {d["protocol"] for d in datasets}
        <= {"paper", "randomized", "rigid", "rigid_wide"}
    )
    assert all(len(d["checksum"]) == 64 for d in datasets)
    joined = "\n".join(d["checksum"] for d in datasets)
    assert meta["data_checksum"] == hashlib.sha256(joined.encode()).hexdigest()
    config = json.loads(meta["config"])
    assert config["model_class"] == "PaperCNN" and config["window"]["length"] == 26
    assert len(config["normalization"]["mean"]) == 9 and config["training"] == training
    command = json.loads(meta["command"])
    assert command.startswith("ddouble train --model cnn") and "--loss l1" in command
    card = json.loads(path.with_suffix(".json").read_text())
    assert card["command"] == command
    # The JSON and Markdown cards say the same: config, data checksum, metrics, command.
    assert card["config"] == config and card["data_checksum"] == meta["data_checksum"]
    # The card adds the run's timings; the weights file leaves them out (byte for byte).
    assert {k: v for k, v in card["metrics"].items() if not k.endswith("_time_s")} == metrics
    markdown = path.with_suffix(".md").read_text()
    assert command in markdown and meta["data_checksum"] in markdown
    assert f"validation MAE {metrics['val_window_mae_pct']:.3f} %" in markdown
    seen = card["seen_trial_hashes"]
    assert seen["train"] and seen["val"] and card["test_trial_hashes"]


def test_make_model_trains_the_shipped_model_with_the_command_its_card_records() -> None:
    """`make model` runs exactly the command the shipped card records (so it reproduces the
    weights byte for byte: training is deterministic)."""
    import subprocess

    repo = DEFAULT_MODEL.parents[1]
    dry = subprocess.run(
        ["make", "-n", "-s", "model"], cwd=repo, capture_output=True, text=True, check=True
    ).stdout
    train = next(line for line in dry.splitlines() if " train " in line)
    card = json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())
    recorded = card["command"].split()
    made = train.split()[train.split().index("train") - 1 :]
    made[0] = "ddouble"
    made = [a for a in made if a != "--json"]

    # The recorded command spells out the defaults; every argument make passes is in it,
    # with the same value, and the data folders come in the same order.
    def args(words):
        out, key = {}, None
        for w in words[2:]:
            if w.startswith("--"):
                key = w
                out[key] = []
            else:
                out[key].append(w)
        return out

    def norm(values):
        out = []
        for v in values or []:
            try:
                out.append(float(v))
            except ValueError:
                out.append(v)
        return out

    rec, mk = args(recorded), args(made)
    for key, value in mk.items():
        assert norm(rec.get(key)) == norm(value), key
