"""The terrain as a 3D scene for Foxglove (``/terrain``): what the real robot walks on.

Built from the terrain's engine-free primitives (:meth:`ddouble.sim.terrain.Terrain.ground`
and each element's ``primitives()``), the same ones PyBullet and MuJoCo are built from:
rigid boxes (steps, ramps, the slabs around a pit) in their own colours, soft tiles
coloured by stiffness (red: collapsible, ~150 N/m; yellow: semi-collapsible, ~10⁴ N/m;
log scale), grass over a pit translucent green, the ground plane grey.
"""

from __future__ import annotations

import math
from typing import Any

from ddouble.report.robot_scene import quat_from_rpy
from ddouble.sim.terrain import Terrain
from ddouble.sim.terrain.base import GroundPlane, SlideTile, SolidBox, VisualBox

#: The stiffness range of the tile colours, N/m (log scale from red to yellow).
STIFFNESS_COLOR_RANGE_N_M = (150.0, 10000.0)
GROUND_SIZE_M = 20.0


def stiffness_rgba(k_n_m: float) -> tuple[float, float, float, float]:
    """Red (soft) to yellow (firm) on a log scale of the tile's stiffness."""
    lo, hi = STIFFNESS_COLOR_RANGE_N_M
    f = (math.log(max(k_n_m, lo)) - math.log(lo)) / (math.log(hi) - math.log(lo))
    f = min(max(f, 0.0), 1.0)
    return (0.9, 0.15 + 0.75 * f, 0.1, 1.0)


def _cube(m, center, half, rpy, rgba):
    qx, qy, qz, qw = quat_from_rpy(*rpy)
    r, g, b, a = rgba
    return m.CubePrimitive(
        pose=m.Pose(
            position=m.Vector3(x=center[0], y=center[1], z=center[2]),
            orientation=m.Quaternion(x=qx, y=qy, z=qz, w=qw),
        ),
        size=m.Vector3(x=2 * half[0], y=2 * half[1], z=2 * half[2]),
        color=m.Color(r=r, g=g, b=b, a=a),
    )


def terrain_cubes(m: Any, terrain: Terrain) -> list[Any]:
    """Every primitive of ``terrain`` as a ``CubePrimitive`` (Foxglove messages ``m``)."""
    cubes = []
    primitives = [*terrain.ground(), *(p for _, p in terrain.element_primitives())]
    for p in primitives:
        if isinstance(p, GroundPlane):
            half = (GROUND_SIZE_M / 2, GROUND_SIZE_M / 2, 0.005)
            cubes.append(_cube(m, (0.0, 0.0, -0.005), half, (0, 0, 0), (0.75, 0.75, 0.72, 1)))
        elif isinstance(p, SolidBox):
            rpy = (0.0, p.pitch_rad, p.yaw_rad)
            cubes.append(_cube(m, p.center_m, p.half_extents_m, rpy, p.rgba))
        elif isinstance(p, SlideTile):
            rgba = stiffness_rgba(p.tile.stiffness_n_m)
            cubes.append(_cube(m, p.anchor_m, p.half_extents_m, (0.0, p.pitch_rad, 0.0), rgba))
        elif isinstance(p, VisualBox):
            cubes.append(_cube(m, p.center_m, p.half_extents_m, (0, 0, 0), (0.3, 0.7, 0.3, 0.35)))
    return cubes


def terrain_entity(m: Any, terrain: Terrain, stamp: Any, frame_id: str = "world") -> Any:
    """The terrain as one ``SceneEntity`` in ``frame_id``."""
    return m.SceneEntity(
        timestamp=stamp, frame_id=frame_id, id="terrain", cubes=terrain_cubes(m, terrain)
    )
