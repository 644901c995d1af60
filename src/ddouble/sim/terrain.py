"""Terrain elements composable into a world: rigid ground, steps, inclines, soft tiles, pits.

A *soft tile* is a rigid tile on a vertical prismatic joint whose spring-damper force
``F_up = preload + k·x + c·ẋ`` (x the sinking, positive down) is applied explicitly to the
tile every physics step; stiff end stops hold it between its rest surface and
``travel_limit_m``.  This models
soft ground faithfully, where PyBullet's soft contacts do not (DESIGN: contact stiffness
scales with the number of contact points).  A tile is *flush* (its rest surface at ground
level, sinking into a recess cut in the ground) or *raised* (a soft step or a mat on a
slope, sinking towards the surface below it).

A *pit* is a hole cut in the ground with a rigid floor, optionally covered by a tile and/or
"grass": a visual-only patch (no collision) that makes the hole look like solid ground.

Every element knows its *nominal* surface (what vision would report) and its *ideal* rigid
replacement, from which the digital double's world is derived (:func:`ideal_terrain`).
Heights are of the surface the feet touch, metres, world frame; sizes are full extents.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pybullet as pb

#: The sinking depth at which ground counts as collapsed (C = 1), m.
X_MAX_M = 0.10
#: Stiffness reported for rigid ground (the paper's rigidity threshold), N/m.
RIGID_STIFFNESS_N_M = 10_000.0

_GROUND_EXTENT_M = 60.0
_SLAB_THICKNESS_M = 0.5
_STOP_STIFFNESS_N_M = 2.0e5
# Explicit stop forces on a 0.5 kg tile at 1 kHz stay stable while k·dt²/m and c·dt/m are
# well below 1 (here 0.4 and 0.4).
_STOP_DAMPING_N_S_M = 2.0e2


@dataclass(frozen=True)
class Box:
    """Rigid box: an elevated step (the paper's 30 × 30 × 6 cm) or any block.

    Attributes:
        center_xy_m: centre of the footprint.
        size_m: (length x, width y, height z).
        base_height_m: height of its bottom face.
        yaw_rad: rotation about z.
        friction: lateral friction coefficient.
    """

    center_xy_m: tuple[float, float] = (1.0, 0.0)
    size_m: tuple[float, float, float] = (0.3, 0.3, 0.06)
    base_height_m: float = 0.0
    yaw_rad: float = 0.0
    friction: float = 1.0
    kind: str = field(default="box", init=False)

    @property
    def top_m(self) -> float:
        return self.base_height_m + self.size_m[2]

    def contains_xy(self, x: float, y: float) -> bool:
        return _in_rect(x, y, self.center_xy_m, self.size_m[:2], self.yaw_rad)

    def surface_height(self, x: float, y: float) -> float | None:
        return self.top_m if self.contains_xy(x, y) else None


@dataclass(frozen=True)
class Incline:
    """Rigid ramp rising along +x (rotated by ``yaw_rad``) followed by a plateau.

    Attributes:
        start_xy_m: where the ramp leaves the ground (centre of its lower edge).
        angle_deg: slope.
        length_m: horizontal length of the ramp.
        width_m: extent across the ramp.
        plateau_m: length of the flat top after the ramp.
        yaw_rad: heading of the uphill direction.
        friction: lateral friction coefficient.
    """

    start_xy_m: tuple[float, float] = (0.8, 0.0)
    angle_deg: float = 7.0
    length_m: float = 2.0
    width_m: float = 3.0
    plateau_m: float = 2.0
    yaw_rad: float = 0.0
    friction: float = 1.0
    kind: str = field(default="incline", init=False)

    @property
    def rise_m(self) -> float:
        return self.length_m * math.tan(math.radians(self.angle_deg))

    def _local(self, x: float, y: float) -> tuple[float, float]:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dx, dy = x - self.start_xy_m[0], y - self.start_xy_m[1]
        return c * dx + s * dy, -s * dx + c * dy

    def surface_height(self, x: float, y: float) -> float | None:
        u, v = self._local(x, y)
        if abs(v) > self.width_m / 2 or u < 0 or u > self.length_m + self.plateau_m:
            return None
        return min(u, self.length_m) * math.tan(math.radians(self.angle_deg))


@dataclass(frozen=True)
class SoftTile:
    """A tile on a vertical spring-damper (see the module docstring).

    Attributes:
        center_xy_m: centre of the tile.
        size_xy_m: footprint.
        surface_height_m: height of the tile's top at rest (its nominal surface).
        stiffness_n_m: spring stiffness k.
        damping_n_s_m: damping c.
        preload_n: spring force at rest beyond carrying the tile's own weight.
        travel_limit_m: maximum sinking (end stop).
        thickness_m: tile thickness.
        mass_kg: tile mass.
        flush: True to sink into a recess cut in the ground (``surface_height_m`` must then
            be the ground height, 0); False for a raised tile (soft step, mat).
        tilt_deg: pitch of the tile surface about the y axis (a mat on an incline).
        friction: lateral friction coefficient.
    """

    center_xy_m: tuple[float, float] = (1.5, -0.13)
    size_xy_m: tuple[float, float] = (0.4, 0.4)
    surface_height_m: float = 0.0
    stiffness_n_m: float = 4905.0
    damping_n_s_m: float = 50.0
    preload_n: float = 0.0
    travel_limit_m: float = 0.25
    thickness_m: float = 0.04
    mass_kg: float = 0.5
    flush: bool = True
    tilt_deg: float = 0.0
    friction: float = 1.0
    kind: str = field(default="soft_tile", init=False)

    def contains_xy(self, x: float, y: float) -> bool:
        return _in_rect(x, y, self.center_xy_m, self.size_xy_m, 0.0)

    def surface_height(self, x: float, y: float) -> float | None:
        if not self.contains_xy(x, y):
            return None
        dx = x - self.center_xy_m[0]
        return self.surface_height_m - dx * math.tan(math.radians(self.tilt_deg))

    def is_collapsible(self, load_n: float) -> bool:
        """True if a static load ``load_n`` pushes the tile past x_max."""
        return (load_n - self.preload_n) / self.stiffness_n_m >= X_MAX_M


@dataclass(frozen=True)
class Pit:
    """A hole in the ground with a rigid floor, optionally covered and hidden by grass.

    Attributes:
        center_xy_m: centre of the hole.
        size_xy_m: footprint.
        depth_m: depth of the floor below the ground surface.
        grass: True to draw visual-only grass over the hole (it looks like solid ground).
        grass_height_m: height of the grass blades above the ground.
        cover: an optional flush tile laid over the hole (e.g. collapsible boards).
    """

    center_xy_m: tuple[float, float] = (1.5, 0.0)
    size_xy_m: tuple[float, float] = (0.6, 1.2)
    depth_m: float = 0.25
    grass: bool = True
    grass_height_m: float = 0.12
    cover: SoftTile | None = None
    kind: str = field(default="pit", init=False)

    def contains_xy(self, x: float, y: float) -> bool:
        return _in_rect(x, y, self.center_xy_m, self.size_xy_m, 0.0)

    def surface_height(self, x: float, y: float) -> float | None:
        return 0.0 if self.contains_xy(x, y) else None


Element = Box | Incline | SoftTile | Pit


@dataclass(frozen=True)
class Terrain:
    """A world's ground: a rigid ground plane at height 0 plus elements.

    Attributes:
        elements: the elements, in any order.
        ground_friction: lateral friction of the ground plane.
    """

    elements: tuple[Element, ...] = ()
    ground_friction: float = 1.0

    def nominal_height(self, x: float, y: float) -> float:
        """Nominal surface height at (x, y): what the ground looks like, m."""
        heights = [h for e in self.elements if (h := e.surface_height(x, y)) is not None]
        return max(heights) if heights else 0.0

    def soft_elements(self) -> list[SoftTile | Pit]:
        return [e for e in self.elements if isinstance(e, SoftTile | Pit)]


def ideal_terrain(terrain: Terrain) -> Terrain:
    """The double's world: every soft or collapsing element replaced by rigid ground at its
    nominal surface height (a covered or grass-hidden pit becomes flat ground)."""
    ideal: list[Element] = []
    for e in terrain.elements:
        if isinstance(e, Pit):
            continue  # the uncut ground plane is already there
        if isinstance(e, SoftTile):
            if e.flush and e.tilt_deg == 0.0:
                continue
            if e.tilt_deg != 0.0:
                # A mat on a slope: its rest surface as a thin rigid slab.
                ideal.append(
                    _TiltedSlab(
                        e.center_xy_m,
                        e.size_xy_m,
                        e.surface_height_m,
                        e.tilt_deg,
                        e.thickness_m,
                        e.friction,
                    )
                )
                continue
            ideal.append(
                Box(
                    center_xy_m=e.center_xy_m,
                    size_m=(e.size_xy_m[0], e.size_xy_m[1], e.surface_height_m),
                    base_height_m=0.0,
                    friction=e.friction,
                )
            )
            continue
        ideal.append(e)
    return replace(terrain, elements=tuple(ideal))


@dataclass(frozen=True)
class _TiltedSlab:
    """Rigid thin slab (the ideal replacement of a mat on a slope)."""

    center_xy_m: tuple[float, float]
    size_xy_m: tuple[float, float]
    surface_height_m: float
    tilt_deg: float
    thickness_m: float
    friction: float = 1.0
    kind: str = field(default="tilted_slab", init=False)

    def surface_height(self, x: float, y: float) -> float | None:
        if not _in_rect(x, y, self.center_xy_m, self.size_xy_m, 0.0):
            return None
        return self.surface_height_m - (x - self.center_xy_m[0]) * math.tan(
            math.radians(self.tilt_deg)
        )


def _in_rect(x, y, center, size, yaw) -> bool:
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = x - center[0], y - center[1]
    u, v = c * dx + s * dy, -s * dx + c * dy
    return abs(u) <= size[0] / 2 and abs(v) <= size[1] / 2


# -- building in PyBullet -----------------------------------------------------------------
@dataclass
class TileBody:
    """A soft tile built in a PyBullet world and the forces it needs each physics step."""

    spec: SoftTile
    body_id: int

    def sinking(self, client: int) -> tuple[float, float]:
        """(sinking depth m, sinking speed m/s) of the tile (positive downwards)."""
        pos, vel = pb.getJointState(self.body_id, 0, physicsClientId=client)[:2]
        return -pos, -vel

    def apply_spring(self, client: int) -> float:
        """Apply the spring-damper (and end-stop) force for this physics step; return it (N).

        ``F_up = preload + k x + c ẋ`` with x the sinking; the unloaded spring is at the
        tile's rest surface, so the tile's own weight sinks it by ``m_tile g / k`` (the
        reference model: a load m sinks the tile by ``(m + m_tile) g / k``).  Stiff stops
        keep it between its rest surface and ``travel_limit_m``.
        """
        s = self.spec
        x, xd = self.sinking(client)
        force = s.preload_n + s.stiffness_n_m * x + s.damping_n_s_m * xd
        if x > s.travel_limit_m:
            force += _STOP_STIFFNESS_N_M * (x - s.travel_limit_m) + _STOP_DAMPING_N_S_M * xd
        elif x < 0.0:
            force += _STOP_STIFFNESS_N_M * x + _STOP_DAMPING_N_S_M * xd
        pb.setJointMotorControl2(
            self.body_id, 0, pb.TORQUE_CONTROL, force=force, physicsClientId=client
        )
        return force


@dataclass
class BuiltTerrain:
    """Body ids of a terrain built in a PyBullet client.

    Attributes:
        terrain: what was built.
        element_of_body: maps a PyBullet body id to the index of its element in
            ``terrain.elements`` (−1 for the ground plane and slabs).
        tiles: the soft tiles, whose springs must be applied every physics step.
        grass_ids: visual-only bodies.
    """

    terrain: Terrain
    element_of_body: dict[int, int]
    tiles: dict[int, TileBody]
    grass_ids: list[int]

    def apply_springs(self, client: int) -> None:
        for tile in self.tiles.values():
            tile.apply_spring(client)


def build_terrain(terrain: Terrain, client: int) -> BuiltTerrain:
    """Create the terrain's bodies in a PyBullet client."""
    element_of_body: dict[int, int] = {}
    tiles: dict[int, TileBody] = {}
    grass: list[int] = []
    holes = []
    for e in terrain.elements:
        if isinstance(e, Pit):
            holes.append((e.center_xy_m, e.size_xy_m))
        elif isinstance(e, SoftTile) and e.flush:
            holes.append((e.center_xy_m, e.size_xy_m))
    for body in _ground(holes, terrain.ground_friction, client):
        element_of_body[body] = -1
    for idx, e in enumerate(terrain.elements):
        if isinstance(e, Box):
            bid = _box(
                e.center_xy_m,
                e.size_m,
                e.base_height_m + e.size_m[2] / 2,
                e.yaw_rad,
                e.friction,
                client,
                rgba=(0.55, 0.45, 0.35, 1),
            )
            element_of_body[bid] = idx
        elif isinstance(e, Incline):
            for bid in _incline(e, client):
                element_of_body[bid] = idx
        elif isinstance(e, _TiltedSlab):
            bid = _tilted_slab(e, client)
            element_of_body[bid] = idx
        elif isinstance(e, SoftTile):
            tb = _soft_tile(e, client)
            tiles[tb.body_id] = tb
            element_of_body[tb.body_id] = idx
            if e.flush:
                depth = e.travel_limit_m + e.thickness_m + 0.05
                fid = _box(
                    e.center_xy_m,
                    (*e.size_xy_m, 0.1),
                    -depth - 0.05,
                    0.0,
                    1.0,
                    client,
                    rgba=(0.3, 0.3, 0.3, 1),
                )
                element_of_body[fid] = idx
        elif isinstance(e, Pit):
            fid = _box(
                e.center_xy_m,
                (*e.size_xy_m, 0.1),
                -e.depth_m - 0.05,
                0.0,
                1.0,
                client,
                rgba=(0.35, 0.28, 0.2, 1),
            )
            element_of_body[fid] = idx
            if e.cover is not None:
                cover = replace(
                    e.cover,
                    center_xy_m=e.center_xy_m,
                    size_xy_m=e.size_xy_m,
                    surface_height_m=0.0,
                    flush=True,
                    travel_limit_m=e.depth_m - e.cover.thickness_m,
                )
                tb = _soft_tile(cover, client)
                tiles[tb.body_id] = tb
                element_of_body[tb.body_id] = idx
            if e.grass:
                grass.append(_grass(e, client))
    return BuiltTerrain(terrain, element_of_body, tiles, grass)


def _ground(holes, friction: float, client: int) -> list[int]:
    """The ground plane, or slabs around the holes when there are any (top at z = 0)."""
    if not holes:
        shape = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client)
        bid = pb.createMultiBody(0, shape, physicsClientId=client)
        pb.changeDynamics(bid, -1, lateralFriction=friction, physicsClientId=client)
        return [bid]
    half = _GROUND_EXTENT_M / 2
    xs = sorted(
        {-half, half, *(c[0] - s[0] / 2 for c, s in holes), *(c[0] + s[0] / 2 for c, s in holes)}
    )
    ys = sorted(
        {-half, half, *(c[1] - s[1] / 2 for c, s in holes), *(c[1] + s[1] / 2 for c, s in holes)}
    )
    ids = []
    for i in range(len(xs) - 1):
        # Merge consecutive solid cells of this column into one slab.
        j = 0
        while j < len(ys) - 1:
            cx = 0.5 * (xs[i] + xs[i + 1])
            if _inside_any(cx, 0.5 * (ys[j] + ys[j + 1]), holes):
                j += 1
                continue
            k = j
            while k + 1 < len(ys) - 1 and not _inside_any(cx, 0.5 * (ys[k + 1] + ys[k + 2]), holes):
                k += 1
            size = (xs[i + 1] - xs[i], ys[k + 1] - ys[j], _SLAB_THICKNESS_M)
            center = (cx, 0.5 * (ys[j] + ys[k + 1]))
            ids.append(
                _box(
                    center,
                    size,
                    -_SLAB_THICKNESS_M / 2,
                    0.0,
                    friction,
                    client,
                    rgba=(0.62, 0.62, 0.6, 1),
                )
            )
            j = k + 1
    return ids


def _inside_any(x: float, y: float, holes) -> bool:
    return any(_in_rect(x, y, c, s, 0.0) for c, s in holes)


def _box(center_xy, size, z_center, yaw, friction, client, rgba=(0.6, 0.6, 0.6, 1)) -> int:
    half = [size[0] / 2, size[1] / 2, size[2] / 2]
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client
    )
    quat = pb.getQuaternionFromEuler([0, 0, yaw])
    bid = pb.createMultiBody(
        0, col, vis, [center_xy[0], center_xy[1], z_center], quat, physicsClientId=client
    )
    pb.changeDynamics(bid, -1, lateralFriction=friction, physicsClientId=client)
    return bid


def _incline(e: Incline, client: int) -> list[int]:
    """A ramp (a rotated thin box whose top face is the slope) and a plateau box."""
    a = math.radians(e.angle_deg)
    thick = 0.2
    slope_len = e.length_m / math.cos(a)
    c, s = math.cos(e.yaw_rad), math.sin(e.yaw_rad)
    # Centre of the ramp's top face, then move down along its normal by half the thickness.
    u_mid, z_mid = e.length_m / 2, e.rise_m / 2
    normal = (-math.sin(a), math.cos(a))  # in the (u, z) plane
    u_c, z_c = u_mid - normal[0] * thick / 2, z_mid - normal[1] * thick / 2
    cx, cy = e.start_xy_m[0] + c * u_c, e.start_xy_m[1] + s * u_c
    half = [slope_len / 2, e.width_m / 2, thick / 2]
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=half, rgbaColor=(0.5, 0.55, 0.5, 1), physicsClientId=client
    )
    quat = pb.getQuaternionFromEuler([0, -a, e.yaw_rad])
    ramp = pb.createMultiBody(0, col, vis, [cx, cy, z_c], quat, physicsClientId=client)
    pb.changeDynamics(ramp, -1, lateralFriction=e.friction, physicsClientId=client)
    ids = [ramp]
    if e.plateau_m > 0:
        u_p = e.length_m + e.plateau_m / 2
        ids.append(
            _box(
                (e.start_xy_m[0] + c * u_p, e.start_xy_m[1] + s * u_p),
                (e.plateau_m, e.width_m, e.rise_m),
                e.rise_m / 2,
                e.yaw_rad,
                e.friction,
                client,
                rgba=(0.5, 0.55, 0.5, 1),
            )
        )
    return ids


def _tilted_slab(e: _TiltedSlab, client: int) -> int:
    a = math.radians(e.tilt_deg)
    half = [e.size_xy_m[0] / 2 / math.cos(a), e.size_xy_m[1] / 2, e.thickness_m / 2]
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=half, rgbaColor=(0.55, 0.5, 0.4, 1), physicsClientId=client
    )
    z = e.surface_height_m - e.thickness_m / 2 / math.cos(a)
    bid = pb.createMultiBody(
        0,
        col,
        vis,
        [e.center_xy_m[0], e.center_xy_m[1], z],
        pb.getQuaternionFromEuler([0, a, 0]),
        physicsClientId=client,
    )
    pb.changeDynamics(bid, -1, lateralFriction=e.friction, physicsClientId=client)
    return bid


def _soft_tile(e: SoftTile, client: int) -> TileBody:
    """A static anchor with the tile as a child link on a vertical prismatic joint."""
    a = math.radians(e.tilt_deg)
    half = [e.size_xy_m[0] / 2 / max(math.cos(a), 1e-6), e.size_xy_m[1] / 2, e.thickness_m / 2]
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=half, rgbaColor=(0.45, 0.6, 0.3, 1), physicsClientId=client
    )
    # The top face's centre at the rest surface (a tilted tile is thicker vertically).
    anchor = [
        e.center_xy_m[0],
        e.center_xy_m[1],
        e.surface_height_m - e.thickness_m / 2 / max(math.cos(a), 1e-6),
    ]
    bid = pb.createMultiBody(
        baseMass=0,
        baseCollisionShapeIndex=-1,
        baseVisualShapeIndex=-1,
        basePosition=anchor,
        linkMasses=[e.mass_kg],
        linkCollisionShapeIndices=[col],
        linkVisualShapeIndices=[vis],
        linkPositions=[[0, 0, 0]],
        linkOrientations=[pb.getQuaternionFromEuler([0, a, 0])],
        linkInertialFramePositions=[[0, 0, 0]],
        linkInertialFrameOrientations=[[0, 0, 0, 1]],
        linkParentIndices=[0],
        linkJointTypes=[pb.JOINT_PRISMATIC],
        linkJointAxis=[[0, 0, 1]],
        physicsClientId=client,
    )
    pb.setJointMotorControl2(bid, 0, pb.VELOCITY_CONTROL, force=0, physicsClientId=client)
    pb.changeDynamics(
        bid,
        0,
        lateralFriction=e.friction,
        linearDamping=0,
        angularDamping=0,
        physicsClientId=client,
    )
    return TileBody(e, bid)


def _grass(e: Pit, client: int) -> int:
    """Visual-only green patch over a pit (no collision shape)."""
    half = [e.size_xy_m[0] / 2 + 0.05, e.size_xy_m[1] / 2 + 0.05, e.grass_height_m / 2]
    vis = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=half, rgbaColor=(0.25, 0.6, 0.2, 0.95), physicsClientId=client
    )
    return pb.createMultiBody(
        0, -1, vis, [e.center_xy_m[0], e.center_xy_m[1], half[2]], physicsClientId=client
    )


def static_sinking(tile: SoftTile, load_kg: float) -> float:
    """Expected static sinking (m) of ``tile`` under a load: ((m + m_tile) g − preload) / k,
    limited by its travel."""
    x = ((load_kg + tile.mass_kg) * 9.81 - tile.preload_n) / tile.stiffness_n_m
    return float(np.clip(x, 0.0, tile.travel_limit_m))
