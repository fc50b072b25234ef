"""The paper's controllers as policies with the stable-baselines3 call shape."""

from __future__ import annotations

import time

import numpy as np

from tunnel_env.config import TunnelFlightConfig
from tunnelflight.baselines.fallback import braking_action, shifted_plan_is_safe
from tunnelflight.baselines.names import CONTROLLERS, SOLVERS
from tunnelflight.baselines.presets import MPCParams
from tunnelflight.baselines.problem import MPCProblem
from tunnelflight.baselines.qp import QPSolver
from tunnelflight.baselines.slsqp import SLSQPSolver


class MPCPolicy:
    """Naive MPC, MPC-HC or MPC-CBF reading only the observation.

    ``predict(obs)`` accepts one observation (obs_dim,) or a batch (n_envs, obs_dim)
    (one plan per env, so ``evaluate_policy`` on a vector env works) and returns the
    action ``u / accel_limits`` in [-1, 1] as float32.

    ``diagnostics`` is a list with one dict per solve: ``status``, ``iterations``,
    ``solve_time_s`` (solver plus fallback), ``max_slack`` (largest violation of a
    safety row, 0 when all are met), ``fallback`` (None, "shifted" or "brake"),
    ``h_min`` (smallest barrier value at the current state, NaN for naive MPC),
    ``cost``. ``reset()`` drops the plans (inputs restart at zero, Table II) and
    keeps the diagnostics; ``clear_diagnostics()`` empties them.

    :param config: the environment's config (``env.unwrapped.config``).
    :param controller: "naive_mpc", "mpc_hc" or "mpc_cbf".
    :param params: MPC parameters (see tunnelflight.baselines.presets).
    :param solver: "qp" (PIQP fast path) or "slsqp" (SciPy, the paper's path).
    :param record: keep per-solve diagnostics (True) or only the last one.
    """

    def __init__(self, config: TunnelFlightConfig, controller: str, params: MPCParams,
                 solver: str = "qp", record: bool = True):
        if controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        if not isinstance(config, TunnelFlightConfig):
            raise ValueError(f"config must be a TunnelFlightConfig, got {type(config).__name__}")
        if config.lookahead_steps < params.horizon_steps:
            raise ValueError(
                f"config.lookahead_steps ({config.lookahead_steps}) must be >= the MPC horizon "
                f"horizon_steps ({params.horizon_steps}): the observation carries the reference"
            )
        self.config, self.controller, self.params, self.solver_name = config, controller, params, solver
        self.problem = MPCProblem(config, params, controller)
        self.layout = self.problem.layout
        self.solver = QPSolver(self.problem) if solver == "qp" else SLSQPSolver(self.problem)
        self.record = record
        self.diagnostics: list[dict] = []
        self.last_diagnostics: dict | None = None
        self._plans: list[np.ndarray] = []
        self._limits = np.asarray(config.accel_limits, dtype=float)

    # ---- SB3 call shape --------------------------------------------------------------
    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """:return: (action (4,) or (n, 4) float32 in [-1, 1], state unchanged)."""
        obs = np.asarray(observation, dtype=float)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        if batch.ndim != 2 or batch.shape[1] != self.layout.size:
            raise ValueError(
                f"observation must have shape ({self.layout.size},) or (n_envs, {self.layout.size}), "
                f"got {np.shape(observation)}"
            )
        n = batch.shape[0]
        if len(self._plans) != n:
            self._plans = [np.zeros(self.problem.nu) for _ in range(n)]
        if episode_start is not None:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), (n,))
            for i in np.flatnonzero(starts):
                self._plans[i] = np.zeros(self.problem.nu)
        actions = np.empty((n, 4), dtype=np.float32)
        for i in range(n):
            u, self._plans[i] = self._act(batch[i], self._plans[i])
            actions[i] = np.clip(u / self._limits, -1.0, 1.0)
        return (actions[0] if single else actions), state

    def reset(self) -> None:
        self._plans = []

    def clear_diagnostics(self) -> None:
        self.diagnostics = []
        self.last_diagnostics = None

    # ---- one control step --------------------------------------------------------------
    def solve(self, obs: np.ndarray, U_prev: np.ndarray) -> tuple[np.ndarray, dict]:
        """Solve the MPC at one observation from the previous plan. Returns (plan U, diag)."""
        pr = self.problem
        t0 = time.perf_counter()
        if not np.all(np.isfinite(obs)):
            bad = np.flatnonzero(~np.isfinite(obs)).tolist()
            raise ValueError(f"observation has NaN/inf at indices {bad}")
        U_lin = pr.shift(U_prev)
        pr.set_state(obs, U_lin)
        fallback = None
        try:
            U, info = self.solver.solve(U_lin)
        except Exception as exc:  # a solver crash must not end the episode: fall back
            U, info = U_lin, {"status": f"error: {exc!r}", "ok": False, "iterations": 0,
                              "max_slack": np.inf}
        if (info["ok"] and self.controller == "mpc_hc" and self.params.hc_slack_is_infeasible
                and info["max_slack"] > self.params.row_tol):
            # the paper's hard constraint cannot be met: an infeasible solve, as on
            # the SLSQP path, not a least-violating plan (those ended in the walls, see
            # docs/controllers.md "MPC-HC in Case I")
            info = {**info, "ok": False, "status": f"infeasible (needs slack {info['max_slack']:.3g})"}
        if not info["ok"]:
            if shifted_plan_is_safe(pr, U_lin):
                U, fallback = U_lin, "shifted"
            else:
                U = U_lin.copy()
                Um = U.reshape(4, pr.N)
                Um[:, 0] = braking_action(pr)
                fallback = "brake"
        h = pr.h_now()
        diag = {
            "status": info["status"],
            "iterations": info["iterations"],
            "solve_time_s": time.perf_counter() - t0,
            "max_slack": float(info["max_slack"]),
            "fallback": fallback,
            "h_min": float(h.min()) if h.size else float("nan"),
            "cost": pr.cost(U)[0],
        }
        return U, diag

    def _act(self, obs: np.ndarray, U_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        U, diag = self.solve(obs, U_prev)
        self.last_diagnostics = diag
        if self.record:
            self.diagnostics.append(diag)
        return self.problem.first_input(U), U
