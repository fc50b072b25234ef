"""The shipped rl-zoo3 hyperparameter files are TrainConfig's defaults, so rl-zoo3 and
``tunnelflight-train`` train the same PPO (rewrite them: python -m tunnelflight.train.zoo --write)."""

from __future__ import annotations

import pytest

from tunnelflight.train import TrainConfig, hyperparams_path, list_hyperparams
from tunnelflight.train.config import TUNNEL_ENV_ID
from tunnelflight.train.zoo import FILES, render


def test_the_shipped_files_are_the_ones_written_from_trainconfig():
    assert list_hyperparams() == sorted(FILES)
    for name in FILES:
        assert hyperparams_path(name).read_text() == render(name), (
            f"{name}.yml is stale: python -m tunnelflight.train.zoo --write")


@pytest.mark.parametrize("name", sorted(FILES))
def test_the_files_read_back_as_trainconfigs_defaults(name):
    yaml = pytest.importorskip("yaml")
    cfg = TrainConfig()
    got = yaml.safe_load(hyperparams_path(name).read_text())[TUNNEL_ENV_ID]
    assert got["n_timesteps"] == cfg.total_timesteps
    assert got["policy_kwargs"] == f"dict(net_arch={list(cfg.net_arch)})"
    for key in ("n_envs", "normalize", "n_steps", "batch_size", "n_epochs", "learning_rate",
                "gamma", "gae_lambda", "clip_range", "ent_coef"):
        assert got[key] == getattr(cfg, key) and type(got[key]) is type(getattr(cfg, key)), key
    assert ("env_wrapper" in got) == (name == "ppo_shield")
