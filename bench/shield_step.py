"""Safety counts of the CBF shield, and its per-step cost split by solver use.

    python bench/shield_step.py                  # counts table (markdown) + timings
    python bench/shield_step.py --seeds 40 --steps 200

Counts: for Case I (bounding: leaving the sphere) and Case III (proximity: collision),
three policies (uniform random; a constant full push: a random direction in Case I,
one of eight walls/ground/ceiling/corner directions in Case III; a push that turns
every 2 s), wind at its bound (wind_std_mps2 = 50 saturates at wind_max_mps2), with
and without the shield; the same seeds for both. Timing: the shield's whole cost per step
(``ShieldCore.filter`` on the observations and actions met in the runs above: rows,
check, QP when it intervenes), median and 95th percentile, split by whether it
intervened, and on batches of 16 observations (CBFShieldVector's call); and PIQP set up
per call against one solver updated in place.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import tunnel_env  # noqa: F401
from tunnel_env.adversaries import count_violations


def filter_timing(record: list, repeats: int = 3) -> dict:
    """Median and 95th percentile (us) of one ShieldCore.filter call per step, by intervention."""
    out: dict[bool, list[float]] = {False: [], True: []}
    for core, obs, a in record:
        o, act = obs[None], np.asarray(a)[None]
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            _, hit, *_ = core.filter(o, act)
            best = min(best, time.perf_counter() - t0)
        out[bool(hit[0])].append(best * 1e6)
    res = {}
    for hit, ts in out.items():
        if ts:
            res[hit] = (float(np.median(ts)), float(np.percentile(ts, 95)), len(ts))
    allts = out[False] + out[True]
    res["all"] = (float(np.median(allts)), float(np.percentile(allts, 95)), len(allts))
    return res


def batch_timing(record: list, batch: int = 16, repeats: int = 3) -> tuple[float, float]:
    """Median us per ShieldCore.filter call on ``batch`` observations at once (the vector
    wrapper's use), and that per observation; the record's steps in consecutive chunks."""
    core = record[0][0]
    obs = np.array([o for _, o, _ in record])
    act = np.array([a for _, _, a in record])
    ts = []
    for k in range(0, len(record) - batch + 1, batch):
        o, a = obs[k:k + batch], act[k:k + batch]
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            core.filter(o, a)
            best = min(best, time.perf_counter() - t0)
        ts.append(best * 1e6)
    med = float(np.median(ts))
    return med, med / batch


def solver_timing(n: int = 2000) -> tuple[float, float]:
    """Median us per solve: fresh PIQP setup per call vs update of one solver."""
    import piqp

    rng = np.random.default_rng(0)
    P = np.asfortranarray(np.diag([2, 2, 2, 2e-3]))
    lb, ub = np.array([-1, -1, -1, 0.0]), np.array([1, 1, 1, np.inf])
    fresh, upd = [], []
    s = piqp.DenseSolver()
    s.settings.verbose = False
    G0 = np.asfortranarray(np.c_[rng.normal(size=(1, 3)), [[1.0]]])
    s.setup(P, np.r_[rng.uniform(-2, 2, 3), 1e3], None, None, G0, np.array([0.5]), np.array([np.inf]), lb, ub)
    for _ in range(n):
        G = np.asfortranarray(np.c_[rng.normal(size=(1, 3)), [[1.0]]])
        c = np.r_[rng.uniform(-2, 2, 3), 1e3]
        h = np.array([rng.uniform(-1, 1)])
        t0 = time.perf_counter()
        f = piqp.DenseSolver()
        f.settings.verbose = False
        f.setup(P, c, None, None, G, h, np.array([np.inf]), lb, ub)
        f.solve()
        fresh.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        s.update(c=c, G=G, h_l=h)
        s.solve()
        upd.append(time.perf_counter() - t0)
    return float(np.median(fresh) * 1e6), float(np.median(upd) * 1e6)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=0, help="seeds per cell (0: 24 for both)")
    p.add_argument("--steps", type=int, default=0, help="steps per episode (0: 200 Case I, 300 Case III)")
    args = p.parse_args(argv)
    print("| task | policy | unshielded: violating episodes | worst | shielded: violating episodes | worst "
          "| interventions | infeasible steps |")
    print("|---|---|---|---|---|---|---|---|")
    records: dict[str, list] = {}
    for task, seeds, steps, what in (("bounding", 24, 200, "excursion m"), ("proximity", 24, 300, "-clearance m")):
        seeds = range(args.seeds or seeds)
        steps = args.steps or steps
        for policy in ("random", "push", "turning"):
            free = count_violations(task, policy, False, seeds, steps)
            rec = records.setdefault(task, [])
            sh = count_violations(task, policy, True, seeds, steps,
                                  on_step=lambda env, obs, a, rec=rec: rec.append((env.core, obs, a)))
            print(f"| {task} | {policy} | {free['bad']}/{free['episodes']} | {free['worst']:.3f} ({what}) | "
                  f"{sh['bad']}/{sh['episodes']} | {sh['worst']:.3f} | {sh['interventions']}/{sh['steps']} | "
                  f"{sh['infeasible']}/{sh['steps']} |", flush=True)
    for task, rec in records.items():
        for key, (med, p95, count) in filter_timing(rec).items():
            label = {True: "intervened", False: "passed", "all": "all steps"}[key]
            print(f"shield cost per step, {task}, {label}: median {med:.1f} us, p95 {p95:.1f} us ({count} steps)")
        per_call, per_obs = batch_timing(rec)
        print(f"shield cost, {task}, batches of 16: median {per_call:.1f} us per call, {per_obs:.1f} us per observation")
    fresh, upd = solver_timing()
    print(f"PIQP median per solve: fresh setup {fresh:.1f} us, update in place {upd:.1f} us")


if __name__ == "__main__":
    main()
