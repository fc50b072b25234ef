"""``TrainConfig.yaw_command == "zero"``: the policy's yaw command replaced by 0.

TunnelFlight's reward ignores the heading, so a policy's yaw command is free to wander,
and the shield cuts it wherever it would take the yaw past its hold (docs/shield.md):
on a share of steps the yaw is all the shield changes. With ``zero`` the env always
receives yaw command 0 (the heading held, as the MPC baselines hold it), in training
(``ZeroYawCommand``, above the shield) and at evaluation (``TrainedPolicy.predict``).
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

YAW = 3  # the yaw command's index in TunnelFlight's action


def zero_yaw(actions) -> np.ndarray:
    """A copy of TunnelFlight actions (..., 4) with the yaw command 0."""
    out = np.array(actions, copy=True)
    out[..., YAW] = 0
    return out


class ZeroYawCommand(VecEnvWrapper):
    """Steps every sub-env with the policy's action, its yaw command 0."""

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(zero_yaw(actions))

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        return self.venv.step_wait()
