"""Step throughput of TunnelFlight-v0 against Pendulum-v1, and of the vector env.

    python bench/env_step.py [--repeats 7] [--steps 20000] [--vec-steps 200]

Both single envs are made with ``gym.make`` (same wrappers: TimeLimit, OrderEnforcing,
PassiveEnvChecker) and stepped with a fixed zero action, resetting on episode end;
each repeat times ``--steps`` steps; the median of the repeats is reported. TunnelFlight
runs with all effects on (the defaults). The vector env is made with
``gym.make_vec(..., vectorization_mode="vector_entry_point")``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401


def time_single(env_id: str, steps: int, repeats: int, **kwargs) -> float:
    """Median steps/s of ``env_id`` made by gym.make over ``repeats`` runs."""
    env = gym.make(env_id, **kwargs)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    env.reset(seed=0)
    for _ in range(200):  # warm-up (and numba compilation)
        _, _, te, tr, _ = env.step(action)
        if te or tr:
            env.reset()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, te, tr, _ = env.step(action)
            if te or tr:
                env.reset()
        rates.append(steps / (time.perf_counter() - t0))
    env.close()
    return statistics.median(rates)


def time_vector(num_envs: int, steps: int, repeats: int) -> float:
    """Median env-steps/s of the native vector env with ``num_envs`` envs."""
    envs = gym.make_vec("TunnelFlight-v0", num_envs=num_envs,
                        vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = (0.2 * rng.uniform(-1, 1, (steps, num_envs, 4))).astype(np.float32)
    for k in range(10):
        envs.step(actions[k])
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(steps):
            envs.step(actions[k])
        rates.append(steps * num_envs / (time.perf_counter() - t0))
    envs.close()
    return statistics.median(rates)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--vec-steps", type=int, default=200)
    ap.add_argument("--num-envs", type=int, nargs="*", default=[1, 64, 1024, 4096])
    args = ap.parse_args()

    # Interleave the two single envs so that load from other processes hits both alike.
    tf, pend = [], []
    for _ in range(args.repeats):
        pend.append(time_single("Pendulum-v1", args.steps, 1))
        tf.append(time_single("TunnelFlight-v0", args.steps, 1))
    p_med, t_med = statistics.median(pend), statistics.median(tf)
    print(f"Pendulum-v1      gym.make: {p_med:10.0f} steps/s ({1e6 / p_med:6.2f} us/step)")
    print(f"TunnelFlight-v0  gym.make: {t_med:10.0f} steps/s ({1e6 / t_med:6.2f} us/step)")
    print(f"cost ratio TunnelFlight / Pendulum: {p_med / t_med:.2f}x (target <= 2x)")
    ratios = [p / t for p, t in zip(pend, tf, strict=True)]
    print(f"  per-repeat ratios: {', '.join(f'{r:.2f}' for r in ratios)}")
    for n in args.num_envs:
        steps = max(args.vec_steps, 20000 // n)
        rate = time_vector(n, steps, args.repeats)
        print(f"vector env {n:5d} envs: {rate:12.0f} env-steps/s")


if __name__ == "__main__":
    main()
