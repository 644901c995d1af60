"""Real-side backends by name: what the real side of a run is made of.

A backend turns a :class:`RobotSetup` (scenario, imperfections, seed, control rate, and its
own options) into a :class:`~ddouble.robot.interface.RobotInterface`.  The built-in ones:

==========  ============================================================================
``sim``     PyBullet on the scenario's true terrain, with the real robot's imperfections
``double``  PyBullet on the scenario's ideal rigid world, no imperfections (the double)
``mujoco``  MuJoCo on the true terrain (the second engine; extra ``mujoco``)
``a1``      a Unitree A1 over its UDP low-level link, or ``ddouble a1-emulator``
``replay``  ``replay:PATH``, a recorded run's real side (networked runs only)
==========  ============================================================================

Each lives in its own module here, named in :data:`BUILTIN`; those modules import their
engine or link only when a robot is built (a run that does not use MuJoCo or the A1 link
does not load them, and ``--help`` loads neither).  A new
backend is one new module with a :class:`Backend` subclass plus its line in
:data:`BUILTIN` (or :func:`register` from outside the package); the CLI's ``--real``
choices and its backend options come from here.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

from ddouble.io.config import did_you_mean
from ddouble.robot.robots.a1 import A1
from ddouble.robot.spec import RobotSpec

if TYPE_CHECKING:  # not at run time: the registry stays cheap to import (a fast --help)
    from ddouble.robot.interface import RobotInterface
    from ddouble.sim.scenario import Scenario

#: Built-in backends: name → ``module:class`` (imported on first use).
BUILTIN: dict[str, str] = {
    "sim": "ddouble.backends.pybullet:PyBulletReal",
    "double": "ddouble.backends.pybullet:PyBulletDouble",
    "mujoco": "ddouble.backends.mujoco:MuJoCoReal",
    "a1": "ddouble.backends.a1:A1Hardware",
    "replay": "ddouble.backends.replay:Replay",
}


class BackendError(ValueError):
    """A backend is unknown, unavailable or misconfigured; the message says what to do."""


@dataclass(frozen=True, kw_only=True)
class NoOptions:
    """The options of a backend that has none."""


@dataclass(frozen=True, kw_only=True)
class RobotSetup:
    """What every backend is given to build its robot.

    Attributes:
        scenario: the scenario (its true terrain; the double derives its ideal world).
        imperfect: give a simulated real robot the real robot's imperfections.
        seed: seed of the imperfections.
        control_rate_hz: control rate, Hz.
        options: the backend's own options (see its ``Options``), by field name.
        robot: the robot to build (default: the A1).
        imperfection_overrides: fields of the real robot's imperfections replaced (a
            training trial's randomized dynamics; see
            :meth:`~ddouble.sim.imperfections.Imperfections.with_overrides`).
        gui: a simulated robot is shown in its engine's viewer, paced to the wall clock
            (:mod:`ddouble.sim.viewer`); other backends ignore it.
    """

    scenario: Scenario
    imperfect: bool = True
    seed: int = 0
    control_rate_hz: float = 500.0
    options: Mapping[str, Any] = field(default_factory=dict)
    robot: RobotSpec = A1
    imperfection_overrides: Mapping[str, float] = field(default_factory=dict)
    gui: bool = False

    def __post_init__(self) -> None:
        if self.imperfection_overrides and not self.imperfect:
            raise BackendError("imperfection_overrides need imperfect=True")
        if not self.control_rate_hz > 0:
            raise BackendError(f"control_rate_hz must be > 0, got {self.control_rate_hz}")


class Backend:
    """One kind of real side.  Subclasses set the class attributes and ``make_robot``.

    Attributes:
        name: registry name (``--real NAME``).
        summary: one line for ``--help``.
        lockstep: can run in-process, stepped in lockstep with the double.
        real_side: offered as ``--real`` (the double's own backend is not).
        argument: what ``--real NAME:ARGUMENT`` names, when the backend takes one (replay:
            ``PATH``, the log); empty when it takes none.
        ground_truth: its robot knows the true ground (C_gt per foot): runs can be scored.
        recorded: the real side publishes a recording instead of running a robot.
        verbose_log: the real side logs at INFO (a link to hardware reports what it does).
        Options: its options dataclass (frozen, keyword-only, validating itself).
    """

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    lockstep: ClassVar[bool] = True
    real_side: ClassVar[bool] = True
    argument: ClassVar[str] = ""
    ground_truth: ClassVar[bool] = False
    recorded: ClassVar[bool] = False
    verbose_log: ClassVar[bool] = False
    Options: ClassVar[type] = NoOptions

    def options(self, mapping: Mapping[str, Any]) -> Any:
        """The backend's options built from ``mapping`` (unknown names refused)."""
        known = {f.name for f in dataclasses.fields(self.Options)}
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise BackendError(
                f"backend {self.name!r} has no option {unknown[0]!r} "
                f"(its options: {', '.join(sorted(known)) or 'none'})"
            )
        return self.Options(**mapping)

    def check(
        self, setup_options: Mapping[str, Any], *, lockstep: bool, argument: str = ""
    ) -> None:
        """Refuse, before any process starts, what cannot run (a missing extra, a missing
        option or file, lockstep where not supported); raise :class:`BackendError`.
        ``argument``: the text after ``NAME:`` in ``--real NAME:ARGUMENT``."""
        if lockstep and not self.lockstep:
            raise BackendError(f"--real {self.name} runs networked only (no --lockstep)")
        self.options(setup_options)

    def make_robot(self, setup: RobotSetup) -> RobotInterface:
        """Build the robot."""
        raise NotImplementedError

    # --- command-line options (``add_arguments`` → ``options_from_args`` → ``to_argv``) ---

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        """Add this backend's own flags to ``parser`` (none by default)."""

    def options_from_args(self, args: argparse.Namespace) -> dict[str, Any]:
        """This backend's options from parsed flags (those set by the user)."""
        return {}

    def to_argv(self, options: Mapping[str, Any]) -> list[str]:
        """Flags that give a child process ``options`` (the inverse of the two above)."""
        return []


_registered: dict[str, Backend] = {}  # by register()
_loaded: dict[str, Backend] = {}  # built-ins, once imported


def register(backend: type[Backend]) -> type[Backend]:
    """Add a backend class (usable as a decorator); its ``name`` must be new."""
    if not backend.name:
        raise BackendError(f"{backend.__name__} has no name")
    if backend.name in _registered or backend.name in BUILTIN:
        raise BackendError(f"a backend named {backend.name!r} exists already")
    _registered[backend.name] = backend()
    return backend


def unregister(name: str) -> None:
    """Remove a backend added by :func:`register` (built-ins stay)."""
    _registered.pop(name, None)


def names(*, real_side: bool = True) -> list[str]:
    """The backend names (those offered as ``--real`` with ``real_side``), built-ins first."""
    every = [*BUILTIN, *_registered]
    return [n for n in every if not real_side or get(n).real_side]


def get(name: str) -> Backend:
    """The backend called ``name``.

    Raises:
        BackendError: no such backend (the message lists the valid names).
    """
    if name in _registered:
        return _registered[name]
    if name in _loaded:
        return _loaded[name]
    target = BUILTIN.get(name)
    if target is None:
        valid = ", ".join(_label(n) for n in names())
        hint = did_you_mean(name, names())
        raise BackendError(f"unknown real side {name!r}{hint} (choose from: {valid})")
    module, cls = target.split(":")
    backend = getattr(importlib.import_module(module), cls)()
    _loaded[name] = backend
    return backend


def _label(name: str) -> str:
    argument = get(name).argument
    return f"{name}:{argument}" if argument else name


def parse_real(text: str) -> tuple[Backend, str]:
    """``--real`` text → (backend, argument): ``sim`` → (sim, ""), ``replay:P`` → (replay, P).

    Raises:
        BackendError: unknown name, a missing or unexpected argument.
    """
    name, sep, arg = text.partition(":")
    backend = get(name)
    if backend.argument and not arg:
        raise BackendError(f"--real {name} needs an argument: --real {name}:{backend.argument}")
    if not backend.argument and sep:
        raise BackendError(f"--real {name} takes no argument (got {text!r})")
    return backend, arg


def real_help() -> str:
    """The ``--real`` choices for ``--help``."""
    return "; ".join(f"{_label(n)}: {get(n).summary}" for n in names())
