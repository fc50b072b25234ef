"""The CBF shield: the smallest change to any policy's action that satisfies the barrier
conditions at the current state (docs/training.md).

    import gymnasium as gym, tunnel_env
    from tunnel_env.shield import CBFShield
    env = CBFShield(gym.make("TunnelFlight-v0", task="proximity"))

Case I (``shield_params()``: ``sphere_form = "stopping"``): one row from
``tunnel_env.barriers.lagged_sphere_rows``: the stopping-point barrier h1s after one
period of ``CASE1_HOLD_S`` = 0.2 s with the command held and a first-order lag ``lag_s``
(0.2 s) from the present
acceleration read from the attitude, a discrete-time condition, checked exactly at the
agent's action, linearised at the QP's target for the solve and re-linearised at the
answer (``RELINEARISE``). Cases II/III:

Each step, with a0 the agent's action clipped to [-1, 1] and L = config.accel_limits,
the rows ``A u >= b`` of ``tunnel_env.barriers.cbf_rows`` (the same code MPC-CBF uses;
u = world acceleration in m/s^2 = L[:3] * a[:3]) are evaluated at the observation
predicted ``horizons_s`` ahead (``predict_obs``: the present acceleration, read from
the attitude, held for ``lag_s``, then coasting; default 0.2 s and 0.5 s, all rows
stacked). Why predicted: the inner loop turns a horizontal command into acceleration
only after the attitude has turned (~0.2 s), so rows at the present state act too
late; the coasting row also sees tangential speed that the radial sphere barrier
alone does not (measured, docs/training.md). Surface barriers keep
``surface_margin_m`` (default 0.2 m) on top of ``config.min_clearance_m``: tilting
moves the rotor disks up to ~0.1 m and the ceiling effect pulls harder close in.

If a0 satisfies every row, the agent's action is passed on unchanged (bit for bit:
the shield is the identity wherever no condition binds). Otherwise the shield
solves, with PIQP, for the target t = (a0 + mu a_last) / (1 + mu) (a_last the
previous applied action from the observation; ``rate_weight`` mu, default 1, 5 in
Case I, 0 gives the pure nearest action),

    min_{a, s}  |a_xyz - t_xyz|^2 + w1 sum(s) + w2 |s|^2
    s.t.        (A_i L / |A_i L|) . a_xyz + s_i >= b_i / |A_i L|,   -1 <= a <= 1,  s >= 0

Metric: Euclidean in the action space (each axis scaled by its acceleration limit;
with the default equal xy and z limits this is also Euclidean in m/s^2). Rows are
normalised so the slack ``s`` is comparable across rows (unit: action units along
the row normal). No barrier depends on yaw; with ``hold_yaw`` (default) an
intervening shield sets the yaw command to 0, because yaw torque competes with
thrust for the rotors (see DEFAULT_RATE_WEIGHT for the measurement). The
slack is an exact (L1) penalty, w1 = SLACK_WEIGHT: it is zero whenever some action
within the input bounds satisfies every row. When none does (``shield_feasible``
False, ``shield_slack`` the largest violation left), the least-violation point lies
on a corner of the box, which adds full acceleration across the row normals too;
the shield applies instead the full-authority push along the row normals weighted
by how far each is missed. The same push is the answer if the solver fails (never
seen; guarded anyway): an unchecked action is never passed on as if it were safe.

Note for learning: wrapped around the env, PPO stores and learns from its own
sampled action, not the shielded one; the optional ``penalty`` subtracts
``penalty * shield_correction`` from the reward so the agent learns to need the
shield less.

``info`` keys added each step: ``shield_intervened`` (bool), ``shield_correction``
(float, |a_applied - a0| in action units), ``shield_feasible`` (bool),
``shield_slack`` (float, largest row violation left, 0 when feasible), ``shield_action``
((4,) float32, the action sent to the env).
"""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import piqp
from numba import njit

from tunnel_env.barriers import (
    SURFACE_NORMALS,
    BarrierParams,
    _lagged_rows_batch,
    attitude_accel_batch,
    barrier_kind,
    cbf_rows,
    predicted_surface_rows_batch,
)
from tunnel_env.config import TunnelFlightConfig
from tunnel_env.layout import ObsLayout

# Linear (L1, exact-penalty) slack weight (assumption). The rows are normalised and
# the objective's gradient 2 |a - a0| is at most 4 sqrt(3) < 7 inside the box, so any
# weight above that makes the slack exactly zero whenever the rows can be met; far
# above it, the solver minimises the total violation first when they cannot.
SLACK_WEIGHT = 1e3
# A tiny quadratic slack term keeps the QP strictly convex (assumption, no effect on
# the feasible case).
SLACK_QUAD = 1e-3
# A row counts as satisfied up to this tolerance (row units), so floating-point noise
# in an already-safe action never triggers a solve.
ROW_TOL = 1e-9
# Violation below this after the solve (action units along the row normal) is solver
# tolerance, not infeasibility.
SLACK_TOL = 1e-6
# Look-ahead times (s) at which the rows are imposed, and the extra clearance margin
# (m) on top of config.min_clearance_m: see predict_obs and docs/training.md.
DEFAULT_HORIZONS_S = (0.2, 0.5)
DEFAULT_SURFACE_MARGIN_M = 0.2
DEFAULT_LAG_S = 0.2  # measured: a horizontal step command is ~90 % realised after 0.2-0.25 s
# When it intervenes the QP target is (a0 + mu a_last) / (1 + mu), and the yaw command
# is set to 0: bang-bang corrections and yaw torque saturate the rotor mixer, whose
# clipping then adds thrust (measured: Case III random policy, 32 seeds, wind at its
# bound: 2 collisions with neither, none with both, smallest clearance 0.27 m).
DEFAULT_RATE_WEIGHT = 1.0
# Case I (lag-aware stopping-point rows, barriers.lagged_sphere_rows), chosen by
# measurement (wind at its bound; random / push / turning push; docs/training.md):
# the condition looks CASE1_HOLD_S ahead with the command held, two control periods,
# the length of the lag: with one period the command moves h1s too little within the
# condition's horizon for the lag model's error (40 seeds x 200 steps: 2, 0, 1 episodes
# left the sphere at lag 0.15 s); with two, 0, 0, 0 of 40 (and of 80 x 300 steps), lag
# 0.2 s (the step response's asymptotic lag, as DEFAULT_LAG_S). The heavier rate weight
# damps the 10 Hz bang-bang that overshoots the attitude loop (40 x 200: worst margins
# 0.13-0.14 m inside with 5, 0.07-0.13 m with 1).
CASE1_HOLD_S = 0.2
CASE1_LAG_S = 0.2
CASE1_RATE_WEIGHT = 5.0
# Case I: re-linearisations of the lag-aware row after the first solve (assumption).
RELINEARISE = 2


def shield_params() -> BarrierParams:
    """The shield's barrier preset: ``BarrierParams.default()`` with eps_m = 0.1 m and, in
    Case I, the stopping-point barrier (``sphere_form = "stopping"``, lag-aware rows).

    Why: with the default eps_m = 1 mm the sphere barrier's direction q/|q| flips at the
    centre and its rows there ask for tens of m/s^2 in arbitrary directions, which the
    shield then applies; 0.1 m smooths it (and makes the braking term conservative by
    at most sqrt(2 a_max eps)). Measured in tests/test_shield.py and docs/training.md.
    """
    return BarrierParams.default().with_(eps_m=0.1, sphere_form="stopping")


def predict_obs(obs: np.ndarray, layout, config: TunnelFlightConfig, horizons_s: np.ndarray,
                lag_s: float = 0.2) -> np.ndarray:
    """Observations propagated ``horizons_s`` ahead: the present acceleration for ``lag_s``,
    then constant velocity.

    Why: the inner loop realises a horizontal acceleration command only after the
    attitude has turned (about 0.15-0.25 s here), so the command chosen now acts on
    the state some time ahead, reached under the acceleration the present attitude
    produces. The horizontal acceleration is read from the attitude (thrust along
    body z, vertical thrust balancing gravity plus the last vertical command); the
    vertical one is taken as zero, since the vertical command acts within a physics
    step or two and is the QP's own variable. Position, velocity, clearances and the
    sphere centre are moved accordingly; the barrier rows are then evaluated there
    with the same ``cbf_rows`` as everywhere.

    :param obs: (n, obs_dim) observations.
    :param horizons_s: (K,) look-ahead times, s (>= 0; 0 = the present state).
    :param lag_s: how long the present acceleration is held before the new command
        takes over (s); beyond it the prediction coasts at the velocity reached.
    :return: (n, K, obs_dim) predicted observations (float64).
    """
    obs = np.asarray(obs, dtype=float)
    t = np.asarray(horizons_s, dtype=float)
    out = np.empty((obs.shape[0], t.size, obs.shape[1]))
    out[:] = obs[:, None, :]
    acc = attitude_accel(obs, layout, config)[:, None, :]
    t = t[None, :, None]  # (1, K, 1)
    ta = np.minimum(t, lag_s)  # time under the present acceleration
    dp = obs[:, None, layout["vel_mps"]] * t + acc * (ta * (t - 0.5 * ta))  # (n, K, 3)
    out[..., layout["pos_m"]] += dp
    out[..., layout["vel_mps"]] += acc * ta
    out[..., layout["clearance_m"]] += dp @ SURFACE_NORMALS.T
    out[..., layout["sphere_center_rel_m"]] += obs[:, None, layout["sphere_vel_mps"]] * t - dp
    return out


def attitude_accel(obs: np.ndarray, layout, config: TunnelFlightConfig) -> np.ndarray:
    """Horizontal world acceleration the present attitude produces (z entry 0).

    Thrust along body z (ZYX Euler angles), its vertical part balancing gravity plus the
    last vertical command (that command acts within a physics step or two).

    :param obs: (n, obs_dim) observations.
    :return: (n, 3) m/s^2.
    """
    euler = obs[:, layout["euler_rad"]]
    (cr, cp, cy), (sr, sp, sy) = np.cos(euler).T, np.sin(euler).T
    zz = np.maximum(cp * cr, 0.2)
    lift = (config.gravity_mps2 + obs[:, layout["last_action"].start + 2] * config.accel_limit_z_mps2) / zz
    acc = np.zeros((obs.shape[0], 3))
    acc[:, 0] = lift * (cy * sp * cr + sy * sr)
    acc[:, 1] = lift * (sy * sp * cr - cy * sr)
    return acc


@njit(cache=True)
def _rows_violated(A, b, u, tol, out):
    """out[i] = some row m of obs i has A[i, m] . u[i] < b[i, m] - tol."""
    for i in range(A.shape[0]):
        hit = False
        for m in range(A.shape[1]):
            if A[i, m, 0] * u[i, 0] + A[i, m, 1] * u[i, 1] + A[i, m, 2] * u[i, 2] < b[i, m] - tol:
                hit = True
                break
        out[i] = hit


@njit(cache=True)
def _unit_rows(A, b, scale, rows, hl):
    """rows = A * scale normalised per row (a zero row kept, norm taken as 1), hl = b / norm."""
    for i in range(A.shape[0]):
        r0, r1, r2 = A[i, 0] * scale[0], A[i, 1] * scale[1], A[i, 2] * scale[2]
        nrm = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        if nrm < 1e-12:
            nrm = 1.0
        rows[i, 0], rows[i, 1], rows[i, 2] = r0 / nrm, r1 / nrm, r2 / nrm
        hl[i] = b[i] / nrm


class ShieldQP:
    """The projection QP for one env: PIQP's dense solver, one per row count, set up on
    first use and updated in place afterwards (measured 16 us against 20 us for a fresh
    setup per solve, PIQP 0.7, bench/shield_step.py). Matrices are preallocated.

    :param accel_limits: (3,) scale from action to m/s^2 for x, y, z.
    """

    def __init__(self, accel_limits) -> None:
        self.scale = np.asarray(accel_limits, dtype=float)[:3]
        self._cache: dict[int, tuple] = {}
        self._solvers: dict[int, piqp.DenseSolver] = {}

    def _buffers(self, m: int):
        if m not in self._cache:
            n = 3 + m
            P = np.zeros((n, n), order="F")
            P[:3, :3] = 2.0 * np.eye(3)
            P[3:, 3:] = 2.0 * SLACK_QUAD * np.eye(m)
            c = np.concatenate([np.zeros(3), np.full(m, SLACK_WEIGHT)])
            G = np.zeros((m, n), order="F")
            G[:, 3:] = np.eye(m)
            lb = np.concatenate([-np.ones(3), np.zeros(m)])
            ub = np.concatenate([np.ones(3), np.full(m, np.inf)])
            self._cache[m] = (P, c, G, np.full(m, np.inf), lb, ub)
        return self._cache[m]

    def solve(self, a0_xyz: np.ndarray, A: np.ndarray, b: np.ndarray, a_prev_xyz: np.ndarray | None = None,
              rate_weight: float = 0.0) -> tuple[np.ndarray, float, bool]:
        """Project ``a0_xyz`` onto {a : A (L a) >= b} within [-1, 1]^3 (L1 slack if empty).

        :param a0_xyz: (3,) clipped agent action (x, y, z entries).
        :param A: (m, 3) rows in m/s^2 (from cbf_rows).
        :param b: (m,) right-hand sides.
        :return: (a_xyz in [-1, 1]^3, largest remaining row violation in action units,
            solver succeeded).
        """
        m = A.shape[0]
        rows, hl = np.empty((m, 3)), np.empty(m)
        # rows in action units, normalised (compiled: the NumPy version cost ~10 us here)
        _unit_rows(np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(b, dtype=float), self.scale,
                   rows, hl)
        if rate_weight > 0 and a_prev_xyz is not None:
            # min |a - a0|^2 + mu |a - a_prev|^2 = (1 + mu) |a - (a0 + mu a_prev) / (1 + mu)|^2 + const
            target = (a0_xyz + rate_weight * a_prev_xyz) / (1.0 + rate_weight)
        else:
            target = a0_xyz
        if m == 1:  # Case I: one row, no constraint generation needed
            a, ok = self._solve_rows(target, rows, hl)
            if not ok:
                a = self.fallback(rows)
            short = float(hl[0] - rows[0] @ a)
            if short > SLACK_TOL:  # no admissible action: push along the normal (below)
                a = self.fallback(rows)
                short = float(hl[0] - rows[0] @ a)
            return a, max(short, 0.0), ok
        # Constraint generation: solve with the rows the target violates, add any row the
        # answer violates, repeat. Exact (the QP's optimum with all rows), and usually one
        # solve with one or two rows instead of all 2 x 4 (the other surfaces are far).
        active = hl - rows @ np.minimum(np.maximum(target, -1.0), 1.0) > ROW_TOL
        if not active.any():
            active[np.argmax(hl - rows @ a0_xyz)] = True  # the row a0 violates most
        ok = True
        for _ in range(rows.shape[0]):
            a, ok = self._solve_rows(target, rows[active], hl[active])
            if not ok:
                break
            missed = (hl - rows @ a > SLACK_TOL) & ~active
            if not missed.any():
                break
            active |= missed
        if not ok:
            a = self.fallback(rows)
        # Judge the applied action itself, not the solver's slack variables.
        short = np.maximum(hl - rows @ a, 0.0)
        if short.max(initial=0.0) > SLACK_TOL:
            # No admissible action: the least-violation QP point sits on a corner of the
            # box, which adds full acceleration across the row normals too (measured: it
            # drives the vehicle round the sphere). Push along the normals instead, each
            # weighted by how far its row is missed.
            a = self.fallback(rows, short)
            short = np.maximum(hl - rows @ a, 0.0)
        return a, float(short.max(initial=0.0)), ok

    def _solve_rows(self, target: np.ndarray, rows: np.ndarray, hl: np.ndarray) -> tuple[np.ndarray, bool]:
        """min |a - target|^2 + slack terms s.t. rows a + s >= hl, box; (a clipped to the box, solved)."""
        m = rows.shape[0]
        P, c, G, hu, lb, ub = self._buffers(m)
        G[:, :3] = rows
        c[:3] = -2.0 * target
        solver = self._solvers.get(m)
        if solver is None:
            solver = piqp.DenseSolver()
            solver.settings.verbose = False
            solver.setup(P, c, None, None, G, hl, hu, lb, ub)
            self._solvers[m] = solver
        else:
            solver.update(c=c, G=G, h_l=hl)
        if solver.solve() != piqp.PIQP_SOLVED:
            self._solvers.pop(m)  # start the next solve from a fresh setup
            return np.zeros(3), False
        # Interior-point iterates sit a hair inside the box: clip onto it exactly.
        return np.minimum(np.maximum(solver.result.x[:3], -1.0), 1.0), True

    @staticmethod
    def fallback(rows_unit: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """Full-authority push along the (weighted) sum of the row normals, toward safety."""
        d = rows_unit.sum(axis=0) if weights is None else weights @ rows_unit
        n = np.abs(d).max()
        return d / n if n > 0 else np.zeros(3)


class ShieldCore:
    """Shield logic shared by the single and the batched wrapper (no env inside).

    :param config: the env's TunnelFlightConfig.
    :param layout: the env's ObsLayout.
    :param params: barrier parameters (same presets as MPC-CBF).
    :param penalty: reward penalty per unit of correction, >= 0.
    """

    def __init__(self, config: TunnelFlightConfig, layout: ObsLayout, params: BarrierParams,
                 penalty: float, horizons_s=DEFAULT_HORIZONS_S,
                 surface_margin_m: float = DEFAULT_SURFACE_MARGIN_M, lag_s: float | None = None,
                 rate_weight: float | None = None, hold_yaw: bool = True) -> None:
        h = np.asarray(horizons_s, dtype=float)
        if h.ndim != 1 or h.size < 1 or h.size > 10 or not np.all(np.isfinite(h)) or np.any(h < 0) or np.any(h > 2.0):
            raise ValueError(f"horizons_s must be 1 to 10 look-ahead times in [0, 2] s, got {horizons_s!r}")
        if not (isinstance(surface_margin_m, (int, float)) and math.isfinite(surface_margin_m)
                and 0 <= surface_margin_m <= 0.5):
            raise ValueError(f"surface_margin_m must be in [0, 0.5] m, got {surface_margin_m!r}")
        if not isinstance(params, BarrierParams):
            raise TypeError(f"params must be a BarrierParams, got {type(params).__name__}")
        if not (isinstance(penalty, (int, float)) and math.isfinite(penalty) and penalty >= 0):
            raise ValueError(f"penalty must be a finite number >= 0, got {penalty!r}")
        if params.accel_max_mps2 is None:
            # one braking authority for every barrier (the sphere's: what the inner loop
            # delivers in every direction less the disturbance bound). The per-surface
            # budgets of MPC-CBF (docs/controllers.md §4) made the shield's predicted
            # surface rows infeasible at the walls (measured: 5 of 16 Case III push
            # episodes ended in a wall); its rows are not covered by that argument.
            params = params.with_(accel_max_mps2=params.accel_max(config))  # raises if none is left
        self.env_config = config
        # The barriers read d_s from config.min_clearance_m: the shield keeps its margin
        # on top of the task's (the envelope moves with attitude faster than the rows see).
        self.config = dataclasses.replace(config, min_clearance_m=config.min_clearance_m + surface_margin_m)
        self.horizons_s = h
        case1 = barrier_kind(config) == "sphere" and params.sphere_form == "stopping"
        if lag_s is None:
            lag_s = CASE1_LAG_S if case1 else DEFAULT_LAG_S
        if rate_weight is None:
            rate_weight = CASE1_RATE_WEIGHT if case1 else DEFAULT_RATE_WEIGHT
        if not (isinstance(lag_s, (int, float)) and math.isfinite(lag_s) and 0 <= lag_s <= 1.0):
            raise ValueError(f"lag_s must be in [0, 1] s, got {lag_s!r}")
        self.lag_s = float(lag_s)
        if not (isinstance(rate_weight, (int, float)) and math.isfinite(rate_weight) and rate_weight >= 0):
            raise ValueError(f"rate_weight must be a finite number >= 0, got {rate_weight!r}")
        self.rate_weight = float(rate_weight)
        if not isinstance(hold_yaw, bool):
            raise ValueError(f"hold_yaw must be a bool, got {hold_yaw!r}")
        self.hold_yaw = hold_yaw
        self.surface_margin_m = float(surface_margin_m)
        self.layout = layout
        self.params = params
        self.penalty = float(penalty)
        self.scale = np.asarray(config.accel_limits, dtype=float)
        self.qp = ShieldQP(self.scale[:3])
        # Slice lookups cached once: ObsLayout rebuilds its dict on every [] (~1.7 us each).
        self.fast_layout = _CachedLayout(layout)
        self.lag_rows = case1
        if case1 and self.lag_s <= 0:
            raise ValueError(f"lag_s must be in (0, 1] s for the Case I lag-aware rows, got {lag_s!r}")
        # Compiled row paths (same numbers as predict_obs + cbf_rows / lagged_sphere_rows,
        # which stay the reference; measured: the NumPy versions cost ~50-60 us a step on
        # one observation, bench/shield_step.py). Scalars are fixed here once.
        L = self.fast_layout
        cfg = self.config
        self._euler_i = L["euler_rad"].start
        self._last_i = L["last_action"].start
        self._vel_i = L["vel_mps"].start
        self._sc = L["sphere_center_rel_m"]
        self._svel = L["sphere_vel_mps"]
        self._dist = params.disturbance(cfg) if params.robust else 0.0
        self._surf_args = None
        if case1:
            self._lag_args = (cfg.sphere_radius_m - params.radius_margin_m, params.stop_brake_mps2,
                              params.eps_m, params.stop_speed_eps_mps, params.stop_gamma, CASE1_HOLD_S,
                              self.lag_s, self._dist)
        elif barrier_kind(config) == "surface" and L["clearance_m"].stop - L["clearance_m"].start == 4:
            self._surf_args = (self.horizons_s, self.lag_s, self._vel_i, L["clearance_m"].start,
                               np.ascontiguousarray(SURFACE_NORMALS), params.surface_safe_distance(cfg),
                               params.surface_accel_max(cfg), params.eps_m, params.gamma, params.z, params.lam,
                               self._dist * float(np.linalg.norm(SURFACE_NORMALS[0])))

    def filter(self, obs: np.ndarray, action: np.ndarray):
        """Shielded actions for a batch.

        :param obs: (n, obs_dim) current observations.
        :param action: (n, 4) agent actions (any finite values; clipped like the env does).
        :return: (applied (n, 4) float32, intervened (n,), correction (n,), feasible (n,), slack (n,)).
        """
        action = np.asarray(action)
        if not np.isfinite(action).all():
            bad = ~np.isfinite(action)
            raise ValueError(f"action has NaN or inf at entries {np.argwhere(bad).tolist()}: {action}")
        a0 = np.clip(action.astype(np.float64), -1.0, 1.0)
        n = action.shape[0]
        obs = np.asarray(obs, dtype=float).reshape(n, -1)
        u0 = np.ascontiguousarray(a0[:, :3] * self.scale[:3])
        if self.lag_rows:
            lag_state = self._lag_state(obs)
            A, b = self._lag_rows(lag_state, u0)
        elif self._surf_args is not None:
            acc = np.empty((n, 3))
            attitude_accel_batch(obs, self._euler_i, self._last_i + 2, self.config.gravity_mps2,
                                 self.config.accel_limit_z_mps2, acc)
            A = np.empty((n, self.horizons_s.size * 4, 3))
            b = np.empty((n, self.horizons_s.size * 4))
            predicted_surface_rows_batch(obs, acc, *self._surf_args, A, b)
        else:
            pred = predict_obs(obs, self.fast_layout, self.config, self.horizons_s, self.lag_s)
            A, b = cbf_rows(pred, self.fast_layout, self.config, self.params)  # (n, K, m, 3), (n, K, m)
            A = A.reshape(n, -1, 3)
            b = b.reshape(n, -1)
        violated = np.empty(n, dtype=bool)
        _rows_violated(A, b, u0, ROW_TOL, violated)
        applied = a0.astype(np.float32)  # clipped first: a finite 1e300 must not become inf
        correction = np.zeros(n)
        feasible = np.ones(n, dtype=bool)
        slack = np.zeros(n)
        for i in np.flatnonzero(violated):
            a_prev = obs[i, self._last_i:self._last_i + 3].copy()
            Ai, bi = A[i], b[i]
            if self.lag_rows:
                state_i = [x[i:i + 1] for x in lag_state]
                # Linearise the Case I row at the QP's target (a0 + mu a_prev) / (1 + mu),
                # nearer the answer than a0 (fewer re-linearisations; measured).
                t = np.minimum(np.maximum((a0[i, :3] + self.rate_weight * a_prev) / (1.0 + self.rate_weight),
                                          -1.0), 1.0)
                Ai, bi = (x[0] for x in self._lag_rows(state_i, (t * self.scale[:3])[None]))
            a_xyz, s, ok = self.qp.solve(a0[i, :3], Ai, bi, a_prev, self.rate_weight)
            for _ in range(RELINEARISE if self.lag_rows else 0):
                # The Case I row is linearised at the agent's action: re-linearise at the
                # answer and solve again while the exact (nonlinear) condition misses.
                u_xyz = a_xyz * self.scale[:3]
                Ai, bi = self._lag_rows(state_i, u_xyz[None])
                if Ai[0, 0] @ u_xyz >= bi[0, 0] - ROW_TOL:
                    break
                a_xyz, s, ok = self.qp.solve(a0[i, :3], Ai[0], bi[0], a_prev, self.rate_weight)
            new = a0[i].copy()
            new[:3] = a_xyz
            if self.hold_yaw:
                new[3] = 0.0
            applied[i] = new.astype(np.float32)
            correction[i] = float(np.linalg.norm(new - a0[i]))
            feasible[i] = ok and s <= SLACK_TOL
            slack[i] = s
        return applied, violated, correction, feasible, slack


    def _lag_state(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Case I: (q, w, present acceleration) from the observations, each (n, 3)."""
        q = np.ascontiguousarray(-obs[:, self._sc])
        w = np.ascontiguousarray(obs[:, self._vel_i:self._vel_i + 3] - obs[:, self._svel])
        acc = np.empty((obs.shape[0], 3))
        attitude_accel_batch(obs, self._euler_i, self._last_i + 2, self.config.gravity_mps2,
                             self.config.accel_limit_z_mps2, acc)
        return q, w, acc

    def _lag_rows(self, lag_state, u_ref: np.ndarray):
        """Case I rows (n, 1, 3), (n, 1): barriers.lagged_sphere_rows linearised at u_ref."""
        # The kernel behind barriers.lagged_sphere_rows, called directly (its argument
        # checks and conversions were done once in __init__).
        q, w, acc = lag_state
        n = q.shape[0]
        A, b, value = np.empty((n, 1, 3)), np.empty((n, 1)), np.empty(n)
        _lagged_rows_batch(q, w, acc, np.ascontiguousarray(u_ref, dtype=float), *self._lag_args,
                           A.reshape(n, 3), b.reshape(n), value)
        return A, b


class _CachedLayout:
    """ObsLayout's ``[]`` with the slices computed once (duck-typed for barriers)."""

    def __init__(self, layout: ObsLayout) -> None:
        self._slices = dict(layout.slices)
        self.lookahead_steps = layout.lookahead_steps
        self.size = layout.size

    def __getitem__(self, name: str) -> slice:
        return self._slices[name]


class CBFShield(gym.Wrapper):
    """Gymnasium wrapper applying the CBF safety filter to every action.

    :param env: a TunnelFlight env (``gym.make("TunnelFlight-v0", ...)``, any wrappers).
    :param params: barrier parameters; ``shield_params()`` (``BarrierParams.default()``
        with eps_m = 0.1 m, robust rows) unless given.
    :param penalty: reward penalty per unit of correction (action units), >= 0; 0 = none.
    :param horizons_s: look-ahead times of the rows, 1 to 10 values in [0, 2] s.
    :param surface_margin_m: extra clearance kept by the surface barriers, [0, 0.5] m.
    :param lag_s: time the present acceleration is held in the prediction, [0, 1] s
        (Case I: the first-order lag constant, (0, 1] s). None: 0.2 s.
    :param rate_weight: weight mu of |a - last_action|^2 in the QP when it intervenes,
        >= 0 (0 = the pure nearest action). None: 1, Case I 5.
    :param hold_yaw: when it intervenes, also set the yaw command to 0 (default True).
    """

    def __init__(self, env: gym.Env, params: BarrierParams | None = None, penalty: float = 0.0,
                 horizons_s=DEFAULT_HORIZONS_S, surface_margin_m: float = DEFAULT_SURFACE_MARGIN_M,
                 lag_s: float | None = None, rate_weight: float | None = None,
                 hold_yaw: bool = True):
        super().__init__(env)
        base = env.unwrapped
        for attr in ("config", "obs_layout"):
            if not hasattr(base, attr):
                raise TypeError(f"CBFShield needs a TunnelFlight env (with .{attr}), got {base!r}")
        self.core = ShieldCore(base.config, base.obs_layout, params or shield_params(), penalty,
                               horizons_s, surface_margin_m, lag_s, rate_weight, hold_yaw)
        self._obs: np.ndarray | None = None

    @property
    def params(self) -> BarrierParams:
        return self.core.params

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        act = np.asarray(action)
        if act.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {act.shape}")
        applied, hit, corr, ok, slack = self.core.filter(self._obs[None], act[None])
        # Identity: the agent's own object goes on when no condition binds.
        out = applied[0] if hit[0] else action
        obs, reward, terminated, truncated, info = self.env.step(out)
        self._obs = obs
        # NumPy scalars, as every other info value (clients that batch infos read .dtype)
        info["shield_intervened"] = np.bool_(hit[0])
        info["shield_correction"] = np.float64(corr[0])
        info["shield_feasible"] = np.bool_(ok[0])
        info["shield_slack"] = np.float64(slack[0])
        # what the env applies: clipped (a finite 1e300 must not be cast to inf)
        info["shield_action"] = np.clip(np.asarray(out, dtype=np.float64), -1.0, 1.0).astype(np.float32)
        if self.core.penalty:
            reward = float(reward) - self.core.penalty * float(corr[0])
        return obs, reward, terminated, truncated, info


class CBFShieldVector(gym.vector.VectorWrapper):
    """The shield for the native vector env (``gym.make_vec(..., "vector_entry_point")``).

    Same QP per sub-env (only those whose action violates a row are solved). ``info``
    carries the shield keys as arrays of length ``num_envs`` with Gymnasium's ``_key``
    masks. Sub-envs that autoreset this step (``AutoresetMode.NEXT_STEP``) ignore their
    action, so the shield passes it through and reports no intervention there.

    :param env: a TunnelFlight vector env.
    :param params, penalty, horizons_s, surface_margin_m, lag_s, rate_weight, hold_yaw: as CBFShield.
    """

    def __init__(self, env: gym.vector.VectorEnv, params: BarrierParams | None = None,
                 penalty: float = 0.0, horizons_s=DEFAULT_HORIZONS_S,
                 surface_margin_m: float = DEFAULT_SURFACE_MARGIN_M, lag_s: float | None = None,
                 rate_weight: float | None = None, hold_yaw: bool = True):
        super().__init__(env)
        base = env.unwrapped
        config = getattr(base, "config", None)
        layout = getattr(base, "obs_layout", None)
        if config is None or layout is None:
            raise TypeError(f"CBFShieldVector needs a TunnelFlight vector env (.config, .obs_layout), got {base!r}")
        self.core = ShieldCore(config, layout, params or shield_params(), penalty,
                               horizons_s, surface_margin_m, lag_s, rate_weight, hold_yaw)
        self._obs: np.ndarray | None = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        self._next_step_reset = mode == gym.vector.AutoresetMode.NEXT_STEP

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = np.array(obs, copy=True)
        self._autoreset[:] = False
        return obs, info

    def step(self, actions):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        acts = np.asarray(actions)
        if acts.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {acts.shape}")
        applied, hit, corr, ok, slack = self.core.filter(self._obs, acts)
        skip = self._autoreset
        hit = hit & ~skip
        applied[skip] = acts[skip]
        corr[skip], ok[skip], slack[skip] = 0.0, True, 0.0
        out = np.where(hit[:, None], applied, np.clip(acts.astype(np.float64), -1.0, 1.0).astype(np.float32))
        obs, reward, terminated, truncated, info = self.env.step(out)
        self._obs = np.array(obs, copy=True)
        if self._next_step_reset:
            self._autoreset = np.logical_or(terminated, truncated)
        mask = np.ones(self.num_envs, dtype=bool)
        for key, value in (("shield_intervened", hit), ("shield_correction", corr),
                           ("shield_feasible", ok), ("shield_slack", slack), ("shield_action", out)):
            info[key] = value
            info["_" + key] = mask
        if self.core.penalty:
            reward = np.asarray(reward, dtype=float) - self.core.penalty * corr
        return obs, reward, terminated, truncated, info
