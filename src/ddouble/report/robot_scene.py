"""The robot as a 3D scene for Foxglove: its URDF's links as primitives, its joints as frames.

:func:`robot_description` reads a robot's URDF once: every joint (parent and child link,
origin, axis) and every link's collision primitives (boxes, cylinders, spheres; meshes are
left out).  Per log row, :func:`joint_transforms` gives each joint's transform
parent → child at the row's joint angles; published on ``/tf`` under a side's prefix
(``real_FR_hip`` …, rooted at ``real_trunk``), they move the primitives, which are
published once as a ``SceneUpdate`` of frame-locked entities (:func:`scene_entities`).
Both robots appear: the real one in grey, the double in translucent orange.

Pure Python: the transforms are the URDF's own chain, no kinematics library.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from ddouble.robot.spec import RobotSpec

Quat = tuple[float, float, float, float]  # (x, y, z, w)
Vec = tuple[float, float, float]
#: RGBA of each side's primitives.
SIDE_COLORS = {"real": (0.55, 0.6, 0.68, 1.0), "double": (1.0, 0.6, 0.2, 0.45)}


@dataclass(frozen=True)
class UrdfJoint:
    """A URDF joint: ``kind`` (revolute, continuous, prismatic, fixed), links, origin, axis."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: Vec
    rpy: Vec
    axis: Vec


@dataclass(frozen=True)
class UrdfShape:
    """A link's collision primitive: ``kind`` (box, cylinder, sphere), its size (x, y, z
    extents, m) and its pose in the link frame."""

    link: str
    kind: str
    size: Vec
    xyz: Vec
    rpy: Vec


@dataclass(frozen=True)
class RobotDescription:
    """A robot's joints (in the URDF's order), primitives, and its root link."""

    root: str
    joints: tuple[UrdfJoint, ...]
    shapes: tuple[UrdfShape, ...]


def _triple(text: str | None, default: Vec = (0.0, 0.0, 0.0)) -> Vec:
    if not text:
        return default
    a, b, c = (float(v) for v in text.split())
    return (a, b, c)


def _origin(node: ET.Element | None) -> tuple[Vec, Vec]:
    o = None if node is None else node.find("origin")
    if o is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return _triple(o.get("xyz")), _triple(o.get("rpy"))


def read_urdf(path: str | Path) -> RobotDescription:
    """The joints and collision primitives of a URDF file."""
    root = ET.parse(path).getroot()
    joints = []
    for j in root.findall("joint"):
        xyz, rpy = _origin(j)
        axis = j.find("axis")
        joints.append(
            UrdfJoint(
                name=j.get("name", ""),
                kind=j.get("type", "fixed"),
                parent=j.find("parent").get("link"),
                child=j.find("child").get("link"),
                xyz=xyz,
                rpy=rpy,
                axis=_triple(None if axis is None else axis.get("xyz"), (1.0, 0.0, 0.0)),
            )
        )
    shapes = []
    for link in root.findall("link"):
        for col in link.findall("collision"):
            geom = col.find("geometry")
            if geom is None or len(geom) == 0:
                continue
            g = geom[0]
            xyz, rpy = _origin(col)
            if g.tag == "box":
                size = _triple(g.get("size"))
            elif g.tag == "cylinder":
                r, h = float(g.get("radius", 0)), float(g.get("length", 0))
                size = (2 * r, 2 * r, h)
            elif g.tag == "sphere":
                d = 2 * float(g.get("radius", 0))
                size = (d, d, d)
            else:
                continue  # meshes: not drawn
            if min(size) > 0.002:  # skip the 1 mm placeholders (IMU)
                shapes.append(UrdfShape(link.get("name", ""), g.tag, size, xyz, rpy))
    children = {j.child for j in joints}
    roots = [ln.get("name") for ln in root.findall("link") if ln.get("name") not in children]
    return RobotDescription(roots[0] if roots else "", tuple(joints), tuple(shapes))


@cache
def robot_description(robot: RobotSpec) -> RobotDescription:
    """The (cached) description of a robot spec's URDF."""
    return read_urdf(robot.urdf_path())


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> Quat:
    """(x, y, z, w) of fixed-axis roll, pitch, yaw (URDF's convention: R = Rz Ry Rx)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def quat_mul(a: Quat, b: Quat) -> Quat:
    """The product ``a ⊗ b`` (apply ``b``, then ``a``)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quat_axis_angle(axis: Vec, angle: float) -> Quat:
    n = math.sqrt(sum(v * v for v in axis)) or 1.0
    s = math.sin(angle / 2) / n
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2))


def joint_transforms(
    description: RobotDescription, q_by_joint: Mapping[str, float]
) -> list[tuple[UrdfJoint, Vec, Quat]]:
    """Each joint's transform parent → child, (joint, translation m, rotation), at the
    joint angles ``q_by_joint`` (rad; a joint not given is at 0; prismatic joints move
    along their axis)."""
    out = []
    for j in description.joints:
        q = float(q_by_joint.get(j.name, 0.0))
        rotation = quat_from_rpy(*j.rpy)
        translation = j.xyz
        if j.kind in ("revolute", "continuous"):
            rotation = quat_mul(rotation, quat_axis_angle(j.axis, q))
        elif j.kind == "prismatic":
            moved = _rotate(rotation, tuple(a * q for a in j.axis))
            translation = tuple(t + m for t, m in zip(j.xyz, moved, strict=True))
        out.append((j, translation, rotation))
    return out


def _rotate(q: Quat, v: Vec) -> Vec:
    x, y, z, _ = quat_mul(quat_mul(q, (v[0], v[1], v[2], 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def joint_angles_of_row(
    row: Mapping[str, Any], side: str, robot: RobotSpec
) -> dict[str, float] | None:
    """URDF joint name → angle (rad) of one side in a log row, or None when the row lacks
    them."""
    columns = robot.joint_columns(f"{side}_q_{{joint}}_rad")
    try:
        return {name: float(row[col]) for name, col in zip(robot.joint_names, columns, strict=True)}
    except KeyError:
        return None


def scene_entities(fg_messages: Any, robot: RobotSpec, side: str, stamp: Any) -> list[Any]:
    """The frame-locked ``SceneEntity`` of every link of one side (Foxglove messages)."""
    m = fg_messages
    r, g, b, a = SIDE_COLORS[side]
    color = m.Color(r=r, g=g, b=b, a=a)
    entities = []
    by_link: dict[str, list[UrdfShape]] = {}
    for shape in robot_description(robot).shapes:
        by_link.setdefault(shape.link, []).append(shape)
    for link, shapes in by_link.items():
        cubes, cylinders, spheres = [], [], []
        for s in shapes:
            qx, qy, qz, qw = quat_from_rpy(*s.rpy)
            pose = m.Pose(
                position=m.Vector3(x=s.xyz[0], y=s.xyz[1], z=s.xyz[2]),
                orientation=m.Quaternion(x=qx, y=qy, z=qz, w=qw),
            )
            size = m.Vector3(x=s.size[0], y=s.size[1], z=s.size[2])
            if s.kind == "box":
                cubes.append(m.CubePrimitive(pose=pose, size=size, color=color))
            elif s.kind == "cylinder":
                cylinders.append(
                    m.CylinderPrimitive(
                        pose=pose, size=size, bottom_scale=1.0, top_scale=1.0, color=color
                    )
                )
            else:
                spheres.append(m.SpherePrimitive(pose=pose, size=size, color=color))
        entities.append(
            m.SceneEntity(
                timestamp=stamp,
                frame_id=f"{side}_{link}",
                id=f"{side}/{link}",
                frame_locked=True,
                cubes=cubes,
                cylinders=cylinders,
                spheres=spheres,
            )
        )
    return entities
