"""A trained policy with the SB3 ``predict`` call shape, normalisation folded in.

    from tunnelflight.train import load_policy
    policy = load_policy("bounding_shield_train")     # a shipped policy by name, or a run folder
    env = policy.make_env()              # the benchmark task, shielded if the run says so
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs, deterministic=True)

``predict`` takes raw observations (one or a batch) and applies the run's saved
VecNormalize observation statistics itself, so callers never touch VecNormalize.
Loading unpickles nothing that can run code (``tunnelflight.train.sb3_files``, ``tunnelflight.train.normstats``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from tunnelflight.train import run_dir as rd
from tunnelflight.train.config import TrainConfig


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
        if self.config.yaw_command == "zero":
            from tunnelflight.train.yaw import zero_yaw

            action = zero_yaw(action)
        return action, state

    def reset(self) -> None:
        """Stateless (MLP) policy: nothing to reset; present for the policy contract."""

    def make_env(self, shield: bool | None = None, **overrides):
        """The evaluation env of this run (``randomize=False``), without Monitor.

        :param shield: override whether the CBF shield wraps it (default: the run's mode).
        :param overrides: extra ``gym.make`` keywords (e.g. ``render_mode="rgb_array"``).
        """
        from tunnelflight.train.envs import make_env

        cfg = self.config
        if shield is not None and cfg.is_tunnel:
            # learning-only fields go too: they only apply with shield='train'
            cfg = cfg.replace(shield="deploy" if shield else "none", shield_penalty=0.0,
                              shield_penalty_ramp=0.0, shield_penalty_mode="subtract",
                              shield_learn="sampled", lag_cost="env")
        return make_env(cfg, training=False, monitor=False, **overrides)


def resolve_run_dir(run_dir: str | os.PathLike) -> Path:
    """A shipped policy's folder for a bare shipped name (``"bounding_none"``), else the path.

    A string without a path separator that names a shipped policy is that policy;
    write ``./bounding_none`` for a local folder of the same name.
    """
    from tunnelflight.train.shipped import list_policies, policy_dir

    if isinstance(run_dir, str) and "/" not in run_dir and os.sep not in run_dir \
            and run_dir in list_policies():
        return policy_dir(run_dir)
    return Path(run_dir)


def load_policy(run_dir: str | os.PathLike, checkpoint: str | None = None, device: str = "cpu") -> TrainedPolicy:
    """Load a run's final policy (or one of its checkpoints).

    :param run_dir: a shipped policy's name (``tunnelflight.train.list_policies()``) or a run directory
        written by ``python -m train``.
    :param checkpoint: None for the final ``model.zip``; ``"latest"`` or a checkpoint folder path.
    :raises CheckpointError: missing or corrupt files, with the path in the message.
    """
    run_dir = resolve_run_dir(run_dir)
    try:
        cfg = TrainConfig.from_dict(rd.read_json(run_dir / rd.CONFIG, "run config"))
    except (TypeError, ValueError) as err:
        raise rd.CheckpointError(f"run config {run_dir / rd.CONFIG} is invalid: {err}") from None
    if checkpoint is None:
        folder = run_dir
    elif checkpoint == "latest":
        folder = rd.latest_checkpoint(run_dir)
    else:
        folder = Path(checkpoint)
    model, vecnorm, _ = load_model_files(folder, device=device)
    return TrainedPolicy(model, vecnorm, cfg)


def load_model_files(folder: str | os.PathLike, env=None, device: str = "cpu", algo_class=None):
    """(PPO model, VecNormalize or None, meta) from a folder holding meta.json + files.

    Nothing is unpickled but tensors (``torch.load(weights_only=True)``): the spaces
    come from meta.json, the statistics from vecnormalize.json, and every pickled entry
    of the model zip is replaced (``tunnelflight.train.sb3_files``).

    :param env: optional env (or VecEnv) whose spaces are used when meta.json has none.
    :param algo_class: the SB3 class to load with (``tunnelflight.train.trainer.algo_class``); None: PPO,
        enough to predict with any run (a PPO-Lagrangian zip loads as PPO without its multiplier).
    """
    from stable_baselines3 import PPO

    from tunnelflight.train.sb3_files import UnsafeModelError, load_model

    folder = Path(folder)
    meta, blobs = rd.verified_files(folder)
    spaces = rd.read_spaces(meta, str(folder))
    if spaces is None and env is not None:
        spaces = (env.observation_space, env.action_space)
    if spaces is None:
        raise rd.CheckpointError(
            f"{folder / rd.META} records no observation/action spaces (written by an earlier "
            f"version); if you trust this folder, convert it once: python -m train.convert "
            f"{folder} --trust-pickle")
    try:
        model = load_model(blobs[rd.MODEL], algo_class or PPO, *spaces, device=device, where=str(folder / rd.MODEL))
    except UnsafeModelError as err:
        raise rd.CheckpointError(str(err)) from None
    except Exception as err:  # zip/torch errors vary; say which file and why
        raise rd.CheckpointError(f"cannot load {folder / rd.MODEL}: {type(err).__name__}: {err}") from None
    if env is not None:
        model.set_env(env)
    vecnorm = rd.load_vecnorm(blobs.get(rd.VECNORM), str(folder), *spaces)
    return model, vecnorm, meta
