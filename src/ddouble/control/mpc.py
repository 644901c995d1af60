"""Convex centroidal MPC (Di Carlo et al. 2018), condensed to ground-reaction forces.

State ``x = [Θ (roll, pitch, yaw), p_com, ω_world, v_com, −g]`` (13,), input the four
feet's ground-reaction forces in the world frame (12,).  Linearised about the reference
yaw; the discretisation ``I + A dt + A² dt²/2`` is exact because ``A³ = 0`` and ``A²B = 0``.
Force variables of feet the contact schedule puts in swing are removed before solving.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ddouble.control.qp import INF, solve_dense
from ddouble.io.config import (
    check,
    freeze_tuple,
    non_negative,
    non_negative_seq,
    positive,
    positive_int,
)
from ddouble.robot.a1_constants import GRAVITY_M_S2, N_LEGS
from ddouble.robot.fastmath import add_to_diagonal


@dataclass(frozen=True, kw_only=True)
class MPCConfig:
    """MPC settings.

    Attributes:
        horizon: number of prediction steps.
        dt_s: prediction step.
        weights: (12,) state weights (rpy, p, ω, v).
        force_weight: α, weight on the squared forces, 1/N².
        friction_coefficient: μ of the friction pyramid.
        force_min_n: minimum normal force of a stance foot.
        force_max_n: maximum normal force of a stance foot.
    """

    horizon: int = 10
    dt_s: float = 0.03
    weights: tuple[float, ...] = (2.0, 2.0, 10.0, 2.0, 2.0, 50.0, 0.1, 0.1, 0.3, 0.5, 0.5, 0.2)
    force_weight: float = 2e-5
    friction_coefficient: float = 0.5
    force_min_n: float = 1.0
    force_max_n: float = 160.0

    def __post_init__(self) -> None:
        freeze_tuple(self, "weights")
        positive_int(self, "horizon")
        positive(self, "dt_s")
        non_negative_seq(self, "weights", 12)
        non_negative(self, "force_weight")
        positive(self, "friction_coefficient")
        non_negative(self, "force_min_n")
        positive(self, "force_max_n")
        ok = self.force_min_n <= self.force_max_n
        check(ok, self, "force_min_n", f"≤ force_max_n ({self.force_max_n})", self.force_min_n)


@dataclass
class MPCProblem:
    """Inputs of one MPC solve.

    Attributes:
        x0: (13,) current state.
        x_ref: (horizon, 13) reference states at steps 1..horizon.
        foot_offsets_world_m: (horizon, 4, 3) foot positions minus the CoM, per step.
        contact: (horizon, 4) stance flags per step.
        mass_kg: total mass.
        inertia_base: (3, 3) rotational inertia about the CoM in the base frame.
    """

    x0: np.ndarray
    x_ref: np.ndarray
    foot_offsets_world_m: np.ndarray
    contact: np.ndarray
    mass_kg: float
    inertia_base: np.ndarray


@dataclass
class MPCSolution:
    """Result of one MPC solve.

    Attributes:
        forces_world_n: (horizon, 4, 3) planned ground-reaction forces (zero in swing).
        ok: True when the QP was solved.
        predicted_states: (horizon, 13) predicted trajectory ((0, 13) when the QP failed),
            a property computed on first access from the terms :meth:`MPC.solve` keeps (a
            controller that applies only the first forces never pays for it); pickling
            computes it first and drops the terms.
    """

    forces_world_n: np.ndarray
    ok: bool
    _predicted: np.ndarray | None = field(default=None, repr=False, compare=False)
    #: (Aqp (n·13, 13), x0 (13,), Bqp (n·13, n_cols), u (n_cols,)) of the prediction.
    _prediction_terms: tuple[np.ndarray, ...] | None = field(
        default=None, repr=False, compare=False
    )

    @property
    def predicted_states(self) -> np.ndarray:
        """(horizon, 13) predicted trajectory, ``Aqp x0 + Bqp u`` ((0, 13) when unsolved)."""
        if self._predicted is None:
            if self._prediction_terms is None:
                self._predicted = np.zeros((0, 13))
            else:
                aqp, x0, bqp, u = self._prediction_terms
                self._predicted = (aqp @ x0 + bqp @ u).reshape(-1, 13)
                self._prediction_terms = None
        return self._predicted

    def __getstate__(self) -> dict:
        self.predicted_states  # noqa: B018 (computed, so that the big terms are not pickled)
        return self.__dict__.copy()


_EYE13 = np.eye(13)
#: The continuous-time state matrix without its yaw-dependent block (rows 0:3, cols 6:9).
_A_CONST = np.zeros((13, 13))
_A_CONST[3:6, 9:12] = np.eye(3)
_A_CONST[11, 12] = 1.0
_EYE13.flags.writeable = False
_A_CONST.flags.writeable = False


class ConvexMPC:
    """Condensed convex MPC solved as a dense QP."""

    def __init__(self, config: MPCConfig | None = None) -> None:
        self.config = config or MPCConfig()
        n = self.config.horizon
        self._q_sqrt = np.tile(np.sqrt(np.append(self.config.weights, 0.0)), n)
        self._inertia_cache: tuple[bytes, np.ndarray] | None = None
        self._mass_cache: tuple[float, np.ndarray] | None = None
        self._templates: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._columns_cache: dict[tuple, tuple[np.ndarray, list[int]]] = {}

    def _inverse_inertia(self, inertia: np.ndarray) -> np.ndarray:
        key = inertia.tobytes()
        if self._inertia_cache is None or self._inertia_cache[0] != key:
            self._inertia_cache = (key, np.linalg.inv(inertia))
        return self._inertia_cache[1]

    def _linear_block(self, mass_kg: float) -> np.ndarray:
        if self._mass_cache is None or self._mass_cache[0] != mass_kg:
            self._mass_cache = (mass_kg, np.tile(np.eye(3) / mass_kg, (1, N_LEGS)))
        return self._mass_cache[1]

    def _stance_columns(self, contact: np.ndarray) -> tuple[np.ndarray, list[int]]:
        """Force columns of a (horizon, 4) contact schedule (cached: schedules repeat).

        Returns the flat indices into the (horizon · 12) force vector of the stance
        forces, and their count per step.
        """
        key = (contact.shape, contact.tobytes())
        cached = self._columns_cache.get(key)
        if cached is None:
            # (step, 12) flags of the stance-force columns.
            col_mask = np.repeat(np.asarray(contact, dtype=bool), 3, axis=1)
            cached = (np.flatnonzero(col_mask.reshape(-1)), col_mask.sum(axis=1).tolist())
            cached[0].flags.writeable = False  # (shared by every solve of this schedule)
            if len(self._columns_cache) >= 4096:
                self._columns_cache.clear()  # (a bound; trotting uses a few dozen)
            self._columns_cache[key] = cached
        return cached

    def _template(self, n_f: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Friction-pyramid rows and bounds for ``n_f`` stance forces (cached)."""
        if n_f not in self._templates:
            cfg = self.config
            A = friction_pyramid_matrix(n_f, cfg.friction_coefficient)
            lower = np.full(3 * n_f + 4 * n_f, -INF)
            upper = np.full(3 * n_f + 4 * n_f, INF)
            lower[2 : 3 * n_f : 3] = cfg.force_min_n
            upper[2 : 3 * n_f : 3] = cfg.force_max_n
            upper[3 * n_f :] = 0.0
            sense = np.zeros(7 * n_f, dtype=np.int32)
            self._templates[n_f] = (A, lower, upper, sense)
        return self._templates[n_f]

    def dynamics(
        self,
        yaw_rad: float,
        foot_offsets_world_m: np.ndarray,
        mass_kg: float,
        inertia_base: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Discrete (Ad (13, 13), Bd (n, 13, 12)) for per-step foot offsets (n, 4, 3)."""
        dt = self.config.dt_s
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        A = _A_CONST.copy()  # only the yaw rotation block changes
        A[0:3, 6:9] = rz.T
        Ad = _EYE13 + A * dt + (A @ A) * (0.5 * dt * dt)
        inv_inertia = rz @ self._inverse_inertia(inertia_base) @ rz.T
        steps = foot_offsets_world_m.shape[0]
        # Bc is built as (13, steps, 12), the steps' input matrices side by side, so that
        # each product below is one matrix product instead of one per step or foot (every
        # element is the same short dot product); Bd is returned as a (steps, 13, 12) view.
        Bc = np.zeros((13, steps, 12))
        # inv_inertia [r]× for every step and foot: the cross-product matrices laid side
        # by side, sk[a, step, leg, b] = [r]×[a, b].
        r = foot_offsets_world_m
        sk = np.zeros((3, steps, N_LEGS, 3))
        sk[0, ..., 1], sk[0, ..., 2] = -r[..., 2], r[..., 1]
        sk[1, ..., 0], sk[1, ..., 2] = r[..., 2], -r[..., 0]
        sk[2, ..., 0], sk[2, ..., 1] = -r[..., 1], r[..., 0]
        Bc[6:9] = (inv_inertia @ sk.reshape(3, -1)).reshape(3, steps, 12)
        Bc[9:12] = self._linear_block(mass_kg)[:, None, :]
        a_bc = (A @ Bc.reshape(13, -1)).reshape(13, steps, 12)
        Bd = Bc * dt + a_bc * (0.5 * dt * dt)
        return Ad, Bd.transpose(1, 0, 2)

    def solve(self, problem: MPCProblem) -> MPCSolution:
        """Plan forces over the horizon; swing feet get exactly zero force."""
        cfg = self.config
        n = cfg.horizon
        Ad, Bd = self.dynamics(
            float(problem.x_ref[0, 2]),
            problem.foot_offsets_world_m,
            problem.mass_kg,
            problem.inertia_base,
        )
        powers = np.empty((n + 1, 13, 13))
        powers[0] = _EYE13
        for m in range(1, n + 1):
            # (The same product, written in place instead of into a temporary.)
            np.matmul(Ad, powers[m - 1], out=powers[m])
        Aqp = powers[1:].reshape(n * 13, 13)

        # Condensed input matrix restricted to stance-force columns: the column block of
        # step j holds Ad^(k-j) Bd_j in the row block of every step k >= j.
        cols, counts = self._stance_columns(problem.contact)
        # Every step's stance columns Bd_j[:, mask_j] side by side (13, n_cols), F-ordered
        # as the boolean index builds them (the layout selects the same BLAS kernel), and
        # all their products with Ad⁰ … Ad^(n−1) in one matrix product (13 n, n_cols):
        # each element is the same 13-term dot product as step by step.
        bd_all = Bd.transpose(0, 2, 1).reshape(n * 12, 13).take(cols, axis=0).T
        products = powers[:n].reshape(n * 13, 13) @ bd_all
        Bqp = np.zeros((n * 13, cols.size))
        start = 0
        for j in range(n):
            c_j = counts[j]
            if c_j == 0:
                continue
            stop = start + c_j
            Bqp[j * 13 :, start:stop] = products[: (n - j) * 13, start:stop]
            start = stop
        Bw = Bqp * self._q_sqrt[:, None]
        err0 = (Aqp @ problem.x0 - problem.x_ref.reshape(-1)) * self._q_sqrt
        H = 2.0 * (Bw.T @ Bw)
        add_to_diagonal(H, 2.0 * cfg.force_weight)
        g = 2.0 * Bw.T @ err0

        n_f = cols.size // 3
        A_ineq, lower, upper, sense = self._template(n_f)
        res = solve_dense(H, g, A_ineq, lower, upper, sense)
        u = np.zeros(n * 12)
        terms = None
        if res.ok:
            u[cols] = res.x
            # (x0 copied: the caller's array may change before the prediction is read.)
            terms = (Aqp, problem.x0.copy(), Bqp, res.x)
        forces = u.reshape(n, N_LEGS, 3)
        return MPCSolution(forces, res.ok, _prediction_terms=terms)


def friction_pyramid_matrix(n_forces: int, mu: float) -> np.ndarray:
    """(4 n, 3 n) rows ``±f_x − μ f_z ≤ 0``, ``±f_y − μ f_z ≤ 0`` for n stacked forces."""
    cone = np.array([[1.0, 0, -mu], [-1.0, 0, -mu], [0, 1.0, -mu], [0, -1.0, -mu]])
    out = np.zeros((4 * n_forces, 3 * n_forces))
    for i in range(n_forces):
        out[4 * i : 4 * i + 4, 3 * i : 3 * i + 3] = cone
    return out


def gravity_state() -> float:
    """Value of the MPC's 13th state (−g)."""
    return -GRAVITY_M_S2
