"""TunnelFlight: a Gymnasium benchmark for safe quadrotor flight close to tunnel walls.

    import gymnasium as gym
    import tunnel_env  # registers TunnelFlight-v1 and the per-task ids
    env = gym.make("TunnelFlight-v1", task="bounding")
    env = gym.make("TunnelFlight-Bounding-v1")  # the same env, by its task's id
"""

from gymnasium.envs.registration import register

from tunnel_env.config import SURFACES, TASKS, TunnelFlightConfig
from tunnel_env.layout import ObsLayout

__all__ = ["COLLISION_SURFACE_NAMES", "INFO_SPEC", "SURFACES", "TASKS", "TASK_IDS",
           "TERMINATION_NAMES", "ObsLayout", "TunnelFlightConfig"]
_FROM_INFO = ("COLLISION_SURFACE_NAMES", "INFO_SPEC", "TERMINATION_NAMES")


def __getattr__(name: str):
    # The info names live beside the kernel's info-row table in tunnel_env.info, loaded
    # on first use so that `import tunnel_env` (registration only) stays light.
    if name in _FROM_INFO:
        from tunnel_env import info

        return getattr(info, name)
    raise AttributeError(f"module 'tunnel_env' has no attribute {name!r}")

# Per-task ids (task -> id); each equals TunnelFlight-v1 with that task keyword.
TASK_IDS = {
    "bounding": "TunnelFlight-Bounding-v1",
    "hover": "TunnelFlight-Hover-v1",
    "proximity": "TunnelFlight-Proximity-v1",
}

# Case I and III episodes last 100 s (paper Table II) = 1000 control steps at 10 Hz. The
# classes are named by string, so nothing heavy (numba) is imported here.
for _env_id, _suffix in (("TunnelFlight-v1", ""), *((i, t.capitalize()) for t, i in TASK_IDS.items())):
    register(
        id=_env_id,
        entry_point=f"tunnel_env.env:TunnelFlight{_suffix}Env",
        vector_entry_point=f"tunnel_env.vector_env:TunnelFlight{_suffix}VectorEnv",
        max_episode_steps=1000,
    )
del _env_id, _suffix
