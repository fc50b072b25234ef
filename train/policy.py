"""A trained policy with the SB3 ``predict`` call shape, normalisation folded in.

    from train import load_policy
    policy = load_policy("train/policies/bounding_shield_train")
    env = policy.make_env()              # the benchmark task, shielded if the run says so
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs, deterministic=True)

``predict`` takes raw observations (one or a batch) and applies the run's saved
VecNormalize observation statistics itself, so callers never touch VecNormalize.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from train import run_dir as rd
from train.config import TrainConfig


class TrainedPolicy:
    """PPO actor plus frozen observation normalisation.

    :param model: a stable-baselines3 PPO model.
    :param vecnorm: VecNormalize with the observation statistics, or None (no normalisation).
    :param config: the run's TrainConfig.
    """

    def __init__(self, model, vecnorm, config: TrainConfig):
        self.model = model
        self.vecnorm = vecnorm
        self.config = config

    @property
    def shield_at_eval(self) -> bool:
        """Whether this run is meant to be evaluated behind the CBF shield (train/deploy)."""
        return self.config.shield != "none"

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        if self.vecnorm is None or not getattr(self.vecnorm, "norm_obs", False):
            return obs
        return self.vecnorm.normalize_obs(obs)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """SB3 call shape; ``observation`` raw, shape (obs_dim,) or (n, obs_dim)."""
        obs = np.asarray(observation, dtype=np.float32)
        action, _ = self.model.predict(
            self.normalize_obs(obs), state=state, episode_start=episode_start,
            deterministic=deterministic,
        )
        return action, state

    def reset(self) -> None:
        """Stateless (MLP) policy: nothing to reset; present for the policy contract."""

    def make_env(self, shield: bool | None = None, **overrides):
        """The evaluation env of this run (``randomize=False``), without Monitor.

        :param shield: override whether the CBF shield wraps it (default: the run's mode).
        :param overrides: extra ``gym.make`` keywords (e.g. ``render_mode="rgb_array"``).
        """
        from train.envs import make_env

        cfg = self.config
        if shield is not None and cfg.is_tunnel:
            cfg = cfg.replace(shield="deploy" if shield else "none", shield_penalty=0.0)
        return make_env(cfg, training=False, monitor=False, **overrides)


def load_policy(run_dir: str | os.PathLike, checkpoint: str | None = None, device: str = "cpu") -> TrainedPolicy:
    """Load a run's final policy (or one of its checkpoints).

    :param run_dir: a run directory written by ``python -m train`` (or a shipped policy folder).
    :param checkpoint: None for the final ``model.zip``; ``"latest"`` or a checkpoint folder path.
    :raises CheckpointError: missing or corrupt files, with the path in the message.
    """
    run_dir = Path(run_dir)
    cfg = TrainConfig.from_dict(rd.read_json(run_dir / rd.CONFIG, "run config"))
    if checkpoint is None:
        folder = run_dir
    elif checkpoint == "latest":
        folder = rd.latest_checkpoint(run_dir)
    else:
        folder = Path(checkpoint)
    model, vecnorm, _ = load_model_files(folder, device=device)
    return TrainedPolicy(model, vecnorm, cfg)


def load_model_files(folder: str | os.PathLike, env=None, device: str = "cpu", algo_class=None):
    """(model, VecNormalize or None, meta) from a folder holding meta.json + files.

    :param algo_class: the SB3 class to load with (``train.trainer.algo_class``); None: PPO,
        enough to predict with any run (a PPO-Lagrangian zip loads as PPO without its multiplier).
    """
    from stable_baselines3 import PPO

    folder = Path(folder)
    meta, blobs = rd.verified_files(folder)
    try:
        model = (algo_class or PPO).load(io.BytesIO(blobs[rd.MODEL]), env=env, device=device)
    except Exception as err:  # zip/torch errors vary; say which file and why
        raise rd.CheckpointError(f"cannot load {folder / rd.MODEL}: {type(err).__name__}: {err}") from None
    vecnorm = rd.load_vecnorm(blobs.get(rd.VECNORM), str(folder))
    return model, vecnorm, meta
