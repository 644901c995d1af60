"""Small-vector helpers for the 500 Hz loop (numpy's generic versions cost ~10 µs a call)."""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg.lapack import dgesv as _gesv
from scipy.linalg.lapack import dposv as _posv


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of (..., 3) arrays (broadcasting), without numpy's axis handling."""
    if a.ndim == 1 and b.ndim == 1:
        if a.dtype.kind == "f" and b.dtype.kind == "f":
            # tolist gives the elements as Python floats at a fraction of six float() calls.
            a0, a1, a2 = a.tolist()
            b0, b1, b2 = b.tolist()
        else:
            a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
            b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
        return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = ay * bz - az * by
    out[..., 1] = az * bx - ax * bz
    out[..., 2] = ax * by - ay * bx
    return out


def moment_sum(r: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Σ r_i × f_i (3,) of (n, 3) lever arms and forces, via one 3×3 product."""
    m = r.T @ f
    return np.array([m[1, 2] - m[2, 1], m[2, 0] - m[0, 2], m[0, 1] - m[1, 0]])


def add_to_diagonal(m: np.ndarray, d: np.ndarray | list[float] | float) -> None:
    """``m.flat[:: n + 1] += d`` for a square (n, n) ``m``, in place: the same additions,
    through a strided view of a C-contiguous ``m`` (``flat`` costs more than the work)."""
    step = m.shape[1] + 1
    if m.flags.c_contiguous:
        diag = m.reshape(-1)[::step]
        diag += d
    else:
        m.flat[::step] += d


def clamp(x: float, lo: float, hi: float) -> float:
    """``x`` limited to [lo, hi] (scalar)."""
    return lo if x < lo else hi if x > hi else x


def clip(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``np.clip(x, lo, hi)`` for arrays, the same values at half the cost.

    np.clip's Python-level argument handling costs more than the clipping of a few
    elements; ``minimum(maximum(x, lo), hi)`` is its definition (NaN propagates alike).
    """
    return np.minimum(np.maximum(x, lo), hi)


def clip_float(x: float, lo: float, hi: float) -> float:
    """:func:`clip` of one float: ``minimum(maximum(x, lo), hi)`` as numpy computes it.

    numpy's maximum / minimum return the second operand on a tie (so ``maximum(-0.0,
    0.0)`` is ``0.0``) and propagate NaN; the conditionals below do the same, so the
    result is bit-identical to the array form, signed zeros and NaN included.
    """
    x = x if (x > lo or x != x) else lo
    return x if (x < hi or x != x) else hi


def wrap_angle(a: float) -> float:
    """Angle wrapped to [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def solve_spd(S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solve ``S X = B`` for symmetric positive-definite S (LAPACK posv; ~3× numpy's solve).

    Raises:
        np.linalg.LinAlgError: when S is not positive definite.
    """
    _c, x, info = _posv(S, B)
    if info != 0:
        raise np.linalg.LinAlgError(f"matrix not positive definite (posv info={info})")
    return x


def solve_small(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``A x = b`` for a small square A (LAPACK gesv, no numpy dispatch overhead).

    Raises:
        np.linalg.LinAlgError: when A is singular.
    """
    _lu, _piv, x, info = _gesv(A, b)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix (gesv info={info})")
    return x
