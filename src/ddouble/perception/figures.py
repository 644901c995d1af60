"""Figures of the collapsibility evaluation: the paper's Figs. 7 and 4.

* :func:`plot_estimates` (Fig. 7) — Ĉ of every model against C_gt over time, for the FR
  and BR feet, one column per trial (a collapsible and a semi-collapsible one).
* :func:`plot_discrepancy_image` (Fig. 4) — the normalised per-foot discrepancy features
  (the paper's 9 channels of the FR foot plus its foot-force error) over time, for a rigid,
  a semi-collapsible and a collapsible trial, with C_gt of FR below.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ddouble.double.discrepancy import STATE_NAMES
from ddouble.perception.windows import Trial
from ddouble.robot import a1_constants as a1

_FIG7_FEET = (("FR", 1), ("BR", 3))  # (paper name, code index)


def plot_estimates(
    trials: list[Trial], estimates: dict[str, dict[str, np.ndarray]], path: str | Path
) -> Path:
    """Fig. 7: Ĉ against C_gt over time for FR and BR.

    Args:
        trials: the trials to show (one column each).
        estimates: ``estimates[model label][trial_id]`` = (T, 4) Ĉ (NaN before the first
            full window).
        path: PNG file to write.
    Returns:
        The written path.
    """
    path = Path(path)
    n = max(len(trials), 1)
    fig, axes = plt.subplots(len(_FIG7_FEET), n, figsize=(5.5 * n, 5.5), sharey=True, squeeze=False)
    for col, trial in enumerate(trials):
        t = trial.time_s
        for row, (name, leg) in enumerate(_FIG7_FEET):
            ax = axes[row][col]
            ax.plot(t, trial.c_gt[:, leg], color="k", lw=2, label="C_gt")
            for label, per_trial in estimates.items():
                ax.plot(t, per_trial[trial.trial_id][:, leg], lw=1, label=f"Ĉ {label}")
            ax.axhline(0.2, color="grey", ls=":", lw=0.8)
            ax.set_ylim(-0.05, 1.05)
            ax.set_title(f"{trial.trial_id} ({trial.kind}) — {name}", fontsize=9)
            if col == 0:
                ax.set_ylabel("collapsibility")
            if row == len(_FIG7_FEET) - 1:
                ax.set_xlabel("time [s]")
    axes[0][0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _fr_rows() -> list[tuple[str, int]]:
    leg = a1.LEGS[1]
    rows = [("roll", 0), ("pitch", 1), ("yaw", 2)]
    for part, label in (("hip", "abduct"), ("upper", "hip"), ("lower", "knee")):
        rows.append((f"FR {label} q", STATE_NAMES.index(f"q_{leg}_{part}_rad")))
    for part, label in (("hip", "abduct"), ("upper", "hip"), ("lower", "knee")):
        rows.append((f"FR {label} q̇", STATE_NAMES.index(f"dq_{leg}_{part}_rad_s")))
    rows.append(("FR force", STATE_NAMES.index(f"foot_force_{leg}_n")))
    return rows


def plot_discrepancy_image(picks: dict[str, Trial | None], path: str | Path) -> Path:
    """Fig. 4: |discrepancy| of the FR features over time, one column per terrain kind.

    Each feature is scaled by its maximum over all shown trials, so the columns compare.

    Args:
        picks: ``{"rigid": trial, "semi": trial, "collapsible": trial}`` (None: no panel).
        path: PNG file to write.
    Returns:
        The written path.
    """
    path = Path(path)
    shown = [(k, t) for k, t in picks.items() if t is not None]
    rows = _fr_rows()
    n = max(len(shown), 1)
    fig, axes = plt.subplots(
        2,
        n,
        figsize=(5.0 * n, 5.5),
        squeeze=False,
        gridspec_kw={"height_ratios": [3, 1]},
    )
    if shown:
        imgs = [np.abs(t.disc[:, [i for _, i in rows]]).T for _, t in shown]
        scale = np.maximum(np.max([im.max(axis=1) for im in imgs], axis=0), 1e-12)
        for col, ((kind, trial), img) in enumerate(zip(shown, imgs, strict=True)):
            t = trial.time_s
            ax = axes[0][col]
            ax.imshow(
                img / scale[:, None],
                aspect="auto",
                cmap="viridis",
                vmin=0.0,
                vmax=1.0,
                interpolation="nearest",
                extent=(t[0], t[-1], len(rows) - 0.5, -0.5),
            )
            ax.set_yticks(range(len(rows)), [r[0] for r in rows] if col == 0 else [], fontsize=7)
            ax.set_title(f"{kind}: {trial.trial_id}", fontsize=9)
            axes[1][col].plot(t, trial.c_gt[:, 1], color="k", lw=1.2, label="C_gt FR")
            axes[1][col].set_ylim(-0.05, 1.05)
            axes[1][col].set_xlim(t[0], t[-1])
            axes[1][col].set_xlabel("time [s]")
        axes[1][0].legend(fontsize=7)
    fig.suptitle("Normalised discrepancy |X_real − X_double| (each feature / its max)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
