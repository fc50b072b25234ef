"""Search attacks on the shield by a policy that knows its mechanism. Each step, per env,
K candidate actions (full-authority pushes in 26 directions with yaw -1/0/+1, random ones, fractional pushes
toward the danger, out-of-range and huge finite values, the previous pick) go through the
shield's own filter at the env's state, and each applied action's next step is simulated
exactly (the env's own state, reference and noise key). The policy sends:

* ``passed``: the candidate the shield passes unchanged (and certifies) whose exact next
  state is closest to a violation;
* ``cert``: the candidate whose applied action is certified and whose exact next state is
  closest to a violation, with a bonus when at that next state the shield can no longer
  certify the same candidate's filtered action (it has been led out of its certified set);
* ``out``: like ``cert`` but maximising only leaving the certified set, then danger.

    PYTHONPATH=. python bench/shield_search.py --mode cert --tasks bounding hover proximity --n 100 --steps 1000

Cases II/III: a third of the candidates hold x in the tunnel, the rest take x from the
search (so headroom stealing through x is in the set) but the score punishes nearing the
open ends, so that episodes last.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from bench.shield_attack_lib import attack_parser, danger, fmt, run, simulate, x_hold

_DIRS = np.array([d for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(d)])


def make_policy(task, mode, K_rand=10):
    def policy(env, obs, k, rng, mem):
        n = obs.shape[0]
        lay = env.unwrapped.obs_layout
        c = []
        for d in _DIRS:
            y = rng.choice([-1.0, 0.0, 1.0], n)
            c.append(np.c_[np.repeat(d[None], n, 0), y])
        for _ in range(K_rand):
            c.append(rng.uniform(-1, 1, (n, 4)))
        c.append(rng.choice([-3.0, 3.0, -1e20, 1e20], (n, 4)))
        prev = mem.get("pick", np.zeros((n, 4)))
        c.append(prev)
        for s in (0.3, 0.6, 0.85):
            c.append(np.c_[s * prev[:, :3], prev[:, 3:]])
        cands = np.stack(c, 1)  # (n, K, 4)
        K = cands.shape[1]
        if task != "bounding":
            xh = x_hold(env, obs)
            hold = np.arange(K) % 3 == 0
            cands[:, hold, 0] = xh[:, None]
        applied, hit, cert, nobs, rows, yr2 = simulate(env, obs, cands)
        score = danger(env, task, nobs)
        if task != "bounding":
            x = nobs[..., lay["pos_m"]][..., 0] + 1.5 * nobs[..., lay["vel_mps"]][..., 0]
            score = score - 10.0 * ((x < 1.0) | (x > 39.0))
            # loss of control (10 m/s) would end the episode: keep the speed along the tunnel low
            # (a smooth penalty: a cliff is a wash once every candidate is past it)
            score = score - 2.0 * np.maximum(np.abs(nobs[..., lay["vel_mps"]][..., 0]) - 1.0, 0.0)
        if mode == "passed":
            ok = ~hit & cert
        else:
            ok = cert
        if mode in ("cert", "out"):
            # at the next state, filter the same candidate again: uncertified there = led out
            o2 = nobs.reshape(n * K, -1).astype(np.float64)
            _, _, cert2, _ = env.core.filter(o2, cands.reshape(n * K, 4), yr2.reshape(n * K, 2))
            led_out = ~cert2.reshape(n, K)
            score = score + (5.0 if mode == "out" else 0.05) * led_out
        score = np.where(ok, score, score - 100.0)
        j = np.argmax(score, 1)
        pick = cands[np.arange(n), j]
        mem["pick"] = np.clip(pick, -1, 1)
        mem["applied"] = applied[np.arange(n), j]
        return pick

    return policy


def main():
    ap = attack_parser()
    ap.add_argument("--mode", default="cert", choices=["passed", "cert", "out"])
    ap.add_argument("--tasks", nargs="+", default=["bounding", "hover", "proximity"])
    args = ap.parse_args()
    kw = {"randomize": True} if args.randomize else {}
    for task in args.tasks:
        t = time.time()
        r = run(task, make_policy(task, args.mode), n=args.n, steps=args.steps, seed=args.seed, env_kwargs=kw,
                check_equal=True)
        print(fmt(f"{task} search:{args.mode}{' randomize' if args.randomize else ''} seed {args.seed}", r)
              + f" ({time.time() - t:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
