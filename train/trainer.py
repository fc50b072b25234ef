"""Train PPO into a run directory, or resume it from its last checkpoint.

Read top to bottom: build envs, build (or load) the model, learn with callbacks,
save the final model, evaluate, draw the curve.
"""

from __future__ import annotations

import time
from pathlib import Path

from tunnelflight.train import run_dir as rd
from tunnelflight.train.callbacks import (
    CheckpointCallback,
    EvalCallback,
    PenaltyRampCallback,
    RolloutLogCallback,
)
from tunnelflight.train.config import TrainConfig
from tunnelflight.train.envs import EVAL_SEED_OFFSET, make_env, make_vec_env

# Fields that may change when a run is resumed; anything else would make it another run.
RESUMABLE_OVERRIDES = ("total_timesteps", "progress_bar", "device", "torch_threads")


def start_or_resume(cfg: TrainConfig | None, run_dir: str | Path, resume: bool,
                    overrides: dict | None = None) -> dict:
    """Entry point used by the command line.

    :param cfg: the configuration of a new run (ignored when resuming).
    :param resume: continue from the last checkpoint of ``run_dir``.
    :param overrides: on resume, fields to change (only RESUMABLE_OVERRIDES).
    :return: the run's summary (also written to ``summary.json``).
    """
    run_dir = Path(run_dir)
    if resume:
        stored = TrainConfig.from_dict(rd.read_json(run_dir / rd.CONFIG, "run config"))
        bad = sorted(k for k, v in (overrides or {}).items()
                     if k not in RESUMABLE_OVERRIDES and v != getattr(stored, k))
        if bad:
            raise ValueError(
                f"cannot change {bad} when resuming (only {list(RESUMABLE_OVERRIDES)}); "
                "start a new run directory instead"
            )
        changes = {k: v for k, v in (overrides or {}).items() if k in RESUMABLE_OVERRIDES}
        cfg = stored.replace(**changes)
        return train(cfg, run_dir, checkpoint=rd.latest_checkpoint(run_dir))
    if (run_dir / rd.CONFIG).exists():
        raise FileExistsError(
            f"{run_dir} already holds a run ({rd.CONFIG}); pass --resume to continue it "
            "or choose another --run-dir"
        )
    assert cfg is not None
    return train(cfg, run_dir, checkpoint=None)


def train(cfg: TrainConfig, run_dir: Path, checkpoint: Path | None = None) -> dict:
    """Train ``cfg`` in ``run_dir``; from ``checkpoint`` when given."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(cfg.torch_threads)
    run_dir.mkdir(parents=True, exist_ok=True)
    rd.atomic_write_text(run_dir / rd.CONFIG, cfg.to_json() + "\n")
    t0 = time.perf_counter()

    evals, rolls = [], []
    if checkpoint is None:
        venv = make_vec_env(cfg, training=True)
        if cfg.normalize:
            venv = VecNormalize(venv, gamma=cfg.gamma)
        model = algo_class(cfg)(
            "MlpPolicy", venv, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps,
            batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
            gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
            policy_kwargs={"net_arch": list(cfg.net_arch)}, tensorboard_log=str(run_dir / "tb"),
            seed=cfg.seed, device=cfg.device, verbose=0, **algo_kwargs(cfg),
        )
        start_step = 0
    else:
        from tunnelflight.train.policy import load_model_files

        start_step = int(rd.read_json(checkpoint / rd.META, "checkpoint meta")["num_timesteps"])
        # Fresh env seeds after a resume: replaying the first episodes again would bias it.
        venv = make_vec_env(cfg, training=True, seed=cfg.seed + start_step)
        model, vecnorm, _ = load_model_files(checkpoint, device=cfg.device, algo_class=algo_class(cfg))
        if vecnorm is not None:
            vecnorm.set_venv(venv)
            venv = vecnorm
        model.set_env(venv)
        model.set_random_seed(cfg.seed + start_step)
        model.tensorboard_log = str(run_dir / "tb")
        evals = _upto(run_dir / rd.EVALUATIONS, start_step, "evaluations")
        rolls = _upto(run_dir / rd.ROLLOUTS, start_step, "rollouts")

    eval_seed = cfg.seed + EVAL_SEED_OFFSET
    ckpt = CheckpointCallback(run_dir, cfg.checkpoint_freq)
    evaluator = EvalCallback(
        run_dir, cfg.eval_freq, cfg.n_eval_episodes, eval_seed,
        lambda: make_env(cfg, training=False, monitor=False), cfg, history=evals,
    )
    callbacks = [RolloutLogCallback(run_dir, rolls), evaluator, ckpt]
    if cfg.shield_penalty_ramp:
        callbacks.append(PenaltyRampCallback(cfg.shield_penalty, round(cfg.shield_penalty_ramp * cfg.total_timesteps)))
    remaining = cfg.total_timesteps - start_step
    if remaining > 0:
        try:
            model.learn(
                total_timesteps=remaining, callback=callbacks, reset_num_timesteps=checkpoint is None,
                tb_log_name=ALGO_NAMES[cfg.algo], progress_bar=cfg.progress_bar,
            )
        except ValueError as err:
            if "found invalid values" not in str(err):
                raise
            # torch's Normal refuses a NaN mean: the update diverged (docs/training.md)
            last = rd.list_checkpoints(run_dir)
            raise TrainingDiverged(
                f"training diverged at step {model.num_timesteps}: the policy's output is not finite "
                f"(PPO's ratio exploded; with --shield-learn applied see docs/training.md). The last "
                f"checkpoint is {last[-1][1] if last else 'none'}; try --shield-learn sampled or a smaller "
                "--learning-rate") from err
    train_s = time.perf_counter() - t0

    vecnorm = model.get_vec_normalize_env()
    steps = int(model.num_timesteps)
    rd.save_artifacts(run_dir, model, vecnorm, {"num_timesteps": steps, "time": time.time()})
    if not evaluator.history or evaluator.history[-1]["num_timesteps"] != steps:
        evaluator.evaluate_final(model)
    final = evaluator.history[-1]
    from tunnelflight.train.plot import learning_curve

    learning_curve(run_dir, title=_title(cfg))
    summary = {
        "num_timesteps": steps,
        "resumed_from_step": start_step if checkpoint is not None else None,
        "wall_time_s": train_s,
        "steps_per_s": (steps - start_step) / train_s if steps > start_step else None,
        "final_eval": final,
        "eval_seed": eval_seed,
        "shield_at_eval": cfg.shield != "none",
    }
    rd.atomic_write_json(run_dir / rd.SUMMARY, summary)
    evaluator.close()
    venv.close()
    return summary


ALGO_NAMES = {"ppo": "PPO", "ppo_lag": "PPO-Lagrangian"}


def algo_class(cfg: TrainConfig):
    """The SB3 algorithm class of ``cfg.algo`` (and ``cfg.shield_learn``)."""
    if cfg.algo == "ppo_lag":
        from tunnelflight.train.ppo_lag import PPOLagrangian as base
    else:
        from stable_baselines3 import PPO as base
    if cfg.shield_learn == "applied":
        from tunnelflight.train.applied_action import applied_action_class

        return applied_action_class(base)
    return base


def algo_kwargs(cfg: TrainConfig) -> dict:
    """The algorithm's own constructor arguments beyond PPO's."""
    if cfg.algo != "ppo_lag":
        return {}
    out = {"cost_limit": cfg.cost_limit, "lagrange_init": cfg.lagrange_init,
           "lagrange_kp": cfg.lagrange_kp, "lagrange_ki": cfg.lagrange_ki,
           "lagrange_kd": cfg.lagrange_kd, "crash_cost": cfg.crash_cost,
           "cost_source": cfg.lag_cost}
    if cfg.crash_cost != "none":
        import gymnasium as gym

        out["episode_steps"] = int(cfg.env_kwargs.get("max_episode_steps", gym.spec(cfg.env_id).max_episode_steps))
    return out


class TrainingDiverged(RuntimeError):
    """The policy's parameters became non-finite during ``learn``."""


def _upto(path: Path, step: int, what: str) -> list[dict]:
    """Entries of a history file up to ``step`` (later ones belong to the lost future)."""
    if not path.is_file():
        return []
    return [e for e in rd.read_json(path, what) if e["num_timesteps"] <= step]


def _title(cfg: TrainConfig) -> str:
    name = ALGO_NAMES[cfg.algo] + (f" (cost limit {cfg.cost_limit:g})" if cfg.algo == "ppo_lag" else "")
    if not cfg.is_tunnel:
        return f"{name} on {cfg.env_id}, seed {cfg.seed}"
    learn = ", learning applied actions" if cfg.shield_learn == "applied" else ""
    return f"{name} on TunnelFlight {cfg.task}, shield={cfg.shield}{learn}, seed {cfg.seed}"
