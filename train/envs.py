"""Environment construction for training and evaluation, one place for both.

Training envs: ``gym.make`` (+ CBF shield when ``shield == "train"``) + ``Monitor``, in a
DummyVecEnv, wrapped in VecNormalize. Evaluation envs: the benchmark task as
published (``randomize=False``), shielded when ``shield in ("train", "deploy")``.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym

from train.config import TrainConfig

EVAL_SEED_OFFSET = 10_000


def env_kwargs(cfg: TrainConfig, training: bool) -> dict:
    """Keywords for ``gym.make``: the task and randomisation for TunnelFlight, else only env_kwargs."""
    if not cfg.is_tunnel:
        return dict(cfg.env_kwargs)
    kw = {"task": cfg.task, "randomize": bool(cfg.randomize and training)}
    kw.update(cfg.env_kwargs)
    return kw


def shielded(cfg: TrainConfig, training: bool) -> bool:
    """Whether the CBF shield wraps the env in this phase."""
    if cfg.shield == "none":
        return False
    return cfg.shield == "train" or not training


def make_env(cfg: TrainConfig, training: bool, monitor: bool = True, **overrides) -> gym.Env:
    """One environment as the run uses it.

    :param training: the learning env (randomised, penalty) or the evaluation env.
    :param monitor: add SB3's Monitor (episode return, length and, for TunnelFlight, cost).
    :param overrides: extra ``gym.make`` keywords on top of the run's (e.g. ``render_mode``).
    """
    import tunnel_env  # noqa: F401  (registers TunnelFlight-v0)

    env = gym.make(cfg.env_id, **{**env_kwargs(cfg, training), **overrides})
    if shielded(cfg, training):
        from tunnel_env.shield import CBFShield

        env = CBFShield(env, penalty=cfg.shield_penalty if training else 0.0)
    if monitor:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env, info_keywords=("episode_cost",) if cfg.is_tunnel else ())
    return env


def make_vec_env(cfg: TrainConfig, training: bool, n_envs: int | None = None, seed: int | None = None):
    """DummyVecEnv of ``n_envs`` envs seeded ``seed + i`` (seeds apply at the first reset)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    n = cfg.n_envs if n_envs is None else n_envs
    fns: list[Callable[[], gym.Env]] = [
        (lambda: make_env(cfg, training)) for _ in range(n)
    ]
    venv = DummyVecEnv(fns)
    base = cfg.seed if seed is None else seed
    venv.seed(base)
    return venv
