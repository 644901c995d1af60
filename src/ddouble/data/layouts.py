"""Building blocks of trial layouts shared by the training protocols and the benchmark.

A layout is a scenario's data (the schema of the scenario TOML files) wrapped in a
:class:`TrialSpec`.  The rigid negatives (:func:`rigid_trial`) are
*unmapped* (:mod:`ddouble.sim.terrain.unmapped`): the real robot walks on them, the double on
flat ground, so their contact differs from the double's own.  Their sizes come from a
``ranges`` mapping, so that the benchmark (:data:`ddouble.data.benchmark_suite.RIGID_RANGES`)
and the training protocol ``rigid`` (:data:`ddouble.data.protocols.TRAIN_RIGID_RANGES`) draw
from ranges of their own with generators of their own.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ddouble.io.config import check, positive
from ddouble.sim.scenario import Scenario, build_scenario


@dataclass(frozen=True, kw_only=True)
class TrialSpec:
    """One trial of a protocol.

    Attributes:
        trial_id: unique name (the file name of its data).
        protocol: protocol it belongs to.
        family: layout family (``tile``, ``side_tile``, ``pit``, ``soft_step``, ``rigid``).
        kind: ``semi``, ``collapsible`` or ``rigid``.
        lead: paper name of the leg that enters first (``FL``…; "" for rigid/pits).
        duration_s: simulated time.
        seed: seed of the real robot's imperfections.
        scenario: raw scenario data (the same schema as the TOML files).
        dynamics: the real robot's randomized dynamics, as overrides of
            :class:`~ddouble.sim.imperfections.Imperfections` fields (empty: its defaults).
            Left out of :meth:`to_dict` when empty, so that a trial without them keeps the
            trial hash it always had.
    """

    trial_id: str
    protocol: str
    family: str
    kind: str
    lead: str
    duration_s: float
    seed: int
    scenario: dict[str, Any] = field(default_factory=dict)
    dynamics: dict[str, float] = field(default_factory=dict)

    def build(self) -> Scenario:
        return build_scenario(self.scenario)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        if not out["dynamics"]:
            del out["dynamics"]
        return out

    def __post_init__(self) -> None:
        positive(self, "duration_s")
        check(bool(self.trial_id), self, "trial_id", "a name", self.trial_id)
        check(isinstance(self.dynamics, dict), self, "dynamics", "a dict", self.dynamics)


def walk_commands(vx: float, vy: float = 0.0, start: float = 0.5) -> list[dict[str, float]]:
    """Stand until ``start`` s, then walk at (``vx``, ``vy``) m/s."""
    return [{"t_s": 0.0}, {"t_s": start, "vx_m_s": vx, "vy_m_s": vy}]


#: Keys a ``ranges`` mapping of :func:`rigid_trial` must hold, each a (low, high) pair.
RIGID_RANGE_KEYS = (
    "step_height_m",
    "slope_deg",
    "stair_riser_m",
    "stair_tread_m",
    "rough_height_m",
    "turn_rate_rad_s",
)
#: Rigid families of :func:`rigid_trial`.
RIGID_FAMILIES = ("step_up", "step_down", "slope", "stairs", "rough")


def uniform(rng: np.random.Generator, lo: float, hi: float, stratum: int = 0, strata: int = 1):
    """A uniform draw in the ``stratum``-th of ``strata`` equal parts of [lo, hi]."""
    width = (hi - lo) / strata
    return float(lo + width * (stratum + rng.random()))


def trial_duration_s(approach_m: float, speed: float, after_s: float) -> float:
    """Stand (0.5 s) + ramp + the approach at ``speed`` + ``after_s``, within [3.5, 6] s."""
    t = 0.5 + speed / 4.0 + approach_m / speed + after_s
    return round(min(max(t, 3.5), 6.0), 2)


def layout_spec(tid, protocol, family, kind, lead, duration, seed, commands, elements, text):
    """A trial of a scenario made of ``commands`` and terrain ``elements``."""
    data = {
        "name": tid,
        "description": text,
        "duration_s": duration,
        "commands": commands,
        "terrain": {"elements": elements},
    }
    return TrialSpec(
        trial_id=tid,
        protocol=protocol,
        family=family,
        kind=kind,
        lead=lead,
        duration_s=duration,
        seed=seed,
        scenario=data,
    )


def unmapped_box(name, x, y, lx, ly, h, yaw=0.0) -> dict[str, Any]:
    """An unmapped rigid box (centre x, y; size lx × ly × h; m)."""
    return {
        "type": "unmapped_box",
        "name": name,
        "center_xy_m": [round(x, 4), round(y, 4)],
        "size_m": [round(lx, 4), round(ly, 4), round(h, 4)],
        "yaw_rad": yaw,
    }


def flush_soft_tile(x, y, lx, ly, k, c) -> dict[str, Any]:
    """A flush soft tile (centre x, y; size lx × ly, m; stiffness N/m; damping N·s/m)."""
    return {
        "type": "soft_tile",
        "name": "tile",
        "center_xy_m": [round(x, 4), round(y, 4)],
        "size_xy_m": [round(lx, 4), round(ly, 4)],
        "stiffness_n_m": k,
        "damping_n_s_m": c,
        "travel_limit_m": 0.25,
    }


def rigid_trial(
    tid: str,
    protocol: str,
    family: str,
    how: str,
    *,
    stratum: int,
    strata: int,
    seed: int,
    rng: np.random.Generator,
    ranges: Mapping[str, tuple[float, float]],
) -> TrialSpec:
    """An unmapped rigid negative of ``family`` (:data:`RIGID_FAMILIES`).

    Args:
        tid: trial id.
        protocol: protocol name.
        family: ``step_up``, ``step_down``, ``slope``, ``stairs`` or ``rough``.
        how: ``forward``, ``sideways`` (steps up) or ``turning`` (rough ground).
        stratum, strata: the size is drawn in the ``stratum``-th of ``strata`` equal parts
            of its range.
        seed: the real robot's imperfection seed.
        rng: the generator of the layout's parameters.
        ranges: (low, high) of every key of :data:`RIGID_RANGE_KEYS`.
    """
    G = ranges
    elements: list[dict[str, Any]] = []
    if family in ("step_up", "step_down"):
        h = round(uniform(rng, *G["step_height_m"], stratum, strata), 4)
        speed = round(uniform(rng, 0.3 if family == "step_up" else 0.6, 0.8), 3)
        x0 = round(uniform(rng, 0.8, 1.0), 3)
        if how == "sideways":
            speed = min(speed, 0.45)
            elements.append(unmapped_box("step", 0.0, x0 + 1.5, 2.0, 3.0, h))
            commands = walk_commands(0.0, speed)
        else:
            length = 3.0 if family == "step_up" else round(uniform(rng, 0.7, 0.9), 3)
            elements.append(unmapped_box("step", x0 + length / 2, 0.0, length, 1.2, h))
            commands = walk_commands(speed)
        approach = x0 - 0.2 + (0.0 if family == "step_up" else length + 0.4)
        text = f"unmapped rigid step {'up' if family == 'step_up' else 'up and down'}, {h:.3f} m"
        duration = trial_duration_s(approach, speed, 2.0)
    elif family == "slope":
        angle = round(uniform(rng, *G["slope_deg"], stratum, strata), 2)
        speed = round(uniform(rng, 0.5, 0.8), 3)
        x0, ramp, plateau = 0.7, 0.7, 0.4
        for name, start, yaw, top in (
            ("up", x0, 0.0, plateau),
            ("down", x0 + 2 * ramp + plateau, math.pi, 0.05),
        ):
            elements.append(
                {
                    "type": "unmapped_incline",
                    "name": name,
                    "start_xy_m": [start, 0.0],
                    "angle_deg": angle,
                    "length_m": ramp,
                    "width_m": 1.5,
                    "plateau_m": top,
                    "yaw_rad": yaw,
                }
            )
        text = f"unmapped rigid hill, {angle:.1f}° up and down"
        duration = trial_duration_s(x0 + 2 * ramp + plateau, speed, 1.0)
        commands = walk_commands(speed)
    elif family == "stairs":
        riser = round(uniform(rng, *G["stair_riser_m"], stratum, strata), 4)
        tread = round(uniform(rng, *G["stair_tread_m"]), 3)
        speed = round(uniform(rng, 0.4, 0.7), 3)
        x0 = 0.9
        for i in range(3):
            length = tread if i < 2 else 2.0
            elements.append(
                unmapped_box(
                    f"stair{i}", x0 + i * tread + length / 2, 0.0, length, 1.2, (i + 1) * riser
                )
            )
        text = f"unmapped rigid stairs, 3 risers of {riser:.3f} m, treads {tread:.2f} m"
        duration = trial_duration_s(x0 + 2 * tread, speed, 2.0)
        commands = walk_commands(speed)
    elif family == "rough":
        speed = round(uniform(rng, 0.3, 1.0, stratum, strata), 3)
        turning = how == "turning"
        cell = 0.2
        nx, ny = 10, (8 if turning else 5)
        y_lo = -0.5 if not turning else -0.4
        lo, hi = G["rough_height_m"]
        for i in range(nx):
            for j in range(ny):
                h = round(float(rng.uniform(lo, hi)), 4)
                x, y = 0.6 + (i + 0.5) * cell, y_lo + (j + 0.5) * cell
                elements.append(unmapped_box(f"rough{i}_{j}", x, y, cell, cell, h))
        commands = walk_commands(speed)
        if turning:
            commands[1]["yaw_rate_rad_s"] = round(uniform(rng, *G["turn_rate_rad_s"]), 3)
        text = f"unmapped rough ground, {nx}x{ny} cells of {lo:.2f}-{hi:.2f} m" + (
            ", turning" if turning else ""
        )
        duration = trial_duration_s(1.5, speed, 1.0)
    else:
        raise ValueError(f"unknown rigid family {family!r} ({', '.join(RIGID_FAMILIES)})")
    return layout_spec(tid, protocol, family, "rigid", "", duration, seed, commands, elements, text)
