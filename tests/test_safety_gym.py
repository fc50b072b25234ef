"""The Safety-Gymnasium adapter, driven by code written as Safety-Gymnasium users write it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import tunnel_env.safety_gym as safety_gymnasium


def test_single_env_loop_as_written_for_safety_gymnasium():
    # The interaction loop of Safety-Gymnasium's README / OmniSafe's examples, verbatim in
    # shape: make by id, reset with a seed, unpack six values, sum reward and cost.
    env = safety_gymnasium.make("TunnelFlight-Bounding-v1", wind=False, max_episode_steps=60)
    obs, info = env.reset(seed=0)
    env.action_space.seed(0)
    ep_ret, ep_cost, ep_len = 0.0, 0.0, 0
    while True:
        # a short sideways push, then coast: drifts out of the safe sphere
        act = np.array([0.0, 0.05 if ep_len < 6 else 0.0, 0.0, 0.0], np.float32)
        obs, reward, cost, terminated, truncated, info = env.step(act)
        ep_ret += reward
        ep_cost += cost
        ep_len += 1
        assert env.observation_space.contains(obs)
        assert cost == info["cost"] and cost in (0.0, 1.0)
        if terminated or truncated:
            break
    assert ep_len == 60 and truncated and not terminated
    assert 0 < ep_cost < ep_len  # starts inside the sphere, ends outside
    assert ep_cost == pytest.approx(info["episode_cost"])
    assert 0 < ep_ret < ep_len
    env.close()


def test_adapter_changes_only_the_tuple_shape():
    kw = dict(randomize=True, max_episode_steps=40)
    safe = safety_gymnasium.make("TunnelFlight-Proximity-v1", **kw)
    plain = gym.make("TunnelFlight-v1", task="proximity", **kw)
    a, _ = safe.reset(seed=4)
    b, _ = plain.reset(seed=4)
    assert np.array_equal(a, b)
    rng = np.random.default_rng(1)
    for _ in range(40):
        act = rng.uniform(-1, 1, 4).astype(np.float32)
        o1, r1, c1, t1, u1, i1 = safe.step(act)
        o2, r2, t2, u2, i2 = plain.step(act)
        assert np.array_equal(o1, o2) and (r1, t1, u1) == (r2, t2, u2) and c1 == i2["cost"]
        if t1 or u1:
            break


def test_vector_loop_as_written_for_safety_gymnasium():
    # safety_gymnasium.vector.make(env_id, num_envs=...) and its 6-tuple over envs, with
    # a Lagrange multiplier updated from the observed cost rate (a PPO-Lag style loop).
    envs = safety_gymnasium.vector.make("TunnelFlight-Hover-v1", num_envs=4, surface="ground",
                                        hover_clearance_m=0.03, wind=False, max_episode_steps=20)
    obs, info = envs.reset(seed=0)
    lagrange, cost_limit, lr = 0.0, 0.02, 0.5
    history = []
    for _ in range(3):  # three "epochs" of 20 steps
        costs_seen = []
        for _ in range(20):
            obs, rewards, costs, terminated, truncated, info = envs.step(
                np.zeros((4, 4), np.float32))
            assert rewards.shape == costs.shape == (4,) and costs.dtype == np.float64
            np.testing.assert_array_equal(costs, info["cost"])
            costs_seen.append(costs)
        lagrange = max(0.0, lagrange + lr * (np.mean(costs_seen) - cost_limit))
        history.append(lagrange)
    # Every episode starts 0.03 m above the ground (below min_clearance_m = 0.05 m): a
    # cost rate above the limit in each epoch, so the multiplier grows.
    assert 0.0 < history[0] < history[1] < history[2]
    envs.close()


def test_an_env_without_cost_is_refused_with_a_clear_message():
    env = safety_gymnasium.make("Pendulum-v1")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="has no 'cost' key"):
        env.step(np.zeros(1, np.float32))
