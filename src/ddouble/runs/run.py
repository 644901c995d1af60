"""``ddouble run``: which mode (lockstep, networked, the main job), checked before any
process starts, run, and summed up.

* lockstep: both robots in this process, stepped alternately (:mod:`ddouble.double.lockstep`);
* session: synchronizer, real side and double as processes (:mod:`ddouble.runs.session`);
* perceive: a session with the online estimator and the reflex (:mod:`ddouble.runs.perceive`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ddouble import backends
from ddouble.control.support import SUPPORT_FIGURES
from ddouble.double.lockstep import LockstepConfig
from ddouble.io.table_log import TableLog
from ddouble.runs.session import SessionConfig

#: The modes of ``ddouble run``.
MODES = ("lockstep", "session", "perceive")


class RunModeError(ValueError):
    """A combination of options that no mode runs."""


def choose_mode(session: SessionConfig, *, lockstep: bool, estimator: bool, live: bool) -> str:
    """The mode of a run (one of :data:`MODES`), after checking the real side's backend
    and options; raise ``ValueError`` (:class:`RunModeError`, ``BackendError``) otherwise."""
    backend, argument = backends.parse_real(session.real)
    backend.check(session.real_options, lockstep=lockstep, argument=argument)
    if backend.recorded:  # a log that does not replay: refused before any process starts
        from ddouble.double.replay import check_replay

        check_replay(argument)
    if estimator:
        if lockstep or not session.sync:
            raise RunModeError("--model runs over the synchronizer (no --lockstep, --no-sync)")
        return "perceive"
    if lockstep and live:
        raise RunModeError("--live streams a networked run (no --lockstep)")
    if lockstep and session.support_reflex:
        raise RunModeError("--support-reflex runs on the networked real side (no --lockstep)")
    if lockstep and session.gui:
        raise RunModeError("--gui shows a networked run, one window per side (no --lockstep)")
    return "lockstep" if lockstep else "session"


@dataclass(frozen=True, kw_only=True)
class RunResult:
    """A finished lockstep or networked run: its log, sync events and figures."""

    log: TableLog
    events: list[tuple[int, float, str]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)


def lockstep_config(session: SessionConfig) -> LockstepConfig:
    """The lockstep run of ``session``'s scenario, real side, seed and re-anchoring."""
    from ddouble.double.anchor import AnchorConfig
    from ddouble.sim.scenario import load_scenario

    every = session.anchor_every_s
    return LockstepConfig(
        scenario=load_scenario(session.scenario, list(session.overrides)),
        real_backend=session.real,
        imperfect=session.imperfect,
        seed=session.seed,
        duration_s=session.duration_s,
        anchor=None if every is None else AnchorConfig(every_s=every),
    )


def run_in_lockstep(
    session: SessionConfig,
    config: LockstepConfig,
    on_progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Run ``config`` (from :func:`lockstep_config`) and sum it up."""
    from ddouble.double.lockstep import run_lockstep

    res = run_lockstep(config, on_progress)
    anchor = res.anchor.figures() if res.anchor is not None else {}
    summary = _summary(res.log, [], session, True, anchor)
    summary["fell"] = res.real_fell  # (the real robot's own fall check, as networked runs)
    return RunResult(log=res.log, summary=summary)


def run_networked(session: SessionConfig, listeners: tuple[Any, ...] = ()) -> RunResult:
    """Run ``session`` as processes on localhost and sum it up."""
    from ddouble.double.summary import anchor_figures, loop_overrun
    from ddouble.runs.session import run_session

    res = run_session(session, None, listeners)
    anchor = anchor_figures(res.side_figures.get("double", {}))
    summary = _summary(res.log, res.events, session, False, anchor)
    # The real side's damping fault, if any ("" when none): the run's exit code follows it.
    real = res.side_figures.get("real", {})
    summary["robot_fault"] = real.get("robot_fault", "")
    # The perception watchdog's safe stop (None: never): the exit code follows it too.
    summary["perception_lost_s"] = real.get("perception_lost_s")
    summary["safe_stop_reason"] = real.get("safe_stop_reason", "")
    summary["safe_damping_s"] = real.get("safe_damping_s")
    # Whether the real robot fell, by its own side's fall check (None: it sent no figures).
    summary["fell"] = real.get("fell")
    # Lowered to the ground under the damping command (by design, not a fall).
    summary["sat_down_damped"] = real.get("sat_down_damped")
    for key in SUPPORT_FIGURES:  # (with --support-reflex)
        if key in real:
            summary[key] = real[key]
    summary["exit_codes"] = dict(res.exit_codes)
    summary.update(loop_overrun(summary, session.real_loop_target_ms))
    summary["errors"] = dict(res.errors)
    if res.interrupted:
        summary.update(interrupted=True, interrupted_at_s=res.interrupted_at_s)
    return RunResult(log=res.log, events=res.events, summary=summary)


def _summary(log, events, session: SessionConfig, lockstep: bool, anchor: dict) -> dict:
    from ddouble.double.summary import summarize_run

    summary = summarize_run(log, events, sync=session.sync, lockstep=lockstep)
    summary.update(anchor)
    summary.update(scenario=session.scenario, overrides=list(session.overrides))
    return summary


def write_run_folder(result: RunResult, out: Path) -> None:
    """The log (with the sync events) and the plots of a run, into ``out``."""
    from ddouble.io.table_log import remove_partial_log
    from ddouble.report.run_plots import plot_run

    meta = {"events": json.dumps(result.events), "summary": json.dumps(result.summary, default=str)}
    result.log.write(out / "log.parquet", meta)
    remove_partial_log(out)  # log.parquet holds all its rows
    plot_run(result.log, out)
