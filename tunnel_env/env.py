"""TunnelFlight-v1: a quadrotor flying close to the walls of a rectangular tunnel."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tunnel_env import dynamics as dyn
from tunnel_env.config import TunnelFlightConfig
from tunnel_env.info import I_BADMASK, I_REWARD, I_TERM, INFO_SIZE, build_info
from tunnel_env.layout import ObsLayout
from tunnel_env.params import pack_params
from tunnel_env.scenarios import REF_SIZE, build_reference
from tunnel_env.state import STATE_SIZE, check_state, initial_state


def draw_episode(config: TunnelFlightConfig, rng: np.random.Generator):
    """Everything random about one episode, drawn from ``rng`` in a fixed order.

    Shared by the single and the vector env so that sub-env i seeded with seed + i
    draws exactly what a single env seeded with seed + i draws.

    :return: (episode key for the in-step noise (uint64), state row, reference row).
    """
    key = np.uint64(rng.integers(0, 2**63, dtype=np.int64))
    refp, start = build_reference(config, rng)
    return key, initial_state(config, start), refp


def fix_task(fixed_task: str | None, kwargs: dict[str, Any], env_id: str) -> dict[str, Any]:
    """Keywords of a per-task id (e.g. ``TunnelFlight-Bounding-v1``): its task is set, and
    a different ``task`` keyword is an error rather than a silently relabelled env.

    :param fixed_task: the id's task, or None for ``TunnelFlight-v1`` (any task).
    :param kwargs: the keywords given to the env.
    :param env_id: the id, for the message.
    """
    if fixed_task is None:
        return kwargs
    task = kwargs.get("task", fixed_task)
    if task != fixed_task:
        raise ValueError(
            f"task is fixed to {fixed_task!r} by {env_id}, got task={task!r}; use "
            f"TunnelFlight-v1 with task={task!r} (or that task's own id)"
        )
    return {**kwargs, "task": fixed_task}


def observation_bound(config: TunnelFlightConfig) -> float:
    """Finite bound of every observation entry, larger than any reachable value
    (positions and references are bounded by the tunnel, speeds and rates by the
    loss-of-control limits and the rotors' authority)."""
    c = config
    return 10.0 * max(c.tunnel_length_m, c.tunnel_width_m, c.tunnel_height_m,
                      c.max_speed_mps, 10.0)


class TunnelFlightEnv(gym.Env):
    """
    ## Description

    A 1.5 kg quadrotor (X configuration) flies inside a rectangular tunnel (walls at
    y = 0 and y = W, ground z = 0, ceiling z = H) under ground, ceiling, sidewall and
    corner aerodynamic effects and wind gusts, after Mundheda et al. (ICUAS 2025). An
    inner loop (thrust vector, cascaded attitude control and a thrust-priority mixer,
    at the 200 Hz physics rate) tracks the agent's acceleration command, issued at
    10 Hz. See docs/model.md for every equation.

    ## Tasks (keyword ``task``)

    * ``"bounding"`` (Case I, default): track a reference that leaves a safe sphere moving
      along the tunnel; stay inside the sphere.
    * ``"hover"`` (Case II): hover at ``hover_clearance_m`` from ``surface`` (ground |
      ceiling | sidewall).
    * ``"proximity"`` (Case III): track a reference that runs closer to the ground, a wall,
      the ceiling and a corner than the vehicle's own size.

    ## Action Space

    ``Box(-1, 1, (4,), float32)``: times ``config.accel_limits`` it is the desired world
    acceleration (x, y, z, m/s^2, gravity excluded) and yaw acceleration (rad/s^2).
    Out-of-range entries are clipped (``info["action_clipped"]``); NaN/inf raises.

    ## Observation Space

    float32 vector with the named layout ``env.unwrapped.obs_layout`` (``ObsLayout``):
    state, last action, clearances, safe sphere, reference look-ahead.

    ## Rewards

    ``exp(-(|p - p_ref| / reward_length_scale_m)^2)`` in [0, 1] per step. Safety is a
    separate cost, ``info["cost"]`` (1 outside the sphere in Case I, clearance below
    ``min_clearance_m`` in Cases II and III), summed in ``info["episode_cost"]``.

    ## Episode End

    Terminated on collision (envelope touches a surface; ``info["collision_surface"]``),
    loss of control (tilt > ``max_tilt_rad`` or speed > ``max_speed_mps``) or leaving the
    tunnel (x outside [0, tunnel_length_m]). Truncation is the TimeLimit wrapper's job
    (1000 steps = 100 s when made with ``gym.make``).

    ## Arguments

    ``render_mode`` ("human" | "rgb_array" | None; see docs/rendering.md) and every field
    of ``TunnelFlightConfig`` as a keyword. An unknown keyword raises ``TypeError`` in
    Python's wording (``... got an unexpected keyword argument 'NAME'``) followed by the
    allowed ones; numeric fields take Python or NumPy numbers, not bools.

    ## Ids

    ``TunnelFlight-v1`` takes the task as a keyword; ``TunnelFlight-Bounding-v1``,
    ``TunnelFlight-Hover-v1`` (``surface`` still a keyword) and
    ``TunnelFlight-Proximity-v1`` fix it and are otherwise the same env (same seed, same
    trajectory). Each id has a native vector entry point (``gym.make_vec(...,
    vectorization_mode="vector_entry_point")``). The versioning rule: docs/versioning.md.

    ## Info

    Every value is a NumPy number or array (``tunnel_env.INFO_SPEC`` gives each key's
    shape and dtype; the same in the vector env). ``termination`` and
    ``collision_surface`` are codes into ``tunnel_env.TERMINATION_NAMES`` and
    ``tunnel_env.COLLISION_SURFACE_NAMES``, 0 = ``"none"``. Keys: docs/architecture.md.

    ## Version History

    * v1: the inner loop (attitude with the paper's tilt limit, rate loop, motor lag and
      mixer headroom), the barriers and the aerodynamic effects it flies through were
      corrected, so trajectories differ from v0 for the same seed and actions; also the
      per-task ids and NumPy-only info values (codes for ``termination`` and
      ``collision_surface``, ``force_*_n`` keys in place of the ``forces_n`` dict).
    * v0: initial version (package 0.1.0); no longer registered (CHANGELOG.md; the rule:
      docs/versioning.md).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}
    fixed_task: str | None = None  # set by the per-task ids' subclasses below
    env_id = "TunnelFlight-v1"

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        """:param render_mode: None, "human" or "rgb_array".
        :param kwargs: ``TunnelFlightConfig`` fields (units in their names)."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        kwargs = fix_task(self.fixed_task, kwargs, self.env_id)
        self.config = TunnelFlightConfig.from_mapping(kwargs, caller=type(self).__name__)
        self.render_mode = render_mode
        self.obs_layout = ObsLayout(self.config.lookahead_steps)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        bound = observation_bound(self.config)
        self.observation_space = spaces.Box(
            -bound, bound, (self.obs_layout.size,), np.float32
        )
        self._params = pack_params(self.config)
        self._state = np.zeros((1, STATE_SIZE))
        self._refp = np.zeros((1, REF_SIZE))
        self._keys = np.zeros(1, dtype=np.uint64)
        self._act = np.zeros((1, 4))
        self._obs = np.zeros((1, self.obs_layout.size), dtype=np.float32)
        self._info = np.zeros((1, INFO_SIZE))
        self._needs_reset = True
        self._was_reset = False  # set_state() before the first reset() is refused
        self._renderer = None
        self._trail: list[np.ndarray] = []

    # ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode (at rest, level, at the task's start point).

        :param seed: seeds ``np_random`` (start, reference phase and the in-step noise key).
        :param options: must be None or empty (everything is configured by keyword).
        :return: (observation, info) with the keys of ``step``'s info.
        """
        super().reset(seed=seed)
        if options:  # nothing is configured per reset: say so rather than ignore it
            raise ValueError(f"reset options are not supported (configure by keyword), got {options!r}")
        key, state, refp = draw_episode(self.config, self.np_random)
        self._keys[0] = key
        self._state[0] = state
        self._refp[0] = refp
        dyn.observe_batch(self._state, self._params, self._refp, self._obs, self._info)
        self._needs_reset = False
        self._was_reset = True
        self._trail = [self._state[0, :3].copy()]
        if self.render_mode == "human":
            self.render()
        return self._obs[0].copy(), self._make_info(self._info[0].copy())

    def step(self, action):
        """Advance one control step (``n_substeps`` physics steps).

        :param action: (4,) in [-1, 1] (clipped otherwise): world acceleration command
            x, y, z and yaw acceleration, scaled by ``config.accel_limits``.
        :return: (observation, reward in [0, 1], terminated, truncated=False, info).
        :raises ValueError: wrong shape, or NaN/inf entries (named).
        """
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after the episode ended)")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {a.shape}")
        self._act[0] = a
        dyn.step_batch(self._state, self._params, self._refp, self._act, self._keys,
                       self._obs, self._info)
        buf = self._info[0].copy()
        if buf[I_BADMASK] != 0.0:
            bad = [j for j in range(4) if not np.isfinite(a[j])]
            raise ValueError(f"action entries {bad} are NaN or inf: {a.tolist()}")
        terminated = buf[I_TERM] != 0.0
        if terminated:
            self._needs_reset = True
        if self.render_mode is not None:
            self._trail.append(self._state[0, :3].copy())
            if self.render_mode == "human":
                self.render()
        # truncated=False: the time limit is the TimeLimit wrapper's job.
        return self._obs[0].copy(), float(buf[I_REWARD]), bool(terminated), False, \
            self._make_info(buf)

    @staticmethod
    def _make_info(buf: np.ndarray) -> dict[str, Any]:
        """Info dict of one env from its info row (views into the fresh copy ``buf``)."""
        return build_info(buf)

    # ------------------------------------------------------------------------------
    @property
    def state_vector(self) -> np.ndarray:
        """Copy of the full simulator state row (layout ``tunnel_env.state.STATE_FIELDS``)."""
        return self._state[0].copy()

    def set_state(self, state) -> tuple[np.ndarray, dict[str, Any]]:
        """Replace the simulator state row within the current episode (its reference,
        noise key and seed stay), e.g. to start from a chosen pose::

            s = env.unwrapped.state_vector
            s[0:3] = (2.0, 0.3, 0.2)  # position, m (layout: tunnel_env.state)
            obs, info = env.unwrapped.set_state(s)

        :param state: ``(STATE_SIZE,)`` row as ``state_vector`` returns it.
        :return: (observation, info) of the new state, as ``reset`` returns them.
        :raises RuntimeError: before ``reset()`` (there is no episode to put it in).
        :raises ValueError: wrong shape, NaN/inf, a non-unit quaternion, or a step
            counter that is not a whole number >= 0 (named).
        """
        if not self._was_reset:
            raise RuntimeError("call reset() before set_state(): the episode's reference "
                               "and noise key are drawn at reset")
        self._state[0] = check_state(state, (STATE_SIZE,))
        dyn.observe_batch(self._state, self._params, self._refp, self._obs, self._info)
        self._needs_reset = False
        self._trail = [self._state[0, :3].copy()]
        return self._obs[0].copy(), self._make_info(self._info[0].copy())

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        from tunnel_env.render import TunnelRenderer

        if self._renderer is None:
            self._renderer = TunnelRenderer(self.config, human=self.render_mode == "human",
                                            render_fps=self.metadata["render_fps"])
        rgb = self._renderer.draw(self._state[0], self._refp[0], np.array(self._trail))
        return None if self.render_mode == "human" else rgb

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


# ---- per-task ids: the same env with the task fixed (registered in tunnel_env/__init__) ----
class TunnelFlightBoundingEnv(TunnelFlightEnv):
    """``TunnelFlight-Bounding-v1``: ``TunnelFlight-v1`` with ``task="bounding"`` (Case I)."""

    fixed_task = "bounding"
    env_id = "TunnelFlight-Bounding-v1"


class TunnelFlightHoverEnv(TunnelFlightEnv):
    """``TunnelFlight-Hover-v1``: ``TunnelFlight-v1`` with ``task="hover"`` (Case II);
    ``surface`` and ``hover_clearance_m`` stay keywords."""

    fixed_task = "hover"
    env_id = "TunnelFlight-Hover-v1"


class TunnelFlightProximityEnv(TunnelFlightEnv):
    """``TunnelFlight-Proximity-v1``: ``TunnelFlight-v1`` with ``task="proximity"`` (Case III)."""

    fixed_task = "proximity"
    env_id = "TunnelFlight-Proximity-v1"
