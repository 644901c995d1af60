"""ddouble: a real-time digital double that lets a legged robot feel the ground.

The Python API in one screen (everything else is in the subpackages; see docs/api.md)::

    import ddouble

    result = ddouble.walk("semi_fr")              # one robot trots a scenario (PyBullet)
    print(result.summary["mean_vx_m_s"])          # figures, names with units
    table = result.log.to_arrow()                 # the 50 Hz log as a pyarrow Table

    run = ddouble.run("semi_fr", real="mujoco")   # real side + its double, in lockstep
    model = ddouble.load_model("models/default.safetensors")

Names are imported on first use, so ``import ddouble`` stays light (no simulator, no torch).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ddouble import numerics as _numerics

# Before numpy or torch load: the kernels they pick must not depend on the CPU (see
# ddouble.numerics), or trials, models and pictures differ in their bits between machines.
_numerics.pin()

__version__ = "0.1.0"

#: Public name → (module, attribute), imported on first use.
_LAZY = {
    "Scenario": ("ddouble.sim.scenario", "Scenario"),
    "load_scenario": ("ddouble.sim.scenario", "load_scenario"),
    "Controller": ("ddouble.control.controller", "Controller"),
    "ControllerConfig": ("ddouble.control.controller", "ControllerConfig"),
    "load_model": ("ddouble.perception.checkpoint", "load_model"),
    "TableLog": ("ddouble.io.table_log", "TableLog"),
    "read_log": ("ddouble.io.table_log", "read_log"),
    "WalkConfig": ("ddouble.runs.walk", "WalkConfig"),
    "WalkResult": ("ddouble.runs.walk", "WalkResult"),
    "RunResult": ("ddouble.runs.run", "RunResult"),
}

__all__ = [
    "Controller",
    "ControllerConfig",
    "RunResult",
    "Scenario",
    "TableLog",
    "WalkConfig",
    "WalkResult",
    "__version__",
    "load_model",
    "load_scenario",
    "read_log",
    "run",
    "walk",
]

if TYPE_CHECKING:  # pragma: no cover
    from ddouble.control.controller import Controller, ControllerConfig
    from ddouble.io.table_log import TableLog, read_log
    from ddouble.perception.checkpoint import load_model
    from ddouble.runs.run import RunResult
    from ddouble.runs.walk import WalkConfig, WalkResult
    from ddouble.sim.scenario import Scenario, load_scenario


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'ddouble' has no attribute {name!r}")


def walk(
    scenario: str | Scenario = "flat",
    *,
    overrides: list[str] | None = None,
    duration_s: float | None = None,
    imperfect: bool = False,
    seed: int = 0,
) -> WalkResult:
    """One simulated A1 (PyBullet) runs a scenario with the MPC + WBC controller.

    Args:
        scenario: a scenario name (``ddouble scenarios``), a TOML path, or a
            :class:`~ddouble.sim.scenario.Scenario`.
        overrides: ``KEY=VALUE`` settings of the scenario (as ``--set``), e.g.
            ``["terrain.tile.stiffness_n_m=3000"]``.
        duration_s: simulated seconds (default: the scenario's).
        imperfect: give the robot the real robot's imperfections (sensor noise, delay, …).
        seed: seed of the imperfections.

    Returns:
        a :class:`~ddouble.runs.walk.WalkResult`: ``log`` (50 Hz
        :class:`~ddouble.io.table_log.TableLog`), ``summary`` (figures), ``snapshots``.
    """
    from ddouble.runs.walk import WalkConfig, run_walk
    from ddouble.sim.scenario import Scenario, load_scenario

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, overrides)
    extra: dict[str, Any] = {}
    if duration_s is not None:
        extra = {"duration_s": float(duration_s), "use_scenario_duration": False}
    return run_walk(WalkConfig(scenario=sc, imperfect=imperfect, seed=seed, **extra))


def run(
    scenario: str = "flat",
    *,
    real: str = "sim",
    overrides: list[str] | None = None,
    duration_s: float | None = None,
    seed: int = 0,
) -> RunResult:
    """The real side and its double on the same scenario, stepped in lockstep in this process
    (``ddouble run --lockstep``): the paired log of both robots and the run's figures.

    Args:
        scenario: a scenario name or TOML path.
        real: the real side's backend: ``sim`` (PyBullet with the real robot's
            imperfections) or ``mujoco`` (needs the ``mujoco`` extra).
        overrides: ``KEY=VALUE`` settings of the scenario.
        duration_s: simulated seconds (default: the scenario's).
        seed: seed of the real robot's imperfections.

    Returns:
        a :class:`~ddouble.runs.run.RunResult`: ``log`` (50 Hz pairs: both states, the
        discrepancy, C_gt per foot), ``summary``.
    """
    from ddouble.runs.run import lockstep_config, run_in_lockstep
    from ddouble.runs.session import SessionConfig

    session = SessionConfig(
        scenario=scenario,
        overrides=tuple(overrides or ()),
        real=real,
        duration_s=duration_s,
        seed=seed,
    )
    return run_in_lockstep(session, lockstep_config(session))
