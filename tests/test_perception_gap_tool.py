"""tools/perception_gap.py: the selection rule on recipes trained with several seeds."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def _rows(*per_confirm: tuple[int, float], threshold: float = 0.2) -> list[dict]:
    """Selection rows at 0, 20, 40 ms: (safety errors, soft MAE %) each."""
    return [
        {"confirm_s": c, "reflex_threshold": threshold, "safety_errors": e, "soft_mae_pct": m}
        for c, (e, m) in zip((0.0, 0.02, 0.04), per_confirm, strict=True)
    ]


def _confirm(choice: dict) -> dict[str, float]:
    return {n: s["confirm_s"] for n, s in choice["setting"].items()}


def test_a_recipe_is_chosen_on_its_seeds_mean_not_on_its_best_seed(tool):
    selection = {
        # a: its best seed (2 errors) is the best single model, its mean (6) is not.
        "a@0": _rows((9, 3.0), (2, 3.0), (4, 3.0)),
        "a@1": _rows((9, 3.0), (10, 3.0), (8, 3.0)),
        # b: every seed at 4 errors at 40 ms (mean 4).
        "b@0": _rows((7, 2.0), (5, 2.0), (4, 2.5)),
        "b@1": _rows((7, 2.0), (6, 2.0), (4, 2.0)),
    }
    choice = tool("perception_gap").choose(selection)
    assert choice["recipe"] == "b"
    # b's confirmation is the one with the fewest mean errors (40 ms), shared by its seeds;
    # a's means tie at 20 and 40 ms (6 errors, the same MAE): the shorter time wins.
    assert choice["recipes"]["b"]["confirm_s"] == 0.04
    assert choice["recipes"]["a"]["confirm_s"] == 0.02
    assert _confirm(choice) == {"a@0": 0.02, "a@1": 0.02, "b@0": 0.04, "b@1": 0.04}
    assert choice["recipes"]["b"]["mean_safety_errors"] == 4.0
    assert choice["recipes"]["b"]["safety_errors_range"] == [4, 4]
    assert choice["recipes"]["a"]["safety_errors_range"] == [2, 10]
    # Within b, the seed with the lower soft MAE at b's confirmation (a tie on errors).
    assert choice["model"] == "b@1"
    # a's seeds span b's: the difference is inside the seed spread.
    assert choice["separated"] is False


def test_recipes_of_one_seed_are_chosen_as_single_models_and_can_be_separated(tool):
    selection = {
        "old": _rows((9, 3.0), (7, 3.5), (7, 3.1)),
        "new": _rows((8, 2.0), (3, 2.7), (3, 2.9)),
    }
    choice = tool("perception_gap").choose(selection)
    assert choice["recipe"] == choice["model"] == "new"
    # The per-model rule: fewest errors, then the lower MAE (20 ms for new, 40 ms for old).
    assert _confirm(choice) == {"old": 0.04, "new": 0.02}
    assert choice["separated"] is True
    assert (
        tool("perception_gap").choose({"only": _rows((1, 1.0), (1, 1.0), (1, 1.0))})["separated"]
        is None
    )


def test_a_lower_reflex_threshold_is_chosen_only_for_fewer_errors_and_a_tie_keeps_the_higher(tool):
    # Rows of two thresholds, 0.16 then 0.2, each at 0, 20 and 40 ms.
    fewer = _rows((5, 3.0), (2, 3.0), (3, 3.0), threshold=0.16) + _rows(
        (5, 3.0), (4, 3.0), (4, 3.0)
    )
    choice = tool("perception_gap").choose({"m": fewer})
    assert choice["setting"]["m"] == {"confirm_s": 0.02, "reflex_threshold": 0.16}
    tie = _rows((5, 3.0), (3, 3.0), (3, 3.0), threshold=0.16) + _rows((5, 3.0), (3, 3.0), (4, 3.0))
    choice = tool("perception_gap").choose({"m": tie})
    assert choice["setting"]["m"] == {"confirm_s": 0.02, "reflex_threshold": 0.2}


def test_models_scored_on_different_settings_are_refused_by_name(tool):
    selection = {
        "a@0": _rows((1, 1.0), (1, 1.0), (1, 1.0)),
        "a@1": _rows((1, 1.0), (1, 1.0), (1, 1.0), threshold=0.16),
    }
    with pytest.raises(ValueError, match="a@1"):
        tool("perception_gap").choose(selection)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--model", "m"], "NAME=CHECKPOINT"),
        (["--model", "m=x.safetensors", "--confirm-ms", "a"], "comma-separated numbers"),
        (["--model", "m=missing.safetensors"], "not found"),
    ],
)
def test_bad_arguments_and_missing_files_are_one_line_without_a_traceback(tmp_path, args, message):
    tool = Path(__file__).resolve().parents[1] / "tools" / "perception_gap.py"
    run = subprocess.run(
        [sys.executable, str(tool), "--select", str(tmp_path), "--out", str(tmp_path / "o"), *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert run.returncode != 0
    assert message in run.stderr and "Traceback" not in run.stderr
