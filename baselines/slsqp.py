"""Paper path: SciPy SLSQP over the stacked inputs, with analytic gradients.

The paper solved its MPC with ``scipy.optimize.minimize(method="SLSQP")``. Here the
cost and the (nonlinear) safety rows of :class:`baselines.problem.MPCProblem` are given
with their exact gradients, so SLSQP needs no finite differences. No slack: as in the
paper, an infeasible problem is a failed solve (the policy then falls back).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import Bounds, minimize

from tunnelflight.baselines.problem import MPCProblem


class SLSQPSolver:
    """:param problem: the problem to solve (its rows are used unlinearised)."""

    def __init__(self, problem: MPCProblem):
        self.problem = problem
        self.bounds = Bounds(problem.lb, problem.ub)
        self._key: bytes | None = None
        self._rows: tuple[np.ndarray, np.ndarray] | None = None

    def _cached_rows(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # SLSQP asks for fun and jac separately at the same point: compute once
        key = U.tobytes()
        if key != self._key:
            self._key, self._rows = key, self.problem.rows(U)
        return self._rows

    def solve(self, U_lin: np.ndarray) -> tuple[np.ndarray, dict]:
        pr = self.problem
        prm = pr.params
        self._key = None
        cons = []
        if pr.n_rows:
            cons = [{"type": "ineq", "fun": lambda U: self._cached_rows(U)[0],
                     "jac": lambda U: self._cached_rows(U)[1]}]
        if pr.coupling_A.shape[0]:
            C = np.zeros((pr.coupling_A.shape[0], pr.nu))
            C[:, : pr.coupling_A.shape[1]] = pr.coupling_A
            cons.append({"type": "ineq", "fun": lambda U: pr.coupling_b - C @ U, "jac": lambda U: -C})
        t0 = time.perf_counter()
        res = minimize(pr.cost, np.clip(U_lin, pr.lb, pr.ub), jac=True, method="SLSQP",
                       bounds=self.bounds, constraints=cons,
                       options={"maxiter": prm.slsqp_maxiter, "ftol": prm.slsqp_ftol})
        elapsed = time.perf_counter() - t0
        U = np.clip(res.x, pr.lb, pr.ub)
        viol = 0.0
        if pr.n_rows:
            viol = max(0.0, -float(pr.rows(U)[0].min()))
        ok = bool(res.success) and bool(np.all(np.isfinite(U))) and viol <= prm.row_tol
        status = "solved" if ok else f"failed: {res.message}"
        return U, {"status": status, "ok": ok, "iterations": int(res.nit), "max_slack": viol,
                   "solve_time_s": elapsed}
