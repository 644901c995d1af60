"""The frozen held-out perception benchmark: its trials, seeds and ranges.

Every change to perception is judged on this suite, so it is defined here once, by a seed
namespace and ranges that no training command uses, and it never enters training:

* **Its own seed namespace.**  Trial ``i``'s parameters are drawn from a generator seeded by
  SHA-256(``"ddouble-benchmark-v1:params:i"``) and its imperfection seed is 31 bits of
  SHA-256(``"ddouble-benchmark-v1:imperfections:i"``) (:func:`benchmark_seed`); the training
  protocols (:mod:`ddouble.data.protocols`) draw theirs from ``"paper:…"`` digests and
  ``numpy`` generators of small protocol seeds, and refuse a benchmark seed as their protocol
  seed.
* **Its own protocols.**  ``benchmark-pybullet`` (the PyBullet real side with the real
  robot's imperfections) and ``benchmark-mujoco`` (MuJoCo with the same imperfections: the
  stand-in for the real world, *never* used for training).  The protocol name is part of the
  trial hash (:func:`ddouble.data.datasets.trial_hash`), so no benchmark trial can have a
  training trial's hash; ``make_protocol`` (training) refuses these names, training
  collection refuses the MuJoCo real side, and ``ddouble train`` refuses a benchmark
  dataset (:func:`benchmark_dataset_reason`).
* **Frozen.**  :data:`SUITE_SHA256` is the digest of the suite's trial hashes; a test fails
  when a change to the suite (or to anything its trial hashes depend on) is not deliberate
  (then bump the namespace to ``-v2`` and the digest).

The suite, per engine (the same 32 layouts and imperfection seeds on both engines, so the
two columns are paired): 16 soft trials and 16 rigid negatives.

=============  ====  =====================================================================
family         n     what
=============  ====  =====================================================================
tile           4+4   flush tile ahead of (FL, FR) / behind (BL, BR, walking backwards)
                     the lead foot, collapsible ×4 and semi ×4
side_tile      2+1   sideways walking onto a tile (semi ×2, collapsible ×1)
turn_tile      1+1   walking forwards while turning, onto a tile on the arc
mat            2     semi mat on a (mapped) 3–10° incline
soft_step      1     raised semi-collapsible step (6 cm)
step_up        3     unmapped rigid step up, 3–10 cm (sideways onto 3–5 cm)
step_down      3     unmapped rigid platform, 3–10 cm: up and down again
slope          4     unmapped rigid hill, 3–12° up, plateau, down (one per quarter)
stairs         3     unmapped rigid stairs up, 3 risers of 3–7 cm
rough          3     unmapped rough ground: 0.2 m cells of 1–4 cm (one while turning)
=============  ====  =====================================================================

Soft ground spans the full stiffness ranges of :data:`~ddouble.data.protocols.RANDOM_RANGES`
(semi 1500–10000 N/m, collapsible 150–600 N/m, stratified over the trials of a family);
speeds span 0.3–1.5 m/s (steps, stairs and hills ≤ 0.8 m/s, sideways ≤ 0.5 m/s).  The rigid
negatives are *unmapped* (:mod:`ddouble.sim.terrain.unmapped`): the double walks on flat
ground over them, so their contact differs from the double's own — the case where a model
could take rigid ground for collapsible.  Durations are 3.5–6 s (152 s simulated per
engine).  A lockstep trial costs about 2.6 CPU-seconds per simulated second on either
engine, so the 64 trials need about 800 CPU-seconds: about 7 minutes on 2 free cores.  The
first collection here took 24 minutes, on 2 cores shared with other jobs (load 6–10).
Scoring a model on the cached suite takes about 10 s.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from typing import Any

import numpy as np

from ddouble.data.datasets import trial_hash
from ddouble.data.layouts import (
    flush_soft_tile,
    layout_spec,
    rigid_trial,
    trial_duration_s,
    uniform,
)
from ddouble.data.protocols import RANDOM_RANGES, TrialSpec, _tile_trial, walk_commands

NAMESPACE = "ddouble-benchmark-v1"
#: Engine name → the lockstep real backend it runs on.
ENGINES = {"pybullet": "sim", "mujoco": "mujoco"}
#: Benchmark protocol name of each engine.
PROTOCOLS = {engine: f"benchmark-{engine}" for engine in ENGINES}
_ID_PREFIX = {"pybullet": "bench_pb", "mujoco": "bench_mj"}
#: Ranges of the rigid negatives (the soft ones are :data:`RANDOM_RANGES`).
RIGID_RANGES = {
    "step_height_m": (0.03, 0.10),
    "slope_deg": (3.0, 12.0),
    "stair_riser_m": (0.03, 0.07),
    "stair_tread_m": (0.30, 0.40),
    "rough_height_m": (0.01, 0.04),
    "mat_incline_deg": (3.0, 10.0),
    "turn_rate_rad_s": (0.3, 0.5),
}
#: The suite's layouts in order: (family, kind, lead or motion, stratum, strata).
_LAYOUTS: tuple[tuple[str, str, str, int, int], ...] = (
    *(("tile", "collapsible", lead, r, 4) for r, lead in enumerate(("FL", "FR", "BL", "BR"))),
    *(("tile", "semi", lead, r, 4) for r, lead in enumerate(("FR", "FL", "BR", "BL"))),
    ("side_tile", "semi", "left", 0, 2),
    ("side_tile", "semi", "right", 1, 2),
    ("side_tile", "collapsible", "right", 0, 1),
    ("turn_tile", "semi", "left", 0, 1),
    ("turn_tile", "collapsible", "right", 0, 1),
    ("mat", "semi", "FR", 0, 2),
    ("mat", "semi", "FL", 1, 2),
    ("soft_step", "semi", "FR", 0, 1),
    # Sideways onto the lowest third (3–5 cm): the trot falls sideways onto 9 cm.
    ("step_up", "rigid", "sideways", 0, 3),
    ("step_up", "rigid", "forward", 1, 3),
    ("step_up", "rigid", "forward", 2, 3),
    *(("step_down", "rigid", "forward", r, 3) for r in range(3)),
    *(("slope", "rigid", "forward", r, 4) for r in range(4)),
    *(("stairs", "rigid", "forward", r, 3) for r in range(3)),
    ("rough", "rigid", "forward", 0, 3),
    ("rough", "rigid", "forward", 1, 3),
    ("rough", "rigid", "turning", 2, 3),
)
N_TRIALS = len(_LAYOUTS)
#: SHA-256 of the suite's trial hashes (both engines, in order): the frozen suite.
SUITE_SHA256 = "7e73e515e89b1e1ee3900eb2777804c8411f575ebe0036590a5f8c678d63beef"


def _digest31(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "big") & 0x7FFFFFFF


def benchmark_seed(index: int) -> int:
    """The imperfection seed of benchmark trial ``index`` (the same on both engines)."""
    return _digest31(f"{NAMESPACE}:imperfections:{index}")


def benchmark_seeds() -> frozenset[int]:
    """Every imperfection seed of the suite."""
    return frozenset(benchmark_seed(i) for i in range(N_TRIALS))


def _rng(index: int) -> np.random.Generator:
    return np.random.default_rng(_digest31(f"{NAMESPACE}:params:{index}"))


def is_benchmark_protocol(name: str | None) -> bool:
    """Whether a protocol name is the benchmark's (``benchmark``, ``benchmark-<engine>``)."""
    return isinstance(name, str) and name.startswith("benchmark")


def engine_of(protocol: str, real_backend: str = "sim") -> str:
    """The engine of a benchmark protocol (``benchmark`` takes it from ``real_backend``).

    Raises:
        ValueError: not a benchmark protocol, or an unknown engine.
    """
    if protocol == "benchmark":
        for engine, backend in ENGINES.items():
            if real_backend in (engine, backend):
                return engine
        raise ValueError(f"the benchmark has no real side {real_backend!r} (sim, mujoco)")
    for engine, name in PROTOCOLS.items():
        if protocol == name:
            return engine
    raise ValueError(f"{protocol!r} is not a benchmark protocol ({', '.join(PROTOCOLS.values())})")


def real_backend_of(protocol: str) -> str:
    """The lockstep real backend a trial of ``protocol`` runs on (``sim`` unless it is the
    MuJoCo benchmark)."""
    if is_benchmark_protocol(protocol) and protocol != "benchmark":
        return ENGINES[engine_of(protocol)]
    return "sim"


def benchmark_dataset_reason(manifest: dict[str, Any]) -> str | None:
    """Why a dataset (its manifest) is benchmark data that training must refuse, or None."""
    config = manifest.get("config", {})
    if is_benchmark_protocol(config.get("protocol")):
        return f"its protocol is {config.get('protocol')!r}"
    if config.get("real_backend", "sim") != "sim":
        return f"its real side is {config.get('real_backend')!r}"
    for entry in manifest.get("trials", []):
        protocol = entry.get("spec", {}).get("protocol")
        if is_benchmark_protocol(protocol):
            return f"trial {entry.get('trial_id')!r} is of protocol {protocol!r}"
    return None


def _trial(index: int, engine: str) -> TrialSpec:
    family, kind, how, stratum, strata = _LAYOUTS[index]
    rng = _rng(index)
    seed = benchmark_seed(index)
    protocol = PROTOCOLS[engine]
    tid = f"{_ID_PREFIX[engine]}_{index:02d}_{family}_{kind}"
    R = RANDOM_RANGES
    k = c = 0.0
    if kind != "rigid":
        k = round(uniform(rng, *R[f"{kind}_stiffness_n_m"], stratum, strata), 1)
        c = round(uniform(rng, *R["damping_n_s_m"]), 1)
    after = 1.5 if kind == "collapsible" else 2.5
    if family in ("tile", "mat"):
        speed = round(uniform(rng, *R["speed_m_s"], stratum, strata), 3)
        incline = round(uniform(rng, *RIGID_RANGES["mat_incline_deg"], stratum, strata), 2)
        if family == "tile":
            incline = 0.0
        else:
            speed = min(speed, 0.8)
        length = round(uniform(rng, *R["tile_length_m"]), 3)
        duration = trial_duration_s(0.45 + speed * 0.9, speed, after)
        spec = _tile_trial(
            tid,
            protocol,
            kind,
            how,
            k,
            c,
            duration,
            seed,
            speed=speed,
            length=length,
            width=round(uniform(rng, *R["tile_width_m"]), 3),
            jitter=round(uniform(rng, *R["placement_jitter_m"]), 3),
            incline_deg=incline,
        )
        return dataclasses.replace(spec, family=family)
    if family == "side_tile":
        side = 1.0 if how == "left" else -1.0
        vy = side * round(uniform(rng, 0.3, 0.5), 3)
        y = side * (0.6 + abs(vy) * 0.9 + 0.4)
        duration = trial_duration_s(0.5 + abs(vy) * 0.9, abs(vy), after)
        tile = flush_soft_tile(uniform(rng, *R["placement_jitter_m"]), y, 1.0, 0.8, k, c)
        lead = "FL" if side > 0 else "FR"
        text = f"{kind} tile, walking sideways ({how})"
        return layout_spec(
            tid, protocol, family, kind, lead, duration, seed, walk_commands(0.0, vy), [tile], text
        )
    if family == "turn_tile":
        sign = 1.0 if how == "left" else -1.0
        speed = round(uniform(rng, 0.5, 1.0), 3)
        rate = sign * round(uniform(rng, *RIGID_RANGES["turn_rate_rad_s"]), 3)
        arc = 0.6 + speed * 0.9 + 0.4
        radius = speed / abs(rate)
        theta = arc / radius
        x, y = radius * math.sin(theta), sign * radius * (1.0 - math.cos(theta))
        duration = trial_duration_s(arc - 0.4, speed, after)
        commands = [{"t_s": 0.0}, {"t_s": 0.5, "vx_m_s": speed, "yaw_rate_rad_s": rate}]
        tile = flush_soft_tile(x, y, 0.8, 0.8, k, c)
        lead = "FL" if sign > 0 else "FR"
        text = f"{kind} tile on a {how} turn"
        return layout_spec(
            tid, protocol, family, kind, lead, duration, seed, commands, [tile], text
        )
    if family == "soft_step":
        speed = round(uniform(rng, 0.3, 0.8), 3)
        x = 0.6 + speed * 0.9 + 0.2
        duration = trial_duration_s(x - 0.35, speed, after)
        step = {
            "type": "soft_tile",
            "name": "step",
            "flush": False,
            "center_xy_m": [round(x, 4), -0.13],
            "size_xy_m": [0.3, 0.3],
            "surface_height_m": 0.06,
            "thickness_m": 0.03,
            "stiffness_n_m": k,
            "damping_n_s_m": c,
            "travel_limit_m": 0.03,
        }
        text = "semi-collapsible raised step (6 cm), FR first"
        commands = walk_commands(speed)
        return layout_spec(
            tid, protocol, family, kind, "FR", duration, seed, commands, [step], text
        )
    return rigid_trial(
        tid,
        protocol,
        family,
        how,
        stratum=stratum,
        strata=strata,
        seed=seed,
        rng=rng,
        ranges=RIGID_RANGES,
    )


def benchmark_protocol(
    engine: str, n_trials: int | None = None, max_duration_s: float | None = None
) -> list[TrialSpec]:
    """The suite's trials on one engine (``pybullet`` or ``mujoco``).

    ``n_trials`` (the first ones) and ``max_duration_s`` (every trial cut to at most this
    long) make a quick subset for tests; the suite is the whole list, uncut.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown benchmark engine {engine!r} ({', '.join(ENGINES)})")
    n = N_TRIALS if n_trials is None else min(n_trials, N_TRIALS)
    specs = [_trial(i, engine) for i in range(n)]
    if max_duration_s is not None:
        cut = [min(s.duration_s, float(max_duration_s)) for s in specs]
        specs = [
            dataclasses.replace(s, duration_s=d, scenario={**s.scenario, "duration_s": d})
            for s, d in zip(specs, cut, strict=True)
        ]
    return specs


def suite_trial_hashes() -> dict[str, list[str]]:
    """The trial hashes of the whole suite, per engine, in order."""
    return {e: [trial_hash(s.to_dict()) for s in benchmark_protocol(e)] for e in ENGINES}


def suite_sha256() -> str:
    """SHA-256 of the suite's trial hashes (compare with :data:`SUITE_SHA256`)."""
    h = hashlib.sha256(f"{NAMESPACE}\n".encode())
    for engine, hashes in suite_trial_hashes().items():
        h.update(f"{engine}:{','.join(hashes)}\n".encode())
    return h.hexdigest()
