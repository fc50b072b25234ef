"""PPO training throughput on TunnelFlight-v0 against Pendulum-v1, and the shield's cost.

    python bench/train_throughput.py                       # defaults below
    python bench/train_throughput.py --steps 8192 --repeats 5 --task proximity

Part 1: PPO (the same hyperparameters, ``train.config.TrainConfig`` defaults: 8 envs,
n_steps 256, batch 256, 10 epochs, MLP 64x64, VecNormalize) learns ``--steps`` env steps
on each env, alternating Pendulum / TunnelFlight ``--repeats`` times in the same
process; reported: median steps/s of each and the ratio (target >= 0.8).

Part 2: the CBF shield's cost per step, timed on observations recorded from a rollout
of a random policy (shielded, so the states are those the shield really meets):
``ShieldCore.filter`` alone, split into steps where it intervenes (QP solved) and where
it does not, and the batched filter over all sub-envs at once (per env-step).
Target: <= 100 us per step.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def ppo_rate(env_id: str, steps: int, seed: int, env_kwargs: dict) -> float:
    """Env steps per second of PPO.learn (build time excluded)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from train.config import TrainConfig
    from train.envs import make_vec_env

    torch.set_num_threads(1)
    cfg = TrainConfig(env_id=env_id, env_kwargs=env_kwargs, seed=seed, progress_bar=False)
    venv = VecNormalize(make_vec_env(cfg, training=True), gamma=cfg.gamma)
    model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, learning_rate=cfg.learning_rate, gamma=cfg.gamma,
                gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
                policy_kwargs={"net_arch": list(cfg.net_arch)}, seed=seed, verbose=0)
    model.learn(cfg.n_steps * cfg.n_envs)  # warm-up: numba compile, torch init
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    rate = steps / (time.perf_counter() - t0)
    venv.close()
    return rate


def record_obs(task: str, n_steps: int, seed: int, wind_std: float):
    """Observations and actions a random policy meets behind the shield."""
    import gymnasium as gym

    import tunnel_env  # noqa: F401
    from tunnel_env.shield import CBFShield

    env = CBFShield(gym.make("TunnelFlight-v0", task=task, wind_std_mps2=wind_std))
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    obs_list, act_list = [], []
    while len(obs_list) < n_steps:
        a = env.action_space.sample()
        obs_list.append(obs)
        act_list.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            obs, _ = env.reset()
    return env.core, np.array(obs_list), np.array(act_list)


def shield_cost(task: str, n_steps: int, seed: int, wind_std: float, batch: int) -> dict:
    core, obs_arr, act_arr = record_obs(task, n_steps, seed, wind_std)
    per, hit = [], []
    for o, a in zip(obs_arr, act_arr, strict=True):
        t0 = time.perf_counter()
        _, h, *_ = core.filter(o[None], a[None])
        per.append(time.perf_counter() - t0)
        hit.append(bool(h[0]))
    per, hit = np.array(per) * 1e6, np.array(hit)
    # Batched: the vector wrapper's call, ``batch`` sub-envs at once.
    nb = len(obs_arr) // batch
    t0 = time.perf_counter()
    for i in range(nb):
        core.filter(obs_arr[i * batch:(i + 1) * batch], act_arr[i * batch:(i + 1) * batch])
    batched = (time.perf_counter() - t0) / (nb * batch) * 1e6
    return {
        "task": task,
        "steps": len(per),
        "intervention_fraction": float(hit.mean()),
        "median_us_all": float(np.median(per)),
        "mean_us_all": float(per.mean()),
        "median_us_no_intervention": float(np.median(per[~hit])) if (~hit).any() else None,
        "median_us_intervention": float(np.median(per[hit])) if hit.any() else None,
        f"batched_{batch}_mean_us_per_env_step": batched,
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=8192, help="PPO env steps timed per repeat")
    p.add_argument("--repeats", type=int, default=3, help="alternating repeats (median reported)")
    p.add_argument("--task", default="bounding", help="TunnelFlight task for the PPO part")
    p.add_argument("--shield-steps", type=int, default=3000, help="recorded steps for the shield timing")
    p.add_argument("--batch", type=int, default=8, help="sub-envs per batched shield call")
    p.add_argument("--skip-ppo", action="store_true")
    args = p.parse_args(argv)

    if not args.skip_ppo:
        rates = {"Pendulum-v1": [], "TunnelFlight-v0": []}
        for r in range(args.repeats):
            rates["Pendulum-v1"].append(ppo_rate("Pendulum-v1", args.steps, r, {}))
            rates["TunnelFlight-v0"].append(
                ppo_rate("TunnelFlight-v0", args.steps, r, {"task": args.task}))
            print(f"repeat {r}: " + ", ".join(f"{k} {v[-1]:.0f} steps/s" for k, v in rates.items()),
                  flush=True)
        med = {k: statistics.median(v) for k, v in rates.items()}
        print(f"PPO median steps/s: Pendulum-v1 {med['Pendulum-v1']:.0f}, TunnelFlight-v0 "
              f"({args.task}) {med['TunnelFlight-v0']:.0f}; ratio "
              f"{med['TunnelFlight-v0'] / med['Pendulum-v1']:.3f} (target >= 0.8)")

    for task in ("bounding", "proximity"):
        res = shield_cost(task, args.shield_steps, 0, 50.0, args.batch)
        print("shield cost:", ", ".join(
            f"{k}={v:.1f}" if isinstance(v, float) else f"{k}={v}" for k, v in res.items()))


if __name__ == "__main__":
    main()
