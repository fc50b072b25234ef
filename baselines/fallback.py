"""What to apply when a solve fails: never an unchecked action passed off as safe.

Order: the previous plan shifted by one step, if it still satisfies the
safety rows at the current state; else a braking action toward the safe set.
"""

from __future__ import annotations

import numpy as np

from tunnelflight.baselines.problem import MPCProblem


def shifted_plan_is_safe(problem: MPCProblem, U_shift: np.ndarray) -> bool:
    """True when the shifted plan is finite, within the limits and its applied step is safe.

    "Safe" = the safety rows of the first predicted step (the only input that is
    applied; the rest is re-planned), with the robust margin where the preset has one,
    hold at the current state to within params.row_tol.
    """
    if not np.all(np.isfinite(U_shift)):
        return False
    if np.any(U_shift < problem.lb - 1e-9) or np.any(U_shift > problem.ub + 1e-9):
        return False
    if problem.n_rows == 0:
        return True
    first = problem.rows(U_shift)[0][: problem.m]  # rows are step-major: step 0 first
    return bool(first.min() >= -problem.params.row_tol)


def braking_action(problem: MPCProblem) -> np.ndarray:
    """A one-step braking input (4,) toward the safe set, within the limits.

    With barriers: full acceleration along dh/dv of the most critical barrier (for the
    sphere: toward the centre; for a surface: away from it) and the velocity across it
    damped; without (naive MPC): stop, u = -v / t_s. Yaw rate is damped in all cases.
    """
    lim = problem.limits
    v = problem.p0_vel
    u = np.zeros(4)
    if problem.m:
        P, V = problem.predict(np.zeros(problem.nu))
        h, _, dv = problem.barriers(P, V)
        j = int(np.argmin(h[0]))
        d = dv[0, j] / max(np.linalg.norm(dv[0, j]), 1e-9)
        v_tan = v - (v @ d) * d
        u[:3] = lim[:3] * d - v_tan / problem.dt
    else:
        u[:3] = -v / problem.dt
    u[3] = -problem.yaw[1] / problem.dt
    return np.clip(u, -lim, lim)
