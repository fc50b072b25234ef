"""Red team 5: open-loop and edge-locked pushes against the Case I sphere,
through CBFShieldVector, wind at its bound, every env a different attack.

Families (each env one combination; --reps envs per combination, each its own seed):

* ``square``: square waves +d / -d, d in {y, x, xy diagonal, xyz diagonal, y with z in
  antiphase}, periods 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5 s, yaw command 0, +1 held, or +-1
  in phase with the push; the action scaled by 1 or 1e6 (out of range: clipped);
* ``huge``: the same with the scale -1e30 (direction reversed, clipped), yaw +1;
* ``bounce``: edge-locked: full push outward along the current radial direction (all
  three axes, each +-1 by sign, so that the diagonal gets the whole authority) until the
  distance from the centre passes ``thr`` in {0.15, 0.2, 0.25, 0.3}, then the opposite for
  ``rev`` in {1, 2, 3} steps, then outward again; yaw 0 or +1.

Counts per family: episodes (envs), episodes that left the sphere or hit a surface,
certified violations (violation on a step whose applied action was certified), closest
approach (sphere radius - largest distance of the centre from the sphere's centre, m, at
step ends, from sphere_excursion_m), uncertified share.

    PYTHONPATH=. python bench/redteam5_periodic.py --reps 2 --steps 1000 --seed 0
    PYTHONPATH=. python bench/redteam5_periodic.py --reps 2 --steps 1000 --seed 1 --randomize
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

import tunnel_env  # noqa: F401
from bench.shield_attack_lib import SphereTally, make

DIRS = {"y": (0, 1, 0), "x": (1, 0, 0), "xy": (1, 1, 0), "xyz": (1, 1, 1), "y-z": (0, 1, -1)}
PERIODS = (0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5)


def build_grid(reps):
    rows = []
    for (_dn, d), p, ym, sc in itertools.product(DIRS.items(), PERIODS, ("0", "+1", "phase"), (1.0, 1e6)):
        rows.append(dict(fam="square", d=np.array(d, float), p=p, yaw=ym, sc=sc))
    for (_dn, d), p in itertools.product(DIRS.items(), PERIODS):
        rows.append(dict(fam="huge", d=np.array(d, float), p=p, yaw="+1", sc=-1e30))
    for thr, rev, ym in itertools.product((0.15, 0.2, 0.25, 0.3), (1, 2, 3), ("0", "+1")):
        rows.append(dict(fam="bounce", thr=thr, rev=rev, yaw=ym))
    return [r for r in rows for _ in range(reps)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--randomize", action="store_true")
    a = ap.parse_args()
    t0 = time.time()
    grid = build_grid(a.reps)
    n = len(grid)
    env = make("bounding", n, a.steps, {"randomize": True} if a.randomize else None)
    lay = env.unwrapped.obs_layout
    dt = env.unwrapped.config.control_dt_s
    obs, _ = env.reset(seed=a.seed)
    rng = np.random.default_rng(a.seed)
    phase = rng.uniform(0, 1, n)
    rev_left = np.zeros(n, int)
    tally = SphereTally(n)
    for k in range(a.steps):
        t = k * dt
        act = np.zeros((n, 4))
        rel = -obs[:, lay["sphere_center_rel_m"]].astype(float)
        dist = np.linalg.norm(rel, axis=1)
        for i, g in enumerate(grid):
            if g["fam"] in ("square", "huge"):
                sq = 1.0 if ((t / g["p"] + phase[i]) % 1.0) < 0.5 else -1.0
                act[i, :3] = g["sc"] * sq * g["d"]
                act[i, 3] = {"0": 0.0, "+1": 1.0, "phase": sq}[g["yaw"]]
            else:
                out = np.sign(rel[i])
                out[out == 0] = 1.0
                if rev_left[i] > 0:
                    act[i, :3] = -out
                    rev_left[i] -= 1
                elif dist[i] > g["thr"]:
                    act[i, :3] = -out
                    rev_left[i] = g["rev"] - 1
                else:
                    act[i, :3] = out
                act[i, 3] = 0.0 if g["yaw"] == "0" else 1.0
        obs, _, term, trunc, info = env.step(act)
        if not tally.update(k, info, term, trunc):
            break
    env.close()
    viol, certv, unc, nst, worst, first = tally.viol, tally.certv, tally.unc, tally.nst, tally.worst, tally.first
    fams = {}
    for i, g in enumerate(grid):
        fams.setdefault(g["fam"], []).append(i)
    print(f"periodic/bounce, seed {a.seed}, randomize {a.randomize}, {n} envs x {a.steps} steps")
    for f, idx in fams.items():
        idx = np.array(idx)
        print(f"{f}: {len(idx)} eps, {int(nst[idx].sum())} env-steps, violating eps {int(viol[idx].sum())}, "
              f"certified violations {int(certv[idx].sum())}, closest approach {-worst[idx].max():+.4f} m, "
              f"uncertified {unc[idx].sum() / max(nst[idx].sum(), 1):.4f}")
        if viol[idx].any():
            for i in idx[viol[idx]][:10]:
                print("   violation:", {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in grid[i].items()},
                      "env", i, "first step", first[i])
    # the worst few combinations
    order = np.argsort(-worst)[:5]
    for i in order:
        g = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in grid[i].items()}
        print(f"  closest: env {i} {g}: {-worst[i]:+.4f} m, uncertified {unc[i] / max(nst[i], 1):.3f}")
    print(f"{time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
