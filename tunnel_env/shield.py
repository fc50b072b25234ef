"""The CBF shield: the smallest change to any policy's action that satisfies the barrier
conditions at the current state (DESIGN.md §8).

    import gymnasium as gym, tunnel_env
    from tunnel_env.shield import CBFShield
    env = CBFShield(gym.make("TunnelFlight-v0", task="proximity"))

Each step, with a0 the agent's action clipped to [-1, 1] and L = config.accel_limits,
the rows ``A u >= b`` of ``tunnel_env.barriers.cbf_rows`` (the same code MPC-CBF uses;
u = world acceleration in m/s^2 = L[:3] * a[:3]) are checked at the current
observation. If a0 satisfies every row, the agent's action is passed on unchanged
(bit for bit: the shield is the identity wherever no condition binds). Otherwise
the shield solves, with PIQP,

    min_{a, s}  |a_xyz - a0_xyz|^2 + w1 sum(s) + w2 |s|^2
    s.t.        (A_i L / |A_i L|) . a_xyz + s_i >= b_i / |A_i L|,   -1 <= a <= 1,  s >= 0

Metric: Euclidean in the action space (each axis scaled by its acceleration limit;
with the default equal xy and z limits this is also Euclidean in m/s^2). Rows are
normalised so the slack ``s`` is comparable across rows (unit: action units along
the row normal). The yaw entry is never touched (no barrier depends on it). The
slack is an exact (L1) penalty, w1 = SLACK_WEIGHT: it is zero whenever some action
within the input bounds satisfies every row, and when none does the solver
minimises the total violation first (``shield_feasible`` False, ``shield_slack`` the
largest remaining violation of the applied action). If the solver fails (never seen;
guarded anyway), the shield does not pass the agent's action on as if it were safe:
it applies the full-authority push along the sum of the row normals and reports
``shield_feasible = False``.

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

import math

import gymnasium as gym
import numpy as np
import piqp

from tunnel_env.barriers import BarrierParams, cbf_rows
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


class ShieldQP:
    """The projection QP for one env, PIQP dense solver, set up per call.

    Setting the solver up anew each call measured faster than ``update`` for this
    size (about 25 us against 54 us per solve, PIQP 0.7; bench/shield_step.py).
    Matrices are preallocated per row count and filled in place.

    :param accel_limits: (3,) scale from action to m/s^2 for x, y, z.
    """

    def __init__(self, accel_limits) -> None:
        self.scale = np.asarray(accel_limits, dtype=float)[:3]
        self._cache: dict[int, tuple] = {}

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

    def solve(self, a0_xyz: np.ndarray, A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """Project ``a0_xyz`` onto {a : A (L a) >= b} within [-1, 1]^3 (L1 slack if empty).

        :param a0_xyz: (3,) clipped agent action (x, y, z entries).
        :param A: (m, 3) rows in m/s^2 (from cbf_rows).
        :param b: (m,) right-hand sides.
        :return: (a_xyz in [-1, 1]^3, largest remaining row violation in action units,
            solver succeeded).
        """
        m = A.shape[0]
        P, c, G, hu, lb, ub = self._buffers(m)
        rows = A * self.scale  # rows in action units
        norms = np.sqrt(np.einsum("mi,mi->m", rows, rows))
        norms[norms < 1e-12] = 1.0
        rows /= norms[:, None]
        hl = b / norms
        G[:, :3] = rows
        c[:3] = -2.0 * a0_xyz
        solver = piqp.DenseSolver()
        solver.settings.verbose = False
        solver.setup(P, c, None, None, G, hl, hu, lb, ub)
        ok = solver.solve() == piqp.PIQP_SOLVED
        if ok:
            # Interior-point iterates sit a hair inside the box: clip onto it exactly.
            a = np.clip(solver.result.x[:3], -1.0, 1.0)
        else:
            a = self.fallback(rows)
        # Judge the applied action itself, not the solver's slack variables.
        violation = float(np.max(hl - rows @ a, initial=0.0))
        return a, max(violation, 0.0), ok

    @staticmethod
    def fallback(rows_unit: np.ndarray) -> np.ndarray:
        """Full-authority push along the summed row normals (toward the safe set)."""
        d = rows_unit.sum(axis=0)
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
                 penalty: float) -> None:
        if not isinstance(params, BarrierParams):
            raise TypeError(f"params must be a BarrierParams, got {type(params).__name__}")
        if not (isinstance(penalty, (int, float)) and math.isfinite(penalty) and penalty >= 0):
            raise ValueError(f"penalty must be a finite number >= 0, got {penalty!r}")
        params.accel_max(config)  # raises now if the limits cannot beat the disturbance
        self.config = config
        self.layout = layout
        self.params = params
        self.penalty = float(penalty)
        self.scale = np.asarray(config.accel_limits, dtype=float)
        self.qp = ShieldQP(self.scale[:3])
        # Slice lookups cached once: ObsLayout rebuilds its dict on every [] (~1.7 us each).
        self.fast_layout = _CachedLayout(layout)

    def filter(self, obs: np.ndarray, action: np.ndarray):
        """Shielded actions for a batch.

        :param obs: (n, obs_dim) current observations.
        :param action: (n, 4) agent actions (any finite values; clipped like the env does).
        :return: (applied (n, 4) float32, intervened (n,), correction (n,), feasible (n,), slack (n,)).
        """
        action = np.asarray(action)
        bad = ~np.isfinite(action)
        if bad.any():
            raise ValueError(f"action has NaN or inf at entries {np.argwhere(bad).tolist()}: {action}")
        a0 = np.clip(action.astype(np.float64), -1.0, 1.0)
        A, b = cbf_rows(obs, self.fast_layout, self.config, self.params)  # (n, m, 3), (n, m)
        lhs = np.einsum("nmi,ni->nm", A, a0[:, :3] * self.scale[:3])
        violated = (lhs < b - ROW_TOL).any(axis=1)
        n = action.shape[0]
        applied = action.astype(np.float32, copy=True)
        correction = np.zeros(n)
        feasible = np.ones(n, dtype=bool)
        slack = np.zeros(n)
        for i in np.flatnonzero(violated):
            a_xyz, s, ok = self.qp.solve(a0[i, :3], A[i], b[i])
            new = a0[i].copy()
            new[:3] = a_xyz
            applied[i] = new.astype(np.float32)
            correction[i] = float(np.linalg.norm(new - a0[i]))
            feasible[i] = ok and s <= SLACK_TOL
            slack[i] = s
        return applied, violated, correction, feasible, slack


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
    :param params: barrier parameters; ``BarrierParams.default()`` (robust rows) unless given.
    :param penalty: reward penalty per unit of correction (action units), >= 0; 0 = none.
    """

    def __init__(self, env: gym.Env, params: BarrierParams | None = None, penalty: float = 0.0):
        super().__init__(env)
        base = env.unwrapped
        for attr in ("config", "obs_layout"):
            if not hasattr(base, attr):
                raise TypeError(f"CBFShield needs a TunnelFlight env (with .{attr}), got {base!r}")
        self.core = ShieldCore(base.config, base.obs_layout, params or BarrierParams.default(), penalty)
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
        info["shield_intervened"] = bool(hit[0])
        info["shield_correction"] = float(corr[0])
        info["shield_feasible"] = bool(ok[0])
        info["shield_slack"] = float(slack[0])
        info["shield_action"] = np.asarray(out, dtype=np.float32)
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
    :param params: barrier parameters (default ``BarrierParams.default()``).
    :param penalty: reward penalty per unit of correction, >= 0.
    """

    def __init__(self, env: gym.vector.VectorEnv, params: BarrierParams | None = None,
                 penalty: float = 0.0):
        super().__init__(env)
        base = env.unwrapped
        config = getattr(base, "config", None)
        layout = getattr(base, "obs_layout", None)
        if config is None or layout is None:
            raise TypeError(f"CBFShieldVector needs a TunnelFlight vector env (.config, .obs_layout), got {base!r}")
        self.core = ShieldCore(config, layout, params or BarrierParams.default(), penalty)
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
        out = np.where(hit[:, None], applied, acts.astype(np.float32))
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
