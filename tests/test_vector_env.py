"""Native vector env: equals N single envs bit for bit, Gymnasium 1.x vector API."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import tunnel_env  # noqa: F401
from tunnel_env.layout import ObsLayout
from tunnel_env.vector_env import PARALLEL_MIN_ENVS

LAYOUT = ObsLayout(20)


def pd_policy(obs: np.ndarray) -> np.ndarray:
    """Crude tracking law (works on (4,) or (N, 90) obs): enough to fly whole episodes."""
    ref = obs[..., LAYOUT["ref_rel_m"]][..., 3:6]
    vel = obs[..., LAYOUT["vel_mps"]]
    acc = (1.0 * ref - 1.5 * vel) / 3.0
    yaw = -obs[..., LAYOUT["euler_rad"]][..., 2] - obs[..., LAYOUT["omega_radps"]][..., 2]
    return np.clip(np.concatenate([acc, yaw[..., None]], -1), -1, 1).astype(np.float32)


def make_vec(n, **kw):
    return gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point",
                        **kw)


def test_api_and_spaces():
    envs = make_vec(3)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.num_envs == 3
    assert envs.single_action_space == gym.spaces.Box(-1, 1, (4,), np.float32)
    assert envs.observation_space.shape == (3, LAYOUT.size)
    obs, info = envs.reset(seed=0)
    assert obs.shape == (3, LAYOUT.size) and obs.dtype == np.float32
    obs, rew, term, trunc, info = envs.step(np.zeros((3, 4), np.float32))
    assert rew.shape == (3,) and term.dtype == bool and trunc.dtype == bool
    assert info["clearance_m"].shape == (3, 4) and info["_clearance_m"].all()
    assert info["force_wind_n"].shape == (3, 3)
    assert envs.unwrapped.spec.max_episode_steps == 1000


@pytest.mark.parametrize("task, n", [("bounding", 6), ("hover", 6), ("proximity", 6),
                                     pytest.param("bounding", PARALLEL_MIN_ENVS, marks=pytest.mark.slow)])
def test_sub_env_i_equals_single_env_seeded_seed_plus_i_bit_for_bit(task, n):
    # n = PARALLEL_MIN_ENVS exercises the parallel (prange) kernel, n = 6 the serial one.
    steps = 400 if n < PARALLEL_MIN_ENVS else 120
    kw = dict(task=task, randomize=True, max_episode_steps=150)
    envs = make_vec(n, **kw)
    obs, _ = envs.reset(seed=21)
    singles = [gym.make("TunnelFlight-v1", **kw) for _ in range(n)]
    sobs = np.array([e.reset(seed=21 + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(obs, sobs)
    done = np.zeros(n, dtype=bool)
    ends = 0
    for _ in range(steps):
        act = pd_policy(obs)
        obs, rew, term, trunc, info = envs.step(act)
        srew = np.zeros(n)
        for i, e in enumerate(singles):
            if done[i]:  # NEXT_STEP autoreset: this step is the reset
                sobs[i] = e.reset()[0]
                done[i] = False
                continue
            sobs[i], srew[i], t1, t2, sinfo = e.step(act[i])
            assert (t1, t2) == (term[i], trunc[i])
            assert sinfo["cost"] == info["cost"][i]
            np.testing.assert_array_equal(sinfo["force_sidewall_n"],
                                          info["force_sidewall_n"][i])
            done[i] = t1 or t2
            ends += t1 or t2
        assert np.array_equal(obs, sobs)
        assert np.array_equal(rew, srew)
    assert ends >= min(n, 6)  # episodes ended and were reset along the way


def test_autoreset_next_step_and_truncation():
    envs = make_vec(2, task="hover", wind=False, max_episode_steps=5)
    obs0, _ = envs.reset(seed=0)
    for _ in range(5):
        obs, rew, term, trunc, info = envs.step(np.zeros((2, 4), np.float32))
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, info = envs.step(np.ones((2, 4), np.float32))  # ignored: reset
    np.testing.assert_array_equal(obs, obs0)  # hover start is deterministic
    assert (rew == 0).all() and not trunc.any() and (info["episode_cost"] == 0).all()


def test_bad_actions_raise_naming_env_and_entry():
    envs = make_vec(3)
    envs.reset(seed=0)
    a = np.zeros((3, 4), np.float32)
    a[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"\[\[2, 1\]\]"):
        envs.step(a)
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros((2, 4), np.float32))
    _, _, _, _, info = envs.step(np.full((3, 4), 3.0, np.float32))
    assert info["action_clipped"].all()


def test_seed_list_and_invalid_construction():
    envs = make_vec(2, task="bounding", randomize=True)
    a, _ = envs.reset(seed=[4, 9])
    b = np.array([gym.make("TunnelFlight-v1", randomize=True).reset(seed=s)[0] for s in (4, 9)])
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="num_envs"):
        make_vec(0)
    with pytest.raises(ValueError, match="mass_kg"):
        make_vec(2, mass_kg=0.0)


def test_step_before_reset_is_a_clear_runtime_error():
    envs = make_vec(2)
    with pytest.raises(RuntimeError, match=r"reset\(\) before step\(\)"):
        envs.step(np.zeros((2, 4), np.float32))
    envs.reset(seed=0)
    envs.step(np.zeros((2, 4), np.float32))  # fine once reset


def test_vector_render_gives_one_frame_per_env():
    envs = make_vec(2, render_mode="rgb_array")
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and all(f.dtype == np.uint8 and f.ndim == 3 for f in frames)
    envs.close()


def test_set_state_of_one_row_equals_the_single_env_set_state():
    n = 3
    envs = make_vec(n, task="proximity")
    envs.reset(seed=10)
    single = gym.make("TunnelFlight-v1", task="proximity").unwrapped
    single.reset(seed=11)  # sub-env 1's seed
    s = single.state_vector
    s[1:3] = (0.4, 0.3)
    obs1, _ = single.set_state(s)
    obs, infos = envs.unwrapped.set_state(s, env_index=1)
    np.testing.assert_array_equal(obs[1], obs1)
    np.testing.assert_array_equal(envs.unwrapped.state_vectors[1], s)
    a = np.tile(np.array([0.2, 0.1, -0.1, 0.0], np.float32), (n, 1))
    for _ in range(4):
        np.testing.assert_array_equal(envs.step(a)[0][1], single.step(a[1])[0])


def test_set_state_of_all_rows_and_bad_input():
    n = 2
    envs = make_vec(n).unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        envs.set_state(np.zeros((n, 40)))
    envs.reset(seed=0)
    rows = envs.state_vectors
    rows[:, 2] = (0.5, 1.5)
    obs, _ = envs.set_state(rows)
    np.testing.assert_allclose(obs[:, LAYOUT["pos_m"]][:, 2], (0.5, 1.5), rtol=1e-7)
    with pytest.raises(ValueError, match=r"shape \(2, 40\)"):
        envs.set_state(rows[0])
    with pytest.raises(ValueError, match="env_index"):
        envs.set_state(rows[0], env_index=2)
    bad = rows.copy()
    bad[1, 0] = np.inf
    with pytest.raises(ValueError, match=r"row 1, entry 0 \(pos_m\)"):
        envs.set_state(bad)
    np.testing.assert_array_equal(envs.state_vectors, rows)  # untouched
