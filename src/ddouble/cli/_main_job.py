"""The main job's report on the terminal (``ddouble run --model``, ``ddouble demo``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ddouble.cli._common import (
    CliError,
    emit,
    live_ready,
    live_stream,
    live_view,
    perception_exit,
    ros2_bridge,
)


def perceive_and_report(
    cfg,
    out: Path | None,
    as_json: bool,
    title: str,
    live: int | None,
    allow_perception_loss: bool = False,
    ros2: int | None = None,
) -> int:
    """Run the main job (estimator + reflex over the synchronizer), show it live, report;
    the exit code is non-zero when the real side lost its perception (unless allowed)."""
    from ddouble.perception.checkpoint import ModelLoadError
    from ddouble.report.foxglove_io import LiveError
    from ddouble.runs import perceive
    from ddouble.runs.session import SessionError

    live_ready(live, title)
    if out is not None:  # a killed run keeps its rows there
        cfg = replace(cfg, session=replace(cfg.session, partial_log_dir=str(out)))
    try:
        perceive.check_model(cfg)
    except (ModelLoadError, FileNotFoundError) as exc:
        raise CliError(exc, title) from None
    try:
        session = cfg.session
        with (
            live_stream(live, True, session.scenario, session.overrides) as stream,
            ros2_bridge(ros2) as bridge,
        ):
            listeners = tuple(x for x in (stream, bridge) if x is not None)
            if as_json:
                result = perceive.run_perceive(cfg, None, listeners)
            else:
                result = live_view(
                    lambda cb: perceive.run_perceive(cfg, cb, listeners),
                    title,
                    _run_length_s(session),
                )
    except (LiveError, SessionError) as exc:
        raise CliError(exc, title) from None
    if out is not None:
        perceive.write_run_folder(result, cfg, out)
    emit(result.summary, out, as_json, title, perceive.HEADLINE_KEYS)
    if out is not None and not as_json:
        print(f"run folder: {out}  (log.parquet, plots, report.html, summary.json)")
    if result.summary.get("interrupted"):
        return 130  # Ctrl-C: what was recorded is written, marked interrupted
    return perception_exit(result.summary, allow_perception_loss)


def _run_length_s(session) -> float | None:
    """The simulated length of a session's run, s (None when it cannot be told)."""
    if session.duration_s:
        return float(session.duration_s)
    from ddouble.sim.scenario import ScenarioError, load_scenario

    try:
        return float(load_scenario(session.scenario, list(session.overrides)).duration_s)
    except (ScenarioError, FileNotFoundError, ValueError):
        return None
