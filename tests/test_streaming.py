"""The streaming paper CNN: the same Ĉ as the batch model, sample by sample, across gaps and
non-finite samples; the online estimator uses it for the shipped model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ddouble.double.discrepancy import STATE_NAMES
from ddouble.perception.checkpoint import load_model
from ddouble.perception.estimator import Estimator
from ddouble.perception.models import build_model
from ddouble.perception.online import OnlineEstimator, default_model_path
from ddouble.perception.streaming import (
    StreamingPaperCNN,
    foot_sample_features,
    streaming_applicable,
)
from ddouble.perception.windows import Normalizer, Trial, WindowSpec, features, foot_feature_index

TOL = 1e-5  # float32 rounding (the paths sum in different orders)


def random_cnn(spec: WindowSpec, seed: int = 0, f32_norm: bool = False) -> Estimator:
    """A random-weight paper CNN with a random (non-trivial) normaliser."""
    torch.manual_seed(seed)
    model = build_model("cnn", spec.n_channels, spec.length, spec.n_outputs)
    # Larger output bias so that many raw outputs fall inside (0, 1), not clamped.
    with torch.no_grad():
        model.fc2.bias.fill_(0.5)
    rng = np.random.default_rng(seed)
    mean = rng.normal(0, 0.1, spec.n_channels)
    std = rng.uniform(0.02, 0.2, spec.n_channels)
    if f32_norm:
        mean, std = mean.astype(np.float32), std.astype(np.float32)
    return Estimator("cnn", model, spec, Normalizer(mean, std))


def shipped() -> Estimator:
    path = default_model_path()
    if not path.is_file():
        pytest.skip(f"no shipped model at {path}")
    return load_model(path)


def make_trial(n: int = 100, seed: int = 3) -> Trial:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 50.0
    disc = rng.normal(0, 0.05, (n, len(STATE_NAMES))) + 0.1 * np.sin(7 * t)[:, None]
    return Trial(
        trial_id="s",
        kind="semi",
        lead="FL",
        family="tile",
        time_s=t,
        disc=disc,
        c_gt=np.zeros((n, 4)),
        contact=rng.integers(0, 2, (n, 4)).astype(float),
        real_force=rng.uniform(0, 80, (n, 4)),
    )


def segment_reference(est: Estimator, trial: Trial, start: int, stop: int) -> np.ndarray:
    """Batch Ĉ (stop − start, 4) of a trial segment treated as its own trial (NaN early)."""
    sub = Trial(
        "seg",
        "",
        "",
        "",
        trial.time_s[start:stop],
        trial.disc[start:stop],
        trial.c_gt[start:stop],
        trial.contact[start:stop],
        trial.real_force[start:stop],
    )
    return est.estimate_trial(sub)


def run_online(online: OnlineEstimator, trial: Trial, gaps=(), bad=()) -> np.ndarray:
    out = np.full((len(trial), 4), np.nan)
    for i in range(len(trial)):
        disc = trial.disc[i].copy()
        if i in bad:
            disc[5] = np.nan
        c = online.push(disc, trial.contact[i], trial.real_force[i], gap_before=i in gaps)
        if c is not None:
            out[i] = c
    return out


ESTIMATORS = {
    "shipped": shipped,
    "random": lambda: random_cnn(WindowSpec()),
    "random_f32_norm": lambda: random_cnn(WindowSpec(), seed=1, f32_norm=True),
    "random_odd_length": lambda: random_cnn(WindowSpec(length=27, first_index=26), seed=2),
    "random_late_first": lambda: random_cnn(WindowSpec(first_index=30), seed=4),
    "random_force_contact": lambda: random_cnn(WindowSpec(extras=("force", "contact")), seed=5),
    "random_all_extras": lambda: random_cnn(
        WindowSpec(extras=("contact", "other_legs", "force")), seed=6
    ),
}


@pytest.mark.parametrize("which", list(ESTIMATORS))
def test_streaming_equals_the_batch_model_sample_by_sample(which):
    est = ESTIMATORS[which]()
    assert streaming_applicable(est)
    trial = make_trial()
    ref = est.estimate_trial(trial)
    stream = StreamingPaperCNN(est)
    feats = features(trial, est.spec)  # (T, 4, C)
    got = np.full_like(ref, np.nan)
    for i in range(len(trial)):
        c = stream.push(feats[i])
        if c is not None:
            got[i] = c
    first = est.spec.length - 1  # the streaming model answers once its window is full
    assert np.isnan(got[:first]).all()
    valid = ~np.isnan(ref[:, 0])
    assert valid[first:].sum() > 50
    np.testing.assert_allclose(got[valid], ref[valid], rtol=0, atol=TOL)
    # Not a trivially clamped output: most estimates lie strictly inside (0, 1).
    if which != "shipped":
        inside = (ref[valid] > 0) & (ref[valid] < 1)
        assert inside.mean() > 0.5


@pytest.mark.parametrize(
    "which", ["shipped", "random", "random_late_first", "random_force_contact"]
)
def test_online_streaming_equals_batch_path_with_a_gap_and_a_nan_sample(which):
    est = ESTIMATORS[which]()
    trial = make_trial(n=110)
    gaps, bad = (40,), (75,)
    streaming = OnlineEstimator(est)
    batch = OnlineEstimator(est, streaming=False)
    assert streaming.streaming is not None and batch.streaming is None
    got = run_online(streaming, trial, gaps, bad)
    want = run_online(batch, trial, gaps, bad)
    assert streaming.resets == batch.resets == 2
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=0, atol=TOL)
    # The segments between the resets are estimated as if they were trials of their own.
    m = est.spec.first_index
    for start, stop in ((0, 40), (40, 75), (76, 110)):
        seg = segment_reference(est, trial, start, stop)
        np.testing.assert_allclose(got[start:stop], seg, rtol=0, atol=TOL)
        assert np.isnan(got[start : start + m]).all()
    assert np.isnan(got[75]).all()
    assert ((got[~np.isnan(got)] >= 0) & (got[~np.isnan(got)] <= 1)).all()


def test_the_online_estimator_streams_the_shipped_model_and_falls_back_otherwise():
    assert OnlineEstimator(shipped()).streaming is not None
    tcn_spec = WindowSpec(layout="robot", extras=("contact",))
    tcn = build_model("tcn", tcn_spec.n_channels, tcn_spec.length, tcn_spec.n_outputs)
    norm = Normalizer(np.zeros(tcn_spec.n_channels), np.ones(tcn_spec.n_channels))
    assert OnlineEstimator(Estimator("tcn", tcn, tcn_spec, norm)).streaming is None
    extra = WindowSpec(extras=("force",))
    cnn = build_model("cnn", extra.n_channels, extra.length, extra.n_outputs)
    norm = Normalizer(np.zeros(extra.n_channels), np.ones(extra.n_channels))
    assert OnlineEstimator(Estimator("cnn", cnn, extra, norm)).streaming is not None
    # A CNN built for other channels than its spec's is not streamed.
    narrow = build_model("cnn", 9, extra.length, extra.n_outputs)
    assert not streaming_applicable(Estimator("cnn", narrow, extra, norm))
    padded = random_cnn(WindowSpec(length=30))  # first window repeats sample 0: batch path
    assert OnlineEstimator(padded).streaming is None
    with pytest.raises(ValueError):
        StreamingPaperCNN(padded)


@pytest.mark.parametrize(
    "extras", [(), ("force",), ("contact",), ("other_legs", "force", "contact")]
)
def test_one_sample_s_foot_features_match_the_window_features(extras):
    trial = make_trial(n=5)
    spec = WindowSpec(extras=extras)
    feats = features(trial, spec)
    index = foot_feature_index(spec.extras)
    for i in range(len(trial)):
        got = foot_sample_features(trial.disc[i], trial.contact[i], index, "contact" in extras)
        assert got.dtype == np.float32 and got.shape == (4, spec.n_channels)
        np.testing.assert_array_equal(got, feats[i])
