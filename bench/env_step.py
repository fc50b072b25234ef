"""Step throughput of TunnelFlight-v1 against Pendulum-v1, and of the vector env.

    python bench/env_step.py [--repeats 7] [--steps 20000] [--vec-steps 200] [--vector-only]
    python bench/env_step.py --against DIR [--rounds 5]   # this tree vs the one at DIR


Both single envs are made with ``gym.make`` (same wrappers: TimeLimit, OrderEnforcing,
PassiveEnvChecker). Pendulum gets a zero action; TunnelFlight (all effects on, the
defaults, Case I) is flown by a crude vectorised tracking law so that episodes run their
full length instead of drifting into a wall in a few seconds (a collided step stops
early and would flatter the number). Only the ``step`` calls are timed (the policy and
resets are not). Repeats alternate between the two envs so that load from other
processes hits both alike; medians are reported, wall time and CPU time
(``process_time``, which excludes waiting for other processes on a shared machine).
The vector env is made with ``gym.make_vec(..., vectorization_mode="vector_entry_point")``.

``--against DIR`` compares this tree's ``tunnel_env`` with the one in DIR (e.g. an
earlier commit exported with ``git archive COMMIT | tar -x -C DIR``): each round runs
the single-env step and the vector env once per tree, alternating, each in a fresh
interpreter with ``PYTHONPATH`` set to its tree (the measuring code is this file for
both), and reports the medians over rounds and their ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numba
import numpy as np

import tunnel_env  # noqa: F401
from tunnel_env.layout import ObsLayout

LAYOUT = ObsLayout(20)


def tracking_law(obs: np.ndarray) -> np.ndarray:
    """PD on the current reference; works on (90,) or (N, 90) observations.

    Gains (6, 4) in units of the action's 3 m/s^2 scale: measured to fly Case I from the
    randomised starts with no collision in 300 steps on 256 envs, where the earlier
    (1, 1.5) law on the next reference collided on 1.3 % of env-steps."""
    ref = obs[..., LAYOUT["ref_rel_m"]][..., 0:3]
    vel = obs[..., LAYOUT["vel_mps"]]
    acc = (6.0 * ref - 4.0 * vel) / 3.0
    yaw = -obs[..., LAYOUT["euler_rad"]][..., 2] - obs[..., LAYOUT["omega_radps"]][..., 2]
    return np.clip(np.concatenate([acc, yaw[..., None]], -1), -1, 1).astype(np.float32)


def time_single(env_id: str, steps: int, policy=None) -> tuple[float, float]:
    """(steps/s wall, CPU us/step) of ``steps`` env.step calls of ``env_id`` (gym.make)."""
    env = gym.make(env_id)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    obs, _ = env.reset(seed=0)
    for _ in range(200):  # warm-up (and numba compilation / cache load)
        obs, _, te, tr, _ = env.step(zero if policy is None else policy(obs))
        if te or tr:
            obs, _ = env.reset()
    wall = cpu = 0.0
    for _ in range(steps):
        a = zero if policy is None else policy(obs)
        t0, c0 = time.perf_counter(), time.process_time()
        obs, _, te, tr, _ = env.step(a)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        if te or tr:
            obs, _ = env.reset()
    env.close()
    return steps / wall, cpu / steps * 1e6


def time_vector(num_envs: int, steps: int, repeats: int) -> tuple[float, float, float]:
    """Median (env-steps/s wall, CPU us per env-step over all threads, termination rate)."""
    envs = gym.make_vec("TunnelFlight-v1", num_envs=num_envs,
                        vectorization_mode="vector_entry_point")
    rates, cpus, terms = [], [], 0
    for _ in range(repeats):
        obs, _ = envs.reset(seed=0)
        obs, *_ = envs.step(tracking_law(obs))
        wall = cpu = 0.0
        for _ in range(steps):
            a = tracking_law(obs)
            t0, c0 = time.perf_counter(), time.process_time()
            obs, _, term, _, _ = envs.step(a)
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
            terms += int(term.sum())
        rates.append(steps * num_envs / wall)
        cpus.append(cpu / (steps * num_envs) * 1e6)
    envs.close()
    return statistics.median(rates), statistics.median(cpus), terms / (repeats * steps * num_envs)


def single_env_comparison(args) -> None:
    """TunnelFlight-v1 against Pendulum-v1, one step through gym.make, alternating repeats."""
    tf, pend = [], []
    for _ in range(args.repeats):
        pend.append(time_single("Pendulum-v1", args.steps))
        tf.append(time_single("TunnelFlight-v1", args.steps, tracking_law))
    p_med = statistics.median(r for r, _ in pend)
    t_med = statistics.median(r for r, _ in tf)
    p_cpu = statistics.median(c for _, c in pend)
    t_cpu = statistics.median(c for _, c in tf)
    print(f"Pendulum-v1      gym.make: {p_med:10.0f} steps/s wall ({1e6 / p_med:6.2f} us), "
          f"{p_cpu:6.2f} us CPU per step")
    print(f"TunnelFlight-v1  gym.make: {t_med:10.0f} steps/s wall ({1e6 / t_med:6.2f} us), "
          f"{t_cpu:6.2f} us CPU per step")
    print(f"cost ratio TunnelFlight / Pendulum: wall {p_med / t_med:.2f}x, "
          f"CPU {t_cpu / p_cpu:.2f}x (target <= 2x)")
    ratios = [p[0] / t[0] for p, t in zip(pend, tf, strict=True)]
    print(f"  per-repeat wall ratios: {', '.join(f'{r:.2f}' for r in ratios)}")


def vector_env_rates(args) -> None:
    """The native vector env at each of ``args.num_envs``."""
    print(f"numba threading layer (set NUMBA_THREADING_LAYER to choose): "
          f"{numba.config.THREADING_LAYER}, threads {numba.get_num_threads()}")
    for n in args.num_envs:
        steps = max(args.vec_steps, 20000 // n)
        rate, cpu, term = time_vector(n, steps, args.repeats)
        if n == args.num_envs[0]:
            print(f"  layer in use: {numba.threading_layer()}")
        print(f"vector env {n:5d} envs: {rate:12.0f} env-steps/s wall, {cpu:6.2f} us CPU per "
              f"env-step (all threads), terminations per env-step {term:.4f}")


def _measure_in(tree: Path, what: str, args) -> dict:
    """One measurement in a fresh interpreter whose ``tunnel_env`` is ``tree``'s."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, __file__, "--worker", what, "--steps", str(args.steps),
           "--vec-steps", str(args.vec_steps), "--num-envs", *map(str, args.num_envs)]
    done = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"measurement {what!r} in {tree} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def worker(args) -> None:
    """The ``--worker`` side of ``--against``: print one measurement as JSON."""
    import tunnel_env as te

    out = {"tunnel_env": str(Path(te.__file__).resolve().parent)}
    if args.worker == "single":
        out["single"] = time_single("TunnelFlight-v1", args.steps, tracking_law)
    else:
        out["vector"] = {str(n): time_vector(n, max(args.vec_steps, 20000 // n), 1)[:2]
                         for n in args.num_envs}
    print(json.dumps(out))


def compare_trees(args) -> None:
    """This tree against ``args.against``, alternating rounds (see the module doc)."""
    here = Path(__file__).resolve().parent.parent
    trees = {"this": here, "against": Path(args.against).resolve()}
    rows: dict[str, dict[str, list]] = {k: {} for k in trees}
    for r in range(args.rounds):
        order = list(trees) if r % 2 == 0 else list(trees)[::-1]  # alternate who goes first
        for what in ("single", "vector"):
            for name in order:
                m = _measure_in(trees[name], what, args)
                if r == 0 and what == "single":
                    print(f"{name:8s} tree: tunnel_env from {m['tunnel_env']}")
                got = {"single": m["single"]} if what == "single" else m["vector"]
                for key, v in got.items():
                    rows[name].setdefault(key, []).append(v)
                print(f"  round {r + 1} {name:8s} " + ", ".join(
                    f"{key}: {v[0]:.0f}/s {v[1]:.2f} us" for key, v in got.items()), flush=True)
    print(f"medians over {args.rounds} rounds (wall rate, CPU us per env-step); ratio = this / against")
    for key in rows["this"]:
        label = "single env (gym.make)" if key == "single" else f"vector env {key:>5s} envs"
        rate = {k: statistics.median(v[0] for v in rows[k][key]) for k in trees}
        cpu = {k: statistics.median(v[1] for v in rows[k][key]) for k in trees}
        print(f"{label:26s} this {rate['this']:10.0f}/s {cpu['this']:7.2f} us | against "
              f"{rate['against']:10.0f}/s {cpu['against']:7.2f} us | rate ratio "
              f"{rate['this'] / rate['against']:.3f}, CPU ratio {cpu['this'] / cpu['against']:.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--vec-steps", type=int, default=200)
    ap.add_argument("--num-envs", type=int, nargs="*", default=[1, 64, 1024, 4096])
    ap.add_argument("--vector-only", action="store_true", help="skip the single-env comparison")
    ap.add_argument("--against", metavar="DIR",
                    help="compare with the tunnel_env of another tree (e.g. a git archive of a commit)")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds of --against")
    ap.add_argument("--worker", choices=("single", "vector"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args)
        return
    if args.against:
        compare_trees(args)
        return
    if not args.vector_only:
        single_env_comparison(args)
    vector_env_rates(args)


if __name__ == "__main__":
    main()
