"""The robot's 3D scene for Foxglove: its URDF chain agrees with the controller's kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from ddouble.report.robot_scene import (
    _rotate,
    joint_transforms,
    quat_mul,
    robot_description,
)
from ddouble.robot.model import RobotModel
from ddouble.robot.robots.a1 import A1


def _world_frames(q_rad: np.ndarray) -> dict[str, np.ndarray]:
    """Every link's origin in the base frame, chained from the published joint frames."""
    desc = robot_description(A1)
    pose = {desc.root: (np.zeros(3), (0.0, 0.0, 0.0, 1.0))}
    angles = dict(zip(A1.joint_names, q_rad.tolist(), strict=True))
    for joint, t, r in joint_transforms(desc, angles):  # URDF order: parents first
        p, q = pose[joint.parent]
        pose[joint.child] = (p + np.array(_rotate(q, t)), quat_mul(q, r))
    return {link: p for link, (p, _) in pose.items()}


@pytest.mark.parametrize("seed", [0, 1])
def test_the_published_frames_put_the_feet_where_the_controllers_model_does(seed) -> None:
    rng = np.random.default_rng(seed)
    q = np.asarray(A1.stand_joint_angles_rad) + rng.uniform(-0.3, 0.3, 12)
    frames = _world_frames(q)
    model = RobotModel(robot=A1)
    feet = model.foot_positions_world(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), q)
    mine = np.array([frames[f] for f in A1.foot_frames])
    assert np.abs(mine - feet).max() < 1e-6


def test_every_link_the_robot_moves_has_a_primitive() -> None:
    desc = robot_description(A1)
    drawn = {s.link for s in desc.shapes}
    moved = {j.child for j in desc.joints if j.kind == "revolute"}
    assert moved <= drawn and desc.root in drawn
    assert {s.kind for s in desc.shapes} >= {"box", "cylinder", "sphere"}
