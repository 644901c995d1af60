"""``ddouble bench qp``: the MPC's dense QP solved by each available solver.

The controller uses DAQP; this benchmark is the measurement behind that choice.  The QP is
captured from a real trotting run (reduced 60-variable problem: two stance feet over a
horizon of 10), then solved repeatedly by DAQP, quadprog, OSQP and proxsuite (whichever are
installed: ``pip install ddouble[qp]``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ddouble.control import mpc as mpc_module
from ddouble.control.controller import Controller
from ddouble.robot.types import Command
from ddouble.sim.pybullet_world import PyBulletA1


def capture_mpc_qp(seconds: float = 1.5) -> dict[str, np.ndarray]:
    """Run a short trot and return the last MPC QP (H, g, A, lower, upper, sense)."""
    captured: dict[str, np.ndarray] = {}
    original = mpc_module.solve_dense

    def spy(H, g, A, lower, upper, sense):
        captured.update(
            H=H.copy(),
            g=g.copy(),
            A=A.copy(),
            lower=lower.copy(),
            upper=upper.copy(),
            sense=sense.copy(),
        )
        return original(H, g, A, lower, upper, sense)

    sim = PyBulletA1()
    ctl = Controller()
    mpc_module.solve_dense = spy
    try:
        state = sim.reset()
        for k in range(int(seconds * 500)):
            t = k / 500
            state = sim.step(ctl.step(state, Command() if t < 0.3 else Command(1.0), t))
    finally:
        mpc_module.solve_dense = original
        sim.close()
    return captured


def _solvers(qp: dict[str, np.ndarray]):
    H, g, A = qp["H"], qp["g"], qp["A"]
    n = g.size
    lo, hi = qp["lower"], qp["upper"]
    lb, ub, al, au = lo[:n], hi[:n], lo[n:], hi[n:]
    big = 1e20
    lb_c, ub_c = np.where(lb < -big, -np.inf, lb), np.where(ub > big, np.inf, ub)
    al_c, au_c = np.where(al < -big, -np.inf, al), np.where(au > big, np.inf, au)

    def daqp_solve():
        from ddouble.control.qp import solve_dense

        return solve_dense(H, g, A, lo, hi, qp["sense"]).x

    yield "daqp", daqp_solve
    try:
        import quadprog

        fin_l, fin_u = np.isfinite(lb_c), np.isfinite(ub_c)
        fin_al, fin_au = np.isfinite(al_c), np.isfinite(au_c)
        C = np.vstack([np.eye(n)[fin_l], -np.eye(n)[fin_u], A[fin_al], -A[fin_au]]).T
        b = np.concatenate([lb_c[fin_l], -ub_c[fin_u], al_c[fin_al], -au_c[fin_au]])
        yield "quadprog", lambda: quadprog.solve_qp(H, -g, C, b, 0)[0]
    except ImportError:
        pass
    try:
        import osqp
        import scipy.sparse as sp

        solver = osqp.OSQP()
        P = sp.csc_matrix(np.triu(H))
        Aall = sp.csc_matrix(np.vstack([np.eye(n), A]))
        solver.setup(
            P,
            g,
            Aall,
            np.concatenate([lb_c, al_c]),
            np.concatenate([ub_c, au_c]),
            verbose=False,
            eps_abs=1e-6,
            eps_rel=1e-6,
            polishing=True,
        )
        yield "osqp", lambda: solver.solve().x
    except ImportError:
        pass
    try:
        import proxsuite

        def prox():
            qp_p = proxsuite.proxqp.dense.QP(n, 0, A.shape[0], box_constraints=True)
            qp_p.init(H, g, None, None, A, al_c, au_c, lb_c, ub_c)
            qp_p.settings.eps_abs = 1e-6
            qp_p.solve()
            return qp_p.results.x

        yield "proxsuite", prox
    except ImportError:
        pass


def run_qp_bench(repeats: int = 300) -> dict[str, Any]:
    """Median/p99 solve time per solver (ms) and agreement with DAQP's solution."""
    qp = capture_mpc_qp()
    out: dict[str, Any] = {"variables": int(qp["g"].size), "constraints": int(qp["A"].shape[0])}
    reference = None
    for name, solve in _solvers(qp):
        x = solve()
        times = []
        for _ in range(repeats):
            a = time.perf_counter()
            solve()
            times.append(time.perf_counter() - a)
        ms = np.asarray(times) * 1e3
        if reference is None:
            reference = np.asarray(x)
        out[f"{name}_median_ms"] = float(np.median(ms))
        out[f"{name}_p99_ms"] = float(np.percentile(ms, 99))
        out[f"{name}_max_abs_diff_vs_daqp_n"] = float(np.max(np.abs(np.asarray(x) - reference)))
    return out
