"""Native batched TunnelFlight: N envs advanced by one parallel numba call per step.

    envs = gym.make_vec("TunnelFlight-v1", num_envs=4096, vectorization_mode="vector_entry_point")

Sub-env i reset with ``seed`` uses ``seed + i`` and then equals a single
``TunnelFlightEnv`` reset with ``seed + i`` bit for bit (same kernel, same draws: the
in-step noise is counter-based, so nothing is drawn per step in Python). Autoreset is
Gymnasium's default NEXT_STEP: the step after a sub-env ends returns its reset
observation, reward 0 and no flags, ignoring its action. Truncation happens after
``max_episode_steps`` (passed by ``gym.make_vec`` from the registration: 1000).
Infos follow the vector convention: arrays over envs plus ``"_key"`` masks.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from tunnel_env import dynamics as dyn
from tunnel_env.config import TunnelFlightConfig
from tunnel_env.env import draw_episode, fix_task, observation_bound
from tunnel_env.info import I_REWARD, I_TERM, INFO_SIZE, build_infos, info_fields
from tunnel_env.layout import ObsLayout
from tunnel_env.params import pack_params
from tunnel_env.scenarios import REF_SIZE
from tunnel_env.state import STATE_SIZE, check_state

# Below this many envs the serial kernel is used: thread wake-up and barrier costs exceed
# the work (bench/env_step.py: 1 env took ~875 us CPU per step on the parallel kernel).
# From 32 envs the parallel kernel was not slower alone and 8-20 % faster behind the
# shield, whose kernel wakes the threads first (bench/vector_parallel_threshold.py, 2 cores).
PARALLEL_MIN_ENVS = 32


class TunnelFlightVectorEnv(VectorEnv):
    """Batched TunnelFlight-v1 (see ``TunnelFlightEnv`` for the task and interface).

    :param num_envs: number of sub-envs (>= 1).
    :param max_episode_steps: truncation length in control steps (>= 1), or None for none.
    :param render_mode: None or "rgb_array" (one frame per sub-env).
    :param kwargs: ``TunnelFlightConfig`` fields.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10,
                "autoreset_mode": AutoresetMode.NEXT_STEP}
    fixed_task: str | None = None  # set by the per-task ids' subclasses below
    env_id = "TunnelFlight-v1"
    _info_fields = info_fields()  # every info key (a subclass may build fewer)

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = 1000,
                 render_mode: str | None = None, **kwargs: Any) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if max_episode_steps is not None and (
            not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps must be an int >= 1 or None, got {max_episode_steps!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        kwargs = fix_task(self.fixed_task, kwargs, self.env_id)
        self.config = TunnelFlightConfig.from_mapping(kwargs, caller=type(self).__name__)
        self.num_envs = int(num_envs)
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.obs_layout = ObsLayout(self.config.lookahead_steps)
        self.single_action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        bound = observation_bound(self.config)
        self.single_observation_space = spaces.Box(
            -bound, bound, (self.obs_layout.size,), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

        n = self.num_envs
        self._params = pack_params(self.config)
        self._states = np.zeros((n, STATE_SIZE))
        self._refps = np.zeros((n, REF_SIZE))
        self._keys = np.zeros(n, dtype=np.uint64)
        self._actions = np.zeros((n, 4))
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._needs_reset = np.zeros(n, dtype=bool)
        self._active = np.ones(n, dtype=np.uint8)
        self._rngs: list[np.random.Generator] = []
        self._renderers: list = []
        self._all_true = np.ones(n, dtype=bool)
        self._was_reset = False  # step() before the first reset() is refused, not run

    # ------------------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every sub-env; an int seed gives sub-env i the seed ``seed + i``."""
        if options:  # nothing is configured per reset: say so rather than ignore it
            raise ValueError(f"reset options are not supported (configure by keyword), got {options!r}")
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list must have num_envs={self.num_envs} entries, got {len(seeds)}")
        if seed is not None or not self._rngs:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        for i in range(self.num_envs):
            self._reset_row(i)
        self._elapsed[:] = 0
        self._needs_reset[:] = False
        self._was_reset = True
        obs, buf = self._new_buffers()
        dyn.observe_batch(self._states, self._params, self._refps, obs, buf)
        return obs, self._make_infos(buf)

    def _new_buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """Fresh observation and info-row arrays for the kernel to fill: what a step
        returns is then the caller's own, with no copy (the kernel writes every entry
        that is read)."""
        return (np.empty((self.num_envs, self.obs_layout.size), dtype=np.float32),
                np.empty((self.num_envs, INFO_SIZE)))

    def _reset_row(self, i: int) -> None:
        key, state, refp = draw_episode(self.config, self._rngs[i])
        self._keys[i] = key
        self._states[i] = state
        self._refps[i] = refp

    def step(self, actions):
        """Advance every sub-env one control step (NEXT_STEP autoreset, see module doc).

        :param actions: (num_envs, 4) in [-1, 1] (clipped otherwise).
        :return: (obs (N, size), rewards (N,), terminated (N,), truncated (N,), infos).
        :raises RuntimeError: before the first ``reset()`` (the state rows are empty).
        :raises ValueError: wrong shape, or NaN/inf entries (named as (env, index)).
        """
        if not self._was_reset:
            raise RuntimeError("call reset() before step(): the vector env has no state yet")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {a.shape}")
        finite = np.isfinite(a)
        if not finite.all():
            bad = np.argwhere(~finite)
            raise ValueError(f"action entries (env, index) {bad.tolist()} are NaN or inf")
        self._actions[:] = a
        resets = np.flatnonzero(self._needs_reset)
        for i in resets:  # rare: once per episode per sub-env
            self._reset_row(int(i))
        self._active[:] = 1
        self._active[resets] = 0
        kernel = (dyn.step_batch_parallel if self.num_envs >= PARALLEL_MIN_ENVS
                  else dyn.step_batch_masked)
        obs, buf = self._new_buffers()
        kernel(self._states, self._params, self._refps, self._actions, self._keys,
               obs, buf, self._active)
        active = self._active.astype(bool)
        terminated = (buf[:, I_TERM] != 0.0) & active
        self._elapsed += 1
        self._elapsed[resets] = 0
        if self.max_episode_steps is None:
            truncated = np.zeros(self.num_envs, dtype=bool)
        else:
            truncated = (self._elapsed >= self.max_episode_steps) & ~terminated & active
        self._needs_reset = terminated | truncated
        rewards = buf[:, I_REWARD].copy()
        return obs, rewards, terminated, truncated, self._make_infos(buf)

    def _make_infos(self, buf: np.ndarray) -> dict[str, Any]:
        """Vector-convention info (arrays over envs, all masks True) from the info rows."""
        infos = build_infos(buf, self._info_fields)
        m = self._all_true
        for k in list(infos):
            infos["_" + k] = m
        return infos

    # ------------------------------------------------------------------------------
    @property
    def state_vectors(self) -> np.ndarray:
        """Copy of the simulator state rows (num_envs, STATE_SIZE); layout
        ``tunnel_env.state.STATE_FIELDS``."""
        return self._states.copy()

    def set_state(self, states, env_index: int | None = None):
        """Replace simulator state rows within the current episodes (references, noise
        keys, seeds and elapsed steps stay). A replaced row whose episode had ended is
        live again: the next step advances it rather than resetting it, and its elapsed
        steps count from 0.

        :param states: ``(num_envs, STATE_SIZE)`` rows as ``state_vectors`` returns
            them, or one ``(STATE_SIZE,)`` row when ``env_index`` is given.
        :param env_index: the one sub-env to set, or None for all.
        :return: (observations (N, size), infos) of every sub-env's current state, as
            ``reset`` returns them.
        :raises RuntimeError: before ``reset()``.
        :raises ValueError: wrong shape or index, NaN/inf, a non-unit quaternion, or a
            step counter that is not a whole number >= 0 (named).
        """
        if not self._was_reset:
            raise RuntimeError("call reset() before set_state(): the episodes' references "
                               "and noise keys are drawn at reset")
        if env_index is None:
            self._states[:] = check_state(states, (self.num_envs, STATE_SIZE), "states")
            rows = np.arange(self.num_envs)
        else:
            if (not isinstance(env_index, (int, np.integer)) or isinstance(env_index, bool)
                    or not 0 <= env_index < self.num_envs):
                raise ValueError(f"env_index must be an int in [0, {self.num_envs}), "
                                 f"got {env_index!r}")
            self._states[env_index] = check_state(states, (STATE_SIZE,))
            rows = np.array([env_index])
        ended = rows[self._needs_reset[rows]]
        self._elapsed[ended] = 0
        self._needs_reset[rows] = False
        obs, buf = self._new_buffers()
        dyn.observe_batch(self._states, self._params, self._refps, obs, buf)
        return obs, self._make_infos(buf)

    def render(self):
        if self.render_mode is None:
            return None
        from tunnel_env.render import TunnelRenderer

        if not self._renderers:
            self._renderers = [TunnelRenderer(self.config) for _ in range(self.num_envs)]
        return tuple(
            r.draw(self._states[i], self._refps[i], self._states[i:i + 1, :3])
            for i, r in enumerate(self._renderers)
        )

    def close_extras(self, **kwargs: Any) -> None:
        for r in self._renderers:
            r.close()
        self._renderers = []


# ---- per-task ids' vector entry points (see the single-env classes in env.py) ----------
class TunnelFlightBoundingVectorEnv(TunnelFlightVectorEnv):
    """Vector entry point of ``TunnelFlight-Bounding-v1`` (``task="bounding"``)."""

    fixed_task = "bounding"
    env_id = "TunnelFlight-Bounding-v1"


class TunnelFlightHoverVectorEnv(TunnelFlightVectorEnv):
    """Vector entry point of ``TunnelFlight-Hover-v1`` (``task="hover"``)."""

    fixed_task = "hover"
    env_id = "TunnelFlight-Hover-v1"


class TunnelFlightProximityVectorEnv(TunnelFlightVectorEnv):
    """Vector entry point of ``TunnelFlight-Proximity-v1`` (``task="proximity"``)."""

    fixed_task = "proximity"
    env_id = "TunnelFlight-Proximity-v1"
