"""The experiment suite's bookkeeping: selection, the results table, the suite report."""

from __future__ import annotations

import pytest

from ddouble import cli
from ddouble.runs.experiments import (
    EXPERIMENTS,
    WITHSTAND_EXPERIMENTS,
    effect_markdown,
    results_table,
    select,
    table_markdown,
    write_suite_report,
)
from ddouble.sim.scenario import load_scenario


def test_every_experiment_names_a_shipped_scenario():
    for exp in (*EXPERIMENTS, *WITHSTAND_EXPERIMENTS):
        assert load_scenario(exp.scenario).name == exp.scenario


def test_a_group_name_selects_its_experiments_once_and_the_default_is_the_papers_suite():
    assert select(None) == list(EXPERIMENTS)
    withstand = select(["withstand"])
    assert withstand == list(WITHSTAND_EXPERIMENTS) and all(e.compare_reflex for e in withstand)
    # A name also in a named group counts once, where it first appears.
    both = select(["pitfall_deep", "withstand", "paper"])
    names = [e.name for e in both]
    assert names[0] == "pitfall_deep" and len(names) == len(set(names))
    assert set(names) == {e.name for e in (*EXPERIMENTS, *WITHSTAND_EXPERIMENTS)}


def test_select_refuses_unknown_names(capsys):
    assert [e.name for e in select(["pitfall_deep"])] == ["pitfall_deep"]
    with pytest.raises(ValueError, match="unknown experiments"):
        select(["pitfall_deep", "moon"])
    assert cli.main(["experiments", "--out", "x", "--only", "moon"]) == 2
    assert "moon" in capsys.readouterr().err
    assert cli.main(["experiments", "--out", "x", "--real", "gazebo"]) == 2


def _run(exp, seed, reflex, collapse, latency, mae_fr, error=None, lost=None, condition=None):
    return {
        "experiment": exp, "real": "sim", "seed": seed, "reflex": reflex,
        **({"condition": condition} if condition else {}),
        "folder": f"{exp}/sim/seed{seed}", "error": error,
        "mae_percent_FL": 0.1, "mae_percent_FR": mae_fr, "mae_percent_BL": 0.1,
        "mae_percent_BR": 1.0, "mae_percent_mean": 0.5, "stiffness_mae_percent_mean": 9.0,
        "detection_latency_s": latency, "false_alarms": 1 if seed == 0 else 0,
        "fell": collapse, "went_down": collapse, "entered_collapse": collapse,
        "reflex_count": 1 if reflex else 0,
        "estimator_latency_median_ms": 5.0, "fr_hip_q_pearson_run": 0.99,
        "perception_lost_s": lost,
    }  # fmt: skip


def test_results_table_counts_falls_with_and_without_reflex(tmp_path):
    exps = select(["flat_collapsible"])
    runs = [
        _run("flat_collapsible", 0, True, False, 0.10, 4.0),
        _run("flat_collapsible", 1, True, True, 0.30, 6.0),
        _run("flat_collapsible", 0, False, True, None, 5.0),
        _run("flat_collapsible", 1, False, True, None, 5.0, lost=1.2),
        _run("flat_collapsible", 2, True, False, None, None, error="boom"),
    ]
    (row,) = results_table(runs, exps, ("sim",))
    assert row["n"] == 2 and row["failed_runs"] == 1
    # A run the perception watchdog stopped is counted, so that a table of stopped runs
    # does not read as a table of safe ones.
    assert (row["safe_stops"], row["n_runs"]) == (1, 4)
    assert row["mae_percent_FR"] == pytest.approx(5.0)
    assert row["detection_latency_s"] == pytest.approx(0.2)
    assert row["falls_with_reflex"] == 1 and row["falls_without_reflex"] == 2
    assert row["n_without_reflex"] == 2 and row["false_alarms"] == 1
    md = table_markdown([row])
    assert "| 1/2 | 2/2 |" in md and "5.00" in md
    effect = {
        "without": {"real_loop_p99_ms": 2.6, "estimates_received": None},
        "with": {"real_loop_p99_ms": 2.7, "estimates_received": 140},
    }
    page = write_suite_report(tmp_path, [row], runs, effect).read_text()
    assert "flat_collapsible/sim/seed2" in page and "failed: boom" in page
    assert "without estimator" in page and "2.7" in page
    assert "| real_loop_p99_ms | 2.60 | 2.70 |" in effect_markdown(effect)


def test_the_full_reflex_is_a_third_condition_counted_on_its_own():
    from ddouble.runs.experiments import conditions

    (pit,) = select(["pitfall_deep"])
    (step,) = select(["step_rigid"])
    assert conditions(pit, False) == ("velocity", "none")
    assert conditions(pit, True) == ("velocity", "none", "full")
    assert conditions(step, True) == ("velocity", "full")
    runs = [
        _run("pitfall_deep", 0, True, True, 0.1, 4.0),  # velocity only (an old summary)
        _run("pitfall_deep", 0, False, True, None, 5.0),  # none
        _run("pitfall_deep", 0, True, False, 0.1, 4.0, condition="full"),
        _run("pitfall_deep", 1, True, True, 0.1, 4.0, condition="full"),
    ]
    (row,) = results_table(runs, [pit], ("sim",))
    assert (row["n"], row["falls_with_reflex"]) == (1, 1)
    assert (row["n_without_reflex"], row["falls_without_reflex"]) == (1, 1)
    assert (row["n_full_reflex"], row["falls_with_full_reflex"]) == (2, 1)
    assert row["n_runs"] == 4 and row["full_reflex_fired"] == 2
    assert "| 1/1 | 1/1 | 1/2 |" in table_markdown([row])
