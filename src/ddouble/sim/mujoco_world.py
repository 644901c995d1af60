"""Headless MuJoCo world with the A1: a second physics engine, the "reality gap".

:class:`MuJoCoA1` has the public interface of :class:`~ddouble.sim.pybullet_world.PyBulletA1`
(same constructor, leg / joint order, units, base frame, command-delay model and ground
truth), so the unchanged :class:`~ddouble.control.controller.Controller` drives either.
MuJoCo is an optional extra (``pip install 'ddouble[mujoco]'``); it is imported lazily.

The robot:

* The A1 URDF of ``pybullet_data`` is compiled by MuJoCo's own URDF importer with
  ``discardvisual`` (the .obj meshes are visuals only, so nothing has to be copied or
  converted) and ``fusestatic="false"`` (every URDF link stays a body: the toes, the IMU
  link and the shoulder collision links keep their own inertials), then a free joint is
  added to the trunk.  Masses and inertias are the URDF's (total 12.458 kg; the tests check
  the mass matrix against pinocchio's); joint damping, armature and friction loss are 0 and
  the URDF joint ranges are enforced (PyBullet enforces them too).
* Every URDF collision primitive is kept (foot spheres r = 0.02 m, trunk / leg boxes, hip
  cylinders): they collide with the terrain but never with each other (PyBullet's default,
  no self-collision).
* Joint torques (PD + feed-forward, evaluated every physics step, clipped) go through
  ``qfrc_applied``; there are no MuJoCo actuators.

Contact and solver settings (chosen so the A1 stands and trots with the shared controller):

* ``timestep = 1 / physics_rate_hz``, semi-implicit Euler integrator (no damping to treat
  implicitly), Newton solver.
* Elliptic friction cones with ``impratio = 10`` and ``condim = 3`` (no torsional or rolling
  friction, as in PyBullet): Coulomb friction without the pyramidal cone's anisotropy, and
  stiff enough tangentially that a standing foot does not creep.
* Soft contacts with ``solref = (0.01, 1)`` (time constant 10 physics steps, critically
  damped; MuJoCo's default is 0.02) and the default ``solimp = (0.9, 0.95, 0.001)``.  A
  standing foot (~31 N) penetrates 0.65 mm (2 mm with the default, which lowers the trunk by
  as much); 0.005 s would cut it to 0.25 mm but doubles the solver's time.  Stance and trot
  behave the same with any of the three; a fall onto a pit floor penetrates a few cm.
* Friction: a terrain geom has priority 1 and friction ``μ_element · μ_foot``, so a foot
  contact uses the product of the two coefficients, as PyBullet does (MuJoCo would take the
  larger of the two otherwise).  Trunk and leg links touching the terrain get the same.

The terrain mirrors :func:`ddouble.sim.terrain.build_terrain`: a plane (or, with holes, 0.5 m
slabs around them), boxes, inclines (ramp + plateau), soft tiles as bodies on a vertical slide
joint whose spring-damper and end-stop force is applied explicitly each physics step (exactly
:meth:`ddouble.sim.terrain.TileBody.apply_spring`), pits with a rigid floor and an optional
cover tile; grass is a visual-only geom.  Terrain geoms collide with the robot only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ddouble.robot import a1_constants as a1
from ddouble.robot.model import leg_forward_kinematics
from ddouble.robot.types import JointCommand, RobotState, quat_to_matrix
from ddouble.sim.ground_truth import (
    GROUND,
    NOTHING,
    FootContact,
    FootGroundTruth,
    GroundTruthTracker,
)
from ddouble.sim.imperfections import Imperfections, SensorModel
from ddouble.sim.pybullet_world import SimConfig, TrueBaseState
from ddouble.sim.sensing import measure_state
from ddouble.sim.terrain import (
    _GROUND_EXTENT_M,
    _SLAB_THICKNESS_M,
    _STOP_DAMPING_N_S_M,
    _STOP_STIFFNESS_N_M,
    Box,
    Incline,
    Pit,
    SoftTile,
    Terrain,
    _inside_any,
    _TiltedSlab,
)

__all__ = [
    "CONTACT_SETTINGS",
    "MuJoCoA1",
    "MuJoCoTerrain",
    "MuJoCoTile",
    "TerrainLayout",
    "a1_spec",
    "add_terrain",
    "configure_options",
    "import_mujoco",
]

_INSTALL_HINT = (
    "MuJoCo is an optional extra of ddouble: install it with pip install 'ddouble[mujoco]'"
)

#: MuJoCo options of the world (see the module docstring).
CONTACT_SETTINGS: dict[str, Any] = {
    "cone": "elliptic",
    "impratio": 10.0,
    "condim": 3,
    "solref": (0.01, 1.0),
    "solimp": (0.9, 0.95, 0.001, 0.5, 2.0),
    "solver_iterations": 50,
}

# Collision bits: the robot (and test loads) collide with the terrain, nothing else does.
_TERRAIN_CONTYPE, _TERRAIN_CONAFFINITY = 1, 0
_ROBOT_CONTYPE, _ROBOT_CONAFFINITY = 0, 1
_TORSION_ROLLING = (0.0, 0.0)  # unused with condim 3, kept explicit
# Geom groups: terrain 0, robot 1, grass 2 (e.g. to cast rays at the terrain only).
_ROBOT_GROUP = 1


def import_mujoco():
    """The ``mujoco`` module.

    Raises:
        ImportError: when the ``mujoco`` extra is not installed (the message says how).
    """
    try:
        import mujoco
    except ImportError as exc:
        raise ImportError(_INSTALL_HINT) from exc
    return mujoco


# -- small geometry helpers ---------------------------------------------------------------
def _quat_wxyz(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> list[float]:
    """Quaternion (w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll) (PyBullet's Euler order)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def _ground_slabs(holes) -> list[tuple[tuple[float, float], tuple[float, float, float]]]:
    """(centre xy, size) of the ground slabs around rectangular holes (top at z = 0), the
    same decomposition as :func:`ddouble.sim.terrain._ground`."""
    half = _GROUND_EXTENT_M / 2
    xs = sorted(
        {-half, half, *(c[0] - s[0] / 2 for c, s in holes), *(c[0] + s[0] / 2 for c, s in holes)}
    )
    ys = sorted(
        {-half, half, *(c[1] - s[1] / 2 for c, s in holes), *(c[1] + s[1] / 2 for c, s in holes)}
    )
    slabs = []
    for i in range(len(xs) - 1):
        j = 0
        cx = 0.5 * (xs[i] + xs[i + 1])
        while j < len(ys) - 1:
            if _inside_any(cx, 0.5 * (ys[j] + ys[j + 1]), holes):
                j += 1
                continue
            k = j
            while k + 1 < len(ys) - 1 and not _inside_any(cx, 0.5 * (ys[k + 1] + ys[k + 2]), holes):
                k += 1
            size = (xs[i + 1] - xs[i], ys[k + 1] - ys[j], _SLAB_THICKNESS_M)
            slabs.append(((cx, 0.5 * (ys[j] + ys[k + 1])), size))
            j = k + 1
    return slabs


# -- terrain ------------------------------------------------------------------------------
@dataclass
class MuJoCoTile:
    """A soft tile compiled in a MuJoCo model and the force it needs each physics step.

    Attributes:
        spec: the tile.
        body_id: its body.
        geom_id: its collision geom.
        qpos_adr: address of its slide joint in ``qpos``.
        dof_adr: address of its slide joint in ``qvel`` / ``qfrc_applied``.
    """

    spec: SoftTile
    body_id: int
    geom_id: int
    qpos_adr: int
    dof_adr: int

    def sinking(self, data) -> tuple[float, float]:
        """(sinking depth m, sinking speed m/s) of the tile (positive downwards)."""
        return -float(data.qpos[self.qpos_adr]), -float(data.qvel[self.dof_adr])

    def apply_spring(self, data) -> float:
        """Set the spring-damper (and end-stop) force for the coming physics step; return it
        (N).  Exactly :meth:`ddouble.sim.terrain.TileBody.apply_spring`:
        ``F_up = preload + k x + c ẋ`` plus stiff stops at 0 and ``travel_limit_m``."""
        s = self.spec
        x, xd = self.sinking(data)
        force = s.preload_n + s.stiffness_n_m * x + s.damping_n_s_m * xd
        if x > s.travel_limit_m:
            force += _STOP_STIFFNESS_N_M * (x - s.travel_limit_m) + _STOP_DAMPING_N_S_M * xd
        elif x < 0.0:
            force += _STOP_STIFFNESS_N_M * x + _STOP_DAMPING_N_S_M * xd
        data.qfrc_applied[self.dof_adr] = force
        return force


@dataclass
class MuJoCoTerrain:
    """A terrain compiled in a MuJoCo model.

    Attributes:
        terrain: what was built.
        element_of_geom: maps a geom id to the index of its element in ``terrain.elements``
            (−1 for the ground plane and slabs).
        tiles: the soft tiles by geom id; their springs must be applied every physics step.
        grass_geom_ids: visual-only geoms.
    """

    terrain: Terrain
    element_of_geom: dict[int, int]
    tiles: dict[int, MuJoCoTile]
    grass_geom_ids: list[int]

    def apply_springs(self, data) -> None:
        for tile in self.tiles.values():
            tile.apply_spring(data)


@dataclass
class TerrainLayout:
    """Names given to the terrain's geoms and tiles in an ``MjSpec`` (before compiling).

    Attributes:
        terrain: the terrain.
        geoms: (geom name, element index) of every collision geom.
        tiles: (body name, geom name, joint name, tile) of every soft tile.
        grass: names of the visual-only geoms.
    """

    terrain: Terrain
    geoms: list[tuple[str, int]] = field(default_factory=list)
    tiles: list[tuple[str, str, str, SoftTile]] = field(default_factory=list)
    grass: list[str] = field(default_factory=list)

    def bind(self, model) -> MuJoCoTerrain:
        """Resolve the names in a compiled model."""
        mujoco = import_mujoco()
        geom = mujoco.mjtObj.mjOBJ_GEOM
        element_of_geom = {mujoco.mj_name2id(model, geom, n): i for n, i in self.geoms}
        tiles = {}
        for body_name, geom_name, joint_name, spec in self.tiles:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint_name)
            gid = mujoco.mj_name2id(model, geom, geom_name)
            tiles[gid] = MuJoCoTile(
                spec=spec,
                body_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name),
                geom_id=gid,
                qpos_adr=int(model.jnt_qposadr[jid]),
                dof_adr=int(model.jnt_dofadr[jid]),
            )
        grass = [mujoco.mj_name2id(model, geom, n) for n in self.grass]
        return MuJoCoTerrain(self.terrain, element_of_geom, tiles, grass)


class _TerrainBuilder:
    def __init__(self, spec, terrain: Terrain, friction_scale: float) -> None:
        self.mujoco = import_mujoco()
        self.spec = spec
        self.layout = TerrainLayout(terrain)
        self.friction_scale = friction_scale
        self._n = 0

    def _name(self, prefix: str) -> str:
        self._n += 1
        return f"terrain_{prefix}_{self._n}"

    def _friction(self, mu: float) -> list[float]:
        return [mu * self.friction_scale, *_TORSION_ROLLING]

    def geom(self, body, element: int, kind: str, size, pos, quat, friction, rgba) -> str:
        name = self._name(kind)
        mj = self.mujoco
        body.add_geom(
            name=name,
            type=mj.mjtGeom.mjGEOM_PLANE if kind == "plane" else mj.mjtGeom.mjGEOM_BOX,
            size=list(size),
            pos=list(pos),
            quat=list(quat),
            friction=self._friction(friction),
            priority=1,
            condim=CONTACT_SETTINGS["condim"],
            solref=list(CONTACT_SETTINGS["solref"]),
            solimp=list(CONTACT_SETTINGS["solimp"]),
            contype=_TERRAIN_CONTYPE,
            conaffinity=_TERRAIN_CONAFFINITY,
            rgba=list(rgba),
        )
        self.layout.geoms.append((name, element))
        return name

    def box(self, element, center_xy, size, z_center, yaw, friction, rgba) -> str:
        half = [size[0] / 2, size[1] / 2, size[2] / 2]
        pos = [center_xy[0], center_xy[1], z_center]
        return self.geom(
            self.spec.worldbody, element, "box", half, pos, _quat_wxyz(yaw=yaw), friction, rgba
        )

    def build(self) -> TerrainLayout:
        terrain = self.layout.terrain
        holes = [
            (e.center_xy_m, e.size_xy_m)
            for e in terrain.elements
            if isinstance(e, Pit) or (isinstance(e, SoftTile) and e.flush)
        ]
        if not holes:
            half = _GROUND_EXTENT_M / 2
            self.geom(
                self.spec.worldbody,
                GROUND,
                "plane",
                (half, half, 0.1),
                (0, 0, 0),
                (1, 0, 0, 0),
                terrain.ground_friction,
                (0.62, 0.62, 0.6, 1),
            )
        for center, size in _ground_slabs(holes) if holes else []:
            self.box(
                GROUND,
                center,
                size,
                -_SLAB_THICKNESS_M / 2,
                0.0,
                terrain.ground_friction,
                (0.62, 0.62, 0.6, 1),
            )
        for idx, e in enumerate(terrain.elements):
            if isinstance(e, Box):
                self.box(
                    idx,
                    e.center_xy_m,
                    e.size_m,
                    e.base_height_m + e.size_m[2] / 2,
                    e.yaw_rad,
                    e.friction,
                    (0.55, 0.45, 0.35, 1),
                )
            elif isinstance(e, Incline):
                self.incline(idx, e)
            elif isinstance(e, _TiltedSlab):
                self.tilted_slab(idx, e)
            elif isinstance(e, SoftTile):
                self.soft_tile(idx, e)
                if e.flush:
                    depth = e.travel_limit_m + e.thickness_m + 0.05
                    self.box(
                        idx,
                        e.center_xy_m,
                        (*e.size_xy_m, 0.1),
                        -depth - 0.05,
                        0.0,
                        1.0,
                        (0.3, 0.3, 0.3, 1),
                    )
            elif isinstance(e, Pit):
                self.box(
                    idx,
                    e.center_xy_m,
                    (*e.size_xy_m, 0.1),
                    -e.depth_m - 0.05,
                    0.0,
                    1.0,
                    (0.35, 0.28, 0.2, 1),
                )
                if e.cover is not None:
                    cover = replace(
                        e.cover,
                        center_xy_m=e.center_xy_m,
                        size_xy_m=e.size_xy_m,
                        surface_height_m=0.0,
                        flush=True,
                        travel_limit_m=e.depth_m - e.cover.thickness_m,
                    )
                    self.soft_tile(idx, cover)
                if e.grass:
                    self.grass(e)
        return self.layout

    def incline(self, idx: int, e: Incline) -> None:
        """A ramp (a rotated thin box whose top face is the slope) and a plateau box."""
        a = math.radians(e.angle_deg)
        thick = 0.2
        slope_len = e.length_m / math.cos(a)
        c, s = math.cos(e.yaw_rad), math.sin(e.yaw_rad)
        u_mid, z_mid = e.length_m / 2, e.rise_m / 2
        normal = (-math.sin(a), math.cos(a))
        u_c, z_c = u_mid - normal[0] * thick / 2, z_mid - normal[1] * thick / 2
        pos = (e.start_xy_m[0] + c * u_c, e.start_xy_m[1] + s * u_c, z_c)
        half = (slope_len / 2, e.width_m / 2, thick / 2)
        quat = _quat_wxyz(pitch=-a, yaw=e.yaw_rad)
        rgba = (0.5, 0.55, 0.5, 1)
        self.geom(self.spec.worldbody, idx, "ramp", half, pos, quat, e.friction, rgba)
        if e.plateau_m > 0:
            u_p = e.length_m + e.plateau_m / 2
            self.box(
                idx,
                (e.start_xy_m[0] + c * u_p, e.start_xy_m[1] + s * u_p),
                (e.plateau_m, e.width_m, e.rise_m),
                e.rise_m / 2,
                e.yaw_rad,
                e.friction,
                rgba,
            )

    def tilted_slab(self, idx: int, e: _TiltedSlab) -> None:
        a = math.radians(e.tilt_deg)
        half = (e.size_xy_m[0] / 2 / math.cos(a), e.size_xy_m[1] / 2, e.thickness_m / 2)
        z = e.surface_height_m - e.thickness_m / 2 / math.cos(a)
        pos = (e.center_xy_m[0], e.center_xy_m[1], z)
        self.geom(
            self.spec.worldbody,
            idx,
            "slab",
            half,
            pos,
            _quat_wxyz(pitch=a),
            e.friction,
            (0.55, 0.5, 0.4, 1),
        )

    def soft_tile(self, idx: int, e: SoftTile) -> None:
        """The tile as a body on a vertical slide joint at its rest pose (no joint limits:
        the end stops are part of the explicit spring force)."""
        mj = self.mujoco
        a = math.radians(e.tilt_deg)
        half = (e.size_xy_m[0] / 2 / max(math.cos(a), 1e-6), e.size_xy_m[1] / 2, e.thickness_m / 2)
        body_name = self._name("tile")
        body = self.spec.worldbody.add_body(
            name=body_name,
            pos=[
                e.center_xy_m[0],
                e.center_xy_m[1],
                e.surface_height_m - e.thickness_m / 2 / max(math.cos(a), 1e-6),
            ],
        )
        # The tile's inertia is that of its box (only the vertical motion is free anyway).
        hx, hy, hz = half
        body.mass = e.mass_kg
        body.inertia = [
            e.mass_kg / 3 * (hy * hy + hz * hz),
            e.mass_kg / 3 * (hx * hx + hz * hz),
            e.mass_kg / 3 * (hx * hx + hy * hy),
        ]
        body.explicitinertial = True
        joint_name = f"{body_name}_slide"
        body.add_joint(
            name=joint_name,
            type=mj.mjtJoint.mjJNT_SLIDE,
            axis=[0.0, 0.0, 1.0],
        )
        geom_name = self.geom(
            body,
            idx,
            "tilegeom",
            half,
            (0, 0, 0),
            _quat_wxyz(pitch=a),
            e.friction,
            (0.45, 0.6, 0.3, 1),
        )
        body.first_geom().mass = 0.0  # the body's explicit inertial holds the mass
        self.layout.tiles.append((body_name, geom_name, joint_name, e))

    def grass(self, e: Pit) -> None:
        """Visual-only green patch over a pit (collides with nothing)."""
        name = self._name("grass")
        half = [e.size_xy_m[0] / 2 + 0.05, e.size_xy_m[1] / 2 + 0.05, e.grass_height_m / 2]
        self.spec.worldbody.add_geom(
            name=name,
            type=self.mujoco.mjtGeom.mjGEOM_BOX,
            size=half,
            pos=[e.center_xy_m[0], e.center_xy_m[1], half[2]],
            contype=0,
            conaffinity=0,
            group=2,
            rgba=[0.25, 0.6, 0.2, 0.95],
        )
        self.layout.grass.append(name)


def add_terrain(spec, terrain: Terrain, friction_scale: float = 1.0) -> TerrainLayout:
    """Add the terrain's geoms and tile bodies to an ``MjSpec``.

    Args:
        spec: the ``mujoco.MjSpec`` to add to.
        terrain: what to build.
        friction_scale: multiplies every terrain friction coefficient (pass the foot friction
            so that a foot contact uses ``μ_element · μ_foot``, PyBullet's combination).

    Returns:
        The names to :meth:`TerrainLayout.bind` to the compiled model.
    """
    return _TerrainBuilder(spec, terrain, friction_scale).build()


def configure_options(spec, physics_rate_hz: float) -> None:
    """Set the world options of :data:`CONTACT_SETTINGS` on an ``MjSpec``."""
    mj = import_mujoco()
    opt = spec.option
    opt.timestep = 1.0 / physics_rate_hz
    opt.gravity = [0.0, 0.0, -a1.GRAVITY_M_S2]
    opt.integrator = mj.mjtIntegrator.mjINT_EULER
    opt.solver = mj.mjtSolver.mjSOL_NEWTON
    opt.iterations = CONTACT_SETTINGS["solver_iterations"]
    opt.cone = (
        mj.mjtCone.mjCONE_ELLIPTIC
        if CONTACT_SETTINGS["cone"] == "elliptic"
        else mj.mjtCone.mjCONE_PYRAMIDAL
    )
    opt.impratio = CONTACT_SETTINGS["impratio"]


# -- ground truth -------------------------------------------------------------------------
class _MuJoCoGroundTruthTracker(GroundTruthTracker):
    """:class:`~ddouble.sim.ground_truth.GroundTruthTracker` reading MuJoCo contacts."""

    def __init__(self, built: MuJoCoTerrain) -> None:
        super().__init__(built)  # only ``built.terrain`` is used by the base class
        self.mj_built = built

    def update_from_contacts(
        self, data, best_geom: list[int | None], foot_positions_m: np.ndarray
    ) -> FootGroundTruth:
        """Label the feet from the geom carrying the largest normal force on each foot
        (``None``: the foot touches nothing)."""
        built = self.mj_built
        contacts: list[FootContact | None] = []
        for geom in best_geom:
            if geom is None:
                contacts.append(None)
            elif geom not in built.element_of_geom:
                contacts.append(FootContact(NOTHING))
            else:
                tile = built.tiles.get(geom)
                contacts.append(
                    FootContact(
                        built.element_of_geom[geom],
                        None if tile is None else tile.sinking(data)[0],
                        None if tile is None else tile.spec.stiffness_n_m,
                    )
                )
        return self.label(contacts, foot_positions_m)


# -- the robot ----------------------------------------------------------------------------
def a1_spec(payload_kg: float = 0.0, foot_friction: float = 1.0):
    """The A1 URDF compiled as an ``MjSpec`` with a free-flying trunk (see the module
    docstring): collision primitives only, URDF inertials, no self-collision."""
    mj = import_mujoco()
    text = a1.urdf_path().read_text()
    head = text.find(">", text.find("<robot")) + 1
    if head <= 0:
        raise ValueError(f"{a1.urdf_path()} has no <robot> element")
    options = (
        '<mujoco><compiler discardvisual="true" fusestatic="false" strippath="false" '
        'balanceinertia="false"/></mujoco>'
    )
    spec = mj.MjSpec.from_string(text[:head] + options + text[head:])
    trunk = spec.body(a1.BASE_LINK)
    trunk.add_freejoint(name="base_free")
    if payload_kg:
        trunk.mass = trunk.mass + payload_kg
    foot_bodies = {f"{leg}_toe" for leg in a1.LEGS}
    for body in spec.bodies:
        if body.name == "world":
            continue
        for geom in body.geoms:
            geom.group = _ROBOT_GROUP
            geom.contype = _ROBOT_CONTYPE
            geom.conaffinity = _ROBOT_CONAFFINITY
            geom.condim = CONTACT_SETTINGS["condim"]
            geom.solref = list(CONTACT_SETTINGS["solref"])
            geom.solimp = list(CONTACT_SETTINGS["solimp"])
            geom.friction = [foot_friction, *_TORSION_ROLLING]
            if body.name in foot_bodies:
                geom.name = f"{body.name}_sphere"
    for joint in spec.joints:
        if joint.name in a1.JOINT_NAMES:
            joint.damping = np.zeros_like(joint.damping)
            joint.armature = 0.0
            joint.frictionloss = 0.0
    return spec


class MuJoCoA1:
    """The A1 in a headless MuJoCo world; same interface as ``PyBulletA1``."""

    def __init__(
        self,
        config: SimConfig | None = None,
        terrain: Terrain | None = None,
        imperfections: Imperfections | None = None,
    ) -> None:
        self._mj = import_mujoco()
        self.config = config or SimConfig()
        self.terrain = terrain or Terrain()
        self.imperfections = imperfections or Imperfections.none()
        self.built_terrain: MuJoCoTerrain | None = None
        self.control_rate_hz = self.config.control_rate_hz
        self.model = None
        self.data = None
        self._step = 0
        self._physics_step = 0
        self._last_tau = np.zeros(a1.N_JOINTS)
        self._last_cmd = JointCommand()
        self._active_cmd = JointCommand()
        self._incoming: list[tuple[int, JointCommand]] = []
        self._prev_vel_world: np.ndarray | None = None
        self.time_s = 0.0

    # -- setup ---------------------------------------------------------------------------
    def _build(self) -> None:
        mj = self._mj
        imp = self.imperfections
        spec = a1_spec(payload_kg=imp.payload_kg, foot_friction=imp.foot_friction)
        configure_options(spec, self.config.physics_rate_hz)
        layout = add_terrain(spec, self.terrain, friction_scale=imp.foot_friction)
        model = spec.compile()
        self.model, self.data = model, mj.MjData(model)
        self.built_terrain = layout.bind(model)
        name2id = mj.mj_name2id
        joint_ids = [name2id(model, mj.mjtObj.mjOBJ_JOINT, n) for n in a1.JOINT_NAMES]
        self.joint_ids = joint_ids
        self._qpos_adr = np.array([model.jnt_qposadr[j] for j in joint_ids])
        self._dof_adr = np.array([model.jnt_dofadr[j] for j in joint_ids])
        free = name2id(model, mj.mjtObj.mjOBJ_JOINT, "base_free")
        self._base_qpos = int(model.jnt_qposadr[free])
        self._base_dof = int(model.jnt_dofadr[free])
        self.trunk_body_id = name2id(model, mj.mjtObj.mjOBJ_BODY, a1.BASE_LINK)
        self.foot_geom_ids = [
            name2id(model, mj.mjtObj.mjOBJ_GEOM, f"{leg}_toe_sphere") for leg in a1.LEGS
        ]
        self._leg_of_geom = {g: i for i, g in enumerate(self.foot_geom_ids)}
        self._geom_is_foot = np.zeros(model.ngeom, dtype=bool)
        self._geom_is_foot[self.foot_geom_ids] = True
        self._elliptic = model.opt.cone == mj.mjtCone.mjCONE_ELLIPTIC
        self._contacts_cache: tuple[int, np.ndarray, list[int | None]] | None = None

    @property
    def robot_mass_kg(self) -> float:
        """Total mass of the robot (trunk subtree) in the compiled model."""
        self._require()
        return float(self.model.body_subtreemass[self.trunk_body_id])

    def _require(self) -> None:
        if self.model is None:
            raise RuntimeError("simulation not started: call reset() first")

    def build_ground(self) -> None:
        """Build the world (robot and terrain: MuJoCo compiles them together)."""
        self._build()

    def start_base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Trunk origin and quaternion (x, y, z, w) at reset: feet just touching the ground."""
        q = np.asarray(self.config.start_joint_angles_rad, float)
        lowest = min(leg_forward_kinematics(i, q[3 * i : 3 * i + 3])[2] for i in range(a1.N_LEGS))
        z = -lowest + a1.FOOT_RADIUS_M + self.ground_height_at(*self.config.start_xy_m) + 1e-3
        yaw = self.config.start_yaw_rad
        quat = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
        return np.array([*self.config.start_xy_m, z]), quat

    def ground_height_at(self, x_m: float, y_m: float) -> float:
        """Nominal height of the ground surface at (x, y)."""
        return self.terrain.nominal_height(x_m, y_m)

    def reset(self) -> RobotState:
        """(Re)build the world, place the A1 standing, return the first state."""
        self._build()
        pos, quat = self.start_base_pose()
        q0 = np.asarray(self.config.start_joint_angles_rad, float)
        self.set_configuration(pos, quat, q0)
        self._step = 0
        self._physics_step = 0
        self._last_tau = np.zeros(a1.N_JOINTS)
        self._last_cmd = JointCommand()
        self._active_cmd = JointCommand()
        self._incoming = []
        self._prev_vel_world = None
        self.time_s = 0.0
        imp = self.imperfections
        self._sensors = None if imp.is_ideal() else SensorModel(imp)
        self._tracker = _MuJoCoGroundTruthTracker(self.built_terrain)
        self._timing_rng = np.random.default_rng(imp.seed + 1)
        return self.read_state()

    def set_base_pose(self, position_world_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        """Place the trunk origin at ``position_world_m`` with orientation ``quat_xyzw``."""
        self._require()
        d, b = self.data, self._base_qpos
        x, y, z, w = (float(c) for c in quat_xyzw)
        d.qpos[b : b + 3] = position_world_m
        d.qpos[b + 3 : b + 7] = np.array([w, x, y, z]) / math.sqrt(x * x + y * y + z * z + w * w)
        d.qvel[self._base_dof : self._base_dof + 6] = 0.0
        self._forward()

    def set_configuration(
        self,
        position_world_m: np.ndarray,
        quat_xyzw: np.ndarray,
        q_rad: np.ndarray,
        dq_rad_s: np.ndarray | None = None,
    ) -> None:
        """Place the robot: trunk origin pose, joints in the code base's order (base at rest)."""
        self._require()
        self.data.qpos[self._qpos_adr] = q_rad
        self.data.qvel[self._dof_adr] = 0.0 if dq_rad_s is None else dq_rad_s
        self.set_base_pose(np.asarray(position_world_m, float), np.asarray(quat_xyzw, float))

    def _forward(self) -> None:
        self._mj.mj_forward(self.model, self.data)
        self._contacts_cache = None

    # -- stepping ------------------------------------------------------------------------
    def _joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos[self._qpos_adr], self.data.qvel[self._dof_adr]

    def step(self, command: JointCommand) -> RobotState:
        """Apply ``command`` for one control period (PD evaluated every physics step)."""
        self._require()
        mj, model, data = self._mj, self.model, self.data
        imp = self.imperfections
        self._last_cmd = command
        delay = imp.actuator_delay_physics_steps
        if (
            imp.late_command_probability
            and self._timing_rng.random() < imp.late_command_probability
        ):
            delay += 1
        self._incoming.append((self._physics_step + delay, command))
        dof = self._dof_adr
        for _ in range(self.config.substeps):
            while self._incoming and self._incoming[0][0] <= self._physics_step:
                self._active_cmd = self._incoming.pop(0)[1]
            q, dq = self._joint_states()
            tau = self._active_cmd.torque(q, dq, imp.torque_limit_nm)
            data.qfrc_applied[dof] = tau
            self.before_physics_step()
            mj.mj_step(model, data)
            self._physics_step += 1
            self._last_tau = tau
        # mj_step leaves positions, contacts and forces of the state *before* integration:
        # recompute them at the new state so that every reading below is consistent.
        self._forward()
        self._step += 1
        self.time_s = self._step / self.config.control_rate_hz
        return self.read_state()

    def before_physics_step(self) -> None:
        """Apply the soft tiles' spring-damper forces for the coming physics step."""
        if self.built_terrain is not None and self.built_terrain.tiles:
            self.built_terrain.apply_springs(self.data)

    # -- sensing -------------------------------------------------------------------------
    def _foot_contacts(self) -> tuple[np.ndarray, list[int | None]]:
        """(4,) summed normal force per foot and, per foot, the geom pushing hardest on it."""
        if self._contacts_cache is not None and self._contacts_cache[0] == self._physics_step:
            return self._contacts_cache[1], self._contacts_cache[2]
        d = self.data
        forces = np.zeros(a1.N_LEGS)
        best: list[int | None] = [None] * a1.N_LEGS
        best_force = np.full(a1.N_LEGS, -np.inf)
        n = d.ncon
        if n:
            contact = d.contact
            geoms = contact.geom[:n]
            adr = contact.efc_address[:n]
            if self._elliptic:
                # Elliptic cones: the first row of a contact is its normal force.
                normal = np.where(adr >= 0, d.efc_force[np.maximum(adr, 0)], 0.0)
            else:
                wrench = np.zeros(6)
                normal = np.zeros(n)
                for k in range(n):
                    if adr[k] >= 0:
                        self._mj.mj_contactForce(self.model, d, k, wrench)
                        normal[k] = wrench[0]
            for k in range(n):
                g1, g2 = int(geoms[k, 0]), int(geoms[k, 1])
                if self._geom_is_foot[g1]:
                    leg, other = self._leg_of_geom[g1], g2
                elif self._geom_is_foot[g2]:
                    leg, other = self._leg_of_geom[g2], g1
                else:
                    continue
                f = float(normal[k])
                forces[leg] += f
                if f > best_force[leg]:
                    best_force[leg], best[leg] = f, other
        self._contacts_cache = (self._physics_step, forces, best)
        return forces, best

    def true_base_state(self) -> TrueBaseState:
        """Ground-truth base pose and velocity (trunk origin, world frame)."""
        self._require()
        d, b, v = self.data, self._base_qpos, self._base_dof
        w, x, y, z = d.qpos[b + 3 : b + 7]
        quat = np.array([x, y, z, w])
        quat /= np.linalg.norm(quat)
        if quat[3] < 0:
            quat = -quat
        rot = quat_to_matrix(quat)
        # Free joint: linear velocity of the body origin in world axes, angular in body axes.
        return TrueBaseState(
            position_world_m=np.array(d.qpos[b : b + 3]),
            quat_xyzw=quat,
            lin_vel_world_m_s=np.array(d.qvel[v : v + 3]),
            ang_vel_world_rad_s=rot @ d.qvel[v + 3 : v + 6],
        )

    def foot_contact_forces(self) -> np.ndarray:
        """(4,) normal force on each foot, summed over its contact points, N."""
        self._require()
        return self._foot_contacts()[0].copy()

    def ground_truth(self) -> FootGroundTruth:
        """Per-foot ground truth now (see :mod:`ddouble.sim.ground_truth`)."""
        self._require()
        _, best = self._foot_contacts()
        return self._tracker.update_from_contacts(self.data, best, self.foot_positions_world())

    def foot_positions_world(self) -> np.ndarray:
        """(4, 3) true foot-centre positions."""
        self._require()
        return np.array(self.data.geom_xpos[self.foot_geom_ids])

    def read_state(self) -> RobotState:
        """Sensor readings: IMU, encoders, foot forces (with the imperfections' noise)."""
        true = self.true_base_state()
        q, dq = self._joint_states()
        state = measure_state(
            true_quat_xyzw=true.quat_xyzw,
            true_ang_vel_world_rad_s=true.ang_vel_world_rad_s,
            true_lin_vel_world_m_s=true.lin_vel_world_m_s,
            prev_lin_vel_world_m_s=self._prev_vel_world,
            dt_s=1.0 / self.config.control_rate_hz,
            q_rad=q,
            dq_rad_s=dq,
            foot_force_n=self.foot_contact_forces(),
            tau_applied_nm=self._last_tau,
            tau_commanded_nm=self._last_cmd.tau_ff_nm,
            time_s=self.time_s,
            step=self._step,
            contact_threshold_n=self.config.contact_threshold_n,
            sensors=self._sensors,
        )
        self._prev_vel_world = true.lin_vel_world_m_s
        return state

    def close(self) -> None:
        """Release the model and data."""
        self.model = None
        self.data = None
        self.built_terrain = None
