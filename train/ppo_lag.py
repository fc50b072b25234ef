"""PPO-Lagrangian: stable-baselines3's PPO with a cost critic and a PID Lagrange multiplier.

    from tunnelflight.train.ppo_lag import PPOLagrangian
    model = PPOLagrangian("MlpPolicy", venv, cost_limit=25.0)   # per-episode cost
    model.learn(200_000)

Shielding is one way to keep a learner safe; a constrained objective, max J_r subject to
J_c <= ``cost_limit`` (J_c the expected sum of ``info["cost"]`` per episode), is the other,
and PPO-Lagrangian is its standard baseline. Only what the constraint needs is added to
SB3's PPO (cost critic, cost advantages, the multiplier update of Stooke et al. 2020 and
the combined advantage (A_r - lambda A_c) / (1 + lambda)); each step, its defaults and
its TensorBoard keys are in docs/training.md, "PPO-Lagrangian", and in the docstrings of
``CostCriticPolicy``, ``pid_lagrange_update`` and ``PPOLagrangian`` below.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel
from stable_baselines3.common.utils import obs_as_tensor
from torch import nn
from torch.nn import functional as F

from tunnelflight.train.config import CRASH_COSTS, LAG_COSTS


@dataclass(frozen=True)
class LagrangeState:
    """The PID Lagrangian's state (saved with the model as a JSON list; resume keeps it)."""

    multiplier: float
    integral: float
    prev_cost: float | None


def pid_lagrange_update(state: LagrangeState, ep_cost: float, cost_limit: float,
                        kp: float, ki: float, kd: float) -> LagrangeState:
    """One PID Lagrangian multiplier update (Stooke et al. 2020), once per rollout::

        e = J_c - d
        I <- max(0, I + K_i e)                        (I starts at lagrange_init)
        D = max(0, J_c - J_c,previous)                (0 at the first update)
        lambda = max(0, K_p e + I + K_d D)

    With K_p = K_d = 0 (the defaults) this is projected gradient ascent on the multiplier,
    lambda <- max(0, lambda + K_i (J_c - d)).

    :param ep_cost: J_c, the mean cost of the episodes that ended in this rollout.
    :param cost_limit: d, the per-episode cost limit.
    """
    err = ep_cost - cost_limit
    integral = max(0.0, state.integral + ki * err)
    deriv = 0.0 if state.prev_cost is None else max(0.0, ep_cost - state.prev_cost)
    multiplier = max(0.0, kp * err + integral + kd * deriv)
    return LagrangeState(float(multiplier), float(integral), float(ep_cost))


class CostCriticPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` with a separate cost value MLP (``cost_net``)."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        arch = self.net_arch["vf"] if isinstance(self.net_arch, dict) else list(self.net_arch)
        layers: list[nn.Module] = []
        last = self.features_dim
        for width in arch:
            layers += [nn.Linear(last, width), self.activation_fn()]
            last = width
        layers.append(nn.Linear(last, 1))
        self.cost_net = nn.Sequential(*layers).to(self.device)
        if self.ortho_init:  # the value net's initialisation (SB3: hidden sqrt 2, output 1)
            self.cost_net[:-1].apply(partial(self.init_weights, gain=np.sqrt(2)))
            self.cost_net[-1].apply(partial(self.init_weights, gain=1.0))
        # One optimizer over all parameters; PPO's update leaves the cost net's
        # gradients empty (Adam skips them) and the cost pass leaves the others empty.
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def predict_cost_values(self, obs) -> th.Tensor:
        """V_c(obs), shape (n, 1)."""
        features = BaseModel.extract_features(self, obs, self.vf_features_extractor)
        return self.cost_net(features)


class CostRolloutBuffer(RolloutBuffer):
    """``RolloutBuffer`` plus per-step costs, cost values, cost returns and advantages."""

    def reset(self) -> None:
        super().reset()
        shape = (self.buffer_size, self.n_envs)
        self.costs = np.zeros(shape, dtype=np.float32)
        self.cost_values = np.zeros(shape, dtype=np.float32)
        self.cost_returns = np.zeros(shape, dtype=np.float32)
        self.cost_advantages = np.zeros(shape, dtype=np.float32)

    def add_costs(self, costs: np.ndarray, cost_values: th.Tensor) -> None:
        """Store the step's costs and V_c at the position the next ``add`` fills."""
        self.costs[self.pos] = np.asarray(costs, dtype=np.float32)
        self.cost_values[self.pos] = cost_values.clone().cpu().numpy().flatten()

    def compute_cost_returns_and_advantage(self, last_cost_values: th.Tensor, dones: np.ndarray) -> None:
        """GAE over the costs, the recursion SB3 uses for rewards."""
        last = last_cost_values.clone().cpu().numpy().flatten()
        gae = 0.0
        for step in reversed(range(self.buffer_size)):
            if step == self.buffer_size - 1:
                non_terminal = 1.0 - dones.astype(np.float32)
                next_values = last
            else:
                non_terminal = 1.0 - self.episode_starts[step + 1]
                next_values = self.cost_values[step + 1]
            delta = self.costs[step] + self.gamma * next_values * non_terminal - self.cost_values[step]
            gae = delta + self.gamma * self.gae_lambda * non_terminal * gae
            self.cost_advantages[step] = gae
        self.cost_returns = self.cost_advantages + self.cost_values


class PPOLagrangian(PPO):
    """PPO with a cost critic (``CostCriticPolicy``: V_c regressed on the cost returns by
    MSE after PPO's update), cost advantages A_c (GAE over ``info["cost"]`` with V_c,
    bootstrapped at time-limit truncations as SB3 does for V), the multiplier of
    ``pid_lagrange_update`` from the episodes that ended in the rollout (none ended: no
    update), and the clipped surrogate on (A_r - lambda A_c) / (1 + lambda), A_r
    standardised and A_c centred over the rollout (OmniSafe's convention). Logged:
    ``lagrangian/multiplier``, ``lagrangian/ep_cost_mean``, ``lagrangian/cost_limit``,
    ``train/cost_value_loss``.

    :param cost_limit: d, the per-episode cost limit, >= 0.
    :param lagrange_init: initial multiplier, >= 0.
    :param lagrange_kp, lagrange_ki, lagrange_kd: PID gains, >= 0 (K_i is the step size
        of the plain gradient-ascent update).
    :param crash_cost: ``"none"``, or ``"remaining"``: an episode that terminates (not a
        time limit) at length l also costs ``episode_steps - l``, every step it did not fly
        counted unsafe (in J_c; in the cost returns their discounted sum), so that a crash
        never lowers the cost (with termination free of cost, a large multiplier makes
        ending the episode the cheapest policy: measured on Case I, see docs/training.md).
    :param episode_steps: the time limit in steps; required with ``crash_cost="remaining"``.
    :param cost_source: ``"env"``: the step's cost is ``info["cost"]``; ``"shield"``: it is 1
        where ``info["shield_intervened"]`` or ``info["cost"]`` is set (behind the shield, a
        limit on the intervention rate: ``cost_limit`` = 200 allows 20 % of a 1000-step episode).
    :param kwargs: SB3 PPO arguments.
    """

    policy_aliases = {"MlpPolicy": CostCriticPolicy}

    def __init__(self, policy, env, cost_limit: float = 25.0, lagrange_init: float = 0.0,
                 lagrange_kp: float = 0.0, lagrange_ki: float = 0.01, lagrange_kd: float = 0.0,
                 crash_cost: str = "none", episode_steps: int | None = None,
                 cost_source: str = "env", _init_setup_model: bool = True, **kwargs: Any):
        for name, v in (("cost_limit", cost_limit), ("lagrange_init", lagrange_init),
                        ("lagrange_kp", lagrange_kp), ("lagrange_ki", lagrange_ki),
                        ("lagrange_kd", lagrange_kd)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if crash_cost not in CRASH_COSTS:
            raise ValueError(f"crash_cost must be one of {CRASH_COSTS}, got {crash_cost!r}")
        if crash_cost == "remaining" and (isinstance(episode_steps, bool) or not isinstance(episode_steps, int)
                                          or episode_steps < 1):
            raise ValueError(f"crash_cost 'remaining' needs episode_steps, an int >= 1, got {episode_steps!r}")
        if cost_source not in LAG_COSTS:
            raise ValueError(f"cost_source must be one of {LAG_COSTS}, got {cost_source!r}")
        self.crash_cost, self.episode_steps, self.cost_source = crash_cost, episode_steps, cost_source
        self.cost_limit = float(cost_limit)
        self.lagrange_kp, self.lagrange_ki, self.lagrange_kd = float(lagrange_kp), float(lagrange_ki), float(lagrange_kd)
        self.lagrange_state = LagrangeState(float(lagrange_init), float(lagrange_init), None)
        kwargs.setdefault("rollout_buffer_class", CostRolloutBuffer)
        super().__init__(policy, env, _init_setup_model=False, **kwargs)
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        # a zip loaded without unpickling has no rollout_buffer_class (tunnelflight.train.sb3_files)
        from stable_baselines3.common.buffers import RolloutBuffer

        if self.rollout_buffer_class in (None, RolloutBuffer):
            self.rollout_buffer_class = CostRolloutBuffer
        super()._setup_model()
        if not isinstance(self.policy, CostCriticPolicy):
            raise TypeError(f"PPOLagrangian needs a CostCriticPolicy, got {type(self.policy).__name__}")
        if not isinstance(self.rollout_buffer, CostRolloutBuffer):
            raise TypeError(f"PPOLagrangian needs a CostRolloutBuffer, got {type(self.rollout_buffer).__name__}")
        self._ep_cost_running = np.zeros(self.n_envs)
        self._ended_costs: list[float] = []

    @property
    def multiplier(self) -> float:
        return self.lagrange_state.multiplier

    # The state is kept as a plain list so that SB3's save writes it as JSON (a dataclass
    # would be pickled, and run folders are loaded without unpickling, tunnelflight.train.sb3_files).
    @property
    def lagrange_state(self) -> LagrangeState:
        multiplier, integral, prev_cost = self._lagrange_values
        return LagrangeState(multiplier, integral, prev_cost)

    @lagrange_state.setter
    def lagrange_state(self, state: LagrangeState) -> None:
        prev = None if state.prev_cost is None else float(state.prev_cost)
        self._lagrange_values = [float(state.multiplier), float(state.integral), prev]

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_ep_cost_running", "_ended_costs"]

    # -- rollouts: PPO's collect_rollouts, plus costs -------------------------------------
    def collect_rollouts(self, env, callback, rollout_buffer: CostRolloutBuffer, n_rollout_steps: int) -> bool:
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        self._ended_costs = []
        if len(self._ep_cost_running) != env.num_envs:
            self._ep_cost_running = np.zeros(env.num_envs)
        if self.use_sde:
            self.policy.reset_noise(env.num_envs)
        callback.on_rollout_start()
        while n_steps < n_rollout_steps:
            if self.use_sde and self.sde_sample_freq > 0 and n_steps % self.sde_sample_freq == 0:
                self.policy.reset_noise(env.num_envs)
            with th.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, self.device)
                actions, values, log_probs = self.policy(obs_tensor)
                cost_values = self.policy.predict_cost_values(obs_tensor)
            actions = actions.cpu().numpy()
            clipped_actions = actions
            if isinstance(self.action_space, spaces.Box):
                if self.policy.squash_output:
                    clipped_actions = self.policy.unscale_action(clipped_actions)
                else:
                    clipped_actions = np.clip(actions, self.action_space.low, self.action_space.high)
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            if isinstance(self.action_space, spaces.Discrete):
                actions = actions.reshape(-1, 1)
            # (zips saved before cost_source existed load without it)
            costs = _costs(infos, getattr(self, "cost_source", "env"))
            self._ep_cost_running += costs
            for idx in np.flatnonzero(dones):
                info = infos[idx]
                # (zips saved before crash_cost existed load without it)
                if getattr(self, "crash_cost", "none") == "remaining" and not info.get("TimeLimit.truncated", False):
                    left, discounted = self._crash_cost(info)
                    self._ep_cost_running[idx] += left
                    costs[idx] += discounted
                self._ended_costs.append(float(self._ep_cost_running[idx]))
                self._ep_cost_running[idx] = 0.0
                if info.get("terminal_observation") is not None and info.get("TimeLimit.truncated", False):
                    # A time limit is not a terminal state: bootstrap both values (SB3 #633).
                    terminal_obs = self.policy.obs_to_tensor(info["terminal_observation"])[0]
                    with th.no_grad():
                        rewards[idx] += self.gamma * self.policy.predict_values(terminal_obs)[0].item()
                        costs[idx] += self.gamma * self.policy.predict_cost_values(terminal_obs)[0].item()
            rollout_buffer.add_costs(costs, cost_values)
            rollout_buffer.add(self._last_obs, actions, rewards, self._last_episode_starts, values, log_probs)
            self._last_obs = new_obs
            self._last_episode_starts = dones
        with th.no_grad():
            last_obs = obs_as_tensor(new_obs, self.device)
            values = self.policy.predict_values(last_obs)
            last_cost_values = self.policy.predict_cost_values(last_obs)
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        rollout_buffer.compute_cost_returns_and_advantage(last_cost_values, dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _crash_cost(self, info: dict) -> tuple[int, float]:
        """(count, discounted sum) of the steps a terminated episode did not fly, each a cost of 1."""
        episode = info.get("episode")
        if episode is None:
            raise KeyError("crash_cost 'remaining' needs Monitor's 'episode' info at episode ends "
                           "(wrap the envs in Monitor or use the native TunnelFlight vec env)")
        left = max(int(self.episode_steps) - int(episode["l"]), 0)
        return left, float(left) if self.gamma >= 1.0 else (1.0 - self.gamma ** left) / (1.0 - self.gamma)

    # -- the update -----------------------------------------------------------------------
    def train(self) -> None:
        if self._ended_costs:
            ep_cost = float(np.mean(self._ended_costs))
            self.lagrange_state = pid_lagrange_update(
                self.lagrange_state, ep_cost, self.cost_limit,
                self.lagrange_kp, self.lagrange_ki, self.lagrange_kd)
            self.logger.record("lagrangian/ep_cost_mean", ep_cost)
        lam = self.lagrange_state.multiplier
        self.logger.record("lagrangian/multiplier", lam)
        self.logger.record("lagrangian/cost_limit", self.cost_limit)

        buf = self.rollout_buffer
        adv_r = buf.advantages.astype(np.float64)
        if self.normalize_advantage and adv_r.size > 1:
            adv_r = (adv_r - adv_r.mean()) / (adv_r.std() + 1e-8)
        adv_c = buf.cost_advantages.astype(np.float64)
        adv_c = adv_c - adv_c.mean()
        buf.advantages = ((adv_r - lam * adv_c) / (1.0 + lam)).astype(np.float32)
        normalize = self.normalize_advantage
        self.normalize_advantage = False  # already standardised above (per rollout)
        try:
            super().train()
        finally:
            self.normalize_advantage = normalize
        self._train_cost_critic()

    def _train_cost_critic(self) -> None:
        """n_epochs passes of MSE regression of V_c on the cost returns."""
        buf = self.rollout_buffer
        self.policy.set_training_mode(True)
        obs = buf.observations if buf.generator_ready else buf.swap_and_flatten(buf.observations)
        obs_t = obs_as_tensor(obs, self.device)
        target = th.as_tensor(buf.swap_and_flatten(buf.cost_returns).reshape(-1), device=self.device)
        n = target.shape[0]
        losses = []
        for _ in range(self.n_epochs):
            perm = np.random.permutation(n)  # the global NumPy stream, as SB3's minibatches
            for start in range(0, n, self.batch_size):
                idx = th.as_tensor(perm[start:start + self.batch_size], device=self.device)
                pred = self.policy.predict_cost_values(obs_t[idx]).flatten()
                loss = F.mse_loss(target[idx], pred)
                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.cost_net.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
                losses.append(loss.item())
        self.policy.set_training_mode(False)
        self.logger.record("train/cost_value_loss", float(np.mean(losses)))


def _costs(infos, source: str = "env") -> np.ndarray:
    """Per-env step costs: info["cost"], and with source "shield" also 1 where the shield intervened."""
    keys = ("cost", "shield_intervened") if source == "shield" else ("cost",)
    for key in keys:
        if key not in infos[0]:
            raise KeyError(f"PPOLagrangian (cost source {source!r}) needs info[{key!r}] from every env step; "
                           f"this env's info has keys {sorted(infos[0])}")
    return np.max([[float(info[k]) for info in infos] for k in keys], axis=0)
