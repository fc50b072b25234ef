"""Callbacks: periodic checkpoints, periodic evaluations, episode-cost logging, the shield
penalty's ramp."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from tunnelflight.train import run_dir as rd
from tunnelflight.train.envs import ramped_penalty, shield_wrappers
from tunnelflight.train.evaluate import run_episodes, summarise
from tunnelflight.train.policy import TrainedPolicy


def _crossed(prev: int, now: int, every: int) -> bool:
    """True when a multiple of ``every`` lies in (prev, now]."""
    return now // every > prev // every


class CheckpointCallback(BaseCallback):
    """Save model + VecNormalize + meta every ``every`` total env steps, atomically."""

    def __init__(self, run_dir: Path, every: int):
        super().__init__()
        self.run_dir = Path(run_dir)
        self.every = every
        self._prev = 0

    def _on_training_start(self) -> None:
        self._prev = self.num_timesteps

    def _on_step(self) -> bool:
        if _crossed(self._prev, self.num_timesteps, self.every):
            self.save()
        self._prev = self.num_timesteps
        return True

    def save(self) -> Path:
        step = int(self.model.num_timesteps)
        folder = rd.checkpoint_dir(self.run_dir, step)
        rd.save_artifacts(
            folder, self.model, self.model.get_vec_normalize_env(),
            {"num_timesteps": step, "time": time.time()},
        )
        return folder


class EvalCallback(BaseCallback):
    """Evaluate the deterministic policy every ``every`` steps on the evaluation env.

    Results go to ``evaluations.json`` (rewritten atomically) and TensorBoard (``eval/*``).

    :param make_eval_env: callable returning a fresh single evaluation env.
    :param history: evaluations so far (kept on resume).
    """

    def __init__(self, run_dir: Path, every: int, n_episodes: int, seed: int, make_eval_env,
                 config, history: list[dict] | None = None):
        super().__init__()
        self.run_dir = Path(run_dir)
        self.every = every
        self.n_episodes = n_episodes
        self.seed = seed
        self.make_eval_env = make_eval_env
        self.config = config
        self.history = list(history or [])
        self._prev = 0
        self._env = None

    def _on_training_start(self) -> None:
        self._prev = self.num_timesteps

    def _on_step(self) -> bool:
        if _crossed(self._prev, self.num_timesteps, self.every):
            self.evaluate()
        self._prev = self.num_timesteps
        return True

    def evaluate(self) -> dict:
        return self.evaluate_final(self.model, log=True)

    def evaluate_final(self, model, log: bool = False) -> dict:
        """Evaluate ``model`` now and append to the history (``log``: also TensorBoard)."""
        if self._env is None:
            self._env = self.make_eval_env()
        policy = TrainedPolicy(model, model.get_vec_normalize_env(), self.config)
        # The same seed at every evaluation: curves compare policies, not wind draws.
        summary = summarise(run_episodes(policy, self._env, self.n_episodes, self.seed))
        summary["num_timesteps"] = int(model.num_timesteps)
        self.history.append(summary)
        rd.atomic_write_json(self.run_dir / rd.EVALUATIONS, self.history)
        if not log:
            return summary
        for key in ("mean_return", "mean_cost", "mean_shield_interventions", "mean_length"):
            if summary[key] is not None:
                self.logger.record(f"eval/{key}", summary[key])
        return summary

    def _on_training_end(self) -> None:
        self.close()

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


class RolloutLogCallback(BaseCallback):
    """Each rollout: log the mean training-episode cost (Monitor's ``episode_cost``) and
    append the training means to ``rollouts.json`` (for the learning curve).
    """

    def __init__(self, run_dir: Path, history: list[dict] | None = None):
        super().__init__()
        self.run_dir = Path(run_dir)
        self.history = list(history or [])

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        eps = list(self.model.ep_info_buffer)
        if not eps:
            return
        row = {"num_timesteps": int(self.num_timesteps),
               "ep_rew_mean": float(np.mean([ep["r"] for ep in eps])),
               "ep_len_mean": float(np.mean([ep["l"] for ep in eps]))}
        costs = [ep["episode_cost"] for ep in eps if "episode_cost" in ep]
        if costs:
            row["ep_cost_mean"] = float(np.mean(costs))
            self.logger.record("rollout/ep_cost_mean", row["ep_cost_mean"])
        self.history.append(row)
        rd.atomic_write_json(self.run_dir / rd.ROLLOUTS, self.history)


class PenaltyRampCallback(BaseCallback):
    """Before each rollout, set the training shield's penalty to ``ramped_penalty`` at the
    present step (so a resumed run continues the ramp where it was) and log it as
    ``train/shield_penalty``."""

    def __init__(self, penalty: float, ramp_steps: int):
        super().__init__()
        self.penalty, self.ramp_steps = float(penalty), int(ramp_steps)

    def _on_rollout_start(self) -> None:
        shields = shield_wrappers(self.training_env)
        if not shields:
            raise RuntimeError("the shield penalty's ramp found no shield in the training env")
        p = ramped_penalty(self.penalty, self.ramp_steps, self.num_timesteps)
        for shield in shields:
            shield.penalty = p
        self.logger.record("train/shield_penalty", p)

    def _on_step(self) -> bool:
        return True
