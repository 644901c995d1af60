"""The configs of a session's child processes, handed over as JSON files.

:func:`ddouble.runs.session.run_session` writes one :class:`ChildConfig` per process
(:func:`write_child`) and starts ``python -m ddouble.cli child FILE``; the command then runs
exactly what ``ddouble sync-server`` / ``double`` / ``real-side`` / ``estimator`` would run
from the same settings given as flags (the flags stay for split deployment).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ddouble.io.config import ConfigError, check, from_dict, positive, positive_int, to_dict
from ddouble.io.realtime import check_priority_field


def _times(cfg: object) -> None:
    check(
        all(isinstance(t, int | float) and t >= 0 for t in cfg.snapshots_s),  # type: ignore[attr-defined]
        cfg,
        "snapshots_s",
        "times ≥ 0",
        cfg.snapshots_s,  # type: ignore[attr-defined]
    )


@dataclass(frozen=True, kw_only=True)
class SyncServerChild:
    """``ddouble sync-server``: bind address, port (0: any), token, pacing, when to exit."""

    host: str = "127.0.0.1"
    port: int = 7700
    token: str = ""
    pair_every: int = 10
    sync: bool = True
    exit_when_done: bool = False
    event_loop: str = "auto"
    port_file: str | None = None

    def __post_init__(self) -> None:
        check(0 <= self.port <= 65535, self, "port", "a TCP port (0-65535)", self.port)
        positive_int(self, "pair_every")


@dataclass(frozen=True, kw_only=True)
class DoubleChild:
    """``ddouble double``: the synchronizer, the scenario, pacing, pictures, anchoring."""

    connect: str
    token: str = ""
    scenario: str = "flat"
    overrides: tuple[str, ...] = ()
    sync: bool = True
    snapshots_s: tuple[float, ...] = ()
    snapshot_dir: str | None = None
    grant_wait: str = "poll"
    anchor_every_s: float | None = None
    gui: bool = False

    def __post_init__(self) -> None:
        _times(self)
        positive(self, "anchor_every_s", optional=True)


@dataclass(frozen=True, kw_only=True)
class RealSideChild:
    """``ddouble real-side``: the synchronizer, the backend and its options, the run.

    The perception watchdog: ``expect_estimates`` (True: an estimator is part of the run,
    from the start; None: from its first ESTIMATE; False: none), ``perception_timeout_ms``
    (the bound on the newest estimate's age, 100 ms), ``allow_perception_loss`` (exit 0
    even when the safe stop happened).  ``reflex_gain``: the velocity reflex's speed as a
    multiple of the motion it reverses (None: the multiplexer's default).
    ``realtime_priority``: the control loop in ``SCHED_FIFO`` at this priority (None: the
    normal class)."""

    connect: str
    token: str = ""
    real: str = "sim"
    real_options: dict[str, Any] = field(default_factory=dict)
    scenario: str = "flat"
    overrides: tuple[str, ...] = ()
    duration_s: float | None = None
    seed: int = 0
    imperfect: bool = True
    loop_period_ms: float | None = None
    reflex: bool = True
    snapshots_s: tuple[float, ...] = ()
    snapshot_dir: str | None = None
    expect_estimates: bool | None = None
    perception_timeout_ms: float = 100.0
    allow_perception_loss: bool = False
    gui: bool = False
    support_reflex: bool = False
    reflex_gain: float | None = None
    realtime_priority: int | None = None

    def __post_init__(self) -> None:
        _times(self)
        check_priority_field(self)
        positive(self, "duration_s", optional=True)
        positive(self, "loop_period_ms", optional=True)
        positive(self, "perception_timeout_ms")
        positive(self, "reflex_gain", optional=True)


@dataclass(frozen=True, kw_only=True)
class EstimatorChild:
    """``ddouble estimator``: the synchronizer, the model (None: shipped), the pacing."""

    connect: str
    token: str = ""
    model: str | None = None
    pair_every: int = 10
    ready_file: str | None = None

    def __post_init__(self) -> None:
        positive_int(self, "pair_every")


#: Command name → its child config class.
CHILDREN: dict[str, type] = {
    "sync-server": SyncServerChild,
    "double": DoubleChild,
    "real-side": RealSideChild,
    "estimator": EstimatorChild,
}

ChildConfig = SyncServerChild | DoubleChild | RealSideChild | EstimatorChild


def command_of(cfg: ChildConfig) -> str:
    for name, cls in CHILDREN.items():
        if isinstance(cfg, cls):
            return name
    raise ConfigError(f"not a child config: {cfg!r}")


def write_child(cfg: ChildConfig, path: Path) -> Path:
    """Write ``{"command": ..., "config": {...}}`` to ``path``."""
    path = Path(path)
    path.write_text(json.dumps({"command": command_of(cfg), "config": to_dict(cfg)}, indent=1))
    return path


def read_child(path: Path) -> tuple[str, ChildConfig]:
    """The command and its config from a file of :func:`write_child` (ConfigError if bad)."""
    try:
        data = json.loads(Path(path).read_text())
        command, config = data["command"], data["config"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: not a child config file ({exc})") from None
    if command not in CHILDREN:
        raise ConfigError(f"{path}: unknown command {command!r}")
    return command, from_dict(CHILDREN[command], config)
