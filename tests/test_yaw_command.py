"""--yaw-command zero: the env receives yaw command 0 whatever the policy outputs, in
training (through the shield) and from TrainedPolicy.predict; the config checks it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from tunnelflight.train.config import TrainConfig  # noqa: E402
from tunnelflight.train.envs import make_vec_env  # noqa: E402


class _Recorder(gym.Wrapper):
    def step(self, action):
        self.unwrapped.seen.append(np.array(action))
        return self.env.step(action)


@pytest.mark.parametrize("yaw_command", ["policy", "zero"])
def test_the_env_under_the_shield_receives_what_yaw_command_says(yaw_command):
    cfg = TrainConfig(task="proximity", shield="train", vec_env="dummy", n_envs=2, n_steps=8,
                      batch_size=16, yaw_command=yaw_command)
    venv = make_vec_env(cfg, training=True)
    for env in venv.envs:  # under the shield: the recorder sees the shield's output
        env.unwrapped.seen = []
        shield = env.env
        shield.env = _Recorder(shield.env)
    venv.reset()
    actions = np.tile(np.array([[0.1, -0.1, 0.05, 0.02]], dtype=np.float32), (2, 1))
    for _ in range(3):
        venv.step(actions)
    seen = np.array([a for env in venv.envs for a in env.unwrapped.seen])
    assert seen.shape == (6, 4)
    if yaw_command == "zero":
        assert np.all(seen[:, 3] == 0.0)
    else:
        assert np.all(seen[:, 3] != 0.0)  # a small yaw command the shield passes
    assert np.allclose(seen[:, :3], actions[0, :3], atol=0.2)  # the rest is the policy's (or the shield's)


def test_yaw_command_is_validated():
    with pytest.raises(ValueError, match=r"yaw_command must be one of \('policy', 'zero'\)"):
        TrainConfig(yaw_command="hold")
    with pytest.raises(ValueError, match="yaw_command must be 'policy' for env_id 'Pendulum-v1'"):
        TrainConfig(env_id="Pendulum-v1", yaw_command="zero")


def test_a_zero_yaw_run_trains_and_its_policy_sends_yaw_zero(tmp_path):
    from tunnelflight.train import load_policy
    from tunnelflight.train.__main__ import main

    run = tmp_path / "yaw0"
    args = ["--task", "proximity", "--shield", "train", "--yaw-command", "zero", "--n-envs", "2",
            "--n-steps", "128", "--batch-size", "256", "--n-epochs", "1", "--total-timesteps", "512",
            "--eval-freq", "512", "--checkpoint-freq", "512", "--n-eval-episodes", "1", "--progress-bar",
            "false", "--run-dir", str(run)]
    assert main(args) == 0
    policy = load_policy(run)
    assert policy.config.yaw_command == "zero"
    env = policy.make_env()
    obs, _ = env.reset(seed=3)
    batch = np.stack([obs] * 5) + np.random.default_rng(0).normal(0.0, 1.0, (5, obs.shape[0])).astype(np.float32)
    for deterministic in (True, False):
        single = policy.predict(obs, deterministic=deterministic)[0]
        many = policy.predict(batch, deterministic=deterministic)[0]
        assert single[3] == 0.0 and np.all(many[:, 3] == 0.0) and np.any(many[:, :3] != 0.0)
    env.close()
