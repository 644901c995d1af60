"""Data-collection protocols: lists of trials, each a scenario built from parameters.

* ``paper`` — the paper's 40 trials: for each leg (FL, FR, BL, BR) entering a movable tile
  first, 5 semi-collapsible trials of 8 s and 5 collapsible trials of 4 s, trotting at
  1.5 m/s.  A front leg leads when the robot walks forwards onto a tile on that leg's side,
  a hind leg when it walks backwards.  Stiffness varies over the 5 repetitions
  (semi 2500–8000 N/m, collapsible 200–500 N/m).  Every trial has its own imperfection
  seed (:func:`paper_trial_seed`, from the protocol seed, lead, kind and repetition), so
  that no two trials are twins (the same imperfection noise on the way to the tile).
* ``randomized`` — the same layout families plus sideways entry, grass-hidden pits,
  soft steps, inclines and rigid-only trials (20 %), with stiffness, damping, tile size and
  placement, speed (0.3–1.5 m/s), heading and the real robot's imperfections drawn per trial
  from the ranges below, reproducibly from one seed.
* ``rigid`` — rigid negatives that differ from the double's own contact: *unmapped* steps up
  and platforms (up and down), hills, stairs and rough ground
  (:func:`ddouble.data.layouts.rigid_trial`), sizes from :data:`TRAIN_RIGID_RANGES`, which
  stop short of the benchmark's upper ends (its 10 cm steps and 12° hills are beyond them).
* ``rigid_wide`` — the same negatives over the whole rigid operating range the robot is
  specified for (:data:`TRAIN_RIGID_WIDE_RANGES`: steps up to 11 cm, hills to 13°, risers to
  8 cm, rough ground to 4.5 cm), walked forward (and turning on rough ground; the trot falls
  sideways onto 9 cm steps, and the ``rigid`` protocol keeps the sideways ones), from its own
  random stream.
* ``semi_threshold`` — semi-collapsible tiles only, stiffer than most (4000–8500 N/m of the
  randomized 1500–10000), the rest drawn as ``randomized`` draws a tile trial: ground whose
  collapsibility peaks around the reflex threshold (measured on ``randomized``'s semi tiles
  in that range: peaks 0.10–0.44, median about 0.2).  It makes selection sets in which a
  missed near-threshold event is visible; it is no training set.

Any training protocol can also randomize the real robot's dynamics per trial
(:func:`randomize_dynamics`, ``ddouble collect --randomize-dynamics``): payload, foot
friction, motor strength and PD response, actuator delay, late commands, a compliant foot
contact and the sensor noise, drawn from :data:`DYNAMICS_RANGES`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from typing import Any

import numpy as np

from ddouble.data import TRAINING_PROTOCOLS
from ddouble.data.layouts import RIGID_RANGE_KEYS, TrialSpec, rigid_trial, walk_commands

LEADS = ("FL", "FR", "BL", "BR")
#: Lateral centre of a tile under one side's feet (feet at ±0.13 m), m.
SIDE_Y_M = 0.19

RANDOM_RANGES = {
    "semi_stiffness_n_m": (1500.0, 10000.0),
    "collapsible_stiffness_n_m": (150.0, 600.0),
    "damping_n_s_m": (10.0, 80.0),
    "tile_length_m": (0.3, 0.8),
    "tile_width_m": (0.2, 0.35),
    "placement_jitter_m": (-0.08, 0.08),
    "speed_m_s": (0.3, 1.5),
    "incline_deg": (0.0, 7.0),
    "pit_depth_semi_m": (0.03, 0.08),
    "pit_depth_collapsible_m": (0.15, 0.35),
}


#: Sizes of the ``rigid`` protocol's negatives (the benchmark's
#: :data:`~ddouble.data.benchmark_suite.RIGID_RANGES` reach further: 10 cm, 12°, 7 cm, 4 cm).
TRAIN_RIGID_RANGES = {
    "step_height_m": (0.02, 0.08),
    "slope_deg": (2.0, 10.0),
    "stair_riser_m": (0.02, 0.06),
    "stair_tread_m": (0.28, 0.42),
    "rough_height_m": (0.005, 0.03),
    "turn_rate_rad_s": (0.2, 0.6),
}
#: Sizes of the ``rigid_wide`` protocol: the rigid operating range the robot is specified
#: for (steps 3–10 cm, slopes 3–12°, stairs, rough ground), with a margin above it.
TRAIN_RIGID_WIDE_RANGES = {
    "step_height_m": (0.03, 0.11),
    "slope_deg": (3.0, 13.0),
    "stair_riser_m": (0.03, 0.08),
    "stair_tread_m": (0.28, 0.42),
    "rough_height_m": (0.01, 0.045),
    "turn_rate_rad_s": (0.2, 0.6),
}
#: The ``rigid`` protocol's families: (family, how, weight).
_RIGID_MIX = (
    ("step_up", "forward", 0.2),
    ("step_up", "sideways", 0.1),
    ("step_down", "forward", 0.2),
    ("slope", "forward", 0.2),
    ("stairs", "forward", 0.15),
    ("rough", "forward", 0.1),
    ("rough", "turning", 0.05),
)
#: The ``rigid_wide`` protocol's families (no sideways steps).
_RIGID_WIDE_MIX = (
    ("step_up", "forward", 0.25),
    ("step_down", "forward", 0.2),
    ("slope", "forward", 0.25),
    ("stairs", "forward", 0.15),
    ("rough", "forward", 0.1),
    ("rough", "turning", 0.05),
)
#: Each rigid protocol: (trial id prefix, sizes, family mix, random-stream salt).
_RIGID_PROTOCOLS = {
    "rigid": ("rigid", TRAIN_RIGID_RANGES, _RIGID_MIX, 0x71),
    "rigid_wide": ("rigidw", TRAIN_RIGID_WIDE_RANGES, _RIGID_WIDE_MIX, 0x72),
}

#: Per-trial dynamics of the simulated real robot (:func:`randomize_dynamics`): fields of
#: :class:`~ddouble.sim.imperfections.Imperfections` and their (low, high) ranges;
#: ``*_noise_scale`` multiplies every noise and bias of that group, and the foot contact is
#: compliant in half of the trials.
DYNAMICS_RANGES = {
    "payload_kg": (-0.3, 2.0),
    "foot_friction": (0.5, 1.1),
    "motor_strength_scale": (0.85, 1.1),
    "kp_scale": (0.8, 1.2),
    "kd_scale": (0.7, 1.3),
    "actuator_delay_physics_steps": (0, 3),
    "late_command_probability": (0.0, 0.15),
    "foot_contact_stiffness_n_m": (2e4, 2e5),
    "foot_contact_damping_n_s_m": (200.0, 2000.0),
    "imu_noise_scale": (0.5, 2.0),
    "encoder_noise_scale": (0.5, 2.0),
    "force_noise_scale": (0.5, 2.0),
}
_NOISE_GROUPS = {
    "imu_noise_scale": (
        "gyro_noise_rad_s",
        "gyro_bias_rad_s",
        "accel_noise_m_s2",
        "accel_bias_m_s2",
        "orientation_noise_rad",
    ),
    "encoder_noise_scale": ("joint_position_noise_rad", "joint_velocity_noise_rad_s"),
    "force_noise_scale": ("foot_force_noise_n", "foot_force_offset_n", "foot_force_gain_error"),
}


def _tile_trial(
    trial_id,
    protocol,
    kind,
    lead,
    k,
    c,
    duration,
    seed,
    speed=1.5,
    length=0.6,
    width=0.22,
    jitter=0.0,
    incline_deg=0.0,
) -> TrialSpec:
    forward = lead.startswith("F")
    side = 1.0 if lead.endswith("L") else -1.0
    sign = 1.0 if forward else -1.0
    # Far enough to reach full speed before the tile (0.5 s stand, 2 m/s² ramp).
    x = sign * (0.6 + speed * 0.9 + length / 2) + jitter
    elements: list[dict[str, Any]] = []
    if incline_deg > 0:
        rise_start = sign * 0.4
        elements.append(
            {
                "type": "incline",
                "name": "ramp",
                "start_xy_m": [rise_start, 0.0],
                "angle_deg": incline_deg,
                "length_m": 8.0,
                "width_m": 3.0,
                "plateau_m": 0.5,
                "yaw_rad": 0.0 if forward else math.pi,
            }
        )
        run = abs(x - rise_start)
        height = run * math.tan(math.radians(incline_deg))
        elements.append(
            {
                "type": "soft_tile",
                "name": "tile",
                "flush": False,
                "center_xy_m": [x, side * SIDE_Y_M],
                "size_xy_m": [length, width],
                "surface_height_m": height + 0.04,
                "thickness_m": 0.03,
                "tilt_deg": -sign * incline_deg,
                "stiffness_n_m": k,
                "damping_n_s_m": c,
                "travel_limit_m": 0.035,
            }
        )
    else:
        elements.append(
            {
                "type": "soft_tile",
                "name": "tile",
                "center_xy_m": [x, side * SIDE_Y_M],
                "size_xy_m": [length, width],
                "stiffness_n_m": k,
                "damping_n_s_m": c,
                "travel_limit_m": 0.25,
            }
        )
    data = {
        "name": trial_id,
        "description": f"{kind} tile, {lead} first",
        "duration_s": duration,
        "commands": walk_commands(sign * speed),
        "terrain": {"elements": elements},
    }
    return TrialSpec(
        trial_id=trial_id,
        protocol=protocol,
        family="tile",
        kind=kind,
        lead=lead,
        duration_s=duration,
        seed=seed,
        scenario=data,
    )


def paper_trial_seed(seed: int, lead: str, kind: str, r: int) -> int:
    """The imperfection seed of repetition ``r`` of a paper trial: 31 bits of a SHA-256 of
    (protocol seed, lead, kind, r), independent for every trial."""
    digest = hashlib.sha256(f"paper:{seed}:{lead}:{kind}:{r}".encode()).digest()
    return int.from_bytes(digest[:4], "big") & 0x7FFFFFFF


def paper_protocol(seed: int = 0) -> list[TrialSpec]:
    """The paper's 40 trials (see the module docstring)."""
    trials = []
    semi_k = np.linspace(2500.0, 8000.0, 5)
    col_k = np.linspace(200.0, 500.0, 5)
    for lead in LEADS:
        for r in range(5):
            trials.append(
                _tile_trial(
                    f"paper_{lead}_semi_{r}",
                    "paper",
                    "semi",
                    lead,
                    float(semi_k[r]),
                    50.0,
                    8.0,
                    paper_trial_seed(seed, lead, "semi", r),
                )
            )
        for r in range(5):
            trials.append(
                _tile_trial(
                    f"paper_{lead}_collapsible_{r}",
                    "paper",
                    "collapsible",
                    lead,
                    float(col_k[r]),
                    20.0,
                    4.0,
                    paper_trial_seed(seed, lead, "collapsible", r),
                )
            )
    return trials


def randomized_protocol(n_trials: int, seed: int = 0) -> list[TrialSpec]:
    """``n_trials`` randomized trials (see the module docstring), reproducible for ``seed``."""
    rng = np.random.default_rng(seed)
    R = RANDOM_RANGES

    def u(name: str) -> float:
        lo, hi = R[name]
        return float(rng.uniform(lo, hi))

    trials = []
    for i in range(n_trials):
        tid = f"rand_{i:05d}"
        trial_seed = int(rng.integers(0, 2**31 - 1))
        family = rng.choice(
            ["tile", "side_tile", "pit", "soft_step", "rigid"], p=[0.4, 0.15, 0.15, 0.1, 0.2]
        )
        speed = u("speed_m_s")
        kind = "collapsible" if rng.random() < 0.35 else "semi"
        k = u(f"{kind}_stiffness_n_m")
        c = u("damping_n_s_m")
        duration = 8.0 if kind == "semi" else 5.0
        if family == "tile":
            lead = str(rng.choice(LEADS))
            incline = u("incline_deg") if rng.random() < 0.25 else 0.0
            trials.append(
                _tile_trial(
                    tid,
                    "randomized",
                    kind,
                    lead,
                    k,
                    c,
                    duration,
                    trial_seed,
                    speed=speed,
                    length=u("tile_length_m"),
                    width=u("tile_width_m"),
                    jitter=u("placement_jitter_m"),
                    incline_deg=incline,
                )
            )
        elif family == "side_tile":
            side = -1.0 if rng.random() < 0.5 else 1.0
            vy = side * min(speed, 0.5)
            y = side * (0.6 + abs(vy) * 0.9 + 0.4)
            data = {
                "name": tid,
                "duration_s": duration,
                "commands": walk_commands(0.0, vy),
                "terrain": {
                    "elements": [
                        {
                            "type": "soft_tile",
                            "name": "tile",
                            "center_xy_m": [u("placement_jitter_m"), y],
                            "size_xy_m": [1.0, 0.8],
                            "stiffness_n_m": k,
                            "damping_n_s_m": c,
                            "travel_limit_m": 0.25,
                        }
                    ]
                },
            }
            lead = "FL" if side > 0 else "FR"
            trials.append(
                TrialSpec(
                    trial_id=tid,
                    protocol="randomized",
                    family="side_tile",
                    kind=kind,
                    lead=lead,
                    duration_s=duration,
                    seed=trial_seed,
                    scenario=data,
                )
            )
        elif family == "pit":
            depth = u("pit_depth_semi_m") if kind == "semi" else u("pit_depth_collapsible_m")
            x = 0.6 + speed * 0.9 + 0.4
            data = {
                "name": tid,
                "duration_s": duration,
                "commands": walk_commands(speed),
                "terrain": {
                    "elements": [
                        {
                            "type": "pit",
                            "name": "pit",
                            "center_xy_m": [x, u("placement_jitter_m")],
                            "size_xy_m": [0.6, 1.2],
                            "depth_m": depth,
                            "grass": True,
                        }
                    ]
                },
            }
            trials.append(
                TrialSpec(
                    trial_id=tid,
                    protocol="randomized",
                    family="pit",
                    kind=kind,
                    lead="",
                    duration_s=duration,
                    seed=trial_seed,
                    scenario=data,
                )
            )
        elif family == "soft_step":
            lead = str(rng.choice(("FL", "FR")))
            side = 1.0 if lead.endswith("L") else -1.0
            x = 0.6 + min(speed, 0.8) * 0.9 + 0.2
            data = {
                "name": tid,
                "duration_s": 8.0,
                "commands": walk_commands(min(speed, 0.8)),
                "terrain": {
                    "elements": [
                        {
                            "type": "soft_tile",
                            "name": "step",
                            "flush": False,
                            "center_xy_m": [x, side * 0.13],
                            "size_xy_m": [0.3, 0.3],
                            "surface_height_m": 0.06,
                            "thickness_m": 0.03,
                            "stiffness_n_m": u("semi_stiffness_n_m"),
                            "damping_n_s_m": c,
                            "travel_limit_m": 0.03,
                        }
                    ]
                },
            }
            trials.append(
                TrialSpec(
                    trial_id=tid,
                    protocol="randomized",
                    family="soft_step",
                    kind="semi",
                    lead=lead,
                    duration_s=8.0,
                    seed=trial_seed,
                    scenario=data,
                )
            )
        else:
            layout = rng.choice(["flat", "incline", "step"])
            elements: list[dict[str, Any]] = []
            if layout == "incline":
                elements.append(
                    {
                        "type": "incline",
                        "name": "ramp",
                        "start_xy_m": [0.8, 0.0],
                        "angle_deg": max(u("incline_deg"), 2.0),
                        "length_m": 6.0,
                        "width_m": 3.0,
                        "plateau_m": 1.0,
                    }
                )
            elif layout == "step":
                elements.append(
                    {
                        "type": "box",
                        "name": "step",
                        "center_xy_m": [1.2, float(rng.choice([-0.13, 0.13]))],
                        "size_m": [0.3, 0.3, 0.06],
                    }
                )
            vx = min(speed, 0.8) if layout != "flat" else speed * float(rng.choice([1, -1]))
            data = {
                "name": tid,
                "duration_s": 6.0,
                "commands": walk_commands(vx),
                "terrain": {"elements": elements},
            }
            trials.append(
                TrialSpec(
                    trial_id=tid,
                    protocol="randomized",
                    family="rigid",
                    kind="rigid",
                    lead="",
                    duration_s=6.0,
                    seed=trial_seed,
                    scenario=data,
                )
            )
    return trials


def rigid_protocol(n_trials: int, seed: int = 0, *, name: str = "rigid") -> list[TrialSpec]:
    """``n_trials`` unmapped rigid negatives of protocol ``name`` (``rigid`` or
    ``rigid_wide``, see the module docstring), reproducible for ``seed``; each family's
    sizes are stratified over its trials."""
    prefix, ranges, mix, salt = _RIGID_PROTOCOLS[name]
    assert set(ranges) == set(RIGID_RANGE_KEYS)
    rng = np.random.default_rng(np.random.SeedSequence([seed, salt]))
    weights = np.array([w for *_, w in mix])
    picks = rng.choice(len(mix), size=n_trials, p=weights / weights.sum())
    counts = {i: int(np.sum(picks == i)) for i in range(len(mix))}
    seen = dict.fromkeys(range(len(mix)), 0)
    trials = []
    for i, pick in enumerate(picks.tolist()):
        family, how, _ = mix[pick]
        stratum = seen[pick]
        seen[pick] += 1
        trials.append(
            rigid_trial(
                f"{prefix}_{i:05d}_{family}",
                name,
                family,
                how,
                stratum=stratum,
                strata=counts[pick],
                seed=int(rng.integers(0, 2**31 - 1)),
                rng=rng,
                ranges=ranges,
            )
        )
    return trials


def draw_dynamics(rng: np.random.Generator) -> dict[str, float]:
    """One draw of the real robot's dynamics from :data:`DYNAMICS_RANGES`, as
    :class:`~ddouble.sim.imperfections.Imperfections` overrides (noise scales applied to
    the default noise)."""
    from ddouble.sim.imperfections import Imperfections

    R = DYNAMICS_RANGES
    default = Imperfections()

    def u(name: str) -> float:
        return round(float(rng.uniform(*R[name])), 4)

    out: dict[str, float] = {
        name: u(name)
        for name in (
            "payload_kg",
            "foot_friction",
            "motor_strength_scale",
            "kp_scale",
            "kd_scale",
            "late_command_probability",
        )
    }
    lo, hi = R["actuator_delay_physics_steps"]
    out["actuator_delay_physics_steps"] = int(rng.integers(lo, hi + 1))
    stiffness, damping = u("foot_contact_stiffness_n_m"), u("foot_contact_damping_n_s_m")
    if rng.random() < 0.5:
        out["foot_contact_stiffness_n_m"] = stiffness
        out["foot_contact_damping_n_s_m"] = damping
    for scale_name, names in _NOISE_GROUPS.items():
        scale = u(scale_name)
        for name in names:
            out[name] = round(getattr(default, name) * scale, 6)
    return out


def randomize_dynamics(specs: list[TrialSpec], seed: int = 0) -> list[TrialSpec]:
    """``specs`` with the real robot's dynamics drawn per trial (:func:`draw_dynamics`),
    reproducibly from ``seed`` and the trial's position; the trials' hashes change with
    them (a randomized-dynamics trial is another experiment)."""
    out = []
    for i, spec in enumerate(specs):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0xD1, i]))
        out.append(dataclasses.replace(spec, dynamics=draw_dynamics(rng)))
    return out


#: Stiffness of the ``semi_threshold`` protocol's tiles, N/m.
SEMI_THRESHOLD_STIFFNESS_N_M = (4000.0, 8500.0)


def semi_threshold_protocol(n_trials: int, seed: int = 0) -> list[TrialSpec]:
    """``n_trials`` semi-collapsible tile trials near the threshold (module docstring),
    reproducible for ``seed``: lead, speed, damping, tile size, placement and incline from
    :data:`RANDOM_RANGES`, stiffness from :data:`SEMI_THRESHOLD_STIFFNESS_N_M`."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5E]))
    R = {**RANDOM_RANGES, "semi_stiffness_n_m": SEMI_THRESHOLD_STIFFNESS_N_M}

    def u(name: str) -> float:
        lo, hi = R[name]
        return float(rng.uniform(lo, hi))

    trials = []
    for i in range(n_trials):
        trial_seed = int(rng.integers(0, 2**31 - 1))
        lead = str(rng.choice(LEADS))
        trials.append(
            _tile_trial(
                f"semith_{i:05d}",
                "semi_threshold",
                "semi",
                lead,
                u("semi_stiffness_n_m"),
                u("damping_n_s_m"),
                8.0,
                trial_seed,
                speed=u("speed_m_s"),
                length=u("tile_length_m"),
                width=u("tile_width_m"),
                jitter=u("placement_jitter_m"),
                incline_deg=u("incline_deg") if rng.random() < 0.25 else 0.0,
            )
        )
    return trials


def make_protocol(
    name: str, n_trials: int | None = None, seed: int = 0, *, dynamics: bool = False
) -> list[TrialSpec]:
    """Trials of a named protocol (``paper``: 40; ``randomized``: ``n_trials``, default 200;
    ``rigid`` and ``rigid_wide``: ``n_trials``, default 60; ``semi_threshold``: ``n_trials``,
    default 16), with randomized dynamics when ``dynamics``.

    These are the training protocols: the held-out benchmark's names and seeds
    (:mod:`ddouble.data.benchmark_suite`) are refused here.
    """
    from ddouble.data.benchmark_suite import benchmark_seeds, is_benchmark_protocol

    if is_benchmark_protocol(name):
        raise ValueError(
            f"{name!r} is the held-out benchmark, not a training protocol "
            "(its trials come from ddouble.data.benchmark_suite and never enter training)"
        )
    if seed in benchmark_seeds():
        raise ValueError(f"seed {seed} is a benchmark seed; training protocols refuse it")
    if name == "paper":
        trials = paper_protocol(seed)
        trials = trials[:n_trials] if n_trials else trials
    elif name == "randomized":
        trials = randomized_protocol(n_trials or 200, seed)
    elif name in _RIGID_PROTOCOLS:
        trials = rigid_protocol(n_trials or 60, seed, name=name)
    elif name == "semi_threshold":
        trials = semi_threshold_protocol(n_trials or 16, seed)
    else:
        raise ValueError(f"unknown protocol {name!r} ({', '.join(TRAINING_PROTOCOLS)})")
    return randomize_dynamics(trials, seed) if dynamics else trials
