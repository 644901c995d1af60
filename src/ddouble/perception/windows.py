"""Windows of discrepancy features, labels, the trial-level split and normalisation.

A trial's 50 Hz rows (``disc_*`` columns, see :data:`ddouble.double.discrepancy.STATE_NAMES`)
become, per window end index ``i`` (causal: the window is samples ``i − L + 1 … i``):

* ``layout="foot"`` (the paper's): one window per foot, channels roll, pitch, yaw and that
  leg's 3 joint position and 3 joint velocity discrepancies (9 channels), optionally more
  (:data:`FOOT_EXTRAS`); label ``C_gt`` of that foot at sample ``i``.
* ``layout="robot"`` (our four-foot model): one window per sample with all 31 discrepancy
  channels (orientation, 12 q, 12 q̇, 4 foot forces) plus optional extras
  (:data:`ROBOT_EXTRAS`); label the four ``C_gt`` at sample ``i``.

Windows end every ``stride`` samples (2 = 0.04 s for training, 1 for evaluation) from
``first_index`` (25: the first sample with a full 26-sample history) on; a window reaching
before the first sample (only for ``length > first_index + 1``) repeats sample 0.

With a **standing calibration** (``WindowSpec.calibration_s = (t0, t1)``) every
discrepancy channel first has its mean over the trial's samples with ``t0 ≤ time < t1``
subtracted: the robot stands there, before it walks, so the offset is the static part of
the gap between the real robot and its double (joint errors under load, sensor biases),
which differs from one robot, engine or session to the next.  The span ends no later than
the first window (``first_index / rate_hz``), so the online estimator
(:class:`~ddouble.perception.online.OnlineEstimator`) has its offset before its first
estimate and computes the same numbers.

Arrays are ``(N, C, L)`` float32 (channels first, as ``torch.nn.Conv1d`` wants).
Normalisation statistics (mean/std per channel) come from the training trials only
(:func:`fit_normalizer`) and travel with the model.  The split is by trial, never by window
(:func:`split_trials`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ddouble.double.discrepancy import FOOT_CHANNELS, STATE_NAMES
from ddouble.robot import a1_constants as a1

#: Extra channels a per-foot window can carry (besides the paper's 9).
FOOT_EXTRAS = ("force", "other_legs", "contact")
#: Extra channels a whole-robot window can carry (besides the 31 discrepancies).
ROBOT_EXTRAS = ("contact", "real_force")
_JOINT_PARTS = ("hip", "upper", "lower")  # column names: abduction, hip, knee


class WindowError(ValueError):
    """A window specification or a trial cannot produce windows; the message says why."""


@dataclass(frozen=True)
class WindowSpec:
    """How trials become model inputs.

    Attributes:
        length: samples per window (26 = 0.5 s at 50 Hz).
        stride: samples between training windows (2 = 0.04 s).
        layout: ``foot`` (one window per foot, one label) or ``robot`` (all feet, 4 labels).
        extras: extra channel groups (:data:`FOOT_EXTRAS` / :data:`ROBOT_EXTRAS`).
        first_index: first window end index (25 by default for every model, so that all
            models are scored on the same samples).
        rate_hz: sample rate of the rows.
        calibration_s: (start, end) s of the standing calibration (see the module
            docstring), or None (no calibration).  It must end by the first window's end.
    """

    length: int = 26
    stride: int = 2
    layout: str = "foot"
    extras: tuple[str, ...] = ()
    first_index: int = 25
    rate_hz: float = 50.0
    calibration_s: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "extras", tuple(self.extras))
        if self.length < 1 or self.stride < 1 or self.first_index < 0:
            raise WindowError(f"bad window spec {self}")
        if self.calibration_s is not None:
            t0, t1 = (float(t) for t in self.calibration_s)
            object.__setattr__(self, "calibration_s", (t0, t1))
            first_s = self.first_index / self.rate_hz
            if not 0.0 <= t0 < t1 <= first_s + 1e-9:
                raise WindowError(
                    f"calibration_s must be (start, end) with 0 ≤ start < end ≤ {first_s:g} s "
                    f"(the first window's end), got {self.calibration_s}"
                )
        allowed = {"foot": FOOT_EXTRAS, "robot": ROBOT_EXTRAS}.get(self.layout)
        if allowed is None:
            raise WindowError(f"layout must be 'foot' or 'robot', got {self.layout!r}")
        bad = [e for e in self.extras if e not in allowed]
        if bad:
            raise WindowError(f"unknown extras {bad} for layout {self.layout!r} ({allowed})")

    @property
    def channels(self) -> tuple[str, ...]:
        """Channel names, in the order of the window's channel axis."""
        if self.layout == "foot":
            names = list(FOOT_CHANNELS)
            if "force" in self.extras:
                names.append("foot_force")
            if "other_legs" in self.extras:
                for rel in ("lateral", "fore_aft", "diagonal"):
                    names += [f"{rel}_{c}" for c in FOOT_CHANNELS[3:]]
            if "contact" in self.extras:
                names.append("contact")
            return tuple(names)
        names = list(STATE_NAMES)
        if "contact" in self.extras:
            names += [f"contact_{leg}" for leg in a1.LEGS]
        if "real_force" in self.extras:
            names += [f"real_foot_force_{leg}_n" for leg in a1.LEGS]
        return tuple(names)

    @property
    def n_channels(self) -> int:
        return len(self.channels)

    @property
    def n_outputs(self) -> int:
        return 1 if self.layout == "foot" else a1.N_LEGS

    @property
    def duration_s(self) -> float:
        return self.length / self.rate_hz

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["extras"] = list(self.extras)
        if self.calibration_s is None:
            del d["calibration_s"]  # (the cards of models without one stay as they were)
        else:
            d["calibration_s"] = list(self.calibration_s)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> WindowSpec:
        if not isinstance(d, dict):  # `k in d` of a string would pass for a default spec
            raise WindowError(f"a window spec must be an object, got {d!r:.40}")
        keys = ("length", "stride", "layout", "extras", "first_index", "rate_hz", "calibration_s")
        tuples = ("extras", "calibration_s")
        return cls(
            **{
                k: (tuple(d[k]) if k in tuples and d[k] is not None else d[k])
                for k in keys
                if k in d
            }
        )


@dataclass
class Trial:
    """One trial's arrays (code leg order FL, FR, RL, RR).

    Attributes:
        trial_id, kind, lead, family: from the manifest spec (``lead`` in paper names).
        time_s: (T,) time of each row.
        disc: (T, 31) discrepancy s_n in :data:`STATE_NAMES` order.
        c_gt: (T, 4) ground-truth collapsibility.
        contact: (T, 4) the real robot's measured contact (0/1).
        real_force: (T, 4) the real robot's measured foot forces, N.
    """

    trial_id: str
    kind: str
    lead: str
    family: str
    time_s: np.ndarray
    disc: np.ndarray
    c_gt: np.ndarray
    contact: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    real_force: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    def __len__(self) -> int:
        return len(self.time_s)


def trial_from_table(table, entry: dict[str, Any]) -> Trial:
    """A :class:`Trial` from a pyarrow table of rows and its manifest entry."""
    names = set(table.column_names)
    need = ["time_s"] + [f"disc_{n}" for n in STATE_NAMES] + [f"real_c_gt_{x}" for x in a1.LEGS]
    missing = [n for n in need if n not in names]
    if missing:
        raise WindowError(f"trial {entry.get('trial_id')!r} lacks columns {missing[:5]}")

    def col(name: str) -> np.ndarray:
        return np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=np.float64)

    def optional(prefix: str, suffix: str) -> np.ndarray:
        cols = [f"{prefix}{leg}{suffix}" for leg in a1.LEGS]
        if all(c in names for c in cols):
            return np.stack([col(c) for c in cols], axis=1)
        return np.zeros((table.num_rows, a1.N_LEGS))

    spec = entry.get("spec", {})
    return Trial(
        trial_id=entry["trial_id"],
        kind=spec.get("kind", ""),
        lead=spec.get("lead", ""),
        family=spec.get("family", ""),
        time_s=col("time_s"),
        disc=np.stack([col(f"disc_{n}") for n in STATE_NAMES], axis=1),
        c_gt=np.stack([col(f"real_c_gt_{leg}") for leg in a1.LEGS], axis=1),
        contact=optional("real_contact_", ""),
        real_force=optional("real_foot_force_", "_n"),
    )


def load_trials(dataset, trial_ids: list[str] | None = None) -> list[Trial]:
    """Trials of a :class:`ddouble.runs.collect.Dataset` (all, or ``trial_ids`` in order)."""
    entries = {e["trial_id"]: e for e in dataset.trials}
    ids = list(entries) if trial_ids is None else list(trial_ids)
    unknown = [t for t in ids if t not in entries]
    if unknown:
        raise WindowError(f"trials {unknown[:5]} are not in {dataset.root}")
    return [trial_from_table(dataset.table(t), entries[t]) for t in ids]


# -- features --------------------------------------------------------------------------------
def leg_columns(leg: int) -> tuple[list[int], list[int]]:
    """Indices in STATE_NAMES of one leg's q (abduction, hip, knee) and dq."""
    name = a1.LEGS[leg]
    q = [STATE_NAMES.index(f"q_{name}_{p}_rad") for p in _JOINT_PARTS]
    dq = [STATE_NAMES.index(f"dq_{name}_{p}_rad_s") for p in _JOINT_PARTS]
    return q, dq


def foot_feature_index(extras: tuple[str, ...] = ()) -> np.ndarray:
    """(4, C) indices into the discrepancy vector s_n of each foot's channels.

    Row ``leg`` is roll, pitch, yaw, the leg's 3 joint position and 3 joint velocity
    discrepancies (code leg order), then, with ``extras``, the foot's force discrepancy
    (``force``) and the other legs' joint discrepancies (``other_legs``: lateral, fore-aft,
    diagonal partner).  The ``contact`` extra is not a discrepancy: it comes last, from the
    real robot's contact flags.  One definition for :func:`features` and the streaming
    estimator.
    """
    rows = []
    for leg in range(a1.N_LEGS):
        q, dq = leg_columns(leg)
        row = [0, 1, 2, *q, *dq]
        if "force" in extras:
            row.append(STATE_NAMES.index(f"foot_force_{a1.LEGS[leg]}_n"))
        if "other_legs" in extras:
            for other in (leg ^ 1, leg ^ 2, leg ^ 3):
                oq, odq = leg_columns(other)
                row += [*oq, *odq]
        rows.append(row)
    return np.asarray(rows, dtype=np.intp)


def calibration_offset(trial: Trial, spec: WindowSpec) -> np.ndarray | None:
    """(31,) mean discrepancy over the trial's standing calibration span, or None when the
    spec has none.

    Raises:
        WindowError: the trial has no sample in the span.
    """
    if spec.calibration_s is None:
        return None
    t0, t1 = spec.calibration_s
    inside = (trial.time_s >= t0 - 1e-9) & (trial.time_s < t1 - 1e-9)
    if not inside.any():
        raise WindowError(
            f"trial {trial.trial_id!r} has no sample in the calibration span {t0:g}–{t1:g} s"
        )
    return trial.disc[inside].mean(axis=0)


def features(trial: Trial, spec: WindowSpec) -> np.ndarray:
    """Per-sample features: (T, 4, C) for the foot layout, (T, C) for the robot layout
    (discrepancies less the standing calibration's offset, when the spec has one)."""
    s = trial.disc
    offset = calibration_offset(trial, spec)
    if offset is not None:
        s = s - offset
    if spec.layout == "robot":
        parts = [s]
        if "contact" in spec.extras:
            parts.append(trial.contact)
        if "real_force" in spec.extras:
            parts.append(trial.real_force)
        return np.concatenate(parts, axis=1).astype(np.float32)
    feats = s[:, foot_feature_index(spec.extras)]  # (T, 4, C): the discrepancy channels
    if "contact" in spec.extras:
        feats = np.concatenate((feats, trial.contact[:, :, None]), axis=2)
    return feats.astype(np.float32)


def window_ends(n_samples: int, spec: WindowSpec, stride: int | None = None) -> np.ndarray:
    """End indices of the windows of a trial of ``n_samples`` rows."""
    return np.arange(spec.first_index, n_samples, stride or spec.stride, dtype=np.int64)


def gather(feats: np.ndarray, ends: np.ndarray, length: int) -> np.ndarray:
    """Causal windows ``feats[i − length + 1 … i]`` for each end ``i`` (index < 0 → 0).

    Args:
        feats: (T, ..., C) per-sample features.
        ends: (N,) end indices.
    Returns:
        (N, ..., C, length) windows, channels before time.
    """
    idx = ends[:, None] + np.arange(1 - length, 1)[None, :]
    w = feats[np.clip(idx, 0, None)]  # (N, L, ..., C)
    return np.ascontiguousarray(np.moveaxis(w, 1, -1))


@dataclass
class Windows:
    """Windows of one or more trials.

    Attributes:
        x: (N, C, L) float32 inputs (not normalised).
        y: (N, n_outputs) float32 labels (C_gt at the window's last sample).
        trial: (N,) index into ``trial_ids``.
        end: (N,) window end index (sample) within its trial.
        foot: (N,) foot index (foot layout) or −1 (robot layout).
        trial_ids: the trials, in order.
    """

    x: np.ndarray
    y: np.ndarray
    trial: np.ndarray
    end: np.ndarray
    foot: np.ndarray
    trial_ids: list[str]

    def __len__(self) -> int:
        return len(self.x)


def trial_windows(trial: Trial, spec: WindowSpec, stride: int | None = None) -> Windows:
    """All windows of one trial (every ``stride`` samples, default the spec's)."""
    feats = features(trial, spec)
    ends = window_ends(len(trial), spec, stride)
    c = spec.n_channels
    if spec.layout == "robot":
        x = gather(feats, ends, spec.length) if len(ends) else np.zeros((0, c, spec.length))
        y = trial.c_gt[ends]
        foot = np.full(len(ends), -1)
        end = ends
    else:
        if len(ends):
            x = gather(feats, ends, spec.length).reshape(-1, c, spec.length)  # (N*4, C, L)
        else:
            x = np.zeros((0, c, spec.length))
        y = trial.c_gt[ends].reshape(-1, 1)
        foot = np.tile(np.arange(a1.N_LEGS), len(ends))
        end = np.repeat(ends, a1.N_LEGS)
    return Windows(
        x.astype(np.float32),
        y.astype(np.float32),
        np.zeros(len(x), dtype=np.int64),
        end.astype(np.int64),
        foot.astype(np.int64),
        [trial.trial_id],
    )


def build_windows(trials: list[Trial], spec: WindowSpec, stride: int | None = None) -> Windows:
    """Windows of several trials, concatenated."""
    parts = [trial_windows(t, spec, stride) for t in trials]
    if not parts:
        raise WindowError("no trials to build windows from")
    return Windows(
        np.concatenate([p.x for p in parts]),
        np.concatenate([p.y for p in parts]),
        np.concatenate([np.full(len(p), k, dtype=np.int64) for k, p in enumerate(parts)]),
        np.concatenate([p.end for p in parts]),
        np.concatenate([p.foot for p in parts]),
        [t.trial_id for t in trials],
    )


# -- normalisation ---------------------------------------------------------------------------
@dataclass
class Normalizer:
    """Per-channel standardisation ``(x − mean) / std``."""

    mean: np.ndarray
    std: np.ndarray

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Normalise (..., C, L) windows (channel axis −2)."""
        return ((x - self.mean[:, None]) / self.std[:, None]).astype(np.float32)

    def to_dict(self) -> dict[str, list[float]]:
        return {"mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Normalizer:
        return cls(np.asarray(d["mean"], np.float32), np.asarray(d["std"], np.float32))


def fit_normalizer(trials: list[Trial], spec: WindowSpec) -> Normalizer:
    """Mean/std per channel over every sample of the given (training) trials.

    For the foot layout the four feet share one model, so statistics pool the feet.  A
    constant channel gets std 1.
    """
    if not trials:
        raise WindowError("no training trials to compute normalisation statistics from")
    feats = np.concatenate([features(t, spec).reshape(-1, spec.n_channels) for t in trials]).astype(
        np.float64
    )
    mean = feats.mean(axis=0)
    std = feats.std(axis=0)
    std = np.where(std > 1e-8, std, 1.0)
    return Normalizer(mean.astype(np.float32), std.astype(np.float32))


# -- split -----------------------------------------------------------------------------------
def split_trials(
    entries: list[dict[str, Any]], test_fraction: float = 0.2, seed: int = 0
) -> tuple[list[str], list[str]]:
    """Seeded 80/20 split *by trial*, stratified by trial kind (and spread over lead legs).

    Within each kind, ``round(test_fraction · n)`` trials go to the test split (at least one
    when the kind has two or more trials, never all of them); they are drawn round-robin over
    the lead legs in a seeded order, so that the paper protocol's test split holds one
    semi-collapsible and one collapsible trial per lead leg.

    Args:
        entries: manifest trial entries (with ``trial_id`` and ``spec``) or :class:`Trial`.
    Returns:
        (train ids, test ids), each in the entries' order.
    """
    if not 0.0 <= test_fraction < 1.0:
        raise WindowError(f"test_fraction must be in [0, 1), got {test_fraction}")

    def info(e) -> tuple[str, str, str]:
        if isinstance(e, Trial):
            return e.trial_id, e.kind, e.lead
        spec = e.get("spec", {})
        return e["trial_id"], spec.get("kind", ""), spec.get("lead", "")

    items = [info(e) for e in entries]
    ids = [i for i, _, _ in items]
    if len(set(ids)) != len(ids):
        raise WindowError("duplicate trial ids")
    rng = np.random.default_rng(seed)
    test: set[str] = set()
    for kind in sorted({k for _, k, _ in items}):
        group = [(i, lead) for i, k, lead in items if k == kind]
        n = len(group)
        n_test = round(test_fraction * n)
        if test_fraction > 0 and n >= 2:
            n_test = min(max(n_test, 1), n - 1)
        leads = sorted({lead for _, lead in group})
        leads = [leads[j] for j in rng.permutation(len(leads))]
        queues = {}
        for lead in leads:
            members = [i for i, ld in group if ld == lead]
            queues[lead] = [members[j] for j in rng.permutation(len(members))]
        order: list[str] = []
        while any(queues.values()):
            for lead in leads:
                if queues[lead]:
                    order.append(queues[lead].pop(0))
        test.update(order[:n_test])
    return [i for i in ids if i not in test], [i for i in ids if i in test]
