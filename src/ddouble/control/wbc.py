"""Whole-body control: one weighted QP over joint-space accelerations and contact forces.

Decision variables ``x = [v̇ (18), f_stance (3·n_c)]``.  Hard constraints: the floating-base
rows of the equations of motion ``M_b v̇ + h_b = J_c,bᵀ f``, the friction pyramid and
normal-force bounds, and the joint torque limits.  Weighted tasks: stance feet do not
accelerate, swing feet follow their trajectories, the base follows the acceleration implied
by the MPC's forces plus feedback, and the contact forces stay close to the MPC's.
Joint torques follow from the actuated rows: ``τ = M_j v̇ + h_j − J_c,jᵀ f``.
(In the spirit of legged_control's weighted WBC and Kim et al. 2019.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddouble.control.mpc import friction_pyramid_matrix
from ddouble.control.qp import solve_qp
from ddouble.robot.a1_constants import N_JOINTS, N_LEGS, TORQUE_LIMIT_NM
from ddouble.robot.model import KinematicsSnapshot


@dataclass
class WBCConfig:
    """Task weights and limits.

    Attributes:
        base_linear_weight: weight of the base linear-acceleration task.
        base_angular_weight: weight of the base angular-acceleration task.
        contact_weight: weight of zero stance-foot acceleration.
        swing_weight: weight of swing-foot acceleration tracking.
        force_weight: weight of tracking the MPC forces, 1/N².
        regularization: weight on joint accelerations.
        friction_coefficient: μ of the friction pyramid.
        force_max_n: maximum normal force per foot.
        torque_limit_nm: joint torque limit.
    """

    base_linear_weight: float = 10.0
    base_angular_weight: float = 10.0
    contact_weight: float = 1000.0
    swing_weight: float = 100.0
    force_weight: float = 0.05
    regularization: float = 1e-4
    friction_coefficient: float = 0.5
    force_max_n: float = 200.0
    torque_limit_nm: float = TORQUE_LIMIT_NM


@dataclass
class WBCTargets:
    """What the WBC is asked to do (world frame).

    Attributes:
        stance: (4,) feet in contact.
        forces_world_n: (4, 3) MPC ground-reaction forces.
        base_lin_acc_world_m_s2: (3,) desired base-origin acceleration.
        base_ang_acc_world_rad_s2: (3,) desired base angular acceleration.
        foot_acc_world_m_s2: (4, 3) desired swing-foot accelerations (stance rows ignored).
    """

    stance: np.ndarray
    forces_world_n: np.ndarray
    base_lin_acc_world_m_s2: np.ndarray
    base_ang_acc_world_rad_s2: np.ndarray
    foot_acc_world_m_s2: np.ndarray


@dataclass
class WBCResult:
    """WBC output.

    Attributes:
        tau_nm: (12,) joint torques.
        dv: (18,) generalized accelerations.
        forces_world_n: (4, 3) contact forces (zero for swing feet).
        ok: True if the QP with torque limits was solved.
    """

    tau_nm: np.ndarray
    dv: np.ndarray
    forces_world_n: np.ndarray
    ok: bool


class WholeBodyController:
    """Weighted-QP whole-body controller on pinocchio dynamics."""

    def __init__(self, config: WBCConfig | None = None) -> None:
        self.config = config or WBCConfig()

    def solve(self, snap: KinematicsSnapshot, targets: WBCTargets) -> WBCResult:
        """Joint torques realising the targets under the floating-base dynamics."""
        cfg = self.config
        nv = snap.mass_matrix.shape[0]
        legs = np.flatnonzero(targets.stance)
        nc = legs.size
        nx = nv + 3 * nc
        M, h, J = snap.mass_matrix, snap.nonlinear_effects, snap.foot_jacobian_world
        rot = snap.rotation_world_base
        v_lin, omega = snap.v[0:3], snap.v[3:6]

        H = np.zeros((nx, nx))
        g = np.zeros(nx)
        # Base tasks, in pinocchio's local free-flyer coordinates.
        b_lin = rot.T @ targets.base_lin_acc_world_m_s2 - np.cross(omega, v_lin)
        b_ang = rot.T @ targets.base_ang_acc_world_rad_s2
        H[0:3, 0:3] += cfg.base_linear_weight * np.eye(3)
        g[0:3] -= cfg.base_linear_weight * b_lin
        H[3:6, 3:6] += cfg.base_angular_weight * np.eye(3)
        g[3:6] -= cfg.base_angular_weight * b_ang
        # Foot tasks: stance feet still, swing feet on their trajectories.
        w_feet = np.where(targets.stance, cfg.contact_weight, cfg.swing_weight)
        b_feet = (
            np.where(targets.stance[:, None], 0.0, targets.foot_acc_world_m_s2)
            - snap.foot_drift_world_m_s2
        )
        Jw = (J * np.sqrt(w_feet)[:, None, None]).reshape(3 * N_LEGS, nv)
        H[:nv, :nv] += Jw.T @ Jw
        g[:nv] -= Jw.T @ (b_feet * np.sqrt(w_feet)[:, None]).reshape(-1)
        H[6:nv, 6:nv] += cfg.regularization * np.eye(nv - 6)
        H[0:6, 0:6] += cfg.regularization * np.eye(6)
        # Contact forces close to the MPC's.
        f_ref = targets.forces_world_n[legs].reshape(-1)
        H[nv:, nv:] += cfg.force_weight * np.eye(3 * nc)
        g[nv:] -= cfg.force_weight * f_ref

        Jc = J[legs].reshape(3 * nc, nv)
        A_eq = np.hstack([M[0:6], -Jc[:, 0:6].T])
        b_eq = -h[0:6]
        A_tau = np.hstack([M[6:], -Jc[:, 6:].T])
        lim = cfg.torque_limit_nm
        fric = friction_pyramid_matrix(nc, cfg.friction_coefficient)
        A_ineq = np.vstack([np.hstack([np.zeros((4 * nc, nv)), fric]), A_tau])
        lower = np.concatenate([np.full(4 * nc, -1e30), -lim - h[6:]])
        upper = np.concatenate([np.zeros(4 * nc), lim - h[6:]])
        lb = np.full(nx, -1e30)
        ub = np.full(nx, 1e30)
        lb[nv + 2 :: 3] = 0.0
        ub[nv + 2 :: 3] = cfg.force_max_n

        res = solve_qp(H, g, lb=lb, ub=ub, A_eq=A_eq, b_eq=b_eq, A=A_ineq, lower=lower, upper=upper)
        ok = res.ok
        if not ok:
            # Torque limits made the problem infeasible: drop them, clip afterwards.
            res = solve_qp(
                H,
                g,
                lb=lb,
                ub=ub,
                A_eq=A_eq,
                b_eq=b_eq,
                A=A_ineq[: 4 * nc],
                lower=lower[: 4 * nc],
                upper=upper[: 4 * nc],
            )
        if not res.ok:
            return WBCResult(np.zeros(N_JOINTS), np.zeros(nv), np.zeros((N_LEGS, 3)), False)
        x = res.x
        dv, f = x[:nv], x[nv:]
        tau = np.clip(A_tau @ x + h[6:], -lim, lim)
        forces = np.zeros((N_LEGS, 3))
        forces[legs] = f.reshape(nc, 3)
        return WBCResult(tau, dv, forces, ok)
