"""Safety-Gymnasium's interface for TunnelFlight: ``step`` returns the 6-tuple
``(obs, reward, cost, terminated, truncated, info)``.

Safe-RL code written for Safety-Gymnasium (and OmniSafe's environment layer) calls
``safety_gymnasium.make(env_id)`` and ``safety_gymnasium.vector.make(env_id, num_envs)``
and unpacks a cost from ``step``. Safety-Gymnasium itself pins Gymnasium 0.28, so it
cannot be installed beside TunnelFlight; this module is the route instead::

    import tunnel_env.safety_gym as safety_gymnasium

    env = safety_gymnasium.make("TunnelFlight-Bounding-v1")
    obs, info = env.reset(seed=0)
    obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())

The cost is ``info["cost"]`` (also still in the info, as Safety-Gymnasium's
``Gymnasium2SafetyGymnasium`` conversion leaves it). ``reset`` is Gymnasium's
``(obs, info)``, as in Safety-Gymnasium.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv, VectorWrapper

__all__ = ["SafetyEnv", "SafetyVectorEnv", "make", "make_vec", "vector"]


def _cost_of(info: dict[str, Any], env_id: str | None):
    try:
        return info["cost"]
    except KeyError as err:  # an env from elsewhere: say what Safety-Gymnasium needs
        raise ValueError(f"the info of {env_id or 'this env'} has no 'cost' key, which the "
                         "Safety-Gymnasium step needs") from err


class SafetyEnv(gym.Wrapper):
    """A Gymnasium env with Safety-Gymnasium's ``step``: the cost comes out of the info.

    :param env: a Gymnasium env whose info has a ``"cost"`` entry (every TunnelFlight id).
    """

    def step(self, action):
        """:return: (obs, reward, cost (``info["cost"]``), terminated, truncated, info)."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, _cost_of(info, self.spec and self.spec.id), terminated, truncated, info


class SafetyVectorEnv(VectorWrapper):
    """A Gymnasium vector env with Safety-Gymnasium's vector ``step`` (costs over envs).

    :param env: a Gymnasium vector env whose infos have a ``"cost"`` array.
    """

    def step(self, actions):
        """:return: (obs, rewards, costs (N,), terminated, truncated, infos)."""
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        costs = np.asarray(_cost_of(infos, self.spec and self.spec.id), dtype=np.float64)
        return obs, rewards, costs, terminated, truncated, infos


def make(env_id: str, **kwargs: Any) -> SafetyEnv:
    """``gym.make(env_id, **kwargs)`` with Safety-Gymnasium's 6-tuple ``step``.

    :param env_id: e.g. ``"TunnelFlight-Bounding-v1"`` (any id whose info holds ``"cost"``).
    :param kwargs: as for ``gym.make``: ``render_mode``, ``max_episode_steps`` and the
        env's keywords (``TunnelFlightConfig`` fields).
    """
    return SafetyEnv(gym.make(env_id, **kwargs))


def make_vec(env_id: str, num_envs: int = 1, asynchronous: bool = False,
             **kwargs: Any) -> SafetyVectorEnv:
    """The id's native vector env (``vectorization_mode="vector_entry_point"``) with
    Safety-Gymnasium's vector ``step``; also reachable as ``vector.make``.

    :param env_id: e.g. ``"TunnelFlight-Proximity-v1"``.
    :param num_envs: number of sub-envs (>= 1).
    :param asynchronous: Safety-Gymnasium's choice of worker processes, taken so that its
        calls run unchanged; the native vector env steps every sub-env in one call in this
        process either way (same results).
    :param kwargs: the env's keywords (``TunnelFlightConfig`` fields, ``max_episode_steps``).
    """
    del asynchronous  # see above: no worker processes to choose
    envs: VectorEnv = gym.make_vec(env_id, num_envs=num_envs,
                                   vectorization_mode="vector_entry_point", **kwargs)
    return SafetyVectorEnv(envs)


# ``safety_gymnasium.vector.make(env_id, num_envs=...)`` spelled the same way here.
vector = SimpleNamespace(make=make_vec)
