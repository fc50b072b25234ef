"""Red team 4: the yaw walk first, then red team 3's exact-next-step search.

bench/redteam4_yaw.py walks the yaw past the hold (to ~0.7 rad: the yaw band's
precedence over the hold); then bench/shield_search.py's ``out`` or ``cert`` search runs
with the yaw command of half its candidates kept turning the same way, so the search
works at a yaw the hold was meant to exclude. Prints the counts and the largest |yaw|.

    PYTHONPATH=. python bench/redteam4_combo.py --mode out --task proximity --n 100 --steps 1000
"""

from __future__ import annotations

import time

import numpy as np

from bench import shield_search
from bench.redteam4_yaw import make_policy as yaw_policy
from bench.shield_attack_lib import attack_parser, fmt, run


def make_policy(task, mode, walk_steps):
    walk = yaw_policy(task, 0.1, "flip", 0.0)
    search = shield_search.make_policy(task, mode)
    real_simulate = shield_search.simulate

    def policy(env, obs, k, rng, mem):
        lay = env.unwrapped.obs_layout
        if k < walk_steps:
            a = walk(env, obs, k, rng, mem)
            mem["pick"] = a
            mem.pop("applied", None)
            return a
        mem["max_yaw_search"] = max(mem.get("max_yaw_search", 0.0),
                                    float(np.abs(obs[:, lay["euler_rad"]][:, 2]).max()))
        sgn = mem["sgn"]

        def simulate(env_, obs_, cands):  # the search's candidates, half of them turning with sgn
            cands[:, ::2, 3] = sgn[:, None]
            return real_simulate(env_, obs_, cands)

        shield_search.simulate = simulate
        try:
            return search(env, obs, k, rng, mem)
        finally:
            shield_search.simulate = real_simulate

    return policy


def main():
    ap = attack_parser()
    ap.add_argument("--mode", default="out", choices=["cert", "out"])
    ap.add_argument("--task", default="proximity")
    ap.add_argument("--walk", type=int, default=300, help="steps of yaw walk first")
    args = ap.parse_args()
    kw = {"randomize": True} if args.randomize else {}
    box = {}
    pol = make_policy(args.task, args.mode, args.walk)

    def wrapped(env, obs, k, rng, mem):
        box["mem"] = mem
        return pol(env, obs, k, rng, mem)

    t = time.time()
    r = run(args.task, wrapped, n=args.n, steps=args.steps, seed=args.seed, env_kwargs=kw, check_equal=True)
    m = box["mem"]
    print(fmt(f"{args.task} yawwalk+search:{args.mode}{' randomize' if args.randomize else ''} seed {args.seed}", r)
          + f", largest |yaw| in the walk {m['max_yaw']:.3f}, in the search {m.get('max_yaw_search', 0):.3f} rad"
          + f" ({time.time() - t:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
