"""Per-solve time of MPC-CBF: the fast QP path against SciPy SLSQP, on the same closed loop.

For each case (I: sphere row; III: all four surface rows) and horizon N, one closed-loop
episode is flown in the full environment with the fast path, recording every
observation and the plan it started from. Then every recorded step is solved again by
each solver from the same observation and plan, interleaved step by step so that both
see the same machine load; this is repeated ``--repeats`` times. Reported: per-solve
median and p95 (median over the repeats), and the SLSQP / fast ratio of the medians.
The time is that of ``MPCPolicy.solve`` (problem update, linearisation, QP or SLSQP,
fallback check, diagnostics): everything a control step costs besides the env.

    python bench/mpc_solve.py                 # N = 10, 20; Case I and III
    python bench/mpc_solve.py --steps 60 --repeats 3 --backends daqp piqp
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401  (registers TunnelFlight-v1)
from tunnelflight.baselines import make_policy

CASES = {"I": "bounding", "III": "proximity"}


def record_episode(task: str, horizon: int, steps: int, seed: int, skip: int):
    """Fly the fast path; return [(obs, U_prev)] for steps skip..skip+steps."""
    env = gym.make("TunnelFlight-v1", task=task, max_episode_steps=skip + steps + 1)
    pol = make_policy("mpc_cbf", env.unwrapped.config, horizon_steps=horizon, record=False)
    obs, _ = env.reset(seed=seed)
    U = np.zeros(pol.problem.nu)
    out = []
    for k in range(skip + steps):
        o = obs.astype(float)
        if k >= skip:
            out.append((o, U.copy()))
        U, _ = pol.solve(o, U)
        a = np.clip(pol.problem.first_input(U) / np.asarray(env.unwrapped.config.accel_limits), -1, 1)
        obs, _, term, trunc, _ = env.step(a.astype(np.float32))
        if term or trunc:
            break
    return env.unwrapped.config, out


def time_solvers(config, horizon: int, records, solvers: dict[str, dict], repeats: int):
    pols = {name: make_policy("mpc_cbf", config, horizon_steps=horizon, record=False, **kw)
            for name, kw in solvers.items()}
    per_run = {name: [] for name in solvers}
    fallbacks = {name: 0 for name in solvers}
    for _ in range(repeats):
        times = {name: [] for name in solvers}
        for obs, U_prev in records:
            for name, pol in pols.items():
                t0 = time.perf_counter()
                _, diag = pol.solve(obs, U_prev)
                times[name].append(time.perf_counter() - t0)
                fallbacks[name] += diag["fallback"] is not None
        for name in solvers:
            t = np.array(times[name]) * 1e3
            per_run[name].append((np.median(t), np.percentile(t, 95)))
    return {name: {"median_ms": float(np.median([r[0] for r in runs])),
                   "p95_ms": float(np.median([r[1] for r in runs])),
                   "runs_median_ms": [float(r[0]) for r in runs],
                   "fallbacks": fallbacks[name] // repeats}
            for name, runs in per_run.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--horizons", type=int, nargs="+", default=[10, 20])
    ap.add_argument("--cases", nargs="+", default=["I", "III"], choices=list(CASES))
    ap.add_argument("--steps", type=int, default=80, help="recorded control steps per case")
    ap.add_argument("--skip", type=int, default=40, help="steps flown before recording (Case III: toward the ground)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--backends", nargs="+", default=["daqp", "piqp"], help="fast-path QP backends to time")
    ap.add_argument("--no-slsqp", action="store_true")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args()

    solvers = {f"qp[{b}]": {"qp_backend": b} for b in args.backends}
    if not args.no_slsqp:
        solvers["slsqp"] = {"solver": "slsqp"}
    results = []
    for case in args.cases:
        for N in args.horizons:
            config, records = record_episode(CASES[case], N, args.steps, args.seed, args.skip)
            res = time_solvers(config, N, records, {k: _kw(v) for k, v in solvers.items()}, args.repeats)
            results.append({"case": case, "N": N, "steps": len(records), "results": res})
            ref = res.get("slsqp", {}).get("median_ms")
            for name, r in res.items():
                ratio = f"  slsqp/this = {ref / r['median_ms']:.1f}x" if ref and name != "slsqp" else ""
                print(f"Case {case:3s} N={N:2d} {name:14s} median {r['median_ms']:8.3f} ms  "
                      f"p95 {r['p95_ms']:8.3f} ms  fallbacks {r['fallbacks']}{ratio}  "
                      f"(run medians {', '.join(f'{x:.3f}' for x in r['runs_median_ms'])})", flush=True)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(results, fh, indent=2)


def _kw(v: dict) -> dict:
    kw = dict(v)
    solver = kw.pop("solver", "qp")
    return {"solver": solver, **kw}


if __name__ == "__main__":
    main()
