"""PPO (and PPO-Lagrangian) that learns from the action the shield applied, not the one it sampled.

    from tunnelflight.train.applied_action import applied_action_class
    from stable_baselines3 import PPO
    model = applied_action_class(PPO)("MlpPolicy", shielded_venv)   # --shield-learn applied

Behind the CBF shield (``--shield train``) SB3 stores the policy's own Gaussian sample
in the rollout buffer, so the ratio and the advantage are credited to an action the
env never received wherever the shield changed it; the shield is invisible to the
learner but for the reward penalty. This mode stores, per env and step, what the env
did instead:

* **Where the shield changed the action** (``info["shield_action"]`` differs from the
  clipped sample SB3 sent): the applied action, and as its "old" log-probability the
  rollout policy's log-density of that action, ``policy.get_distribution(obs).log_prob``
  at the same observation and parameters that drew the sample. PPO's ratio
  pi_theta(a_applied|s) / pi_old(a_applied|s) then starts at 1 and the advantage of
  what the env did moves the policy's density toward (or away from) the shield's
  action: the policy learns the correction. This is the usual heuristic of learning
  from shielded actions, not an unbiased estimator: the behaviour distribution is the
  shield's image of pi_old, which has mass on the barrier's boundary that no density
  of pi describes; an applied action on the box face (the shield's full push) is
  scored by the Gaussian density at the face.
* **Elsewhere** the unclipped sample and its log-probability are kept unchanged (SB3's
  own convention): the env's response to it equals its response to the clipped
  action, and the sample is a genuine draw of pi_old, so the ratio is PPO's usual
  one. Storing the clipped action there instead would score every sample beyond the
  box by the density at the face rather than the mass of the clipped tail, a biased
  ratio on the (many) steps where the shield did nothing.
* **Except in the rollout policy's far tail**: where the applied action lies more than
  ``MAX_SIGMAS`` standard deviations (Mahalanobis distance under the diagonal Gaussian)
  from the rollout policy's mean, the row keeps the sample and its log-probability, as
  ``sampled`` does. Why: once the policy's mean leaves the [-1, 1] box (where the env
  sees only the clipped sample) while its std shrinks, the shield's in-box actions sit
  many stds out; a row's log-probability moves by (a - mean) / std**2 per unit of mean
  and by z**2 - 1 per unit of log-std, so at z = 8-18 ten epochs of small steps move its
  log-ratio by +-20-30 and PPO's ratio overflows. Within the bound a row is as sensitive
  as one of PPO's own tail samples. The bound changes what is learned: by 600k steps most
  changed rows are far-tail rows (docs/training.md, "Learning from the applied action").

The comparison is with the action SB3 sent (recorded by a pass-through ``VecEnv``
tap), not ``info["shield_intervened"]``, so a shield that reports an intervention
but returns the same action replaces nothing. Where no action is changed the buffer
is bit-identical to plain PPO's (tested). Logged per rollout to TensorBoard:
``shield/applied_fraction`` (share of stored actions replaced) and
``shield/tail_fraction`` (share of stored actions that the shield changed but whose
applied action was beyond ``MAX_SIGMAS``, so the sample was kept).
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import VecEnvWrapper

from tunnelflight.train.ppo_lag import PPOLagrangian

APPLIED_KEY = "shield_action"
# Mahalanobis bound for storing an applied action. A genuine 4-d sample lies beyond 4 stds
# with probability 0.3 %, so every applied action the policy could plausibly have drawn is
# kept; at 4 stds a row's log-prob sensitivity to the log-std (z**2 - 1 <= 15) is that of
# PPO's own rare tail samples, against 63-334 (z = 8-18) for the rows that diverged.
MAX_SIGMAS = 4.0


class _StepTap(VecEnvWrapper):
    """Pass-through VecEnv that remembers the actions sent and the infos of the last step."""

    def __init__(self, venv) -> None:
        super().__init__(venv)
        self.sent: np.ndarray | None = None
        self.infos: list[dict] | None = None

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self.sent = np.array(actions, copy=True)  # the caller's array may be reused
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.infos = infos
        return obs, rewards, dones, infos


def applied_rows(sent: np.ndarray, infos) -> tuple[np.ndarray, np.ndarray]:
    """(mask of envs whose applied action differs from the one sent, applied actions (n, dim)).

    :raises KeyError: an info without ``shield_action`` (the env is not shielded).
    """
    try:
        applied = np.stack([np.asarray(info[APPLIED_KEY], dtype=np.float32) for info in infos])
    except KeyError:
        raise KeyError(f"shield_learn='applied' needs the CBF shield's info[{APPLIED_KEY!r}] from "
                       f"every training step (--shield train); this env's info has keys "
                       f"{sorted(infos[0])}") from None
    sent = np.asarray(sent, dtype=np.float32).reshape(applied.shape)
    return np.any(applied != sent, axis=1), applied


def replace_applied(policy, obs, actions: np.ndarray, log_probs: th.Tensor, mask: np.ndarray,
                    applied: np.ndarray, max_sigmas: float = MAX_SIGMAS
                    ) -> tuple[np.ndarray, th.Tensor, np.ndarray]:
    """``actions`` and ``log_probs`` with rows ``mask`` replaced by ``applied`` and its
    log-probability under ``policy`` at ``obs``, except rows whose applied action lies more
    than ``max_sigmas`` stds (Mahalanobis) from the policy's mean, which keep the sample
    (module docstring); the inputs untouched.

    :return: (actions, log_probs, the rows replaced: ``mask`` less the far-tail rows).
    """
    with th.no_grad():
        # The whole batch: a gSDE distribution is built per batch, and this is rare work.
        dist = policy.get_distribution(obs_as_tensor(obs, policy.device))
        target = th.as_tensor(applied, device=policy.device)
        gauss = dist.distribution  # the diagonal Normal behind the (unsquashed) policy
        z2 = (((target - gauss.mean) / gauss.stddev) ** 2).sum(dim=1).cpu().numpy()
        new = dist.log_prob(target)
    keep = mask & (z2 <= max_sigmas ** 2)
    actions = actions.copy()
    actions[keep] = applied[keep]
    log_probs = log_probs.clone()
    rows = th.as_tensor(keep, device=log_probs.device)
    log_probs[rows] = new[rows].to(log_probs.dtype)
    return actions, log_probs, keep


class AppliedActionMixin:
    """``collect_rollouts`` of the algorithm it is mixed into, storing applied actions."""

    def _setup_model(self) -> None:
        super()._setup_model()
        if not isinstance(self.action_space, spaces.Box) or self.policy.squash_output:
            raise ValueError("shield_learn='applied' needs a Box action space and an unsquashed "
                             f"Gaussian policy, got {self.action_space} (squash_output="
                             f"{self.policy.squash_output})")

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        tap = _StepTap(env)
        store = rollout_buffer.add
        counts = [0, 0, 0]  # replaced, changed but in the far tail (kept the sample), stored

        def add(obs, action, reward, episode_start, value, log_prob):
            mask, applied = applied_rows(tap.sent, tap.infos)
            keep = mask
            if mask.any():
                action, log_prob, keep = replace_applied(self.policy, obs, action, log_prob, mask, applied)
            counts[0] += int(keep.sum())
            counts[1] += int(mask.sum() - keep.sum())
            counts[2] += mask.size
            store(obs, action, reward, episode_start, value, log_prob)

        # The base loop (SB3's, or PPO-Lagrangian's) calls add right after env.step: the
        # instance attribute shadows the method for this rollout only.
        rollout_buffer.add = add
        try:
            done = super().collect_rollouts(tap, callback, rollout_buffer, n_rollout_steps)
        finally:
            del rollout_buffer.add
        if counts[2] and getattr(self, "_logger", None) is not None:  # set by learn()
            self.logger.record("shield/applied_fraction", counts[0] / counts[2])
            self.logger.record("shield/tail_fraction", counts[1] / counts[2])
        return done


class AppliedActionPPO(AppliedActionMixin, PPO):
    """SB3's PPO learning from the shield's applied action (module docstring)."""


class AppliedActionPPOLagrangian(AppliedActionMixin, PPOLagrangian):
    """PPO-Lagrangian learning from the shield's applied action (module docstring)."""


def applied_action_class(base: type) -> type:
    """The applied-action class of ``base`` (SB3's ``PPO`` or ``PPOLagrangian``)."""
    variants = {PPO: AppliedActionPPO, PPOLagrangian: AppliedActionPPOLagrangian}
    if base in variants:
        return variants[base]
    raise TypeError(f"no applied-action variant of {base.__name__} (PPO and PPOLagrangian have one)")
