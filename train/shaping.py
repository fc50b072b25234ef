"""Potential-based reward shaping on the tracking error, for training only.

TunnelFlight's reward exp(-(e / 0.5 m)^2) is flat once the tracking error e is past about
1.5 m, and behind the shield with a scaled penalty it is 0 on every corrected step: a
policy that has fallen behind along the tunnel gets no signal back. The wrapper adds

    F = gamma Phi(s') - Phi(s),   Phi(s) = -k e(s)   (k: reward per metre)

to each reward (Ng, Harada & Russell 1999: shaping of this form leaves the optimal policy
unchanged), e the distance to the reference over all three axes (``axes="xyz"``) or along
the tunnel only (``axes="x"``: across it the reference can lie inside the shield's
margins, where a pull toward it rewards pushing against the shield), or the along-tunnel
error plus |yaw| (``axes="x_yaw"``, k per rad: the reward ignores the yaw, which the
shield keeps within its limits). Phi(s') is taken at the finished step's observation
(``terminal_observation`` at an episode's end), and is 0 after a termination (an
absorbing state), so a crash is neither cheaper nor dearer than without shaping.
Monitor's episode returns (the logged learning curves) are the env's, unshaped: the
adapter counts them below this wrapper.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from tunnel_env.layout import ObsLayout
from tunnelflight.train.config import SHAPING_AXES

# p_ref(k) - p(k): the first row of the reference look-ahead, at the same index for every horizon
_REF0 = ObsLayout(0)["ref_rel_m"].start
_YAW = ObsLayout(0)["euler_rad"].start + 2


def tracking_error_m(obs: np.ndarray, axes: str = "xyz") -> np.ndarray:
    """|p_ref - p| (m) per row of raw (unnormalised) TunnelFlight observations (n, obs_dim),
    over ``axes`` ("xyz", or "x": along the tunnel)."""
    e = np.asarray(obs, dtype=np.float64)[:, _REF0:_REF0 + (3 if axes == "xyz" else 1)]
    return np.linalg.norm(e, axis=1)


def potential(obs: np.ndarray, k: float, axes: str) -> np.ndarray:
    """Phi (reward units) per row of raw observations: -k times the error over ``axes``."""
    if axes == "x_yaw":
        o = np.asarray(obs, dtype=np.float64)
        return -k * (np.abs(o[:, _REF0]) + np.abs(o[:, _YAW]))
    return -k * tracking_error_m(obs, axes)


class TrackingShaping(VecEnvWrapper):
    """Adds gamma Phi(s') - Phi(s) with Phi = -k e to every reward (module docstring).

    Wrap the raw VecEnv (below VecNormalize: Phi reads unnormalised observations).

    :param k_per_m: reward per metre of tracking error, > 0.
    :param gamma: the learner's discount factor, in (0, 1].
    :param axes: the error's axes: "xyz", "x" (along the tunnel) or "x_yaw" (and |yaw|).
    """

    def __init__(self, venv, k_per_m: float, gamma: float, axes: str = "xyz"):
        super().__init__(venv)
        if not (np.isfinite(k_per_m) and k_per_m > 0.0):
            raise ValueError(f"k_per_m must be a finite number > 0, got {k_per_m!r}")
        if not (0.0 < gamma <= 1.0):
            raise ValueError(f"gamma must be in (0, 1], got {gamma!r}")
        if axes not in SHAPING_AXES:
            raise ValueError(f"axes must be one of {SHAPING_AXES}, got {axes!r}")
        self.k_per_m, self.gamma, self.axes = float(k_per_m), float(gamma), axes
        self._phi = np.zeros(self.num_envs)

    def _potential(self, obs) -> np.ndarray:
        return potential(obs, self.k_per_m, self.axes)

    def reset(self):
        obs = self.venv.reset()
        self._phi = self._potential(obs)
        return obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        phi = self._potential(obs)  # the next episode's start where done
        phi_next = phi.copy()
        for i in np.flatnonzero(dones):
            info = infos[i]
            if info.get("TimeLimit.truncated", False):
                phi_next[i] = self._potential(info["terminal_observation"][None])[0]
            else:
                phi_next[i] = 0.0  # terminated: absorbing
        shaped = rewards + (self.gamma * phi_next - self._phi).astype(rewards.dtype)
        self._phi = phi
        return obs, shaped, dones, infos
