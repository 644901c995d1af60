"""Thin wrapper over the dense QP solver (DAQP, chosen by measurement: see `ddouble bench qp`).

Problem form::

    minimise   ½ xᵀ H x + gᵀ x
    subject to lb ≤ x ≤ ub          (simple bounds)
               A_eq x = b_eq
               l ≤ A x ≤ u
"""

from __future__ import annotations

from dataclasses import dataclass

import daqp
import numpy as np

#: What DAQP treats as an absent bound.
INF = 1e30
_INF = INF


@dataclass
class QPResult:
    """Solution of a QP.

    Attributes:
        x: (n,) minimiser (NaN when the solver failed).
        ok: True when the solver reported an optimal solution.
        status: solver exit flag.
        iterations: active-set iterations.
    """

    x: np.ndarray
    ok: bool
    status: int
    iterations: int


def solve_qp(
    H: np.ndarray,
    g: np.ndarray,
    lb: np.ndarray | None = None,
    ub: np.ndarray | None = None,
    A_eq: np.ndarray | None = None,
    b_eq: np.ndarray | None = None,
    A: np.ndarray | None = None,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> QPResult:
    """Solve a dense, strictly convex QP with DAQP.

    Args:
        H: (n, n) positive-definite Hessian.
        g: (n,) linear term.
        lb, ub: (n,) simple bounds (omit for none).
        A_eq, b_eq: (m_eq, n), (m_eq,) equality constraints.
        A, lower, upper: (m, n), (m,), (m,) two-sided inequality constraints.
    """
    n = g.shape[0]
    rows, lo, hi, sense = [], [], [], []
    if A_eq is not None and A_eq.shape[0]:
        rows.append(A_eq)
        lo.append(b_eq)
        hi.append(b_eq)
        sense.append(np.full(A_eq.shape[0], 5, dtype=np.int32))
    if A is not None and A.shape[0]:
        rows.append(A)
        lo.append(lower if lower is not None else np.full(A.shape[0], -_INF))
        hi.append(upper if upper is not None else np.full(A.shape[0], _INF))
        sense.append(np.zeros(A.shape[0], dtype=np.int32))
    bl = np.full(n, -_INF) if lb is None else np.asarray(lb, float)
    bu = np.full(n, _INF) if ub is None else np.asarray(ub, float)
    A_all = np.vstack(rows) if rows else np.zeros((0, n))
    blower = np.concatenate([bl, *lo])
    bupper = np.concatenate([bu, *hi])
    sense_all = np.concatenate([np.zeros(n, dtype=np.int32), *sense])
    return solve_dense(H, g, A_all, blower, bupper, sense_all)


def solve_dense(
    H: np.ndarray,
    g: np.ndarray,
    A: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    sense: np.ndarray,
) -> QPResult:
    """DAQP's native form, for callers that assemble their arrays once per tick.

    Args:
        H: (n, n) Hessian; g: (n,) linear term.
        A: (m, n) general constraints.
        lower, upper: (n + m,) bounds: the first n are simple bounds on x, the rest on A x.
        sense: (n + m,) int32 flags: 0 inequality, 5 equality.
    """
    x, _fval, exitflag, info = daqp.solve(H, g, A, upper, lower, sense)
    ok = exitflag >= 1
    n = g.shape[0]
    return QPResult(
        np.asarray(x) if ok else np.full(n, np.nan), ok, int(exitflag), int(info["iterations"])
    )
