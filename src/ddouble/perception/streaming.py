"""Streaming evaluation of the paper's CNN: one new sample in, the four feet's Ĉ out.

The online estimator evaluates :class:`~ddouble.perception.models.PaperCNN` on the window
ending at every new 50 Hz sample (stride 1), and consecutive windows share 25 of their 26
samples.  :class:`StreamingPaperCNN` gives the same numbers (to float32 rounding) as the
batch model on that window while computing only what the new sample adds:

* **conv1** (k = 5): one new output column, from the 5 newest normalised samples.  Columns
  are indexed by the absolute time of their last input sample: ``r1[t] = relu(conv1(x[t −
  4 … t]))``.
* **MaxPool(2)**: in the window ending at sample ``i`` the pooled pairs are ``(r1[t − 1],
  r1[t])`` for the times ``t`` that end the window's conv1 run in steps of 2 (``t ≡ i``
  when the number of conv1 columns, ``L − 4``, is even).  So every sample completes one
  pair, ``p[i] = max(r1[i − 1], r1[i])``, which belongs to the pooled sequence of the parity
  of ``i``; the two parities alternate from one window to the next.
* **conv2** (k = 3, on a pooled sequence): one new column ``r2[i] = relu(conv2(p[i − 4],
  p[i − 2], p[i]))``, on the same-parity pooled elements.
* **fc1 → fc2**: there is no non-linearity between the two linear layers, so they fold into
  one linear map of the flattened (120, nt) conv2 output, ``y = Σₙ vₙ · r2[tₙ] + b``
  (``nt = 9`` columns for L = 26).  Each new conv2 column is projected once onto all ``nt``
  position vectors (``g[t] = V r2[t]``, ``nt`` numbers per foot); the output sums, for each
  position ``n``, the projection of the column sitting there in the current window.

The normalisation (per-channel ``(x − mean) / std``) is applied to each new sample exactly
as :meth:`Normalizer.apply` does it (float32), so the conv1 input is bit-identical to the
batch path's.  The work per sample is about 0.45 M multiply-adds for the four feet (conv2
dominates) against 5.2 M for the batch forward pass; everything is float32 numpy with a few
small BLAS calls.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from ddouble.double.discrepancy import FOOT_CHANNELS
from ddouble.perception.models import MeanEnsemble, PaperCNN
from ddouble.robot import a1_constants as a1

_F32 = np.float32


def streaming_applicable(estimator: Any) -> bool:
    """Whether :func:`streaming_evaluator` has an incremental path for ``estimator``: a
    paper CNN as :func:`cnn_streaming_applicable` says, or a mean ensemble
    (:class:`~ddouble.perception.models.MeanEnsemble`) of such CNNs."""
    model = getattr(estimator, "model", None)
    if isinstance(model, MeanEnsemble):
        return all(cnn_streaming_applicable(_member_view(estimator, m)) for m in model.members)
    return cnn_streaming_applicable(estimator)


def streaming_evaluator(estimator: Any) -> StreamingPaperCNN | StreamingMean | None:
    """The incremental evaluator of ``estimator`` (None when it has none)."""
    if not streaming_applicable(estimator):
        return None
    if isinstance(estimator.model, MeanEnsemble):
        return StreamingMean(estimator)
    return StreamingPaperCNN(estimator)


def _member_view(estimator: Any, member: Any) -> Any:
    """An estimator-like view of one ensemble member (its model, the ensemble's window
    spec and normaliser, which every member shares)."""
    return SimpleNamespace(model=member, spec=estimator.spec, normalizer=estimator.normalizer)


def cnn_streaming_applicable(estimator: Any) -> bool:
    """Whether :class:`StreamingPaperCNN` can stand in for ``estimator`` online.

    It can for a :class:`PaperCNN` (1 output, conv1 k=5, MaxPool(2), conv2 k=3, as built by
    the registry) on the paper's foot layout, with or without the foot layout's extra
    channels (:data:`~ddouble.perception.windows.FOOT_EXTRAS`; ``WindowSpec`` refuses any
    other), whose first estimate comes
    with a full window (``spec.first_index + 1 ≥ spec.length``: no padding by repetition of
    the first sample).
    """
    model = getattr(estimator, "model", None)
    spec = getattr(estimator, "spec", None)
    if not isinstance(model, PaperCNN) or spec is None:
        return False
    try:
        ok = (
            spec.layout == "foot"
            and spec.channels[: len(FOOT_CHANNELS)] == FOOT_CHANNELS
            and spec.first_index + 1 >= spec.length
            and model.conv1.in_channels == spec.n_channels
            and model.conv1.kernel_size == (5,)
            and model.conv1.stride == (1,)
            and model.conv1.padding == (0,)
            and model.conv1.dilation == (1,)
            and model.conv1.groups == 1
            and model.conv2.kernel_size == (3,)
            and model.conv2.stride == (1,)
            and model.conv2.padding == (0,)
            and model.conv2.dilation == (1,)
            and model.conv2.groups == 1
            and model.pool.kernel_size == 2
            and model.pool.stride == 2
            and model.pool.padding == 0
            and model.pool.dilation == 1
            and not model.pool.ceil_mode
            and model.fc2.out_features == 1
            and model.fc1.in_features == model.conv2.out_channels * _n_conv2(spec.length)
        )
    except (AttributeError, TypeError):
        return False
    return bool(ok)


def _n_conv2(length: int) -> int:
    """Conv2 output columns of a window of ``length`` samples."""
    return (length - 4) // 2 - 2


def foot_sample_features(
    disc: np.ndarray, contact: np.ndarray, index: np.ndarray, with_contact: bool
) -> np.ndarray:
    """One sample's (4, C) float32 foot features, as
    :func:`~ddouble.perception.windows.features` gives them for that sample.

    Args:
        disc: (31,) discrepancy s_n.
        contact: (4,) the real feet's contact flags.
        index: :func:`~ddouble.perception.windows.foot_feature_index` of the spec's extras.
        with_contact: whether the spec has the ``contact`` extra (appended last).
    """
    x = disc[index]
    if with_contact:
        x = np.concatenate((x, np.asarray(contact, float).reshape(-1, 1)), axis=1)
    return x.astype(_F32)


class StreamingPaperCNN:
    """The paper's CNN evaluated incrementally, one 50 Hz sample at a time, four feet.

    Args:
        estimator: an :class:`~ddouble.perception.estimator.Estimator` for which
            :func:`cnn_streaming_applicable` holds (its weights and normaliser are copied; later
            changes to the estimator are not seen).

    :meth:`push` takes the raw (not normalised) features of the newest sample and returns
    Ĉ (4,) of the window of the last ``spec.length`` samples once that many have been
    pushed since the last :meth:`reset`, equal to ``estimator.estimate`` on that window.
    """

    def __init__(self, estimator: Any) -> None:
        if not cnn_streaming_applicable(estimator):
            raise ValueError("streaming needs a PaperCNN on the foot layout, first window full")
        model: PaperCNN = estimator.model
        spec = estimator.spec
        self.length: int = int(spec.length)
        n1 = self.length - 4  # conv1 output columns of a window
        self._nt = _n_conv2(self.length)  # conv2 output columns of a window
        # The window's last pooled pair ends ``_lag`` samples before the window's end (an
        # odd number of conv1 columns leaves the last one out of the pooling).
        self._lag = n1 % 2
        norm = estimator.normalizer
        # Kept in their own dtype: Normalizer.apply computes in the promoted dtype of the
        # float32 features and these, then rounds to float32.
        self._mean = np.asarray(norm.mean).reshape(-1)
        self._std = np.asarray(norm.std).reshape(-1)
        c_in = self._mean.size

        def np32(t) -> np.ndarray:
            return t.detach().cpu().numpy().astype(_F32)

        w1 = np32(model.conv1.weight)  # (C1, C_in, 5)
        self._c1 = w1.shape[0]
        # Samples buffer is (foot, 5 time steps, C_in) flattened to k*C_in + c.
        self._a1 = np.ascontiguousarray(w1.transpose(2, 1, 0).reshape(5 * c_in, self._c1))
        self._b1 = np32(model.conv1.bias)
        w2 = np32(model.conv2.weight)  # (C2, C1, 3)
        self._c2 = w2.shape[0]
        # Pooled buffer is (foot, 3 taps, C1) flattened to k*C1 + c.
        self._a2 = np.ascontiguousarray(w2.transpose(2, 1, 0).reshape(3 * self._c1, self._c2))
        self._b2 = np32(model.conv2.bias)
        # fc2 ∘ fc1 folded in float64: y = w · flatten(r2) + b, flatten index c * nt + n.
        f1w = model.fc1.weight.detach().cpu().double().numpy()  # (H, C2 * nt)
        f1b = model.fc1.bias.detach().cpu().double().numpy()
        f2w = model.fc2.weight.detach().cpu().double().numpy()  # (1, H)
        f2b = model.fc2.bias.detach().cpu().double().numpy()
        w = (f2w @ f1w).reshape(self._c2, self._nt)  # (C2, nt)
        self._v = np.ascontiguousarray(w.astype(_F32))  # g[t] = r2[t] @ v → (4, nt)
        self._bias = float((f2w @ f1b + f2b)[0])
        self._feet = a1.N_LEGS
        # Ring of the projections g of the last conv2 columns, indexed by time mod _ring.
        self._ring = 2 * self._nt
        nt, ring, lag = self._nt, self._ring, self._lag
        # For the window ending at i, position n holds the column of time
        # e − 2 (nt − 1 − n) with e = i − lag: the ring rows, per i mod ring.
        self._rows = [
            np.asarray([(i - lag - 2 * (nt - 1 - n)) % ring for n in range(nt)], np.intp)
            for i in range(ring)
        ]
        self._cols = np.arange(nt, dtype=np.intp)
        # Buffers (allocated once; reset() only rewinds the counter).
        f = self._feet
        self._x = np.zeros((f, 10, c_in), _F32)  # doubled ring of 5 normalised samples
        self._r1 = np.zeros((2, f, self._c1), _F32)  # the last two conv1 columns (t mod 2)
        self._p = np.zeros((2, f, 6, self._c1), _F32)  # per parity, doubled ring of 3
        self._g = np.zeros((ring, f, nt), _F32)
        self._n = 0  # samples pushed since the last reset

    @property
    def samples(self) -> int:
        """Samples pushed since the last :meth:`reset`."""
        return self._n

    def reset(self) -> None:
        """Forget every sample (the next window starts with the next push)."""
        self._n = 0

    def push(self, feats: np.ndarray) -> np.ndarray | None:
        """Add the newest sample; Ĉ (4,) of the window ending at it, or None while filling.

        Args:
            feats: (4, C) raw per-foot features of the new sample (roll, pitch, yaw rad; the
                leg's q discrepancies rad and q̇ discrepancies rad/s; the spec's extras),
                code leg order, as :func:`~ddouble.perception.windows.features` gives them
                for one sample (:func:`foot_sample_features`).
        Returns:
            (4,) float32 Ĉ clamped to [0, 1], or None before ``length`` samples.
        """
        n = self._n
        self._n = n + 1
        # Normalise exactly as Normalizer.apply does.
        xn = (np.asarray(feats, _F32) - self._mean) / self._std
        s = n % 5
        self._x[:, s] = xn
        self._x[:, s + 5] = xn
        if n < 4:
            return None
        # conv1 column of time n from samples n − 4 … n (ring slots s + 1 … s + 5).
        xw = self._x[:, s + 1 : s + 6].reshape(self._feet, -1)
        par = n & 1
        r1 = self._r1[par]
        np.matmul(xw, self._a1, out=r1)
        r1 += self._b1
        np.maximum(r1, 0.0, out=r1)
        if n < 5:
            return None
        # Pooled element of time n (parity n & 1): max of conv1 columns n − 1 and n.
        k = (n >> 1) % 3
        pbuf = self._p[par]
        pn = pbuf[:, k]
        np.maximum(self._r1[par ^ 1], r1, out=pn)
        pbuf[:, k + 3] = pn
        if n < 9:
            return None
        # conv2 column of time n from pooled n − 4, n − 2, n (ring slots k + 1 … k + 3).
        pw = pbuf[:, k + 1 : k + 4].reshape(self._feet, -1)
        r2 = pw @ self._a2
        r2 += self._b2
        np.maximum(r2, 0.0, out=r2)
        np.matmul(r2, self._v, out=self._g[n % self._ring])
        if n + 1 < self.length:
            return None
        rows = self._rows[n % self._ring]
        y = self._g[rows, :, self._cols].sum(axis=0)  # (4,)
        y += self._bias
        return np.clip(y, 0.0, 1.0, out=y)


class StreamingMean:
    """A mean ensemble of paper CNNs evaluated incrementally: one :class:`StreamingPaperCNN`
    per member, Ĉ the mean of their clamped Ĉ (as
    :class:`~ddouble.perception.models.MeanEnsemble` computes it, to float32 rounding).

    Args:
        estimator: an estimator of a :class:`~ddouble.perception.models.MeanEnsemble` for
            which :func:`streaming_applicable` holds.
    """

    def __init__(self, estimator: Any) -> None:
        if not isinstance(getattr(estimator, "model", None), MeanEnsemble) or not (
            streaming_applicable(estimator)
        ):
            raise ValueError("StreamingMean needs a mean ensemble of streamable paper CNNs")
        self.members = [
            StreamingPaperCNN(_member_view(estimator, m)) for m in estimator.model.members
        ]
        self.length = self.members[0].length

    @property
    def samples(self) -> int:
        """Samples pushed since the last :meth:`reset`."""
        return self.members[0].samples

    def reset(self) -> None:
        """Forget every sample."""
        for m in self.members:
            m.reset()

    def push(self, feats: np.ndarray) -> np.ndarray | None:
        """As :meth:`StreamingPaperCNN.push`: the members' mean Ĉ (4,), or None while filling."""
        outs = [m.push(feats) for m in self.members]
        if outs[0] is None:
            return None
        return np.mean(outs, axis=0, dtype=_F32)
