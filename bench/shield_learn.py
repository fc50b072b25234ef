"""Which ``--shield-learn`` mode makes the policy need the shield less: train both, evaluate both.

    PYTHONPATH=. python bench/shield_learn.py --task bounding --steps 20480 --seeds 0,1,2
    PYTHONPATH=. python bench/shield_learn.py --algo ppo_lag --cost-limit 25 --steps 204800 --seeds 0-4

For each training seed and mode (``sampled``, ``applied``) it trains
``python -m train --task TASK --shield train --shield-learn MODE --seed S
--total-timesteps STEPS`` (the other options at their defaults; no periodic
evaluation) into ``--out/ALGO_MODE_STEPS_sS``, then runs the deterministic policy for
``--episodes`` episodes from seed ``--eval-seed`` on the benchmark env behind the shield
and again without it (``train.evaluate.run_episodes``). Printed per run and written to
``--out/result_ALGO_STEPS.json``: intervention rate (share of steps the shield changed),
unsafe steps (sum of ``info["cost"]``), steps, mean episode length, episodes that
terminated early, mean return. A learning comparison, not a speed bench: it lives here
because it is a measurement to rerun, not a test.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def _seeds(text: str) -> list[int]:
    if "-" in text:
        lo, hi = (int(x) for x in text.split("-"))
        return list(range(lo, hi + 1))
    return [int(x) for x in text.split(",")]


def evaluate(run: Path, episodes: int, seed: int) -> dict:
    from tunnelflight.train import load_policy
    from tunnelflight.train.evaluate import run_episodes

    policy = load_policy(run)
    row = {}
    for shield in (True, False):
        env = policy.make_env(shield=shield)
        eps = run_episodes(policy, env, episodes, seed=seed)
        env.close()
        steps = sum(e["length"] for e in eps)
        row["shield" if shield else "no_shield"] = {
            "intervention_rate": sum(e["shield_interventions"] for e in eps) / steps,
            "unsafe_steps": int(sum(e["cost"] for e in eps)),
            "steps": int(steps),
            "mean_length": steps / len(eps),
            "terminated": int(sum(e["terminated"] for e in eps)),
            "mean_return": float(np.mean([e["return"] for e in eps])),
        }
    return row


def main(argv: list[str] | None = None) -> int:
    from tunnelflight.train.__main__ import main as train_main

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="bounding")
    parser.add_argument("--algo", default="ppo", choices=("ppo", "ppo_lag"))
    parser.add_argument("--cost-limit", default="25", help="ppo_lag only")
    parser.add_argument("--steps", type=int, default=20480)
    parser.add_argument("--seeds", type=_seeds, default=[0, 1, 2], help="e.g. 0,1,2 or 0-4")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--eval-seed", type=int, default=10_000)
    parser.add_argument("--out", type=Path, default=Path("runs/shield_learn"))
    args = parser.parse_args(argv)
    results = {}
    for seed in args.seeds:
        for mode in ("sampled", "applied"):
            run = args.out / f"{args.algo}_{mode}_{args.steps}_s{seed}"
            extra = ["--cost-limit", args.cost_limit] if args.algo == "ppo_lag" else []
            rc = train_main([
                "--task", args.task, "--shield", "train", "--shield-learn", mode, "--seed", str(seed),
                "--algo", args.algo, *extra, "--total-timesteps", str(args.steps),
                "--eval-freq", str(10**10), "--checkpoint-freq", str(10**10), "--n-eval-episodes", "1",
                "--progress-bar", "false", "--run-dir", str(run)])
            if rc:
                return rc
            row = evaluate(run, args.episodes, args.eval_seed)
            results[f"{mode}_s{seed}"] = row
            print(mode, seed, json.dumps(row), flush=True)
    for mode in ("sampled", "applied"):
        rates = [r["shield"]["intervention_rate"] for k, r in results.items() if k.startswith(mode)]
        print(f"{mode}: intervention rate behind the shield, per seed {np.round(rates, 4).tolist()}, "
              f"mean {np.mean(rates):.4f}")
    (args.out / f"result_{args.algo}_{args.steps}.json").write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
