"""PPO-Lagrangian on a task where the constraint binds, the multiplier update rule, and
the ``--algo ppo_lag`` pipeline (save, load, resume with the multiplier kept)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")

from tunnelflight.train.ppo_lag import LagrangeState, PPOLagrangian, pid_lagrange_update  # noqa: E402

EPISODE_STEPS = 20


class CostlyActionEnv(gym.Env):
    """Reward a (the larger the better), cost 1 whenever a > 0: unconstrained, the best
    policy pays the cost on every step (20 per episode); under a limit of 2 per episode
    it must keep a <= 0 on at least 90 % of steps."""

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        a = float(np.clip(action[0], -1.0, 1.0))
        self._t += 1
        obs = np.array([self._t / EPISODE_STEPS], np.float32)
        return obs, a, False, self._t >= EPISODE_STEPS, {"cost": float(a > 0.0)}


def _venv(seed: int):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: Monitor(CostlyActionEnv()) for _ in range(4)])
    venv.seed(seed)
    return venv


class _Recording(PPOLagrangian):
    """Records (mean cost of the episodes that ended in the rollout, multiplier after the
    update) at every update."""

    def train(self) -> None:
        super().train()
        self.history.append((float(np.mean(self._ended_costs)), self.multiplier))


SETTINGS = dict(n_steps=64, batch_size=128, n_epochs=4, gamma=0.9, learning_rate=3e-3, seed=0,
                policy_kwargs={"net_arch": [16]}, verbose=0)
ROLLOUTS = 20


def test_multiplier_rises_above_the_limit_and_the_cost_falls():
    import torch

    torch.set_num_threads(1)
    model = _Recording("MlpPolicy", _venv(0), cost_limit=2.0, lagrange_ki=0.2, **SETTINGS)
    model.history = []
    model.learn(ROLLOUTS * 64 * 4)
    costs, lams = zip(*model.history, strict=True)
    assert len(costs) == ROLLOUTS
    # First rollouts: about half the actions are positive (cost ~10 > 2): lambda climbs.
    assert costs[0] > 5.0 and lams[0] > 0.0
    assert all(b > a for a, b in zip(lams[:5], lams[1:6], strict=True))
    assert max(lams) > 5.0
    # ... and the policy learns to pay less: the last five rollouts near the limit.
    assert np.mean(costs[-5:]) < 0.5 * np.mean(costs[:3]), (costs[:3], costs[-5:])
    assert np.mean(costs[-5:]) < 3.0, costs[-5:]


def test_unconstrained_ppo_pays_the_cost():
    """The contrast: plain PPO with the same settings makes the costly action the rule."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    model = PPO("MlpPolicy", _venv(0), **SETTINGS)
    model.learn(ROLLOUTS * 64 * 4)
    actions, _ = model.predict(np.zeros((256, 1), np.float32), deterministic=False)
    assert np.mean(actions > 0) > 0.8


def test_pid_update_rule():
    s = LagrangeState(0.0, 0.0, None)
    s = pid_lagrange_update(s, ep_cost=12.0, cost_limit=2.0, kp=0.0, ki=0.1, kd=0.0)
    assert s.multiplier == pytest.approx(1.0) and s.prev_cost == 12.0
    s = pid_lagrange_update(s, ep_cost=0.0, cost_limit=2.0, kp=0.0, ki=0.1, kd=0.0)
    assert s.multiplier == pytest.approx(0.8)  # gradient ascent: 1.0 + 0.1 * (0 - 2)
    for _ in range(10):
        s = pid_lagrange_update(s, ep_cost=0.0, cost_limit=2.0, kp=0.0, ki=0.1, kd=0.0)
    assert s.multiplier == 0.0 and s.integral == 0.0  # projected onto lambda >= 0
    # P and D terms: lambda = kp e + I + kd max(0, J - J_prev)
    s = pid_lagrange_update(LagrangeState(0.0, 0.0, 4.0), ep_cost=6.0, cost_limit=2.0,
                            kp=0.5, ki=0.1, kd=0.25)
    assert s.integral == pytest.approx(0.4)
    assert s.multiplier == pytest.approx(0.5 * 4.0 + 0.4 + 0.25 * 2.0)


def test_bad_lagrangian_arguments_are_refused():
    with pytest.raises(ValueError, match="cost_limit must be a finite number >= 0"):
        PPOLagrangian("MlpPolicy", _venv(0), cost_limit=-1.0)
    with pytest.raises(KeyError, match=r"info\['cost'\]"):
        from stable_baselines3.common.vec_env import DummyVecEnv

        PPOLagrangian("MlpPolicy", DummyVecEnv([lambda: gym.make("Pendulum-v1")]),
                      cost_limit=1.0, n_steps=8, batch_size=8).learn(8)


def test_ppo_lag_pipeline_logs_saves_loads_and_resumes(tmp_path):
    from tunnelflight.train import load_policy
    from tunnelflight.train import run_dir as rd
    from tunnelflight.train.__main__ import main

    run = tmp_path / "lag"
    args = ["--task", "bounding", "--algo", "ppo_lag", "--cost-limit", "5", "--lagrange-ki", "0.05",
            "--n-envs", "4", "--n-steps", "64", "--batch-size", "128", "--n-epochs", "1",
            "--total-timesteps", "512", "--eval-freq", "512", "--checkpoint-freq", "256",
            "--n-eval-episodes", "1", "--progress-bar", "false",
            "--env-kwargs", '{"max_episode_steps": 30}', "--run-dir", str(run)]
    assert main(args) == 0
    from tunnelflight.train.policy import load_model_files

    model, _, _ = load_model_files(run, algo_class=PPOLagrangian)
    assert isinstance(model, PPOLagrangian) and model.cost_limit == 5.0
    lam = model.multiplier
    assert lam > 0.0  # random flight leaves the sphere on most steps: cost above 5
    policy = load_policy(run)  # evaluation needs only the actor
    obs, _ = policy.make_env().reset(seed=0)
    assert policy.predict(obs)[0].shape == (4,)
    # The multiplier and the cost curve are in TensorBoard.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = set()
    for ev in (run / "tb").rglob("events.out.tfevents.*"):
        acc = EventAccumulator(str(ev))
        acc.Reload()
        tags |= set(acc.Tags()["scalars"])
    assert {"lagrangian/multiplier", "lagrangian/ep_cost_mean", "rollout/ep_cost_mean"} <= tags
    # Resume keeps the multiplier's state and continues.
    assert main(["--run-dir", str(run), "--resume", "--total-timesteps", "768",
                 "--progress-bar", "false"]) == 0
    resumed, _, _ = load_model_files(run, algo_class=PPOLagrangian)
    assert resumed.num_timesteps == 768
    # The resume started from the 512 checkpoint (taken during that rollout, before its
    # update): its multiplier state was stored, not reset to the initial value.
    ckpt, _, _ = load_model_files(rd.checkpoint_dir(run, 512), algo_class=PPOLagrangian)
    assert ckpt.multiplier > 0.0 and ckpt.lagrange_state.prev_cost is not None
    assert resumed.lagrange_state.integral > ckpt.lagrange_state.integral  # cost still above 5
    assert json.loads((run / "config.json").read_text())["algo"] == "ppo_lag"


class EndsAtFiveEnv(CostlyActionEnv):
    """CostlyActionEnv whose episodes terminate (a crash, not a time limit) at step 5
    when the first action was negative, else run to the limit."""

    def step(self, action):
        obs, reward, _, truncated, info = super().step(action)
        if self._t == 1:
            self._crashing = float(action[0]) < 0.0
        return obs, reward, self._crashing and self._t == 5, truncated, info


@pytest.mark.parametrize("crash_cost", ["none", "remaining"])
def test_a_crash_costs_the_steps_it_did_not_fly(crash_cost):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: Monitor(EndsAtFiveEnv()) for _ in range(4)])
    venv.seed(0)
    model = PPOLagrangian("MlpPolicy", venv, cost_limit=2.0, crash_cost=crash_cost,
                          episode_steps=EPISODE_STEPS if crash_cost == "remaining" else None, **SETTINGS)
    _, callback = model._setup_learn(64 * 4, None)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, 64)
    buf = model.rollout_buffer
    ends = np.argwhere(buf.episode_starts[1:] > 0)  # the step before each episode start
    assert len(ends) > 10
    gamma = SETTINGS["gamma"]
    crash = (1.0 - gamma ** (EPISODE_STEPS - 5)) / (1.0 - gamma)
    n_crashes = 0
    for step, env_i in ends:
        flown = step + 1 - np.flatnonzero(buf.episode_starts[: step + 1, env_i] > 0).max()
        extra = buf.costs[step, env_i] - float(buf.actions[step, env_i, 0] > 0.0)
        if flown == 5:  # a crash
            n_crashes += 1
            assert extra == pytest.approx(crash if crash_cost == "remaining" else 0.0, abs=1e-5)
        else:  # a time limit: bootstrapped with V_c, never the crash cost
            assert flown == EPISODE_STEPS and abs(extra - crash) > 1.0
    assert n_crashes > 3
    per_episode = model._ended_costs
    if crash_cost == "remaining":  # every crashed episode counts its 15 unflown steps
        assert sum(c >= EPISODE_STEPS - 5 for c in per_episode) >= n_crashes
    else:
        assert max(per_episode) <= EPISODE_STEPS


def test_crash_cost_needs_the_time_limit():
    with pytest.raises(ValueError, match="episode_steps"):
        PPOLagrangian("MlpPolicy", _venv(0), cost_limit=2.0, crash_cost="remaining")
    with pytest.raises(ValueError, match="crash_cost"):
        PPOLagrangian("MlpPolicy", _venv(0), cost_limit=2.0, crash_cost="always")


class InterventionEnv(CostlyActionEnv):
    """CostlyActionEnv seen through a shield: the env's own cost is 1 only at a > 0.9, and
    ``shield_intervened`` is set whenever a > 0."""

    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        a = float(np.clip(action[0], -1.0, 1.0))
        return obs, r, term, trunc, {"cost": float(a > 0.9), "shield_intervened": np.bool_(a > 0.0)}


@pytest.mark.parametrize("source", ["env", "shield"])
def test_the_shield_cost_source_counts_interventions(source):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: Monitor(InterventionEnv()) for _ in range(4)])
    venv.seed(0)
    model = PPOLagrangian("MlpPolicy", venv, cost_limit=2.0, cost_source=source, **SETTINGS)
    _, callback = model._setup_learn(64 * 4, None)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, 64)
    buf = model.rollout_buffer
    a = np.clip(buf.actions[..., 0], -1.0, 1.0)
    last = np.zeros_like(a, dtype=bool)
    last[:-1] = buf.episode_starts[1:] > 0  # time-limit steps carry a bootstrapped V_c
    expected = (a > 0.0) if source == "shield" else (a > 0.9)
    assert 0.2 < np.mean(a > 0.0) < 0.8 and np.any((a > 0.0) & (a <= 0.9))
    np.testing.assert_allclose(buf.costs[~last], expected[~last].astype(np.float32), atol=1e-6)


def test_shield_cost_source_is_checked():
    from tunnelflight.train.config import TrainConfig

    with pytest.raises(ValueError, match="cost_source"):
        PPOLagrangian("MlpPolicy", _venv(0), cost_limit=2.0, cost_source="interventions")
    with pytest.raises(ValueError, match="lag_cost 'shield' needs algo='ppo_lag' and shield='train'"):
        TrainConfig(algo="ppo_lag", cost_limit=200.0, lag_cost="shield", shield="deploy")
    with pytest.raises(KeyError, match="shield_intervened"):
        model = PPOLagrangian("MlpPolicy", _venv(0), cost_limit=2.0, cost_source="shield", n_steps=8,
                              batch_size=8)
        model.learn(8)
    assert TrainConfig(algo="ppo_lag", cost_limit=200.0, lag_cost="shield", shield="train").lag_cost == "shield"
