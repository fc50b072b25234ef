"""Gymnasium wrappers that put the certificate filter between any policy and the env.

    import gymnasium as gym, tunnel_env
    from tunnel_env.shield import CBFShield
    env = CBFShield(gym.make("TunnelFlight-v1", task="proximity"))

Each step the agent's action goes through ``certificate.filter_batch``; the env receives
the filtered one. ``info`` gains ``shield_intervened`` (the applied action differs from
the clipped agent's action), ``shield_certified`` (the applied action is certified: see
docs/shield.md for what that guarantees), ``shield_correction`` (|applied - clipped
action|, action units) and ``shield_action`` (the applied action, float32).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from tunnel_env.safety.certificate import (
    advance_yaw_ref_batch,
    filter_batch,
    filter_batch_parallel,
    obs_index,
)
from tunnel_env.safety.model import (
    ShieldParams,
    build_model,
    hover_inside_margin,
    unmeasured_fields,
)

# Batches at least this large use the parallel kernel: it hands out blocks of 16 rows, so a
# smaller batch would run on one thread anyway (measured on 2 cores: 32 rows 1.9x faster
# than the serial kernel, 16 rows no faster).
PARALLEL_MIN_BATCH = 32

INFO_KEYS = ("shield_intervened", "shield_certified", "shield_correction", "shield_action")


class ShieldFilter:
    """The filter for one config and observation layout: ``filter(obs, actions)`` on batches.

    :param config: the env's ``TunnelFlightConfig``. :param layout: its ``ObsLayout``.
    :param params: ``ShieldParams`` (defaults when None).
    """

    def __init__(self, config, layout, params: ShieldParams | None = None) -> None:
        if params is not None and not isinstance(params, ShieldParams):
            raise TypeError(f"params must be a ShieldParams, got {type(params).__name__}")
        self.params = params or ShieldParams()
        self.config = config
        self.model = build_model(config, self.params)
        self.obs_index = obs_index(layout)
        if config.task == "hover" and hover_inside_margin(config, self.model):
            gym.logger.warn(f"hover_clearance_m={config.hover_clearance_m} puts the hover reference inside the "
                            "shield's limits (safe distance, worst envelope and margins): it holds the vehicle "
                            "further out, and steps from the start may be uncertified")
        changed = unmeasured_fields(config)
        if changed:
            gym.logger.warn(f"the CBF shield's safety counts were measured at the default {changed}; "
                            "with these values its model still applies but its claims are not measured "
                            "(docs/shield.md, Known limits)")

    def filter(self, obs: np.ndarray, actions: np.ndarray, yaw_ref: np.ndarray | None = None):
        """Filter a batch.

        :param obs: (n, obs_dim) observations. :param actions: (n, 4) finite actions.
        :param yaw_ref: (n, 2) the inner loop's yaw-rate reference (rad/s) and yaw reference
            (rad): :meth:`reset_yaw_ref` at reset, :meth:`advance_yaw_ref` after each step.
            None: at rest with the present yaw.
        :return: (applied (n, 4) float32, intervened (n,) bool, certified (n,) bool,
            correction (n,) float64).
        :raises ValueError: NaN or inf in ``actions`` (the env refuses them too).
        """
        obs = np.ascontiguousarray(obs, dtype=np.float64)
        acts = np.ascontiguousarray(actions, dtype=np.float64)
        if not np.all(np.isfinite(acts)):
            rows, cols = np.nonzero(~np.isfinite(acts))
            raise ValueError(f"action entries {sorted(set(cols.tolist()))} of rows "
                             f"{sorted(set(rows.tolist()))[:8]} are NaN or inf")
        n = obs.shape[0]
        applied = np.empty((n, 4))
        hit = np.empty(n, dtype=np.bool_)
        cert = np.empty(n, dtype=np.bool_)
        corr = np.empty(n)
        yr = self.reset_yaw_ref(obs) if yaw_ref is None else np.ascontiguousarray(yaw_ref, dtype=np.float64)
        kernel = filter_batch_parallel if n >= PARALLEL_MIN_BATCH else filter_batch
        kernel(obs, acts, yr, self.obs_index, self.model, applied, hit, cert, corr)
        return applied.astype(np.float32), hit, cert, corr

    def reset_yaw_ref(self, obs: np.ndarray) -> np.ndarray:
        """(n, 2) yaw references at reset: at rest, at the present yaw."""
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        out = np.zeros((obs.shape[0], 2))
        out[:, 1] = obs[:, self.obs_index[2] + 2]
        return out

    def advance_yaw_ref(self, yaw_ref: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """The yaw references after one control period of the applied actions (the inner
        loop integrates the yaw-acceleration command into the yaw-rate reference, clipped at
        yaw_rate_limit, and that into the yaw reference)."""
        c = self.config
        out = np.empty_like(yaw_ref)
        advance_yaw_ref_batch(yaw_ref, applied, c.yaw_accel_limit_radps2, c.yaw_rate_limit_radps,
                              c.control_dt_s, out)
        return out


def _filter_for(env, params, who: str) -> ShieldFilter:
    base = env.unwrapped
    inner = env
    while inner is not base:  # the shield reads the env's observation and certifies its action
        if isinstance(inner, (gym.ObservationWrapper, gym.vector.VectorObservationWrapper)) or \
                inner.observation_space != base.observation_space:
            raise TypeError(f"{who} must wrap the TunnelFlight env below any observation wrapper "
                            f"(it reads the observation by its layout); found {type(inner).__name__} "
                            "inside: put it outside the shield")
        if isinstance(inner, (gym.ActionWrapper, gym.vector.VectorActionWrapper)) or \
                inner.action_space != base.action_space:
            raise TypeError(f"{who} must wrap the TunnelFlight env below any action wrapper (the "
                            f"action it certifies must be the one the env runs); found "
                            f"{type(inner).__name__} inside: put it outside the shield")
        inner = inner.env
    config, layout = getattr(base, "config", None), getattr(base, "obs_layout", None)
    if config is None or layout is None:
        raise TypeError(f"{who} needs a TunnelFlight env (with .config and .obs_layout), got {base!r}")
    return ShieldFilter(config, layout, params)


PENALTY_MODES = ("subtract", "scale")


def _check_penalty(penalty, mode: str) -> float:
    if isinstance(penalty, bool) or not isinstance(penalty, (int, float, np.floating, np.integer)) \
            or not np.isfinite(penalty) or penalty < 0:
        raise ValueError(f"penalty must be a finite number >= 0, got {penalty!r}")
    if mode not in PENALTY_MODES:
        raise ValueError(f"penalty_mode must be one of {PENALTY_MODES}, got {mode!r}")
    return float(penalty)


def penalised(reward, corr, penalty: float, mode: str):
    """The reward after the shield's penalty for a correction ``corr`` (action units):
    ``subtract``: reward - penalty * corr; ``scale``: reward * max(0, 1 - penalty * corr),
    which keeps a non-negative reward non-negative, so that ending an episode never pays."""
    if mode == "scale":
        return reward * np.maximum(0.0, 1.0 - penalty * corr)
    return reward - penalty * corr


class CBFShield(gym.Wrapper):
    """The shield around a single TunnelFlight env.

    :param env: a TunnelFlight env (``gym.make("TunnelFlight-v1", ...)``, any wrappers).
    :param params: ``ShieldParams`` (the defaults of docs/shield.md when None).
    :param penalty: reward penalty per unit of correction (action units), >= 0.
    :param penalty_mode: how it applies (``penalised``): "subtract" (reward - penalty *
        correction) or "scale" (reward * max(0, 1 - penalty * correction)).
    """

    def __init__(self, env: gym.Env, params: ShieldParams | None = None, penalty: float = 0.0,
                 penalty_mode: str = "subtract"):
        super().__init__(env)
        self.core = _filter_for(env, params, "CBFShield")
        self.penalty = _check_penalty(penalty, penalty_mode)
        self.penalty_mode = penalty_mode
        self._obs: np.ndarray | None = None
        self._yaw_ref = np.zeros((1, 2))

    @property
    def params(self) -> ShieldParams:
        return self.core.params

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = np.asarray(obs)
        self._yaw_ref = self.core.reset_yaw_ref(self._obs[None])
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        act = np.asarray(action)
        if act.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {act.shape}")
        applied, hit, cert, corr = self.core.filter(self._obs[None], act[None], self._yaw_ref)
        self._yaw_ref = self.core.advance_yaw_ref(self._yaw_ref, applied)
        out = applied[0] if hit[0] else action  # the agent's own object when nothing binds
        obs, reward, terminated, truncated, info = self.env.step(out)
        self._obs = np.asarray(obs)
        info["shield_intervened"] = np.bool_(hit[0])
        info["shield_certified"] = np.bool_(cert[0])
        info["shield_correction"] = np.float64(corr[0])
        info["shield_action"] = applied[0]
        if self.penalty:
            reward = float(penalised(float(reward), float(corr[0]), self.penalty, self.penalty_mode))
        return obs, reward, terminated, truncated, info


class CBFShieldVector(gym.vector.VectorWrapper):
    """The shield for the native vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``).

    One compiled call filters the whole batch. ``info`` carries the shield keys as arrays
    of length ``num_envs`` with Gymnasium's ``_key`` masks. Sub-envs that autoreset this
    step (``AutoresetMode.NEXT_STEP``) ignore their action; the shield passes it through
    and reports no intervention and an uncertified step there (it did not check the state
    the sub-env resets into).

    :param env: a TunnelFlight vector env. :param params, penalty, penalty_mode: as CBFShield.
    """

    def __init__(self, env: gym.vector.VectorEnv, params: ShieldParams | None = None,
                 penalty: float = 0.0, penalty_mode: str = "subtract"):
        super().__init__(env)
        self.core = _filter_for(env, params, "CBFShieldVector")
        self.penalty = _check_penalty(penalty, penalty_mode)
        self.penalty_mode = penalty_mode
        self._obs: np.ndarray | None = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        self._next_step_reset = mode == gym.vector.AutoresetMode.NEXT_STEP
        self._mask = np.ones(self.num_envs, dtype=bool)
        self._yaw_ref = np.zeros((self.num_envs, 2))

    @property
    def params(self) -> ShieldParams:
        return self.core.params

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = np.array(obs, copy=True)
        self._autoreset[:] = False
        self._yaw_ref = self.core.reset_yaw_ref(self._obs)
        return obs, info

    def step(self, actions):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        acts = np.asarray(actions)
        if acts.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {acts.shape}")
        skip = self._autoreset
        applied, hit, cert, corr = self.core.filter(self._obs, acts, self._yaw_ref)
        if skip.any():  # these sub-envs reset during this step and ignore their action
            applied[skip] = np.clip(acts[skip], -1.0, 1.0)
            hit[skip], cert[skip], corr[skip] = False, False, 0.0
        self._yaw_ref = self.core.advance_yaw_ref(self._yaw_ref, applied)
        out = np.where(hit[:, None], applied, acts) if hit.any() else acts
        obs, reward, terminated, truncated, info = self.env.step(out)
        self._obs = np.array(obs, copy=True)
        if skip.any():
            self._yaw_ref[skip] = self.core.reset_yaw_ref(self._obs[skip])
        done = np.logical_or(terminated, truncated)
        if self._next_step_reset:
            self._autoreset = done
        elif done.any():  # same-step autoreset: these rows already hold the reset observation
            self._yaw_ref[done] = self.core.reset_yaw_ref(self._obs[done])
        for key, value in zip(INFO_KEYS, (hit, cert, corr, applied), strict=True):
            info[key] = value
            info["_" + key] = self._mask
        if self.penalty:
            reward = penalised(np.asarray(reward, dtype=float), corr, self.penalty, self.penalty_mode)
        return obs, reward, terminated, truncated, info
