"""PPO training throughput: the old and new default training paths, the shield's share,
and PPO on TunnelFlight-v1 against Pendulum-v1.

    python bench/train_throughput.py                        # paths + shield-vs-zero-cost
    python bench/train_throughput.py --rounds 7 --chunk 16384 --task proximity
    python bench/train_throughput.py --pendulum --steps 8192 --repeats 5

Default part (``--rounds``): PPO models built once (VecNormalize, warmed up one rollout),
then ``--rounds`` rounds in which each model learns ``--chunk`` more env steps, the
models interleaved in every round so that other processes slow all
alike. Reported per model: median steps/s (wall and per CPU second of this process)
and the median over rounds of paired ratios. Models:

* ``old default``: ``TrainConfig(vec_env="dummy", n_envs=8, n_steps=256, batch_size=256)``,
  the pre-native training path (FreshInfoDummyVecEnv of single envs);
* ``new default``: ``TrainConfig()`` (the native vector env through
  ``tunnelflight.train.vec_env.TunnelFlightSB3VecEnv``, the current n_envs / n_steps / batch_size);
* ``new default + shield``: the same with ``shield="train"`` (``CBFShieldVector``);
* ``new default + shield, every info key``: the same with every info key in each sub-env's
  info dict (``info_keys=None``; training keeps only the learner's, ``train_info_keys``);
* ``zero-cost``: the same PPO configuration on ``ZeroCostVecEnv`` (same observation and
  action shapes and n_envs, no simulation): PPO's own ceiling. Target: the shielded
  model at >= 0.8 of it;
* ``new shape, dummy`` and ``new shape, dummy + shield``: the new default's
  hyperparameters on the old path (``vec_env="dummy"``, single envs, per-env
  ``CBFShield``), which separates what the rollout shape buys from what the native env
  and the batched shield buy.

``--pendulum`` (Part 1): PPO (the same hyperparameters, ``tunnelflight.train.config.TrainConfig`` defaults: 8 envs,
n_steps 256, batch 256, 10 epochs, MLP 64x64, VecNormalize) learns ``--steps`` env steps
on each env, alternating Pendulum / TunnelFlight ``--repeats`` times in the same
process; reported: median steps/s of each and the ratio (target >= 0.8). The vec env is
the training one (``tunnelflight.train.envs.make_vec_env``); ``--also-plain-dummy`` adds, in the same
alternation, both envs on SB3's plain ``DummyVecEnv`` (which deep-copies every info each
step), to measure what ``FreshInfoDummyVecEnv`` saves; ``--ab-rounds N`` measures the
same with less noise from a shared machine: four models built once (each env on each vec
env), then N rounds of 2048-step ``learn`` chunks, the four interleaved in each round;
reported: CPU us per env-step (median, minimum) and the paired per-round saving.

The shield's own cost per step is measured by ``bench/shield_step.py``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def zero_cost_vec_env_class():
    """``ZeroCostVecEnv``: an SB3 VecEnv that does no work (defined lazily: SB3 import)."""
    from gymnasium import spaces
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    class ZeroCostVecEnv(VecEnv):
        """Fixed observations, zero rewards, no episode ends, empty infos."""

        def __init__(self, n_envs: int, obs_dim: int, act_dim: int):
            self.render_mode = None
            super().__init__(n_envs, spaces.Box(-1.0, 1.0, (obs_dim,), np.float32),
                             spaces.Box(-1.0, 1.0, (act_dim,), np.float32))
            self._obs = np.random.default_rng(0).uniform(-1, 1, (n_envs, obs_dim)).astype(np.float32)
            self._rew = np.zeros(n_envs, np.float32)
            self._done = np.zeros(n_envs, bool)

        def reset(self):
            return self._obs.copy()

        def step_async(self, actions):
            pass

        def step_wait(self):
            return self._obs.copy(), self._rew.copy(), self._done.copy(), [{} for _ in range(self.num_envs)]

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            if attr_name == "render_mode":
                return [None] * self.num_envs
            raise AttributeError(attr_name)

        def set_attr(self, attr_name, value, indices=None):
            raise NotImplementedError(f"the zero-cost VecEnv has no attribute {attr_name!r} to set")

        def env_method(self, method_name, *args, indices=None, **kwargs):
            raise NotImplementedError(f"the zero-cost VecEnv has no sub-env method {method_name!r}")

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * self.num_envs

    return ZeroCostVecEnv


def build_model(cfg, venv):
    """PPO of ``cfg``'s hyperparameters on ``venv`` (VecNormalize), warmed up one rollout."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    model = PPO("MlpPolicy", VecNormalize(venv, gamma=cfg.gamma), n_steps=cfg.n_steps,
                batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, learning_rate=cfg.learning_rate,
                gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
                policy_kwargs={"net_arch": list(cfg.net_arch)}, seed=cfg.seed, verbose=0)
    model.learn(cfg.n_steps * cfg.n_envs)  # numba compile, torch init, first rollout
    return model


def interleaved(models: dict, chunk: int, rounds: int) -> dict[str, list[tuple[float, float]]]:
    """(wall, CPU) steps/s of every model per round, the models interleaved each round."""
    rates: dict[str, list[tuple[float, float]]] = {k: [] for k in models}
    for r in range(rounds):
        for name, model in models.items():
            t0, c0 = time.perf_counter(), time.process_time()
            model.learn(chunk, reset_num_timesteps=False)
            rates[name].append((chunk / (time.perf_counter() - t0), chunk / (time.process_time() - c0)))
        print(f"round {r}: " + ", ".join(f"{k} {v[-1][0]:.0f}/s" for k, v in rates.items()), flush=True)
    return rates


def paths_and_shield(task: str, chunk: int, rounds: int, new_batch_size: int | None = None) -> None:
    """The default part (module docstring); ``new_batch_size`` overrides the new default's."""
    import torch

    from tunnelflight.train.config import TrainConfig
    from tunnelflight.train.envs import env_kwargs, make_vec_env
    from tunnelflight.train.vec_env import make_native_sb3_vec_env

    torch.set_num_threads(1)
    old = TrainConfig(task=task, vec_env="dummy", n_envs=8, n_steps=256, batch_size=256, progress_bar=False)
    new = TrainConfig(task=task, progress_bar=False)
    if new_batch_size is not None:
        new = new.replace(batch_size=new_batch_size)
    shielded = new.replace(shield="train")
    probe = make_vec_env(new, training=True)
    shape = (new.n_envs, probe.observation_space.shape[0], probe.action_space.shape[0])
    probe.close()
    print(f"task {task}; old: {old.vec_env} {old.n_envs} envs x {old.n_steps} steps, batch "
          f"{old.batch_size}; new: {new.resolved_vec_env} {new.n_envs} envs x {new.n_steps} steps, "
          f"batch {new.batch_size}; {new.n_epochs} epochs, MLP {new.net_arch}; chunk {chunk} steps", flush=True)
    models = {
        "old default": build_model(old, make_vec_env(old, training=True)),
        "new default": build_model(new, make_vec_env(new, training=True)),
        "new default + shield": build_model(shielded, make_vec_env(shielded, training=True)),
        "new default + shield, every info key": build_model(shielded, make_native_sb3_vec_env(
            shielded.n_envs, env_kwargs(shielded, True), seed=shielded.seed, shield=True)),
        "zero-cost": build_model(new, zero_cost_vec_env_class()(*shape)),
        "new shape, dummy": build_model(new.replace(vec_env="dummy"),
                                        make_vec_env(new.replace(vec_env="dummy"), training=True)),
        "new shape, dummy + shield": build_model(
            shielded.replace(vec_env="dummy"), make_vec_env(shielded.replace(vec_env="dummy"), training=True)),
    }
    rates = interleaved(models, chunk, rounds)
    for i, clock in enumerate(("wall", "CPU")):
        med = {k: statistics.median(x[i] for x in v) for k, v in rates.items()}
        print(f"median steps/s ({clock}): " + ", ".join(f"{k} {v:.0f}" for k, v in med.items()))

        def paired(a: str, b: str, clock_i: int = i) -> float:
            return statistics.median(x[clock_i] / y[clock_i] for x, y in zip(rates[a], rates[b], strict=True))

        print(f"  ({clock}) new / old default: {paired('new default', 'old default'):.2f}x; "
              f"new default / zero-cost: {paired('new default', 'zero-cost'):.2f}; "
              f"shielded / zero-cost: {paired('new default + shield', 'zero-cost'):.2f} (target >= 0.8); "
              f"shielded / unshielded: {paired('new default + shield', 'new default'):.2f}; "
              f"shielded, the learner's info keys / every key: "
              f"{paired('new default + shield', 'new default + shield, every info key'):.2f}x; "
              f"native / dummy at the new shape: {paired('new default', 'new shape, dummy'):.2f}x, "
              f"with the shield {paired('new default + shield', 'new shape, dummy + shield'):.2f}x")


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

    from tunnelflight.train.config import TrainConfig
    from tunnelflight.train.envs import make_env, make_vec_env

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

    from tunnelflight.train.config import TrainConfig
    from tunnelflight.train.envs import make_env, make_vec_env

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
              for plain in (True, False) for e in ("Pendulum-v1", "TunnelFlight-v1")}
    us = {k: [] for k in models}
    for _ in range(rounds):
        for k, model in models.items():
            c0 = time.process_time()
            model.learn(chunk, reset_num_timesteps=False)
            us[k].append(1e6 * (time.process_time() - c0) / chunk)
    for plain in (True, False):
        p, t = us[("Pendulum-v1", plain)], us[("TunnelFlight-v1", plain)]
        paired = statistics.median(a / b for a, b in zip(p, t, strict=True))
        print(f"{'plain DummyVecEnv' if plain else 'training vec env'}: CPU us/env-step Pendulum-v1 "
              f"median {statistics.median(p):.1f} (min {min(p):.1f}), TunnelFlight-v1 median "
              f"{statistics.median(t):.1f} (min {min(t):.1f}); steps/s ratio of medians "
              f"{statistics.median(p) / statistics.median(t):.3f}, median of paired ratios {paired:.3f}, "
              f"of minima {min(p) / min(t):.3f}")
    for e in ("Pendulum-v1", "TunnelFlight-v1"):
        saved = statistics.median(a - b for a, b in zip(us[(e, True)], us[(e, False)], strict=True))
        print(f"{e}: median paired saving of the training vec env {saved:.1f} us/env-step ({rounds} rounds)")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds of the default part (0: skip)")
    p.add_argument("--chunk", type=int, default=16384, help="env steps each model learns per round")
    p.add_argument("--new-batch-size", type=int, default=None,
                   help="minibatch size of the 'new' models (default: TrainConfig's)")
    p.add_argument("--pendulum", action="store_true", help="also Part 1: Pendulum-v1 against TunnelFlight-v1")
    p.add_argument("--steps", type=int, default=8192, help="Part 1: PPO env steps timed per repeat")
    p.add_argument("--repeats", type=int, default=3, help="alternating repeats (median reported)")
    p.add_argument("--task", default="bounding", help="TunnelFlight task for the PPO part")
    p.add_argument("--skip-ppo", action="store_true", help="Part 1 without its PPO timing")
    p.add_argument("--also-plain-dummy", action="store_true",
                   help="also time both envs on SB3's plain DummyVecEnv (the pre-change pipeline)")
    p.add_argument("--ab-rounds", type=int, default=0,
                   help="rounds of the interleaved plain-DummyVecEnv comparison (0: skip)")
    args = p.parse_args(argv)

    if args.rounds:
        paths_and_shield(args.task, args.chunk, args.rounds, args.new_batch_size)

    if args.ab_rounds:
        ab_rounds(args.ab_rounds, args.task)

    if args.pendulum and not args.skip_ppo:
        pipelines = [("", False)] + ([("plain DummyVecEnv: ", True)] if args.also_plain_dummy else [])
        rates = {lab: {"Pendulum-v1": [], "TunnelFlight-v1": []} for lab, _ in pipelines}
        for r in range(args.repeats):
            for label, plain in pipelines:  # pipelines alternate too, so load hits all alike
                rr = rates[label]
                rr["Pendulum-v1"].append(ppo_rate("Pendulum-v1", args.steps, r, {}, plain))
                rr["TunnelFlight-v1"].append(
                    ppo_rate("TunnelFlight-v1", args.steps, r, {"task": args.task}, plain))
                print(f"repeat {r}: {label}" + ", ".join(
                    f"{k} {v[-1][0]:.0f} steps/s wall, {v[-1][1]:.0f} per CPU s" for k, v in rr.items()),
                    flush=True)
        for label, _ in pipelines:
            rr = rates[label]
            for i, clock in enumerate(("wall", "CPU")):
                med = {k: statistics.median(x[i] for x in v) for k, v in rr.items()}
                ratios = [t[i] / p[i] for p, t in zip(rr["Pendulum-v1"], rr["TunnelFlight-v1"], strict=True)]
                print(f"{label}PPO median steps/s ({clock}): Pendulum-v1 {med['Pendulum-v1']:.0f}, "
                      f"TunnelFlight-v1 ({args.task}) {med['TunnelFlight-v1']:.0f}; ratio of medians "
                      f"{med['TunnelFlight-v1'] / med['Pendulum-v1']:.3f}, median of paired ratios "
                      f"{statistics.median(ratios):.3f} (target >= 0.8)")



if __name__ == "__main__":
    main()
