"""Per-task ids: each equals TunnelFlight-v1 with that task keyword, single and vector."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tunnel_env import TASK_IDS
from tunnel_env.info import INFO_SPEC

CASES = [
    ("TunnelFlight-Bounding-v1", {}, {"task": "bounding"}),
    ("TunnelFlight-Hover-v1", {}, {"task": "hover"}),
    ("TunnelFlight-Hover-v1", {"surface": "sidewall"}, {"task": "hover", "surface": "sidewall"}),
    ("TunnelFlight-Proximity-v1", {}, {"task": "proximity"}),
]


def _fly(env, seed: int, steps: int = 60):
    """Observations, rewards, flags and infos of one seeded episode under a fixed sequence."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [(obs, 0.0, False, False, info)]
    for _ in range(steps):
        out.append(env.step(rng.uniform(-0.6, 0.6, 4).astype(np.float32)))
        if out[-1][2] or out[-1][3]:
            break
    return out


def _assert_same(a, b):
    assert len(a) == len(b)
    for (o1, r1, t1, u1, i1), (o2, r2, t2, u2, i2) in zip(a, b, strict=True):
        assert np.array_equal(o1, o2) and r1 == r2 and (t1, u1) == (t2, u2)
        for k in INFO_SPEC:
            assert np.array_equal(i1[k], i2[k]), k


@pytest.mark.parametrize("env_id, extra, keyword_form", CASES)
def test_task_id_equals_keyword_form_same_seed_same_trajectory(env_id, extra, keyword_form):
    kw = dict(randomize=True)
    by_id = gym.make(env_id, **extra, **kw)
    by_kw = gym.make("TunnelFlight-v1", **keyword_form, **kw)
    assert by_id.unwrapped.config == by_kw.unwrapped.config
    assert by_id.spec.max_episode_steps == by_kw.spec.max_episode_steps == 1000
    _assert_same(_fly(by_id, seed=3), _fly(by_kw, seed=3))


@pytest.mark.parametrize("env_id, extra, keyword_form", CASES)
def test_task_id_vector_entry_point_equals_keyword_form(env_id, extra, keyword_form):
    def make(name, **k):
        return gym.make_vec(name, num_envs=3, vectorization_mode="vector_entry_point",
                            randomize=True, **k)

    a, b = make(env_id, **extra), make("TunnelFlight-v1", **keyword_form)
    assert type(a.unwrapped).__name__ != "TunnelFlightVectorEnv"  # its own entry point
    assert a.unwrapped.config == b.unwrapped.config
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    assert np.array_equal(oa, ob)
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = rng.uniform(-0.6, 0.6, (3, 4)).astype(np.float32)
        ra, rb = a.step(act), b.step(act)
        for x, y in zip(ra[:4], rb[:4], strict=True):
            assert np.array_equal(x, y)


def test_the_ids_are_registered_with_the_task_names():
    assert TASK_IDS == {"bounding": "TunnelFlight-Bounding-v1", "hover": "TunnelFlight-Hover-v1",
                        "proximity": "TunnelFlight-Proximity-v1"}
    for task, env_id in TASK_IDS.items():
        spec = gym.spec(env_id)
        assert spec.vector_entry_point is not None
        assert gym.make(env_id).unwrapped.config.task == task


@pytest.mark.parametrize("vector", [False, True])
def test_a_conflicting_task_keyword_is_refused(vector):
    with pytest.raises(ValueError, match="task is fixed to 'bounding' by TunnelFlight-Bounding-v1"):
        if vector:
            gym.make_vec("TunnelFlight-Bounding-v1", num_envs=2,
                         vectorization_mode="vector_entry_point", task="hover")
        else:
            gym.make("TunnelFlight-Bounding-v1", task="hover")
    gym.make("TunnelFlight-Bounding-v1", task="bounding")  # the same task is fine


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("env_id", list(TASK_IDS.values()))
def test_gymnasium_checker_passes_on_each_id(env_id):
    check_env(gym.make(env_id).unwrapped, skip_render_check=True)


def test_the_retired_v0_ids_name_their_successor():
    from gymnasium.error import DeprecatedEnv

    for old, new in (("TunnelFlight-v0", "TunnelFlight-v1"), ("TunnelFlight-Proximity-v0", "TunnelFlight-Proximity-v1")):
        with pytest.raises(DeprecatedEnv, match=new):
            gym.make(old)
