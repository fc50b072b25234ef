"""PPO training throughput on TunnelFlight-v0 against Pendulum-v1, and the shield's cost.

    python bench/train_throughput.py                       # defaults below
    python bench/train_throughput.py --steps 8192 --repeats 5 --task proximity

Part 1: PPO (the same hyperparameters, ``train.config.TrainConfig`` defaults: 8 envs,
n_steps 256, batch 256, 10 epochs, MLP 64x64, VecNormalize) learns ``--steps`` env steps
on each env, alternating Pendulum / TunnelFlight ``--repeats`` times in the same
process; reported: median steps/s of each and the ratio (target >= 0.8). The vec env is
the training one (``train.envs.make_vec_env``); ``--also-plain-dummy`` adds, in the same
alternation, both envs on SB3's plain ``DummyVecEnv`` (which deep-copies every info each
step), to measure what ``FreshInfoDummyVecEnv`` saves; ``--ab-rounds N`` measures the
same with less noise from a shared machine: four models built once (each env on each vec
env), then N rounds of 2048-step ``learn`` chunks, the four interleaved in each round;
reported: CPU us per env-step (median, minimum) and the paired per-round saving.

Part 2: the CBF shield's cost per step, timed on observations recorded from a rollout
of a random policy (shielded, so the states are those the shield really meets, wind at
its bound): ``ShieldCore.filter`` alone, over all steps and split into steps where it
intervenes (QP solved) and where it does not, and the batched filter over ``--batch``
sub-envs at once (per env-step). Minimum and median over 5 passes. Target: <= 100 us.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def ppo_rate(env_id: str, steps: int, seed: int, env_kwargs: dict,
             plain_dummy: bool = False) -> tuple[float, float]:
    """(env steps per wall second, per CPU second of this process) of PPO.learn (build excluded).

    :param plain_dummy: SB3's DummyVecEnv (same envs, same seeds) instead of the training vec env.

    CPU time is reported beside wall time because the machine is shared: other
    processes slow the wall clock, not this process's CPU time.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from train.config import TrainConfig
    from train.envs import make_env, make_vec_env

    torch.set_num_threads(1)
    cfg = TrainConfig(env_id=env_id, env_kwargs=env_kwargs, seed=seed, progress_bar=False)
    if plain_dummy:
        inner = DummyVecEnv([lambda: make_env(cfg, training=True) for _ in range(cfg.n_envs)])
        inner.seed(seed)
    else:
        inner = make_vec_env(cfg, training=True)
    venv = VecNormalize(inner, gamma=cfg.gamma)
    model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, learning_rate=cfg.learning_rate, gamma=cfg.gamma,
                gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
                policy_kwargs={"net_arch": list(cfg.net_arch)}, seed=seed, verbose=0)
    model.learn(cfg.n_steps * cfg.n_envs)  # warm-up: numba compile, torch init
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(steps, reset_num_timesteps=False)
    rate = steps / (time.perf_counter() - t0), steps / (time.process_time() - c0)
    venv.close()
    return rate


def ab_rounds(rounds: int, task: str, chunk: int = 2048) -> None:
    """Print the interleaved plain-DummyVecEnv vs training-vec-env comparison (see top)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from train.config import TrainConfig
    from train.envs import make_env, make_vec_env

    torch.set_num_threads(1)

    def build(env_id: str, kw: dict, plain: bool):
        cfg = TrainConfig(env_id=env_id, env_kwargs=kw, seed=0, progress_bar=False)
        if plain:
            inner = DummyVecEnv([lambda: make_env(cfg, training=True) for _ in range(cfg.n_envs)])
            inner.seed(cfg.seed)
        else:
            inner = make_vec_env(cfg, training=True)
        model = PPO("MlpPolicy", VecNormalize(inner, gamma=cfg.gamma), n_steps=cfg.n_steps,
                    batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, learning_rate=cfg.learning_rate,
                    gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
                    policy_kwargs={"net_arch": list(cfg.net_arch)}, seed=0, verbose=0)
        model.learn(cfg.n_steps * cfg.n_envs)  # warm-up
        return model

    models = {(e, plain): build(e, {} if e == "Pendulum-v1" else {"task": task}, plain)
              for plain in (True, False) for e in ("Pendulum-v1", "TunnelFlight-v0")}
    us = {k: [] for k in models}
    for _ in range(rounds):
        for k, model in models.items():
            c0 = time.process_time()
            model.learn(chunk, reset_num_timesteps=False)
            us[k].append(1e6 * (time.process_time() - c0) / chunk)
    for plain in (True, False):
        p, t = us[("Pendulum-v1", plain)], us[("TunnelFlight-v0", plain)]
        paired = statistics.median(a / b for a, b in zip(p, t, strict=True))
        print(f"{'plain DummyVecEnv' if plain else 'training vec env'}: CPU us/env-step Pendulum-v1 "
              f"median {statistics.median(p):.1f} (min {min(p):.1f}), TunnelFlight-v0 median "
              f"{statistics.median(t):.1f} (min {min(t):.1f}); steps/s ratio of medians "
              f"{statistics.median(p) / statistics.median(t):.3f}, median of paired ratios {paired:.3f}, "
              f"of minima {min(p) / min(t):.3f}")
    for e in ("Pendulum-v1", "TunnelFlight-v0"):
        saved = statistics.median(a - b for a, b in zip(us[(e, True)], us[(e, False)], strict=True))
        print(f"{e}: median paired saving of the training vec env {saved:.1f} us/env-step ({rounds} rounds)")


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


def shield_cost(task: str, n_steps: int, seed: int, wind_std: float, batch: int, repeats: int = 5) -> dict:
    """Mean microseconds per step of ``ShieldCore.filter`` on recorded states.

    Each figure is timed over whole passes through the recorded steps, ``repeats``
    times; reported are the minimum over passes (the cost without interference from
    other processes on this shared machine, as ``timeit`` recommends) and the median.
    """
    core, obs_arr, act_arr = record_obs(task, n_steps, seed, wind_std)
    hit = np.array([bool(core.filter(o[None], a[None])[1][0]) for o, a in zip(obs_arr, act_arr, strict=True)])

    def per_step(obs, act, size):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for k in range(0, len(obs) - size + 1, size):
                core.filter(obs[k:k + size], act[k:k + size])
            times.append((time.perf_counter() - t0) / (len(obs) // size * size) * 1e6)
        return min(times), statistics.median(times)

    out = {"task": task, "steps": len(hit), "intervention_fraction": float(hit.mean())}
    for name, mask in (("all", np.ones_like(hit)), ("intervening", hit), ("not_intervening", ~hit)):
        if mask.any():
            lo, med = per_step(obs_arr[mask], act_arr[mask], 1)
            out[f"single_{name}_us_min"], out[f"single_{name}_us_median"] = lo, med
    lo, med = per_step(obs_arr, act_arr, batch)
    out[f"batched{batch}_all_us_per_env_step_min"], out[f"batched{batch}_all_us_per_env_step_median"] = lo, med
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=8192, help="PPO env steps timed per repeat")
    p.add_argument("--repeats", type=int, default=3, help="alternating repeats (median reported)")
    p.add_argument("--task", default="bounding", help="TunnelFlight task for the PPO part")
    p.add_argument("--shield-steps", type=int, default=3000, help="recorded steps for the shield timing")
    p.add_argument("--batch", type=int, default=8, help="sub-envs per batched shield call")
    p.add_argument("--skip-ppo", action="store_true")
    p.add_argument("--also-plain-dummy", action="store_true",
                   help="also time both envs on SB3's plain DummyVecEnv (the pre-change pipeline)")
    p.add_argument("--ab-rounds", type=int, default=0,
                   help="rounds of the interleaved plain-DummyVecEnv comparison (0: skip)")
    args = p.parse_args(argv)

    if args.ab_rounds:
        ab_rounds(args.ab_rounds, args.task)

    if not args.skip_ppo:
        pipelines = [("", False)] + ([("plain DummyVecEnv: ", True)] if args.also_plain_dummy else [])
        rates = {lab: {"Pendulum-v1": [], "TunnelFlight-v0": []} for lab, _ in pipelines}
        for r in range(args.repeats):
            for label, plain in pipelines:  # pipelines alternate too, so load hits all alike
                rr = rates[label]
                rr["Pendulum-v1"].append(ppo_rate("Pendulum-v1", args.steps, r, {}, plain))
                rr["TunnelFlight-v0"].append(
                    ppo_rate("TunnelFlight-v0", args.steps, r, {"task": args.task}, plain))
                print(f"repeat {r}: {label}" + ", ".join(
                    f"{k} {v[-1][0]:.0f} steps/s wall, {v[-1][1]:.0f} per CPU s" for k, v in rr.items()),
                    flush=True)
        for label, _ in pipelines:
            rr = rates[label]
            for i, clock in enumerate(("wall", "CPU")):
                med = {k: statistics.median(x[i] for x in v) for k, v in rr.items()}
                ratios = [t[i] / p[i] for p, t in zip(rr["Pendulum-v1"], rr["TunnelFlight-v0"], strict=True)]
                print(f"{label}PPO median steps/s ({clock}): Pendulum-v1 {med['Pendulum-v1']:.0f}, "
                      f"TunnelFlight-v0 ({args.task}) {med['TunnelFlight-v0']:.0f}; ratio of medians "
                      f"{med['TunnelFlight-v0'] / med['Pendulum-v1']:.3f}, median of paired ratios "
                      f"{statistics.median(ratios):.3f} (target >= 0.8)")

    for task in ("bounding", "proximity"):
        res = shield_cost(task, args.shield_steps, 0, 50.0, args.batch)
        print("shield cost per step:", ", ".join(
            f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in res.items()))


if __name__ == "__main__":
    main()
