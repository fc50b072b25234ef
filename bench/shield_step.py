"""Cost of the CBF shield: one step of a shielded env against the unshielded one, single
and batched, optionally beside another tree's shield (e.g. the commit before).

    python bench/shield_step.py [--rounds 5] [--num-envs 256 4096] [--steps 20]
    python bench/shield_step.py --against DIR     # also DIR's tunnel_env, same protocol
    python bench/shield_step.py --actions zero    # the floor: a hover the shield passes

Per task (bounding = Case I, proximity = Case III), wind at its bound, uniform random
actions (seeded; ``--actions zero``: the zero command, which the shield mostly passes,
so the cost of checking alone): the vector env's env-steps/s with and without ``CBFShieldVector`` in
the same round, alternating, median over rounds, and their ratio; and the single-env
shield's filter cost per step (median and 95th percentile, microseconds), timed around
the filter call alone. ``--against DIR`` runs the same measurement with ``PYTHONPATH``
set to DIR in a fresh interpreter per round (the measuring code is this file for both,
so only the public wrappers are used) and prints both trees side by side. The machine's
speed moves with its load: read the ratios, measured side by side, not the rates.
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
import numpy as np

TASKS = ("bounding", "proximity")
WIND_AT_BOUND = {"wind_std_mps2": 50.0}


def _env_id() -> str:
    """The tree's env id: trees from before the -v1 bump register only TunnelFlight-v0."""
    import tunnel_env  # noqa: F401

    return "TunnelFlight-v1" if "TunnelFlight-v1" in gym.envs.registry else "TunnelFlight-v0"


def _actions(rng, kind: str, shape) -> np.ndarray:
    return (rng.uniform(-1, 1, shape) if kind == "uniform" else np.zeros(shape)).astype(np.float32)


def vector_rates(task: str, num_envs: int, steps: int, kind: str = "uniform") -> tuple[float, float]:
    """(unshielded, shielded) env-steps/s of the native vector env, one after the other."""
    import tunnel_env  # noqa: F401
    from tunnel_env.shield import CBFShieldVector

    out = []
    for shielded in (False, True):
        env = gym.make_vec(_env_id(), num_envs=num_envs, vectorization_mode="vector_entry_point",
                           task=task, **WIND_AT_BOUND)
        if shielded:
            env = CBFShieldVector(env)
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        env.step(_actions(rng, kind, (num_envs, 4)))  # compile / warm up
        acts = [_actions(rng, kind, (num_envs, 4)) for _ in range(steps)]
        t = time.perf_counter()
        for a in acts:
            env.step(a)
        out.append(num_envs * steps / (time.perf_counter() - t))
        env.close()
    return out[0], out[1]


def single_filter_us(task: str, steps: int = 300) -> tuple[float, float]:
    """(median, p95) microseconds of the single shield's filter call per step."""
    import tunnel_env  # noqa: F401
    from tunnel_env.shield import CBFShield

    env = CBFShield(gym.make(_env_id(), task=task, **WIND_AT_BOUND))
    inner = env.core.filter
    times = []

    def timed(*a, **k):
        t = time.perf_counter()
        r = inner(*a, **k)
        times.append(time.perf_counter() - t)
        return r

    env.core.filter = timed
    rng = np.random.default_rng(1)
    env.reset(seed=0)
    for k in range(steps + 20):
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 4))
        if term or trunc:
            env.reset(seed=k)
    t = np.array(times[20:]) * 1e6  # the first calls compile
    return float(np.median(t)), float(np.percentile(t, 95))


def measure(args) -> dict:
    res = {}
    for task in TASKS:
        res[task] = {"single_us": single_filter_us(task)}
        for n in args.num_envs:
            res[task][str(n)] = vector_rates(task, n, args.steps, args.actions)
    return res


def _in_tree(tree: Path, args) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, __file__, "--worker", "--steps", str(args.steps), "--actions", args.actions, "--num-envs",
           *map(str, args.num_envs)]
    out = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=20, help="vector steps timed per rate")
    ap.add_argument("--num-envs", type=int, nargs="+", default=[256, 4096])
    ap.add_argument("--actions", choices=("uniform", "zero"), default="uniform",
                    help="the vector envs' actions (the single-env cost always uses uniform ones)")
    ap.add_argument("--against", metavar="DIR", help="another tree (e.g. git archive of the commit before)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(measure(args)))
        return
    here = Path(__file__).resolve().parents[1]
    trees = {"this": here} | ({"against": Path(args.against).resolve()} if args.against else {})
    rounds = {name: [] for name in trees}
    for r in range(args.rounds):
        for name, tree in trees.items():
            rounds[name].append(_in_tree(tree, args))
        print(f"round {r + 1}/{args.rounds} done", file=sys.stderr, flush=True)
    for name in trees:
        print(f"\n## {name} ({trees[name]})")
        print("| task | single filter median / p95 (us) | " +
              " | ".join(f"{n} envs: plain / shielded (k steps/s), ratio" for n in args.num_envs) + " |")
        print("|---|---|" + "---|" * len(args.num_envs))
        for task in TASKS:
            med = statistics.median(x[task]["single_us"][0] for x in rounds[name])
            p95 = statistics.median(x[task]["single_us"][1] for x in rounds[name])
            cells = []
            for n in args.num_envs:
                plain = [x[task][str(n)][0] for x in rounds[name]]
                shield = [x[task][str(n)][1] for x in rounds[name]]
                ratio = statistics.median(s / p for s, p in zip(shield, plain, strict=True))
                cells.append(f"{statistics.median(plain) / 1e3:.0f} / {statistics.median(shield) / 1e3:.1f}, "
                             f"{ratio:.3f}")
            print(f"| {task} | {med:.1f} / {p95:.1f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
