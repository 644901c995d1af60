"""The stiffness baseline k = F / Δx against a hand-built case."""

from __future__ import annotations

import numpy as np
import pytest

from ddouble.perception.stiffness import (
    StiffnessEstimator,
    leg_jacobian_base,
    stiffness_mae_percent,
)
from ddouble.robot import a1_constants as a1
from ddouble.robot.model import A1Model


def test_leg_jacobian_matches_pinocchio() -> None:
    model = A1Model()
    q = a1.STAND_JOINT_ANGLES_RAD + np.linspace(-0.1, 0.1, 12)
    snap = model.update(np.array([0, 0, 0, 1.0]), q, np.zeros(3), np.zeros(3), np.zeros(12))
    for leg in range(4):
        J = snap.foot_jacobian_world[leg][:, 6 + 3 * leg : 9 + 3 * leg]
        np.testing.assert_allclose(leg_jacobian_base(leg, q[3 * leg : 3 * leg + 3]), J, atol=1e-7)


def test_sinking_foot_under_a_known_load_gives_the_stiffness() -> None:
    """A standing robot (level, base at rest) whose FL foot sinks 1 cm under 50 N: k = 5000."""
    est = StiffnessEstimator()
    q = a1.STAND_JOINT_ANGLES_RAD.copy()
    stance = np.ones(4, dtype=bool)
    J = leg_jacobian_base(0, q[0:3])
    force_on_leg = np.array([0.0, 0.0, 50.0])  # the ground pushes the leg up with 50 N
    tau = np.zeros(12)
    tau[0:3] = -J.T @ force_on_leg  # statics: τ = −Jᵀ f_ground (legs massless)
    base = np.array([0.0, 0.0, 0.28])
    k0 = est.update(q, tau, np.zeros(3), base, stance)
    assert k0[0] == a1_rigid()  # no sinking yet
    k1 = est.update(q, tau, np.zeros(3), base - [0, 0, 0.01], stance)
    assert k1[0] == pytest.approx(5000.0, rel=1e-3)
    assert k1[1] == a1_rigid()  # unloaded feet stay rigid


def a1_rigid() -> float:
    from ddouble.sim.terrain import RIGID_STIFFNESS_N_M

    return RIGID_STIFFNESS_N_M


def test_mae_percent_is_the_papers_formula() -> None:
    assert stiffness_mae_percent([10000, 5000], [10000, 4000]) == pytest.approx(5.0)
    assert stiffness_mae_percent([10000], [50000]) == pytest.approx(0.0)  # capped at rigid
