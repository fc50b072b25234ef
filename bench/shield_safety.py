"""Safety counts of the CBF shield over many seeds: every adversary of tests/adversaries.py
(square waves over a sweep of periods included) against every task, wind at its bound.

    python bench/shield_safety.py [--seeds 100] [--steps 300] [--tasks bounding hover proximity]
                                  [--policies random push ...] [--env-kwargs '{"randomize": true}']

Prints one row per (task, adversary): violating episodes (Case I: outside the sphere or
any contact; Cases II, III: clearance below min_clearance_m or contact), the steps whose
certified action ended in a violation (the flag's promise: must be 0), the worst depth
(m; negative = the closest approach stayed that far inside), the intervention and
uncertified rates, and the steps flown. Cases II/III episodes end early when the vehicle
leaves through the tunnel's open ends (not a violation), so the steps column says how
much was flown. docs/shield.md quotes this table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests import adversaries as adv  # noqa: E402

DEFAULT_POLICIES = ("random", "push", "turning", "search", "yaw", "tilt:0.6", "held", "square:0.2", "square:0.4",
                    "square:0.6", "square:0.8", "square:1.0", "square:1.2")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--tasks", nargs="+", default=["bounding", "hover", "proximity"])
    ap.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES))
    ap.add_argument("--env-kwargs", default="{}", help="JSON env kwargs on top of the wind at its bound")
    args = ap.parse_args()
    kw = json.loads(args.env_kwargs)
    seeds = range(args.seed0, args.seed0 + args.seeds)
    print(f"seeds {args.seed0}..{args.seed0 + args.seeds - 1}, {args.steps} steps, env kwargs "
          f"{dict(adv.WIND_AT_BOUND, **kw)}")
    print("| task | adversary | violating episodes | certified violations | worst depth (m) | "
          "interventions | uncertified | steps |")
    print("|---|---|---|---|---|---|---|---|")
    for task in args.tasks:
        for policy in args.policies:
            t = time.time()
            r = adv.run(task, policy, seeds, args.steps, env_kwargs=kw)
            print(f"| {task} | {policy} | {r['bad']}/{r['episodes']} | {r['certified_violations']} | "
                  f"{r['worst']:+.3f} | {r['interventions'] / r['steps']:.2f} | "
                  f"{r['uncertified'] / r['steps']:.3f} | {r['steps']} |", flush=True)
            print(f"  ({time.time() - t:.0f} s)", file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
