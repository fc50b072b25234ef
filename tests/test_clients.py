"""Other RL libraries use TunnelFlight by id, infos included (the `clients` extra).

Each test is skipped when its library is not installed:
``pip install -e ".[clients]"`` (see docs/clients.md).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import tunnel_env  # noqa: F401  (registers the ids)
from tunnel_env.info import INFO_SPEC


@pytest.mark.slow
def test_torchrl_gymenv_by_id_with_its_info_reader():
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    # GymEnv passes frameskip; it must retry without it (Python's TypeError wording).
    env = GymEnv("TunnelFlight-v1", task="hover", surface="ground", hover_clearance_m=0.3,
                 wind=False)
    env = env.auto_register_info_dict()  # TorchRL's default reader, every info key
    check_env_specs(env)
    env.set_seed(0)
    td = env.rollout(100, policy=lambda td: td.set("action", torch.tensor([0., 0., -1., 0.])))
    nxt = td["next"]
    for key, (shape, dtype) in INFO_SPEC.items():
        assert nxt[key].shape == (len(td), *shape), key
        assert nxt[key].dtype == getattr(torch, dtype.name), key
    # Flying straight down ends in a ground collision: terminated, code and surface read.
    assert bool(nxt["terminated"][-1]) and bool(nxt["collision"][-1])
    assert tunnel_env.TERMINATION_NAMES[int(nxt["termination"][-1])] == "collision"
    assert tunnel_env.COLLISION_SURFACE_NAMES[int(nxt["collision_surface"][-1])] == "ground"
    assert (nxt["termination"][:-1] == 0).all()
    assert torch.allclose(nxt["episode_cost"], nxt["cost"].cumsum(0))


@pytest.mark.slow
def test_tianshou_ppo_short_run():
    pytest.importorskip("tianshou")
    import torch
    from tianshou.algorithm.modelfree.ppo import PPO
    from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv
    from tianshou.trainer import OnPolicyTrainerParams
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic
    from torch.distributions import Independent, Normal

    torch.manual_seed(0)

    def make():
        return gym.make("TunnelFlight-v1", task="hover", max_episode_steps=50)

    train_envs, test_envs = DummyVectorEnv([make, make]), DummyVectorEnv([make])
    train_envs.seed(0)
    test_envs.seed(100)
    space = make()
    obs_shape, act_shape = space.observation_space.shape, space.action_space.shape
    actor = ContinuousActorProbabilistic(
        preprocess_net=Net(state_shape=obs_shape, hidden_sizes=[32]), action_shape=act_shape,
        unbounded=True)
    critic = ContinuousCritic(preprocess_net=Net(state_shape=obs_shape, hidden_sizes=[32]))
    policy = ProbabilisticActorPolicy(
        actor=actor, dist_fn=lambda loc_scale: Independent(Normal(*loc_scale), 1),
        action_space=space.action_space)
    algo = PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=3e-4))
    train_collector = Collector(algo, train_envs, VectorReplayBuffer(400, len(train_envs)))
    stats = algo.run_training(OnPolicyTrainerParams(
        training_collector=train_collector, test_collector=Collector(algo, test_envs),
        max_epochs=1, epoch_num_steps=200, collection_step_num_env_steps=100,
        update_step_num_repetitions=1, batch_size=50, test_step_num_episodes=1,
        show_progress=False, verbose=False))
    assert stats.train_step == 200 and stats.update_step == 2
    buf = train_collector.buffer
    # Tianshou refuses a buffer with null entries (None infos did that): none here, and
    # every info key is stored as a numeric array.
    assert not buf.hasnull()
    for key, (shape, dtype) in INFO_SPEC.items():
        stored = buf.info[key]
        assert stored.dtype == dtype and stored.shape == (len(stored), *shape), key
    assert np.isfinite(buf.info["cost"][: len(buf)]).all()
