"""TunnelFlight: a Gymnasium benchmark for safe quadrotor flight close to tunnel walls.

    import gymnasium as gym
    import tunnel_env  # registers TunnelFlight-v0
    env = gym.make("TunnelFlight-v0", task="bounding")
"""

from gymnasium.envs.registration import register

from tunnel_env.config import SURFACES, TASKS, TunnelFlightConfig
from tunnel_env.layout import ObsLayout

__all__ = ["SURFACES", "TASKS", "ObsLayout", "TunnelFlightConfig"]

# Case I and III episodes last 100 s (paper Table II) = 1000 control steps at 10 Hz.
register(
    id="TunnelFlight-v0",
    entry_point="tunnel_env.env:TunnelFlightEnv",
    vector_entry_point="tunnel_env.vector_env:TunnelFlightVectorEnv",
    max_episode_steps=1000,
)
