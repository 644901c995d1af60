"""Collapsibility models: the paper's CNN, GRU and RNN, and our four-foot causal TCN.

Every model maps a batch of windows ``(B, C, L)`` (channels first) to raw outputs
``(B, n_outputs)``; it is trained on the raw output (no output non-linearity, so the
paper's CNN is exactly its published layer stack) and :func:`to_collapsibility` clamps to
[0, 1] at inference for every model.

* ``cnn`` — Conv1d(9→280, k=5) → ReLU → MaxPool(2) → Conv1d(280→120, k=3) → ReLU →
  flatten (120×9) → Linear(1080→120) → Linear(120→1): 243,641 parameters for 9 × 26 inputs.
* ``gru`` — one GRU layer (64 hidden) over the window, its last hidden state → Linear(64→1).
* ``rnn`` — one Elman RNN layer (tanh, 64 hidden), last hidden state → Linear(64→64) →
  ReLU → Linear(64→1).  (The paper's counts for its GRU/RNN, 217,217 and 80,305, cannot
  come from one 64-unit layer over 9 inputs; we build the layers as described.)
* ``tcn`` (ours) — all four feet at once (``layout="robot"``: the 31 discrepancy channels —
  orientation, all 12 joint positions and velocities, the 4 foot-force errors — plus the
  real robot's measured contacts) through a causal dilated temporal CNN; the features of the
  window's last sample feed 4 outputs, one per foot.  Cross-leg patterns (a collapsing
  front leg pitches the body and loads the diagonal) are seen directly, and one forward
  pass serves all four feet.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from ddouble.io.config import did_you_mean


class PaperCNN(nn.Module):
    """The paper's CNN (see the module docstring)."""

    default_layout = "foot"

    def __init__(self, in_channels: int = 9, length: int = 26, n_outputs: int = 1) -> None:
        super().__init__()
        t = (length - 4) // 2 - 2
        if t < 1:
            raise ValueError(f"the paper CNN needs windows of ≥ 10 samples, got {length}")
        self.conv1 = nn.Conv1d(in_channels, 280, kernel_size=5)
        self.pool = nn.MaxPool1d(2)
        self.conv2 = nn.Conv1d(280, 120, kernel_size=3)
        self.fc1 = nn.Linear(120 * t, 120)
        self.fc2 = nn.Linear(120, n_outputs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.pool(torch.relu(self.conv1(x)))
        x = torch.relu(self.conv2(x))
        return self.fc2(self.fc1(torch.flatten(x, 1)))


class PaperGRU(nn.Module):
    """One GRU layer (64 hidden) + one linear layer on the last hidden state."""

    default_layout = "foot"

    def __init__(
        self, in_channels: int = 9, length: int = 26, n_outputs: int = 1, hidden: int = 64
    ) -> None:
        super().__init__()
        self.gru = nn.GRU(in_channels, hidden, num_layers=1, batch_first=True)
        self.fc = nn.Linear(hidden, n_outputs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        _, h = self.gru(x.transpose(1, 2))
        return self.fc(h[-1])


class PaperRNN(nn.Module):
    """One RNN layer (tanh, 64 hidden) + two linear layers (ReLU between)."""

    default_layout = "foot"

    def __init__(
        self, in_channels: int = 9, length: int = 26, n_outputs: int = 1, hidden: int = 64
    ) -> None:
        super().__init__()
        self.rnn = nn.RNN(in_channels, hidden, num_layers=1, batch_first=True)
        self.fc1 = nn.Linear(hidden, hidden)
        self.fc2 = nn.Linear(hidden, n_outputs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        _, h = self.rnn(x.transpose(1, 2))
        return self.fc2(torch.relu(self.fc1(h[-1])))


class _CausalBlock(nn.Module):
    """Causal dilated Conv1d → ReLU with a residual connection."""

    def __init__(self, channels: int, kernel: int, dilation: int) -> None:
        super().__init__()
        self.pad = (kernel - 1) * dilation
        self.conv = nn.Conv1d(channels, channels, kernel, dilation=dilation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv(nn.functional.pad(x, (self.pad, 0)))
        return x + torch.relu(y)


class FourFootTCN(nn.Module):
    """Our model: a causal dilated temporal CNN over all four feet, 4 outputs.

    Input projection Conv1d(C→width, k=1) → ReLU, then causal residual blocks with
    dilations 1, 2, 4, 8 (kernel 3: receptive field 31 samples, the whole 0.5 s window and
    more), then the last sample's features → Linear(width→width) → ReLU → Linear(width→4).
    """

    default_layout = "robot"

    def __init__(
        self,
        in_channels: int = 35,
        length: int = 26,
        n_outputs: int = 4,
        width: int = 64,
        kernel: int = 3,
        dilations: tuple[int, ...] = (1, 2, 4, 8),
    ) -> None:
        super().__init__()
        self.inp = nn.Conv1d(in_channels, width, 1)
        self.blocks = nn.Sequential(*[_CausalBlock(width, kernel, d) for d in dilations])
        self.fc1 = nn.Linear(width, width)
        self.fc2 = nn.Linear(width, n_outputs)
        self._lookback = 1 + (kernel - 1) * sum(dilations)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Only the last output sample is used: the samples older than the receptive field
        # cannot influence it, so drop them.
        x = x[..., -self._lookback :]
        h = self.blocks(torch.relu(self.inp(x)))[..., -1]
        return self.fc2(torch.relu(self.fc1(h)))


#: Registry: name → (model class, default window spec keyword arguments).
MODELS: dict[str, type[nn.Module]] = {
    "cnn": PaperCNN,
    "gru": PaperGRU,
    "rnn": PaperRNN,
    "tcn": FourFootTCN,
}
#: Default window specs per model (keyword arguments of WindowSpec).
DEFAULT_WINDOWS: dict[str, dict[str, Any]] = {
    "cnn": {"layout": "foot"},
    "gru": {"layout": "foot"},
    "rnn": {"layout": "foot"},
    "tcn": {"layout": "robot", "extras": ("contact",)},
}


class MeanEnsemble(nn.Module):
    """Several trained members of one model (one recipe, trained with several seeds): Ĉ is
    the mean of the members' Ĉ, each clamped to [0, 1] first.

    Built from trained checkpoints by :func:`ddouble.perception.ensemble.combine`
    (``ddouble ensemble``), never trained as a whole.  A single member's quirks (a spike on
    rigid ground one seed learned and another did not) are averaged out; the members' state
    dicts live under ``members.<i>.``.

    Args:
        member: the members' registered model name (:data:`MODELS`).
        members: how many (≥ 2).
        member_kwargs: the members' own model arguments.
    """

    def __init__(
        self,
        in_channels: int,
        length: int,
        n_outputs: int,
        member: str = "cnn",
        members: int = 2,
        **member_kwargs: Any,
    ) -> None:
        super().__init__()
        if member not in MODELS:
            raise ValueError(f"unknown member model {member!r} (choose from {', '.join(MODELS)})")
        if not isinstance(members, int) or members < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {members!r}")
        self.members = nn.ModuleList(
            build_model(member, in_channels, length, n_outputs, **member_kwargs)
            for _ in range(members)
        )
        self.default_layout = MODELS[member].default_layout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([to_collapsibility(m(x)) for m in self.members]).mean(0)


#: Models combined from trained ones (not trainable on their own): name → class.
COMBINED: dict[str, type[nn.Module]] = {"ensemble": MeanEnsemble}


def build_model(name: str, in_channels: int, length: int, n_outputs: int, **kwargs) -> nn.Module:
    """Instantiate a registered model (:data:`MODELS`, or a :data:`COMBINED` one)."""
    known = {**MODELS, **COMBINED}
    try:
        cls = known[name]
    except KeyError:
        hint = did_you_mean(name, known)
        raise ValueError(f"unknown model {name!r}{hint} (choose from {', '.join(known)})") from None
    return cls(in_channels=in_channels, length=length, n_outputs=n_outputs, **kwargs)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def to_collapsibility(raw: torch.Tensor) -> torch.Tensor:
    """Raw model output → Ĉ in [0, 1] (clamp; used at inference for every model)."""
    return raw.clamp(0.0, 1.0)
