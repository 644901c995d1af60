"""In-process lockstep: the real side and the double stepped alternately, no sockets.

Deterministic for a seed and as fast as the CPU allows; produces the same rows as the
networked runtime (:func:`ddouble.double.record.pair_row`).  Used for data collection.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from ddouble.double.anchor import Anchor, AnchorConfig
from ddouble.double.record import pair_row
from ddouble.double.sides import (
    DOUBLE_EXTRAS,
    REAL_EXTRAS,
    Side,
    SideSpec,
    command_message,
    make_robot,
)
from ddouble.io.config import positive, positive_int
from ddouble.io.table_log import TableLog
from ddouble.sim.scenario import Scenario
from ddouble.sync import protocol as P


@dataclass(frozen=True, kw_only=True)
class LockstepConfig:
    """A lockstep run.

    Attributes:
        scenario: what to run.
        real_backend: a backend that runs in lockstep (``sim``, ``mujoco``; see
            :mod:`ddouble.backends`).
        imperfect: the real side has the real robot's imperfections.
        seed: seed of the imperfections.
        duration_s: simulated time (default: the scenario's).
        pair_every: log every k-th step (50 Hz at 500 Hz control).
        stop_on_fall: stop shortly after the real robot falls.
        anchor: re-anchor the double to the real robot's estimate (None: never).
        imperfection_overrides: fields of the real robot's imperfections replaced (a
            training trial's randomized dynamics).
    """

    scenario: Scenario
    real_backend: str = "sim"
    imperfect: bool = True
    seed: int = 0
    duration_s: float | None = None
    pair_every: int = 10
    stop_on_fall: bool = True
    control_rate_hz: float = 500.0
    anchor: AnchorConfig | None = None
    imperfection_overrides: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        positive(self, "duration_s", optional=True)
        positive_int(self, "pair_every")
        positive(self, "control_rate_hz")


@dataclass
class LockstepResult:
    log: TableLog
    real_fell: bool
    steps: int
    anchor: Anchor | None = None  # its records and figures, when re-anchoring was on


def run_lockstep(
    config: LockstepConfig, on_progress: Callable[[float], None] | None = None
) -> LockstepResult:
    """Run both sides in lockstep and return the paired log."""
    sc = config.scenario
    rate = config.control_rate_hz
    real = Side(
        make_robot(
            SideSpec(
                scenario=sc,
                backend=config.real_backend,
                imperfect=config.imperfect,
                seed=config.seed,
                control_rate_hz=rate,
                imperfection_overrides=config.imperfection_overrides,
            )
        ),
        REAL_EXTRAS,
        control_rate_hz=rate,
    )
    double = Side(
        make_robot(SideSpec(scenario=sc, backend="double", imperfect=False, control_rate_hz=rate)),
        DOUBLE_EXTRAS,
        control_rate_hz=rate,
    )
    duration = config.duration_s if config.duration_s is not None else sc.duration_s
    n_steps = round(duration * rate)
    log = TableLog()
    anchor = None
    if config.anchor is not None:
        anchor = Anchor(config.anchor, rate, REAL_EXTRAS, DOUBLE_EXTRAS)
    fell_at: int | None = None
    try:
        real.reset()
        double.reset()
        for n in range(n_steps):
            command = sc.command_at(n / rate)
            a = real.step(n, command)
            b = double.step(n, command)
            if anchor is not None and anchor.due(n + 1):
                anchor.apply(double, n + 1, a, b)
            if n % config.pair_every == 0:
                msg = command_message(n, command, P.CommandSource.SCRIPT)
                log.append(pair_row(a, b, REAL_EXTRAS, DOUBLE_EXTRAS, msg))
            if real.fell and fell_at is None:
                fell_at = n
            if config.stop_on_fall and fell_at is not None and n - fell_at > int(0.5 * rate):
                break
            if on_progress is not None and n % int(rate / 10) == 0:
                on_progress(n / rate)
    finally:
        real.close()
        double.close()
    return LockstepResult(log, fell_at is not None, n + 1, anchor)
