"""The SB3 VecEnv over the native vector env returns what DummyVecEnv(Monitor(gym.make))
returns for the same seeds: observations, rewards, dones, infos (Monitor's episode dict
but its wall-clock ``t``), terminal observations, reset infos; with and without the shield.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

import tunnel_env  # noqa: E402, F401
from tunnelflight.train.vec_env import make_native_sb3_vec_env, split_infos  # noqa: E402


def _dummy(n: int, kw: dict, shield: bool, penalty: float) -> DummyVecEnv:
    def make():
        env = gym.make("TunnelFlight-v1", **kw)
        if shield:
            from tunnel_env.shield import CBFShield

            env = CBFShield(env, penalty=penalty)
        return Monitor(env, info_keywords=("episode_cost",))

    return DummyVecEnv([make for _ in range(n)])


def _step_both(ref, new, rng, t: int):
    """Step both vec envs with the same random actions (full pushes most of the time, so
    random-walk episodes end by termination too); assert the same observations, rewards
    and dones; return (dones, ref infos, new infos)."""
    a = np.clip(rng.normal(0.0, 1.5, size=(ref.num_envs, 4)), -1, 1).astype(np.float32)
    (o1, r1, d1, i1), (o2, r2, d2, i2) = ref.step(a), new.step(a)
    _assert_same(o1, o2, f"obs at step {t}")
    _assert_same(r1, r2, f"rewards at step {t}")
    _assert_same(d1, d2, f"dones at step {t}")
    return d1, i1, i2


def _assert_same(x, y, where: str) -> None:
    if isinstance(x, dict):
        assert isinstance(y, dict), where
        # dict equality, as SB3 code reads infos by key (the order is not part of the API)
        assert set(x) == set(y), f"{where}: keys {list(x)} != {list(y)}"
        for k in x:
            if k == "t":  # Monitor's wall-clock time since it was built
                continue
            _assert_same(x[k], y[k], f"{where}[{k!r}]")
    elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        np.testing.assert_array_equal(x, y, err_msg=where)
        assert np.asarray(x).dtype == np.asarray(y).dtype, where
    else:
        assert x == y and type(x) is type(y), f"{where}: {x!r} ({type(x).__name__}) != {y!r} ({type(y).__name__})"


@pytest.mark.parametrize("task,shield,penalty", [("bounding", False, 0.0), ("proximity", False, 0.0),
                                                 ("bounding", True, 0.1), ("proximity", True, 0.0)])
def test_native_vec_env_equals_dummy_vec_env_of_monitored_envs(task, shield, penalty):
    n, steps = 3, 60
    # Short episodes and strong wind so truncations and terminations both occur.
    kw = {"task": task, "max_episode_steps": 11, "randomize": True, "wind_std_mps2": 5.0}
    ref = _dummy(n, kw, shield, penalty)
    new = make_native_sb3_vec_env(n, kw, seed=None, shield=shield, shield_penalty=penalty)
    for venv in (ref, new):
        venv.seed(7)
    _assert_same(ref.reset(), new.reset(), "reset obs")
    for i in range(n):
        _assert_same(ref.reset_infos[i], new.reset_infos[i], f"reset info {i}")
    rng = np.random.default_rng(0)
    ends = truncs = terms = 0
    for t in range(steps):
        d1, i1, i2 = _step_both(ref, new, rng, t)
        for j in range(n):
            _assert_same(i1[j], i2[j], f"info {j} at step {t}")
            if d1[j]:
                _assert_same(ref.reset_infos[j], new.reset_infos[j], f"reset info {j} at step {t}")
        ends += int(d1.sum())
        truncs += sum(bool(x["TimeLimit.truncated"]) for x in i1)
        terms += sum(bool(d and not x["TimeLimit.truncated"]) for d, x in zip(d1, i1, strict=True))
    assert truncs >= 3, (ends, truncs, terms)
    if not shield:  # the shield keeps these episodes alive; unshielded both kinds of end occur
        assert terms >= 2, (ends, truncs, terms)
    assert new.env_is_wrapped(Monitor) == [True] * n
    ref.close()
    new.close()


def test_info_keys_keeps_those_keys_of_the_full_infos_and_sb3s_own():
    n, kw = 3, {"task": "proximity", "max_episode_steps": 11, "randomize": True, "wind_std_mps2": 5.0}
    full = make_native_sb3_vec_env(n, kw, seed=4, shield=True, shield_penalty=0.1)
    kept = make_native_sb3_vec_env(n, kw, seed=4, shield=True, shield_penalty=0.1,
                                   info_keys=("cost", "shield_action"))
    _assert_same(full.reset(), kept.reset(), "reset obs")
    rng = np.random.default_rng(1)
    ends = 0
    for t in range(40):
        d1, i1, i2 = _step_both(full, kept, rng, t)
        for j in range(n):
            own = ["episode", "TimeLimit.truncated", "terminal_observation"] if d1[j] else ["TimeLimit.truncated"]
            # the kept keys (info_keywords' episode_cost included), in the env's order, then SB3's
            assert list(i2[j]) == ["cost", "episode_cost", "shield_action"] + own, (t, j, list(i2[j]))
            _assert_same({k: i1[j][k] for k in i2[j]}, i2[j], f"info {j} at step {t}")
        ends += int(d1.sum())
    assert ends >= 3
    # the env itself built only the kept keys of its own (the shield adds its four)
    assert [f[0] for f in kept.venv.unwrapped._info_fields] == ["cost", "episode_cost"]
    with pytest.raises(ValueError, match="info_keys"):
        make_native_sb3_vec_env(1, kw, info_keys="cost")
    with pytest.raises(ValueError, match=r"\['costs'\] are not keys"):
        make_native_sb3_vec_env(1, kw, info_keys=("costs",))
    with pytest.raises(ValueError, match="shield_action"):  # a shield key without the shield
        make_native_sb3_vec_env(1, kw, info_keys=("shield_action",))


def test_ppo_learns_the_same_on_both_vec_envs():
    """Same seeds, same data: PPO's parameters after two updates are bit-identical."""
    import torch
    from stable_baselines3 import PPO

    kw = {"task": "bounding", "max_episode_steps": 40}

    def params(venv):
        torch.manual_seed(0)
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=2, seed=3, verbose=0,
                    policy_kwargs={"net_arch": [16]})
        model.learn(128)
        return torch.cat([p.detach().ravel() for p in model.policy.parameters()]).numpy()

    np.testing.assert_array_equal(params(_dummy(2, kw, False, 0.0)),
                                  params(make_native_sb3_vec_env(2, kw)))


def test_split_infos_keeps_only_masked_in_entries():
    infos = {"a": np.array([1.0, 2.0]), "_a": np.array([True, True]),
             "b": np.array([3, 4]), "_b": np.array([False, True]),
             "d": {"x": np.ones((2, 2)), "_x": np.array([True, True])}, "_d": np.array([True, True])}
    out = split_infos(infos, 2)
    assert out[0].keys() == {"a", "d"} and out[1].keys() == {"a", "d", "b"}
    assert out[1]["b"] == 4 and type(out[1]["b"]) is np.int64 and type(out[0]["a"]) is np.float64
    np.testing.assert_array_equal(out[1]["d"]["x"], [1.0, 1.0])
    # Extra keys come after the env's own, partial ones included (DummyVecEnv's order).
    out = split_infos(infos, 2, extra=(("TimeLimit.truncated", [False, True]),))
    assert list(out[1]) == ["a", "d", "b", "TimeLimit.truncated"] and out[1]["TimeLimit.truncated"] is True
    del infos["_b"], infos["b"]
    assert list(split_infos(infos, 2, extra=(("e", [1, 2]),))[0]) == ["a", "d", "e"]


def test_bad_seed_and_options_are_refused():
    venv = make_native_sb3_vec_env(2, {"task": "bounding"})
    venv._seeds = [1, None]
    with pytest.raises(ValueError, match="seed every sub-env or none"):
        venv.reset()
    venv._seeds = [None, None]
    venv.set_options({"x": 1})
    with pytest.raises(ValueError, match="reset options are not supported"):
        venv.reset()
    with pytest.raises(NotImplementedError, match="--vec-env dummy"):
        venv.env_method("render")
