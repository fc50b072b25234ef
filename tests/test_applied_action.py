"""``--shield-learn applied``: the rollout holds the shield's applied action (and its
log-probability under the policy) where the shield changed the action, the sample
elsewhere, and is bit-identical to plain PPO's where the shield changes nothing."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")

import torch as th  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper  # noqa: E402

from tunnelflight.train import TrainConfig  # noqa: E402
from tunnelflight.train.__main__ import main  # noqa: E402
from tunnelflight.train.applied_action import (  # noqa: E402
    MAX_SIGMAS,
    AppliedActionPPO,
    AppliedActionPPOLagrangian,
    applied_action_class,
    replace_applied,
)
from tunnelflight.train.ppo_lag import PPOLagrangian  # noqa: E402

N_ENVS, N_STEPS = 2, 32
CAP = 0.2  # the stub shield's limit on action[0]


class StubShieldEnv(gym.Env):
    """A 4-d action env with a stand-in shield: it caps action[0] at CAP (when ``cap``)
    and reports what it applied in ``info["shield_action"]``, as CBFShield does."""

    observation_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)

    def __init__(self, cap: bool = True, report: bool = True):
        self.cap, self.report = cap, report
        self.received: list[np.ndarray] = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), {}

    def step(self, action):
        action = np.asarray(action, dtype=np.float32)
        self.received.append(action.copy())
        applied = action.copy()
        hit = self.cap and applied[0] > CAP
        if hit:
            applied[0] = CAP
        self._t += 1
        obs = self.np_random.uniform(-1, 1, 3).astype(np.float32)
        info = {"cost": float(applied[1] > 0.0)}
        if self.report:
            info.update(shield_action=applied, shield_intervened=np.bool_(hit))
        return obs, float(applied[0] - 0.1 * np.sum(applied[1:] ** 2)), False, self._t >= 25, info


def _venv(**kw):
    venv = DummyVecEnv([lambda: Monitor(StubShieldEnv(**kw)) for _ in range(N_ENVS)])
    venv.seed(0)
    return venv


SETTINGS = dict(n_steps=N_STEPS, batch_size=32, n_epochs=2, seed=3, verbose=0,
                policy_kwargs={"net_arch": [8]})


def _snapshots(cls, venv, rollouts: int = 2, **kw):
    """Buffers as filled (before each update), and the policy's log-probability of the
    stored actions at that moment."""

    class Probe(cls):
        def train(self):
            buf = self.rollout_buffer
            obs = th.as_tensor(buf.observations.reshape(-1, 3))
            acts = th.as_tensor(buf.actions.reshape(-1, 4))
            with th.no_grad():
                _, lp, _ = self.policy.evaluate_actions(obs, acts)
            self.snaps.append({k: np.array(getattr(buf, k)) for k in
                               ("observations", "actions", "rewards", "values", "log_probs",
                                "advantages", "returns")} | {"eval_log_probs": lp.numpy()})
            super().train()

    th.set_num_threads(1)
    model = Probe("MlpPolicy", venv, **SETTINGS, **kw)
    model.snaps = []
    model.learn(rollouts * N_STEPS * N_ENVS)
    return model


@pytest.mark.parametrize("cls,kw", [(AppliedActionPPO, {}),
                                    (AppliedActionPPOLagrangian, {"cost_limit": 1.0})])
def test_buffer_holds_the_applied_action_where_the_shield_changed_it(cls, kw):
    venv = _venv()
    model = _snapshots(cls, venv, rollouts=1, **kw)
    (snap,) = model.snaps
    received = np.stack([np.stack(env.unwrapped.received[:N_STEPS]) for env in venv.envs], axis=1)
    stored = snap["actions"]  # (n_steps, n_envs, 4)
    changed = received[..., 0] > CAP
    assert 0.1 < changed.mean() < 0.9  # both kinds of rows are tested
    applied = received.copy()
    applied[..., 0] = np.minimum(applied[..., 0], CAP)
    np.testing.assert_array_equal(stored[changed], applied[changed])
    # Elsewhere the unclipped Gaussian sample, which the env saw clipped.
    np.testing.assert_array_equal(np.clip(stored[~changed], -1, 1), received[~changed])
    assert np.abs(stored[~changed]).max() > 1.0
    # The stored log-probability is the policy's of the stored action, in every row.
    np.testing.assert_allclose(snap["log_probs"].ravel(), snap["eval_log_probs"], rtol=0, atol=1e-5)


@pytest.mark.parametrize("base,kw", [(PPO, {}), (PPOLagrangian, {"cost_limit": 1.0})])
def test_where_nothing_is_changed_the_run_is_bit_identical_to_plain_ppo(base, kw):
    plain = _snapshots(base, _venv(cap=False), **kw)
    applied = _snapshots(applied_action_class(base), _venv(cap=False), **kw)
    assert len(plain.snaps) == len(applied.snaps) == 2
    for a, b in zip(plain.snaps, applied.snaps, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    for p, q in zip(plain.policy.parameters(), applied.policy.parameters(), strict=True):
        assert th.equal(p, q)


def _pin_policy(policy, mean: list[float], std: float) -> None:
    """Make ``policy``'s Gaussian state-independent: mean ``mean``, std ``std`` in every dim."""
    with th.no_grad():
        policy.action_net.weight.zero_()
        policy.action_net.bias.copy_(th.tensor(mean))
        policy.log_std.fill_(float(np.log(std)))


def test_only_applied_actions_within_max_sigmas_are_stored():
    model = AppliedActionPPO("MlpPolicy", _venv(), **SETTINGS)
    _pin_policy(model.policy, [0.0] * 4, 0.1)
    obs = np.zeros((3, 3), np.float32)
    sample = np.full((3, 4), 0.05, np.float32)
    sample_lp = th.tensor([-1.0, -2.0, -3.0])
    applied = sample.copy()
    applied[:, 0] = [0.1 * (MAX_SIGMAS - 0.1), 0.1 * (MAX_SIGMAS + 0.1), 0.3]
    mask = np.array([True, True, False])
    actions, log_probs, kept = replace_applied(model.policy, obs, sample, sample_lp, mask, applied)
    np.testing.assert_array_equal(kept, [True, False, False])
    np.testing.assert_array_equal(actions, np.stack([applied[0], sample[1], sample[2]]))
    with th.no_grad():
        lp0 = model.policy.get_distribution(th.as_tensor(obs[:1])).log_prob(th.as_tensor(applied[:1]))
    np.testing.assert_allclose(log_probs.numpy(), [lp0.item(), -2.0, -3.0], rtol=1e-6)
    assert sample_lp.tolist() == [-1.0, -2.0, -3.0] and sample[0, 0] == np.float32(0.05)  # inputs untouched


def test_an_applied_action_far_in_the_tail_keeps_ppo_finite():
    """The policy's mean beyond the box (5) with a small std (0.01): every sample is sent
    clipped to 1 and the stub shield caps it at CAP, 480 stds from the mean. Storing that
    action would make the ratio overflow after one step; the rows keep the sample."""
    venv = _venv()
    model = AppliedActionPPO("MlpPolicy", venv, **SETTINGS)
    _pin_policy(model.policy, [5.0, 0.0, 0.0, 0.0], 0.01)
    _, callback = model._setup_learn(N_STEPS * N_ENVS)
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, N_STEPS)
    buf = model.rollout_buffer
    received = np.stack([np.stack(env.unwrapped.received[:N_STEPS]) for env in venv.envs], axis=1)
    assert np.all(received[..., 0] == 1.0)  # the shield changed every action
    np.testing.assert_array_equal(np.clip(buf.actions, -1, 1), received)  # the samples
    assert buf.actions[..., 0].min() > 4.9
    obs = th.as_tensor(buf.observations.reshape(-1, 3))
    acts = th.as_tensor(buf.actions.reshape(-1, 4))
    with th.no_grad():
        _, lp, _ = model.policy.evaluate_actions(obs, acts)
    np.testing.assert_allclose(buf.log_probs.ravel(), lp.numpy(), rtol=0, atol=1e-4)
    buf.compute_returns_and_advantage(last_values=th.zeros(N_ENVS), dones=np.zeros(N_ENVS))
    model.train()
    assert np.isfinite(model.logger.name_to_value["train/approx_kl"])
    assert model.logger.name_to_value["train/approx_kl"] < 1.0
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
    with th.no_grad():
        _, lp_new, _ = model.policy.evaluate_actions(obs, acts)
    assert np.abs(lp_new.numpy() - buf.log_probs.ravel()).max() < 5.0  # PPO's log-ratio


def test_an_unshielded_env_is_a_clear_error():
    model = AppliedActionPPO("MlpPolicy", _venv(report=False), **SETTINGS)
    with pytest.raises(KeyError, match=r"needs the CBF shield's info\['shield_action'\]"):
        model.learn(N_STEPS * N_ENVS)


def test_applied_class_lookup():
    assert applied_action_class(PPO) is AppliedActionPPO
    assert applied_action_class(PPOLagrangian) is AppliedActionPPOLagrangian
    with pytest.raises(TypeError, match="no applied-action variant of A2C"):
        from stable_baselines3 import A2C

        applied_action_class(A2C)


# ---- configuration and command line ---------------------------------------------------------
def test_config_names_the_field_and_its_values():
    with pytest.raises(ValueError, match=r"shield_learn must be one of \('sampled', 'applied'\)"):
        TrainConfig(shield="train", shield_learn="both")
    with pytest.raises(ValueError, match="shield_learn 'applied' needs shield='train'"):
        TrainConfig(shield="deploy", shield_learn="applied")
    assert TrainConfig().shield_learn == "sampled"
    assert TrainConfig.from_dict({"shield": "train"}).shield_learn == "sampled"  # older runs


def test_cli_error_names_the_option(tmp_path, capsys):
    assert main(["--shield-learn", "applied", "--run-dir", str(tmp_path / "r")]) == 2
    assert "--shield-learn 'applied' needs shield='train'" in capsys.readouterr().err


# ---- TunnelFlight with the real shield --------------------------------------------------------
class _Recorder(VecEnvWrapper):
    """Records the actions sent and the infos returned per step."""

    def __init__(self, venv):
        super().__init__(venv)
        self.sent, self.infos = [], []

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions):
        self.sent.append(np.array(actions))
        self.venv.step_async(actions)

    def step_wait(self):
        out = self.venv.step_wait()
        self.infos.append(out[3])
        return out


def test_case_i_shield_actions_reach_the_buffer(monkeypatch):
    """Case I with an untrained policy: the shield changes most actions (measured 99 %
    for uniform-ish random actions), and those are what the buffer holds."""
    from tunnelflight.train import envs
    from tunnelflight.train.envs import make_vec_env

    monkeypatch.setattr(envs, "train_info_keys", lambda cfg: None)  # every info key, the flag included
    cfg = TrainConfig(task="bounding", shield="train", shield_learn="applied", n_envs=N_ENVS,
                      n_steps=N_STEPS, batch_size=32)
    venv = _Recorder(make_vec_env(cfg, training=True))
    th.set_num_threads(1)
    model = AppliedActionPPO("MlpPolicy", venv, **{**SETTINGS, "n_epochs": 1})
    _, callback = model._setup_learn(N_STEPS * N_ENVS)
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, N_STEPS)
    buf = model.rollout_buffer
    sent = np.stack(venv.sent)
    applied = np.stack([[info["shield_action"] for info in infos] for infos in venv.infos])
    hit = np.stack([[bool(info["shield_intervened"]) for info in infos] for infos in venv.infos])
    changed = np.any(applied != sent, axis=-1)
    assert changed.mean() > 0.5 and np.array_equal(changed, hit)
    np.testing.assert_array_equal(buf.actions[changed], applied[changed])
    np.testing.assert_array_equal(np.clip(buf.actions[~changed], -1, 1), sent[~changed])
    obs = th.as_tensor(buf.observations.reshape(-1, buf.observations.shape[-1]))
    with th.no_grad():
        _, lp, _ = model.policy.evaluate_actions(obs, th.as_tensor(buf.actions.reshape(-1, 4)))
    np.testing.assert_allclose(buf.log_probs.ravel(), lp.numpy(), rtol=0, atol=1e-5)
    venv.close()


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "ppo_lag"])
@pytest.mark.parametrize("learn", ["sampled", "applied"])
def test_training_runs_behind_the_shield(tmp_path, algo, learn):
    run = tmp_path / "run"
    args = ["--task", "bounding", "--shield", "train", "--shield-learn", learn, "--algo", algo,
            "--n-envs", "2", "--n-steps", "128", "--batch-size", "128", "--n-epochs", "1",
            "--total-timesteps", "512", "--eval-freq", "512", "--checkpoint-freq", "512",
            "--n-eval-episodes", "1", "--progress-bar", "false", "--run-dir", str(run)]
    if algo == "ppo_lag":
        args += ["--cost-limit", "5"]
    assert main(args) == 0
    assert json.loads((run / "config.json").read_text())["shield_learn"] == learn
    summary = json.loads((run / "summary.json").read_text())
    assert summary["num_timesteps"] == 512 and summary["shield_at_eval"] is True
    from tunnelflight.train import load_policy

    policy = load_policy(run)
    for shield in (True, False):  # the evaluation env of either kind, e.g. for python -m eval
        env = policy.make_env(shield=shield)
        obs, _ = env.reset(seed=1)
        assert env.action_space.contains(policy.predict(obs)[0])
        env.close()
