"""Where the vector env's parallel physics kernel starts to pay: the serial and the parallel
kernel at small batches, with and without the CBF shield in front.

    PYTHONPATH=. python bench/vector_parallel_threshold.py [--num-envs 16 32 64 128] [--task proximity]

Per batch size: microseconds per env-step (best of 5 x 300 steps, Gaussian actions
clipped to [-1, 1], what an untrained policy sends) of the native vector env with its
kernel forced serial or parallel (``tunnel_env.vector_env.PARALLEL_MIN_ENVS``), alone and
behind ``CBFShieldVector`` (whose own kernel is parallel from 32 envs, so the worker
threads are awake when the env's kernel runs). The default threshold is the smallest
batch at which the parallel kernel is not slower.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import tunnel_env.vector_env as vector_env
from tunnel_env.shield import CBFShieldVector


def us_per_env_step(n: int, task: str, parallel: bool, shielded: bool, actions) -> float:
    vector_env.PARALLEL_MIN_ENVS = 1 if parallel else n + 1
    env = gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point", task=task)
    if shielded:
        env = CBFShieldVector(env)
    env.reset(seed=0)
    for i in range(100):
        env.step(actions[i % len(actions)])
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for i in range(300):
            env.step(actions[i % len(actions)])
        best = min(best, time.perf_counter() - t0)
    return best / 300 / n * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--num-envs", type=int, nargs="+", default=[16, 32, 64, 128])
    p.add_argument("--task", default="proximity")
    a = p.parse_args()
    default = vector_env.PARALLEL_MIN_ENVS
    rng = np.random.default_rng(0)
    print(f"default PARALLEL_MIN_ENVS = {default}; us per env-step")
    print("| envs | serial | parallel | serial + shield | parallel + shield |")
    print("|---|---|---|---|---|")
    for n in a.num_envs:
        acts = [np.clip(rng.normal(0, 1, (n, 4)), -1, 1).astype(np.float32) for _ in range(100)]
        cells = [us_per_env_step(n, a.task, par, sh, acts) for sh in (False, True) for par in (False, True)]
        print(f"| {n} | " + " | ".join(f"{c:.2f}" for c in cells) + " |", flush=True)
    vector_env.PARALLEL_MIN_ENVS = default


if __name__ == "__main__":
    main()
