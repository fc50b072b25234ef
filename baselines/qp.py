"""Fast path: one QP per control step (real-time iteration).

Variables z = [U_xyz (3 N), s (n_rows)]: the stacked xyz inputs and one slack per safety row.

    min 1/2 U^T H U + f^T U + slack_linear * sum(s) + slack_quadratic * |s|^2
    s.t. J U + s >= J U_lin - c(U_lin)      (safety rows linearised about U_lin)
         -limits <= U <= limits,  s >= 0

U_lin is the previous plan shifted by one step (zero at the start, Table II). The
linear slack penalty is exact: when the rows can be met, s = 0 at the optimum (for
slack_linear above the rows' multipliers); when they cannot (a gust pushed the vehicle
out), the QP returns the least-violating plan instead of failing. Yaw never enters a
safety row and has its own cost block, so it is a separate small box QP.

The matrices are allocated once; each step overwrites f, G and the row bounds in place
and calls the backend's ``update``. Backends (``MPCParams.qp_backend``):

* ``daqp``: DAQP, a dual active-set solver for small dense QPs. Its workspace is set up
  once and every solve starts from the previous step's active set (a real warm start).
  The safety rows are DAQP soft constraints (one slack per row inside the solver,
  penalised by |s|^2 / daqp_rho_soft), so its QP has only the 3N inputs.
  Measured the fastest here (bench/mpc_solve.py), so ``auto`` picks it when installed.
* ``piqp``: PIQP dense interface (interior point; no primal warm start, the warm start
  is the linearisation point). ``piqp_sparse``: its sparse interface (slower here).
"""

from __future__ import annotations

import time

import numpy as np
import piqp

from tunnelflight.baselines.problem import MPCProblem

try:  # optional: the fastest backend measured, chosen by "auto" when present
    import daqp
except ImportError:  # pragma: no cover - depends on the environment
    daqp = None

BACKENDS = ("auto", "daqp", "piqp", "piqp_sparse")
_INF = 1e30  # DAQP's infinity


def resolve_backend(name: str) -> str:
    """The concrete backend for a requested name ("auto" -> "daqp" if installed, else "piqp")."""
    if name not in BACKENDS:
        raise ValueError(f"qp_backend must be one of {BACKENDS}, got {name!r}")
    if name == "auto":
        return "daqp" if daqp is not None else "piqp"
    if name == "daqp" and daqp is None:
        raise ImportError("qp_backend='daqp' needs the daqp package (pip install daqp)")
    return name


class QPSolver:
    """One QP per step for one :class:`MPCProblem` (matrices built once).

    :param problem: the problem whose H, f and rows it solves.
    :param backend: one of BACKENDS; default from problem.params.qp_backend.
    """

    def __init__(self, problem: MPCProblem, backend: str | None = None):
        self.problem = problem
        pr, prm = problem, problem.params
        self.backend = resolve_backend(prm.qp_backend if backend is None else backend)
        N = pr.N
        nu, m = 3 * N, pr.n_rows
        mc = pr.coupling_A.shape[0]  # hard rows (tilt coupling), after the m safety rows
        self.nu, self.m, self.mc, self.n = nu, m, mc, nu + m
        n = self.n
        self.P = np.zeros((n, n), order="F")
        self.P[:nu, :nu] = pr.H[:nu, :nu]
        self.P[nu:, nu:] = 2.0 * prm.slack_quadratic * np.eye(m)
        self.c = np.zeros(n)
        self.c[nu:] = prm.slack_linear
        self.x_l = np.concatenate([pr.lb[:nu], np.zeros(m)])
        self.x_u = np.concatenate([pr.ub[:nu], np.full(m, np.inf)])
        self.G = np.zeros((m + mc, n), order="F")
        self.G[:m, nu:] = np.eye(m)
        self.G[m:, :nu] = pr.coupling_A
        self.h_l = np.concatenate([np.zeros(m), np.full(mc, -np.inf)])
        self.h_u = np.concatenate([np.full(m, np.inf), pr.coupling_b])
        getattr(self, f"_setup_{self.backend}")()
        # yaw: unconstrained optimum when inside the box, else a tiny box QP
        self._yaw_H = np.asfortranarray(pr.H[nu:, nu:])
        self._yaw_inv = np.linalg.inv(self._yaw_H)
        self._yaw_c = np.zeros(N)
        self._yaw = piqp.DenseSolver()
        self._yaw.settings.verbose = False
        self._yaw.setup(self._yaw_H, self._yaw_c, None, None, None, None, None,
                        pr.lb[nu:].copy(), pr.ub[nu:].copy())

    # ---- backends ----------------------------------------------------------------------
    def _setup_daqp(self) -> None:
        # DAQP's own soft constraints: one slack per safety row, penalised by
        # |s|^2 / daqp_rho_soft inside the solver, so the QP keeps only the 3N inputs
        nu, m, mc = self.nu, self.m, self.mc
        self._H = np.ascontiguousarray(self.P[:nu, :nu])
        self._f = np.zeros(nu)
        self._bu = np.concatenate([self.x_u[:nu], np.full(m, _INF), self.h_u[m:]])
        self._bl = np.concatenate([self.x_l[:nu], np.zeros(m), np.full(mc, -_INF)])
        self._sense = np.zeros(nu + m + mc, dtype=np.int32)
        self._sense[nu:nu + m] = 8  # DAQP: soft constraint (the coupling rows stay hard)
        self._A = np.zeros((m + mc, nu))
        self._A[m:] = self.G[m:, :nu]
        self._daqp = daqp.Model()
        flag, _ = self._daqp.setup(self._H, self._f, self._A, self._bu, self._bl, self._sense)
        if flag < 0:
            raise RuntimeError(f"DAQP setup failed with exit flag {flag}")
        self._daqp.settings = {**self._daqp.settings, "rho_soft": self.problem.params.daqp_rho_soft}

    def _solve_daqp(self) -> tuple[np.ndarray | None, float, str, int]:
        nu = self.nu
        self._f[:] = self.c[:nu]
        m = self.m
        if m:
            self._A[:m] = self.G[:m, :nu]
            self._bl[nu:nu + m] = self.h_l[:m]
            flag = self._daqp.update(f=self._f, A=self._A, blower=self._bl)
        else:
            flag = self._daqp.update(f=self._f)
        if flag < 0:
            return None, 0.0, f"DAQP update failed ({flag})", 0
        x, _, flag, info = self._daqp.solve()
        iters = int(info["iterations"])
        if flag < 1:
            # drop the warm start so that a bad active set cannot persist
            self._daqp.update(sense=self._sense.copy())
            return None, 0.0, f"DAQP exit flag {flag}", iters
        x = np.asarray(x)
        slack = float(np.max(self.h_l[:m] - self._A[:m] @ x, initial=0.0)) if m else 0.0
        return x, slack, "solved", iters

    def _setup_piqp(self) -> None:
        self._piqp = piqp.DenseSolver()
        self._piqp_common(self.P, self.G)

    def _setup_piqp_sparse(self) -> None:
        import scipy.sparse as sp

        self._piqp = piqp.SparseSolver()
        # full pattern of the row block so that updates keep the sparsity structure
        pattern = np.ones((self.m + self.mc, self.n))
        pattern[:, self.nu:] = 0.0
        pattern[:self.m, self.nu:] = np.eye(self.m)
        self._Gs = sp.csc_matrix(pattern)
        self._Gs.data[:] = 0.0
        self._piqp_common(sp.csc_matrix(np.triu(self.P)), self._Gs)

    def _piqp_common(self, P, G) -> None:
        s = self._piqp.settings
        s.verbose = False
        s.compute_timings = False
        if self.m + self.mc:
            self._piqp.setup(P, self.c, None, None, G, self.h_l, self.h_u, self.x_l, self.x_u)
        else:
            self._piqp.setup(P, self.c, None, None, None, None, None, self.x_l, self.x_u)

    def _solve_piqp(self) -> tuple[np.ndarray | None, float, str, int]:
        if not self.m:
            self._piqp.update(c=self.c)
        elif self.backend == "piqp":
            self._piqp.update(c=self.c, G=self.G, h_l=self.h_l)
        else:  # CSC data of a full-pattern block: column-major copy of the dense array
            k = self.nu * (self.m + self.mc)
            self._Gs.data[:k] = self.G[:, : self.nu].ravel(order="F")
            self._Gs.data[k:] = 1.0
            self._piqp.update(c=self.c, G=self._Gs, h_l=self.h_l)
        st = self._piqp.solve()
        res = self._piqp.result
        if st != piqp.PIQP_SOLVED:
            return None, 0.0, str(st).split(".")[-1], int(res.info.iter)
        slack = float(res.x[self.nu:].max()) if self.m else 0.0
        return res.x[: self.nu], slack, "solved", int(res.info.iter)

    _solve_piqp_sparse = _solve_piqp

    # ---- one control step ----------------------------------------------------------------
    def _solve_yaw(self) -> tuple[np.ndarray | None, int]:
        pr = self.problem
        self._yaw_c[:] = pr.f[self.nu:]
        u = -self._yaw_inv @ self._yaw_c
        if np.all(np.abs(u) <= pr.ub[self.nu:]):
            return u, 0
        self._yaw.update(c=self._yaw_c)
        st = self._yaw.solve()
        if st != piqp.PIQP_SOLVED:
            return None, int(self._yaw.result.info.iter)
        return np.clip(self._yaw.result.x, pr.lb[self.nu:], pr.ub[self.nu:]), int(self._yaw.result.info.iter)

    def solve(self, U_lin: np.ndarray) -> tuple[np.ndarray, dict]:
        """Solve params.sqp_iters QPs starting from U_lin. Returns (U, info)."""
        pr = self.problem
        nu = self.nu
        solve_backend = getattr(self, f"_solve_{self.backend}")
        U = U_lin.copy()
        iters, status, ok, max_slack = 0, "unsolved", False, 0.0
        t0 = time.perf_counter()
        u_yaw, it_yaw = self._solve_yaw()
        iters += it_yaw
        if u_yaw is None:
            return U, {"status": "yaw qp failed", "ok": False, "iterations": iters, "max_slack": 0.0,
                       "solve_time_s": time.perf_counter() - t0}
        U[nu:] = u_yaw
        n_iters = pr.params.sqp_iters
        if pr.controller == "mpc_hc" and pr.kind == "sphere":
            # the ball's tangent plane is an outer relaxation: iterate until the plan meets
            # the ball itself (see MPCParams.ball_sqp_iters)
            n_iters = max(n_iters, pr.params.ball_sqp_iters)
        for it in range(n_iters):
            self.c[:nu] = pr.f[:nu]
            if self.m:
                cval, J = pr.rows(U)
                Jx = J[:, :nu]
                self.G[:self.m, :nu] = Jx
                self.h_l[:self.m] = Jx @ U[:nu] - cval
            x, slack, status, k = solve_backend()
            iters += k
            ok = x is not None and bool(np.all(np.isfinite(x)))
            if not ok:
                break
            U_new = U.copy()
            x_u = np.clip(x[:nu], pr.lb[:nu], pr.ub[:nu])
            # later SQP iterations take a damped step: the tangent-plane linearisation
            # of a ball constraint can cycle under full steps (the first step is full:
            # the real-time iteration's damping is the shift to the next control step)
            alpha = 1.0 if it == 0 else pr.params.sqp_damping
            U_new[:nu] = U[:nu] + alpha * (x_u - U[:nu])
            max_slack = slack
            step = float(np.max(np.abs(U_new - U)))
            U = U_new
            if step < 1e-7:
                break
        return U, {"status": status, "ok": ok, "iterations": iters, "max_slack": max(max_slack, 0.0),
                   "solve_time_s": time.perf_counter() - t0}
