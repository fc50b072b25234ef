"""Fast path: one QP per control step (real-time iteration), solved by PIQP.

Variables z = [U (4 N), s (n_rows)]: the stacked inputs and one slack per safety row.

    min 1/2 U^T H U + f^T U + slack_linear * sum(s) + slack_quadratic * |s|^2
    s.t. J U + s >= J U_lin - c(U_lin)      (safety rows linearised about U_lin)
         -limits <= U <= limits,  s >= 0

U_lin is the previous plan shifted by one step (zero at the start, Table II). The
linear slack penalty is exact: when the rows can be met, s = 0 at the optimum (for
slack_linear above the rows' multipliers); when they cannot (a gust pushed the vehicle
out), the QP returns the least-violating plan instead of failing. The matrices are
allocated once; each step overwrites c, G and h_l in place and calls ``update``.
PIQP is an interior-point method and has no primal warm start; the warm start is the
linearisation point. The dense PIQP backend was measured faster than the sparse one
for these sizes (bench/mpc_solve.py, docs/controllers.md).
"""

from __future__ import annotations

import time

import numpy as np
import piqp

from baselines.problem import MPCProblem


class QPSolver:
    """PIQP wrapper around one :class:`MPCProblem` (matrices built once).

    :param problem: the problem whose H, f and rows it solves.
    :param backend: "dense" or "sparse" PIQP interface.
    """

    def __init__(self, problem: MPCProblem, backend: str = "dense"):
        if backend not in ("dense", "sparse"):
            raise ValueError(f"backend must be 'dense' or 'sparse', got {backend!r}")
        self.problem, self.backend = problem, backend
        pr, prm = problem, problem.params
        # yaw never enters a safety row and its cost block is separate: it is its own
        # small box-constrained QP, which keeps the coupled QP (the expensive one) smaller
        N = pr.N
        nu, m = 3 * N, pr.n_rows
        self.nu = nu
        n = nu + m
        self.n = n
        self.P = np.zeros((n, n), order="F")
        self.P[:nu, :nu] = pr.H[:nu, :nu]
        self.P[nu:, nu:] = 2.0 * prm.slack_quadratic * np.eye(m)
        self.c = np.zeros(n)
        self.c[nu:] = prm.slack_linear
        self.x_l = np.concatenate([pr.lb[:nu], np.zeros(m)])
        self.x_u = np.concatenate([pr.ub[:nu], np.full(m, np.inf)])
        self.G = np.zeros((m, n), order="F")
        self.G[:, nu:] = np.eye(m)
        self.h_l = np.zeros(m)
        self.h_u = np.full(m, np.inf)
        if backend == "dense":
            self.solver = piqp.DenseSolver()
            mats = (self.P, self.G)
        else:
            import scipy.sparse as sp

            self.solver = piqp.SparseSolver()
            # full pattern of the row block so that updates keep the sparsity structure
            pattern = np.ones((m, n))
            pattern[:, nu:] = np.eye(m)
            self._Gs = sp.csc_matrix(pattern)
            self._Gs.data[:] = 0.0
            mats = (sp.csc_matrix(np.triu(self.P)), self._Gs)
        for solver in (self.solver,):
            solver.settings.verbose = False
            solver.settings.compute_timings = False
        if m:
            self.solver.setup(mats[0], self.c, None, None, mats[1], self.h_l, self.h_u, self.x_l, self.x_u)
        else:
            self.solver.setup(mats[0], self.c, None, None, None, None, None, self.x_l, self.x_u)
        self.yaw_P = np.asfortranarray(pr.H[nu:, nu:])
        self.yaw_c = np.zeros(N)
        self._yaw_inv = np.linalg.inv(pr.H[nu:, nu:])
        self.yaw = piqp.DenseSolver()
        self.yaw.settings.verbose = False
        self.yaw.setup(self.yaw_P, self.yaw_c, None, None, None, None, None, pr.lb[nu:].copy(), pr.ub[nu:].copy())

    def _update_G(self) -> None:
        if self.backend == "dense":
            self.solver.update(c=self.c, G=self.G, h_l=self.h_l)
        else:
            # CSC data of a full-pattern block: column-major copy of the dense array
            nu = self.nu
            m = self.problem.n_rows
            self._Gs.data[: nu * m] = self.G[:, :nu].ravel(order="F")
            self._Gs.data[nu * m:] = 1.0
            self.solver.update(c=self.c, G=self._Gs, h_l=self.h_l)

    def _solve_yaw(self) -> tuple[np.ndarray | None, int]:
        pr = self.problem
        self.yaw_c[:] = pr.f[self.nu:]
        # unconstrained optimum first: when it is inside the box it is the answer
        u = -self._yaw_inv @ self.yaw_c
        if np.all(np.abs(u) <= pr.ub[self.nu:]):
            return u, 0
        self.yaw.update(c=self.yaw_c)
        st = self.yaw.solve()
        if st != piqp.PIQP_SOLVED:
            return None, int(self.yaw.result.info.iter)
        return np.clip(self.yaw.result.x, pr.lb[self.nu:], pr.ub[self.nu:]), int(self.yaw.result.info.iter)

    def solve(self, U_lin: np.ndarray) -> tuple[np.ndarray, dict]:
        """Solve params.sqp_iters QPs starting from U_lin. Returns (U, info)."""
        pr = self.problem
        nu = self.nu
        U = U_lin.copy()
        iters, status, ok, max_slack = 0, "unsolved", False, 0.0
        t0 = time.perf_counter()
        u_yaw, it_yaw = self._solve_yaw()
        iters += it_yaw
        if u_yaw is None:
            return U, {"status": "yaw qp failed", "ok": False, "iterations": iters, "max_slack": 0.0,
                       "solve_time_s": time.perf_counter() - t0}
        U[nu:] = u_yaw
        for it in range(pr.params.sqp_iters):
            self.c[:nu] = pr.f[:nu]
            if pr.n_rows:
                cval, J = pr.rows(U)
                Jx = J[:, :nu]
                self.G[:, :nu] = Jx
                self.h_l[:] = Jx @ U[:nu] - cval
                self._update_G()
            else:
                self.solver.update(c=self.c)
            st = self.solver.solve()
            res = self.solver.result
            iters += int(res.info.iter)
            status = str(st).split(".")[-1]
            ok = st == piqp.PIQP_SOLVED and bool(np.all(np.isfinite(res.x)))
            if not ok:
                break
            U_new = U.copy()
            x = np.clip(res.x[:nu], pr.lb[:nu], pr.ub[:nu])
            # later SQP iterations take a damped step: the tangent-plane linearisation
            # of a ball constraint can cycle under full steps (the first step is full:
            # the real-time iteration's damping is the shift to the next control step)
            alpha = 1.0 if it == 0 else pr.params.sqp_damping
            U_new[:nu] = U[:nu] + alpha * (x - U[:nu])
            max_slack = float(res.x[nu:].max()) if pr.n_rows else 0.0
            step = float(np.max(np.abs(U_new - U)))
            U = U_new
            if step < 1e-7:
                break
        return U, {"status": status, "ok": ok, "iterations": iters, "max_slack": max(max_slack, 0.0),
                   "solve_time_s": time.perf_counter() - t0}
