"""Potential-based tracking shaping (train.shaping): each reward gains exactly
gamma Phi(s') - Phi(s), Phi = -k |p_ref - p|, with Phi(s') from the terminal observation at a
truncation and 0 after a termination; and a run with it trains and is switched on by the config."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from tunnel_env.layout import ObsLayout  # noqa: E402
from tunnelflight.train.config import TrainConfig  # noqa: E402
from tunnelflight.train.envs import make_vec_env  # noqa: E402
from tunnelflight.train.shaping import TrackingShaping, tracking_error_m  # noqa: E402
from tunnelflight.train.vec_env import make_native_sb3_vec_env  # noqa: E402


def _error(obs, axes):
    lay = ObsLayout(0)
    r0, yaw = lay["ref_rel_m"].start, lay["euler_rad"].start + 2  # p_ref - p at this step; yaw
    if axes == "x_yaw":
        return np.abs(obs[:, r0]) + np.abs(obs[:, yaw])
    return np.abs(obs[:, r0]) if axes == "x" else np.linalg.norm(obs[:, r0:r0 + 3], axis=1)


@pytest.mark.parametrize("axes", ["xyz", "x", "x_yaw"])
def test_shaped_reward_is_the_potential_difference_at_truncations_and_terminations(axes):
    k, gamma, n = 2.0, 0.9, 4
    # Short episodes and strong wind so truncations and terminations both occur.
    kw = {"task": "bounding", "max_episode_steps": 15, "randomize": True, "wind_std_mps2": 2.0}
    raw, shaped = (make_native_sb3_vec_env(n, kw, seed=None) for _ in range(2))
    shaped = TrackingShaping(shaped, k, gamma, axes)
    for v in (raw, shaped):
        v.seed(3)
    obs = raw.reset()
    np.testing.assert_array_equal(obs, shaped.reset())
    rng = np.random.default_rng(0)
    seen = {"truncated": 0, "terminated": 0}
    for _ in range(200):
        a = np.sign(rng.uniform(-1, 1, (n, 4))).astype(np.float32)
        a[n // 2:] = 0.0  # these hover to the time limit; the others crash
        o1, r1, d1, i1 = raw.step(a)
        o2, r2, d2, i2 = shaped.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(d1, d2)
        phi, nxt = -k * _error(obs, axes), -k * _error(o1, axes)
        for i in np.flatnonzero(d1):
            trunc = i1[i]["TimeLimit.truncated"]
            seen["truncated" if trunc else "terminated"] += 1
            nxt[i] = -k * _error(i1[i]["terminal_observation"][None], axes)[0] if trunc else 0.0
        np.testing.assert_allclose(r2 - r1, gamma * nxt - phi, rtol=1e-5, atol=1e-5)
        # the logged episode returns stay the env's
        for i in np.flatnonzero(d1):
            assert i2[i]["episode"]["r"] == i1[i]["episode"]["r"]
        obs = o1
    assert seen["truncated"] and seen["terminated"], seen


def test_tracking_error_reads_the_reference_row():
    venv = make_native_sb3_vec_env(2, {"task": "proximity", "randomize": True}, seed=0)
    obs = venv.reset()
    layout = venv.get_attr("obs_layout")[0]
    expect = np.linalg.norm(layout.ref_rel(obs)[:, 0], axis=1)
    np.testing.assert_allclose(tracking_error_m(obs), expect, rtol=1e-6)
    assert np.all(expect > 0.0)


def test_config_switches_it_on_for_training_only_and_validates():
    cfg = TrainConfig(task="proximity", n_envs=2, n_steps=8, batch_size=16, tracking_shaping=1.0)
    assert isinstance(make_vec_env(cfg, training=True), TrackingShaping)
    assert not isinstance(make_vec_env(cfg, training=False), TrackingShaping)
    assert not isinstance(make_vec_env(cfg.replace(tracking_shaping=0.0), training=True), TrackingShaping)
    with pytest.raises(ValueError, match="tracking_shaping"):
        TrainConfig(tracking_shaping=-1.0)
    with pytest.raises(ValueError, match="tracking_shaping"):
        TrainConfig(env_id="Pendulum-v1", tracking_shaping=1.0)
    with pytest.raises(ValueError, match="tracking_shaping_axes"):
        TrainConfig(tracking_shaping_axes="x")
    with pytest.raises(ValueError, match="tracking_shaping_axes"):
        TrainConfig(tracking_shaping=1.0, tracking_shaping_axes="yz")
    with pytest.raises(ValueError, match="axes"):
        TrackingShaping(make_vec_env(cfg, training=False), 1.0, 0.99, "yz")
    with pytest.raises(ValueError, match="k_per_m"):
        TrackingShaping(make_vec_env(cfg, training=False), 0.0, 0.99)


def test_training_infos_keep_what_the_learner_reads():
    from tunnelflight.train.envs import train_info_keys

    base = TrainConfig(task="proximity", shield="train", n_envs=2, n_steps=8, batch_size=16)
    assert train_info_keys(base) == ("episode_cost",)
    lag = base.replace(algo="ppo_lag", cost_limit=10.0, lag_cost="shield", shield_learn="applied")
    assert train_info_keys(lag) == ("episode_cost", "cost", "shield_intervened", "shield_action")
    venv = make_vec_env(lag, training=True)
    venv.reset()
    _, _, _, infos = venv.step(np.zeros((2, 4), np.float32))
    assert list(infos[0]) == ["cost", "episode_cost", "shield_intervened", "shield_action", "TimeLimit.truncated"]


# ---- the shield penalty's ramp (a curriculum) ----------------------------------------------
def test_penalty_ramp_values_and_config():
    from tunnelflight.train.envs import ramped_penalty

    assert [ramped_penalty(200.0, 500, s) for s in (0, 250, 500, 900)] == [0.0, 100.0, 200.0, 200.0]
    assert ramped_penalty(200.0, 0, 0) == 200.0
    ok = TrainConfig(task="proximity", shield="train", shield_penalty=5.0, shield_penalty_ramp=0.5)
    assert ok.shield_penalty_ramp == 0.5
    with pytest.raises(ValueError, match=r"shield_penalty_ramp must be a number in \[0, 1\]"):
        ok.replace(shield_penalty_ramp=1.5)
    with pytest.raises(ValueError, match="shield_penalty_ramp needs a shield_penalty > 0"):
        TrainConfig(task="proximity", shield="train", shield_penalty_ramp=0.5)


@pytest.mark.parametrize("vec_env", ["native", "dummy"])
def test_penalty_ramp_sets_every_training_shield_before_each_rollout(tmp_path, vec_env):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from tunnelflight.train.__main__ import main
    from tunnelflight.train.envs import shield_wrappers

    run = tmp_path / "ramp"
    args = ["--task", "proximity", "--shield", "train", "--shield-penalty", "5", "--shield-penalty-mode", "scale",
            "--shield-penalty-ramp", "0.5", "--tracking-shaping", "1", "--vec-env", vec_env, "--n-envs", "2",
            "--n-steps", "128", "--batch-size", "256", "--n-epochs", "1", "--total-timesteps", "1024",
            "--eval-freq", "1024", "--checkpoint-freq", "1024", "--n-eval-episodes", "1", "--progress-bar",
            "false", "--run-dir", str(run)]
    assert main(args) == 0
    seen = {}
    for ev in (run / "tb").rglob("events.out.tfevents.*"):
        acc = EventAccumulator(str(ev))
        acc.Reload()
        seen.update({e.step: e.value for e in acc.Scalars("train/shield_penalty")})
    # rollouts of 256 steps start at 0, 256, 512, 768; the ramp ends at 512 (logged at each rollout's end)
    assert seen == {256: 0.0, 512: 2.5, 768: 5.0, 1024: 5.0}
    from tunnelflight.train import load_policy

    policy = load_policy(run)
    for shield in (None, True, False):  # the evaluation env drops the ramp with the penalty
        env = policy.make_env(shield=shield)
        obs, _ = env.reset(seed=1)
        assert env.action_space.contains(policy.predict(obs)[0])
        env.close()
    cfg = TrainConfig(task="proximity", shield="train", shield_penalty=5.0, n_envs=2, n_steps=8, batch_size=16,
                      vec_env=vec_env, tracking_shaping=1.0)
    assert len(shield_wrappers(make_vec_env(cfg, training=True))) == (1 if vec_env == "native" else 2)
