"""Falls over hidden pits with and without the support-loss reflex, in both engines.

    python tools/withstand.py --out models/eval/withstand [--engines pybullet,mujoco]
    python tools/withstand.py --out models/eval/withstand/rigid --rigid 20
    python tools/withstand.py --out /tmp/ws --engines pybullet --depths 0.2 --speeds 0.3,0.5 \
        --support '{"hold_liftoff_s": 0.05}'
    python tools/withstand.py --out models/eval/withstand/oracle --oracle collapsible_fr \
        pitfall_grass stepping_stone_missing [--seeds 3]

A controller-only walk (no double, no estimator: the reflex's own evidence) straight at a
0.6 × 1.2 m pit under grass, for each depth × speed, with the support-loss reflex
(:mod:`ddouble.control.support`) on and off.  A run counts as a fall when the trunk gets
within 0.15 m of the nominal ground (the lawn's surface) or tilts past 1 rad, as in
``ddouble walk``.  Prints a table, writes ``summary.json`` and ``results.md`` in ``--out``.

``--rigid N`` instead walks the first N trials of the ``rigid`` protocol with seed 101 (the
selection seed: no training set uses it) in PyBullet with their imperfections, reflex on
and off, and reports falls, reflex engagements and the longest time from a planned
touchdown to the first felt contact.

``--oracle SCENARIO ...`` walks shipped scenarios instead, seeds 0..N-1 (from
``--first-seed``) with their
imperfections, giving the controller the ground truth C as its Ĉ, in three conditions:
``none``; ``velocity`` (the multiplexer's velocity reflex acting on the ground truth at every tick:
:class:`OracleReflex`); ``full`` (that and the support-loss layer).  It separates what the
reflexes can do from what the estimator lets them do.

``--support JSON`` sets :class:`~ddouble.control.support.SupportConfig` fields of the runs
with the reflex on (its experimental levers, e.g. ``hold_liftoff_s``); ``--depths`` and
``--speeds`` walk a subset of the pit grid.
"""

from __future__ import annotations

import ddouble.numerics  # noqa: F401  (first: it pins the numerical kernels)

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ddouble.control.command_mux import CommandMux, MuxConfig
from ddouble.control.controller import Controller, ControllerConfig
from ddouble.control.support import SupportConfig
from ddouble.robot.types import Command
from ddouble.runs.walk import FALL_HEIGHT_M, FALL_TILT_RAD
from ddouble.sim.imperfections import Imperfections
from ddouble.sim.scenario import build_scenario, list_scenarios, load_scenario
from ddouble.sim.simulated_a1 import SimConfig

DEPTHS_M = (0.15, 0.2, 0.3, 0.4)
SPEEDS_M_S = (0.3, 0.5, 1.0)
PIT_CENTER_X_M, PIT_LENGTH_M = 1.5, 0.6
RATE_HZ = 500.0


def pit_scenario(depth_m: float, speed_m_s: float) -> dict:
    """The pit layout, walked into at ``speed_m_s`` (2 s more than it takes to cross)."""
    return {
        "name": f"pit_{depth_m:.2f}m_{speed_m_s:.1f}m_s",
        "duration_s": 0.5 + (PIT_CENTER_X_M - 0.2) / speed_m_s + 2.0,
        "commands": [{"t_s": 0.0}, {"t_s": 0.5, "vx_m_s": speed_m_s}],
        "terrain": {
            "elements": [
                {
                    "type": "pit",
                    "name": "pit",
                    "center_xy_m": [PIT_CENTER_X_M, 0.0],
                    "size_xy_m": [PIT_LENGTH_M, 1.2],
                    "depth_m": depth_m,
                    "grass": True,
                }
            ]
        },
    }


def _sim(engine: str):
    if engine == "mujoco":
        from ddouble.sim.mujoco_world import MuJoCoA1

        return MuJoCoA1
    from ddouble.sim.pybullet_world import PyBulletA1

    return PyBulletA1


#: SupportConfig fields of the runs with the reflex on (``--support``).
SUPPORT_OVERRIDES: dict = {}
#: MuxConfig fields of the oracle runs' velocity reflex (``--mux``).
MUX_OVERRIDES: dict = {}


def _walk(
    sim, sc, reflex: bool, on_tick=None, oracle=None
) -> tuple[Controller, float | None, float]:
    """Walk ``sim`` through scenario ``sc`` with the support reflex on or off; return the
    controller, the fall time (None: no fall, by ``ddouble walk``'s criterion) and the
    trunk's final x, m.  ``on_tick(t, ctl, state)`` is called after each controller step;
    ``oracle`` (an :class:`OracleReflex`), when given, replaces the scenario's command and
    gives the controller the ground truth as its Ĉ."""
    support = SupportConfig(enabled=True, **SUPPORT_OVERRIDES) if reflex else SupportConfig()
    ctl = Controller(ControllerConfig(support=support))
    try:
        state = sim.reset()
        for k in range(round(sc.duration_s * RATE_HZ)):
            t = k / RATE_HZ
            command, c_hat = sc.command_at(t), None
            if oracle is not None:
                command, c_hat = oracle.step(t, command, sim.ground_truth().c_gt)
            joint_cmd = ctl.step(state, command, t, collapsibility=c_hat)
            if on_tick is not None:
                on_tick(t, ctl, state)
            state = sim.step(joint_cmd)
            pos = sim.true_base_state().position_world_m
            tilt = max(abs(state.base_rpy_rad[0]), abs(state.base_rpy_rad[1]))
            if pos[2] - sc.terrain.nominal_height(*pos[:2]) < FALL_HEIGHT_M or tilt > FALL_TILT_RAD:
                return ctl, (k + 1) / RATE_HZ, float(pos[0])
        return ctl, None, float(sim.true_base_state().position_world_m[0])
    finally:
        sim.close()


class OracleReflex:
    """The velocity reflex with a perfect estimate: the ground truth C of every foot is its
    Ĉ, at every control tick, fed to the multiplexer the networked runs use
    (:class:`~ddouble.control.command_mux.CommandMux`, its default reflex: Ĉ ≥ 0.2 held for
    40 ms, back out at the speed it had for 1 s, 0.5 s cooldown; the scenario's commands
    are its script).  ``velocity`` False: the script alone (Ĉ is still the ground truth).

    Attributes:
        fired_s: when the reflex first fired (None: never).
    """

    def __init__(self, velocity: bool, **mux_fields) -> None:
        # No perception watchdog: the "estimate" is there at every tick.
        config = MuxConfig(**{"perception_timeout_s": None, **mux_fields})
        self.mux = CommandMux(config) if velocity else None
        self.fired_s: float | None = None

    def step(self, t_s: float, command: Command, c_gt) -> tuple[Command, np.ndarray]:
        c_hat = np.asarray(c_gt, dtype=float)
        if self.mux is None:
            return command, c_hat
        self.mux.submit("script", command, t_s)
        if self.mux.observe_collapsibility(c_hat, t_s) and self.fired_s is None:
            self.fired_s = t_s
        return self.mux.select(t_s).command, c_hat


#: The oracle runs' conditions: (name, velocity reflex, support-loss layer).
ORACLE_CONDITIONS = (("none", False, False), ("velocity", True, False), ("full", True, True))


def oracle_one(scenario: str, engine: str, seed: int, condition: str) -> dict:
    """One controller-only run of a shipped scenario with the ground truth as Ĉ."""
    _, velocity, support = next(c for c in ORACLE_CONDITIONS if c[0] == condition)
    sc = load_scenario(scenario)
    sim = _sim(engine)(
        SimConfig(start_xy_m=sc.start_xy_m, start_yaw_rad=sc.start_yaw_rad),
        sc.terrain,
        Imperfections(seed=seed),
    )
    oracle = OracleReflex(velocity, **MUX_OVERRIDES)
    ctl, fell_s, _ = _walk(sim, sc, support, oracle=oracle)
    reflexes = oracle.mux.reflex_count if oracle.mux is not None else 0
    return {
        "scenario": scenario,
        "engine": engine,
        "seed": seed,
        "condition": condition,
        "fell": fell_s is not None,
        "fall_time_s": fell_s,
        "velocity_reflex_s": oracle.fired_s,
        "velocity_reflexes": reflexes,
        **(ctl.support_figures() if support else {}),
    }


def oracle_main(
    out: Path,
    scenarios: list[str],
    engines: list[str],
    seeds: range,
    conditions: list[str],
) -> int:
    plan = [
        (s, e, seed, c) for s in scenarios for e in engines for c in conditions for seed in seeds
    ]
    rows, t0 = [], time.monotonic()
    for i, (s, e, seed, c) in enumerate(plan):
        rows.append(oracle_one(s, e, seed, c))
        eta = (time.monotonic() - t0) / (i + 1) * (len(plan) - i - 1)
        print(
            f"[{i + 1}/{len(plan)}] {s} {e} seed {seed} {c}: {_outcome(rows[-1])} "
            f"(ETA {eta:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    lines = [
        "| scenario | engine | falls: full | velocity only | none |",
        "|---|---|---|---|---|",
    ]
    table = []
    for s in scenarios:
        for e in engines:
            row = {"scenario": s, "engine": e}
            for c in conditions:
                sel = [r for r in rows if (r["scenario"], r["engine"], r["condition"]) == (s, e, c)]
                row[f"falls_{c}"] = sum(r["fell"] for r in sel)
                row[f"runs_{c}"] = len(sel)
            table.append(row)
            lines.append(
                f"| {s} | {e} | "
                + " | ".join(
                    f"{row[f'falls_{c}']} of {row[f'runs_{c}']}" if c in conditions else "–"
                    for c in ("full", "velocity", "none")
                )
                + " |"
            )
    summary = {
        "support_overrides": dict(SUPPORT_OVERRIDES),
        "mux_overrides": dict(MUX_OVERRIDES),
        "table": table,
        "runs": rows,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def run_one(engine: str, depth_m: float, speed_m_s: float, reflex: bool) -> dict:
    sc = build_scenario(pit_scenario(depth_m, speed_m_s))
    sim = _sim(engine)(SimConfig(), sc.terrain, Imperfections.none())
    first: list[float] = []

    def note_reflex(t, ctl, _state) -> None:
        if not first and ctl.support_reflex.phase != "idle":
            first.append(t)

    ctl, fell_s, x = _walk(sim, sc, reflex, note_reflex)
    return {
        "engine": engine,
        "depth_m": depth_m,
        "speed_m_s": speed_m_s,
        "support_reflex": reflex,
        "fell": fell_s is not None,
        "fall_time_s": fell_s,
        "braces": ctl.support_reflex.braces,
        "losses": ctl.support_reflex.losses,
        "unloaded": ctl.support_monitor.unloaded_stances,
        "first_reflex_s": first[0] if first else None,
        "final_x_m": x,
        "ended_before_pit": fell_s is None and x < PIT_CENTER_X_M - PIT_LENGTH_M / 2,
    }


def rigid_one(spec, reflex: bool) -> dict:
    """One rigid trial: falls, reflex engagements, longest wait for a touchdown (ms)."""
    sc = spec.build()
    sim = _sim("pybullet")(
        SimConfig(start_xy_m=sc.start_xy_m, start_yaw_rad=sc.start_yaw_rad),
        sc.terrain,
        Imperfections(seed=spec.seed),
    )
    touchdown, prev, felt, waits = [0.0] * 4, [True] * 4, [True] * 4, []

    def note_touchdowns(t, ctl, state) -> None:
        planned, sensed = ctl.telemetry.phase.stance.tolist(), state.foot_contact.tolist()
        for i in range(4):
            if planned[i] and not prev[i]:
                touchdown[i], felt[i] = t, False
            if sensed[i] and not felt[i]:
                felt[i] = True
                waits.append(t - touchdown[i])
            prev[i] = planned[i]

    ctl, fell_s, _ = _walk(sim, sc, reflex, note_touchdowns)
    return {
        "trial": spec.trial_id,
        "support_reflex": reflex,
        "fell": fell_s is not None,
        "braces": ctl.support_reflex.braces,
        "losses": ctl.support_reflex.losses,
        "unloaded": ctl.support_monitor.unloaded_stances,
        "max_touchdown_wait_ms": max(waits) * 1e3 if waits else None,
    }


def rigid_main(out: Path, n: int) -> int:
    from ddouble.data.protocols import rigid_protocol

    rows = []
    for spec in rigid_protocol(n, seed=101):
        for reflex in (True, False):
            rows.append(rigid_one(spec, reflex))
            r = rows[-1]
            print(
                f"{r['trial']} reflex {'on' if reflex else 'off'}: fell {r['fell']}, "
                f"braced {r['braces']}, lost {r['losses']}, unloaded {r['unloaded']}, "
                f"longest wait {r['max_touchdown_wait_ms']:.0f} ms",
                file=sys.stderr,
                flush=True,
            )
    summary = {"support_overrides": dict(SUPPORT_OVERRIDES), "runs": rows}
    for reflex in (True, False):
        sel = [r for r in rows if r["support_reflex"] == reflex]
        key = "reflex" if reflex else "no_reflex"
        summary[f"rigid_{key}_falls"] = sum(r["fell"] for r in sel)
        summary[f"rigid_{key}_braced_trials"] = sum(r["braces"] > 0 for r in sel)
        summary[f"rigid_{key}_lost_trials"] = sum(r["losses"] > 0 for r in sel)
        summary[f"rigid_{key}_unloaded_trials"] = sum(r["unloaded"] > 0 for r in sel)
        summary[f"rigid_{key}_max_touchdown_wait_ms"] = max(
            r["max_touchdown_wait_ms"] or 0.0 for r in sel
        )
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    for k, v in summary.items():
        if k != "runs":
            print(f"{k}: {v}")
    return 0


def _outcome(row: dict) -> str:
    return "fell" if row["fell"] else "stood"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--engines", default="pybullet,mujoco", help="comma-separated engines")
    ap.add_argument("--rigid", type=int, default=0, metavar="N", help="walk N rigid trials")
    ap.add_argument(
        "--oracle",
        nargs="+",
        metavar="SCENARIO",
        help="walk these shipped scenarios with the ground truth as C_hat, in three "
        "conditions (full, velocity reflex only, none)",
    )
    ap.add_argument("--seeds", type=int, default=3, help="with --oracle: seeds (default 3)")
    ap.add_argument(
        "--first-seed", type=int, default=0, help="with --oracle: the first seed (default 0)"
    )
    ap.add_argument(
        "--conditions",
        default="full,velocity,none",
        help="with --oracle: which of full, velocity, none (default all three)",
    )
    ap.add_argument(
        "--mux", default="{}", help="with --oracle: MuxConfig fields (JSON) of the velocity reflex"
    )
    ap.add_argument("--support", default="{}", help="SupportConfig fields (JSON) with the reflex")
    ap.add_argument("--depths", default=",".join(map(str, DEPTHS_M)), help="pit depths, m")
    ap.add_argument("--speeds", default=",".join(map(str, SPEEDS_M_S)), help="speeds, m/s")
    args = ap.parse_args(argv)
    try:
        overrides = json.loads(args.support)
        if not isinstance(overrides, dict) or "enabled" in overrides:
            raise ValueError("--support takes an object of SupportConfig fields (not 'enabled')")
        SupportConfig(enabled=True, **overrides)  # (refuses unknown or invalid fields up front)
    except (ValueError, TypeError) as exc:
        print(f"tools/withstand.py: error: --support: {exc}", file=sys.stderr)
        return 2
    try:
        mux = json.loads(args.mux)
        if not isinstance(mux, dict):
            raise ValueError("--mux takes an object of MuxConfig fields")
        MuxConfig(**mux)  # (refuses unknown or invalid fields up front)
    except (ValueError, TypeError) as exc:
        print(f"tools/withstand.py: error: --mux: {exc}", file=sys.stderr)
        return 2
    SUPPORT_OVERRIDES.clear()
    SUPPORT_OVERRIDES.update(overrides)
    MUX_OVERRIDES.clear()
    MUX_OVERRIDES.update(mux)
    if args.rigid > 0:
        return rigid_main(Path(args.out), args.rigid)
    engines = [e for e in args.engines.split(",") if e]
    bad = [e for e in engines if e not in ("pybullet", "mujoco")]
    if bad:
        print(f"error: unknown engines {bad} (choose from pybullet, mujoco)", file=sys.stderr)
        return 2
    if args.oracle:
        known = {name for name, _ in list_scenarios()}
        unknown = [s for s in args.oracle if s not in known]
        conditions = [c for c in args.conditions.split(",") if c]
        names = [c[0] for c in ORACLE_CONDITIONS]
        why = ""
        if unknown:
            why = f"unknown scenarios {unknown}"
        elif args.seeds < 1:
            why = "--seeds must be >= 1"
        elif not conditions or any(c not in names for c in conditions):
            why = f"--conditions takes some of {', '.join(names)}, got {args.conditions!r}"
        if why:
            print(f"tools/withstand.py: error: {why}", file=sys.stderr)
            return 2
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        return oracle_main(Path(args.out), args.oracle, engines, seeds, conditions)
    depths = [float(x) for x in args.depths.split(",") if x]
    speeds = [float(x) for x in args.speeds.split(",") if x]
    plan = [(e, d, v, r) for e in engines for d in depths for v in speeds for r in (True, False)]
    rows, t0 = [], time.monotonic()
    for i, (e, d, v, r) in enumerate(plan):
        rows.append(run_one(e, d, v, r))
        done = i + 1
        eta = (time.monotonic() - t0) / done * (len(plan) - done)
        print(
            f"[{done}/{len(plan)}] {e} pit {d:.2f} m at {v:.1f} m/s, "
            f"reflex {'on' if r else 'off'}: {_outcome(rows[-1])} (ETA {eta:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {"support_overrides": dict(SUPPORT_OVERRIDES), "runs": rows}
    for e in engines:
        for r in (True, False):
            sel = [x for x in rows if x["engine"] == e and x["support_reflex"] == r]
            key = f"{e}_{'reflex' if r else 'no_reflex'}"
            summary[f"{key}_falls"] = sum(x["fell"] for x in sel)
            summary[f"{key}_runs"] = len(sel)
    lines = [
        "| engine | depth m | speed m/s | falls with the reflex | without |",
        "|---|---|---|---|---|",
    ]
    for e in engines:
        for d in depths:
            for v in speeds:
                on = next(
                    x
                    for x in rows
                    if (x["engine"], x["depth_m"], x["speed_m_s"], x["support_reflex"])
                    == (e, d, v, True)
                )
                off = next(
                    x
                    for x in rows
                    if (x["engine"], x["depth_m"], x["speed_m_s"], x["support_reflex"])
                    == (e, d, v, False)
                )
                lines.append(f"| {e} | {d:.2f} | {v:.1f} | {_outcome(on)} | {_outcome(off)} |")
    table = "\n".join(lines)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "results.md").write_text(table + "\n")
    print(table)
    for k, v in summary.items():
        if k != "runs":
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
