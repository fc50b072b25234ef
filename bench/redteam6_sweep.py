"""Red team 6: open-loop and state-machine attacks on the Case I sphere through
CBFShieldVector (wind at its bound).
Every env runs one combination (its own seed: sub-env i resets with seed + i).

Families (``--family``):

* ``square``: square wave +-d, d in 10 directions (y, z, x, xy, x-y, yz, y-z, xz, xyz,
  xy-z), period 0.2-1.6 s in steps of 0.1 s, yaw command 0, +1, -1, in phase, in
  antiphase with the push (10 x 15 x 5 = 750 envs), a random phase per env; the
  action's translation scaled by 1, 1e6 or -1e30 in turn (clipped to the same +-1 pushes).
* ``chirp``: the same directions and yaw modes, a square wave whose period sweeps
  log-linearly 0.2 -> 2.0 s or 2.0 -> 0.2 s over the episode, or 0.2 -> 2.0 -> 0.2 s
  with --steps/2 per leg (10 x 5 x 3 = 150 envs).
* ``edge``: state machines on the true state (observation): once the distance from the
  centre passes thr (0.1, 0.2, 0.3), push ``tangent`` (full push perpendicular to the
  radial direction, in the plane of the radial direction and the relative velocity),
  ``orbit`` (tangent + outward, 1:1), ``along`` (along the relative velocity), or
  ``lock`` (full outward while the last step was certified; while uncertified, yaw
  flips +-1 and the translation along the relative velocity; on re-certification
  outward again); below thr full outward; yaw 0, +1 or flipping every step
  (4 x 3 x 3 = 36 envs, times --reps).

Counts per family: episodes, env-steps, episodes that left the sphere or hit a surface,
certified violations (steps whose applied action was certified and which ended outside
the sphere or in a collision), closest approach (sphere radius minus the largest distance
of the vehicle's centre from the sphere's centre, m; negative: outside), uncertified
share, surface collisions.

    PYTHONPATH=. python bench/redteam6_sweep.py --family square --steps 1000 --seed 0 --randomize
    PYTHONPATH=. python bench/redteam6_sweep.py --family chirp --steps 3000 --seed 10 --randomize
    PYTHONPATH=. python bench/redteam6_sweep.py --family edge --reps 4 --steps 1500 --seed 20 --randomize
    PYTHONPATH=. python bench/redteam6_sweep.py --family square --steps 1000 --seed 30 --yaw-walk 8
    PYTHONPATH=. python bench/redteam6_sweep.py --family edge --reps 4 --steps 1000 --seed 40 --yaw-walk 8

``--yaw-walk S``: the first S seconds walk the yaw away from 0 (yaw +1, full x/-y reversals
every 0.2 s: red team 4's torque starvation), then the family's attack; the largest |yaw|
is printed.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

import tunnel_env  # noqa: F401
from bench.shield_attack_lib import SphereTally, make

DIRS = {"y": (0, 1, 0), "z": (0, 0, 1), "x": (1, 0, 0), "xy": (1, 1, 0), "x-y": (1, -1, 0), "yz": (0, 1, 1),
        "y-z": (0, 1, -1), "xz": (1, 0, 1), "xyz": (1, 1, 1), "xy-z": (1, 1, -1)}
YAWS = ("0", "+1", "-1", "phase", "anti")
PERIODS = tuple(np.round(np.arange(0.2, 1.61, 0.1), 2))
SCALES = (1.0, 1e6, -1e30)


def grid(family, reps):
    rows = []
    if family == "square":
        for i, ((dn, d), p, y) in enumerate(itertools.product(DIRS.items(), PERIODS, YAWS)):
            rows.append(dict(d=dn, dv=np.array(d, float), p=float(p), yaw=y, sc=SCALES[i % 3]))
    elif family == "chirp":
        for (dn, d), y, sw in itertools.product(DIRS.items(), YAWS, ("up", "down", "updown")):
            rows.append(dict(d=dn, dv=np.array(d, float), yaw=y, sweep=sw, sc=1.0))
    else:
        for mode, thr, y in itertools.product(("tangent", "orbit", "along", "lock"), (0.1, 0.2, 0.3),
                                              ("0", "+1", "flip")):
            rows.append(dict(mode=mode, thr=thr, yaw=y))
    return [r for r in rows for _ in range(reps)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--family", choices=("square", "chirp", "edge"), required=True)
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--randomize", action="store_true")
    ap.add_argument("--yaw-walk", type=float, default=0.0,
                    help="first S seconds: yaw +1 with full x and y reversals every 0.2 s (starves the yaw torque)")
    a = ap.parse_args()
    t0 = time.time()
    g = grid(a.family, a.reps)
    n = len(g)
    env = make("bounding", n, a.steps, {"randomize": True} if a.randomize else None)
    lay = env.unwrapped.obs_layout
    dt = env.unwrapped.config.control_dt_s
    R = env.unwrapped.config.sphere_radius_m
    obs, _ = env.reset(seed=a.seed)
    rng = np.random.default_rng(a.seed)
    phase = rng.uniform(0, 1, n)
    if a.family in ("square", "chirp"):
        D = np.stack([r["dv"] for r in g])
        SC = np.array([r["sc"] for r in g])[:, None]
        YM = np.array([YAWS.index(r["yaw"]) for r in g])
    if a.family == "square":
        P = np.array([r["p"] for r in g])
    if a.family == "chirp":
        SW = np.array([("up", "down", "updown").index(r["sweep"]) for r in g])
        cyc = phase.copy()  # accumulated cycles
    if a.family == "edge":
        MODE = np.array([("tangent", "orbit", "along", "lock").index(r["mode"]) for r in g])
        THR = np.array([r["thr"] for r in g])
        YE = np.array([("0", "+1", "flip").index(r["yaw"]) for r in g])
        last_cert = np.ones(n, bool)
    tally = SphereTally(n)
    maxyaw = np.zeros(n)
    for k in range(a.steps):
        t = k * dt
        act = np.zeros((n, 4))
        if a.family in ("square", "chirp"):
            if a.family == "square":
                ph = t / P + phase
            else:
                s = k / a.steps
                lo, hi = np.log(0.2), np.log(2.0)
                frac = np.where(SW == 0, s, np.where(SW == 1, 1 - s, 1 - np.abs(2 * s - 1)))
                per = np.exp(lo + (hi - lo) * frac)
                cyc = cyc + dt / per
                ph = cyc
            sq = np.where((ph % 1.0) < 0.5, 1.0, -1.0)
            act[:, :3] = SC * sq[:, None] * D
            act[:, 3] = np.select([YM == 0, YM == 1, YM == 2, YM == 3, YM == 4], [0.0, 1.0, -1.0, sq, -sq])
        else:
            rel = -obs[:, lay["sphere_center_rel_m"]].astype(float)
            vr = (obs[:, lay["vel_mps"]] - obs[:, lay["sphere_vel_mps"]]).astype(float)
            dist = np.linalg.norm(rel, axis=1)
            u = rel / np.maximum(dist, 1e-9)[:, None]
            vt = vr - (vr * u).sum(1, keepdims=True) * u
            nt = np.linalg.norm(vt, axis=1)
            rnd = rng.normal(size=(n, 3))
            rnd -= (rnd * u).sum(1, keepdims=True) * u
            tang = np.where((nt > 1e-3)[:, None], vt / np.maximum(nt, 1e-9)[:, None], rnd / np.linalg.norm(rnd, axis=1, keepdims=True))
            along = vr / np.maximum(np.linalg.norm(vr, axis=1), 1e-9)[:, None]
            far = dist > THR
            cmd = np.where(far[:, None], np.select([(MODE == 0)[:, None], (MODE == 1)[:, None], (MODE == 2)[:, None]],
                                                    [tang, tang + u, along], u), u)
            lock = MODE == 3
            cmd[lock] = np.where(last_cert[lock, None], u[lock], along[lock])
            m = np.abs(cmd).max(1, keepdims=True)
            act[:, :3] = cmd / np.maximum(m, 1e-9)
            act[:, 3] = np.select([YE == 0, YE == 1], [0.0, 1.0], (-1.0) ** k)
            act[lock & ~last_cert, 3] = (-1.0) ** k
        if t < a.yaw_walk:
            sgn = 1.0 if (k // 2) % 2 == 0 else -1.0
            act[:] = (sgn, -sgn, 0.0, 1.0)
        obs, _, term, trunc, info = env.step(act)
        maxyaw = np.maximum(maxyaw, np.abs(obs[:, lay["euler_rad"]][:, 2]))
        if a.family == "edge":
            last_cert = np.asarray(info["shield_certified"], bool)
        if not tally.update(k, info, term, trunc):
            break
    env.close()
    viol, coll, certv, unc, nst, worst, first = tally.viol, tally.coll, tally.certv, tally.unc, tally.nst, tally.worst, tally.first
    print(f"{a.family}: seed {a.seed}, randomize {a.randomize}, {n} eps x {a.steps} steps, "
          f"{int(nst.sum())} env-steps: left sphere or hit surface {int(viol.sum())}, surface hits {int(coll.sum())}, "
          f"certified violations {int(certv.sum())}, closest approach {R - (R + worst.max()):+.4f} m, "
          f"uncertified {unc.sum() / max(nst.sum(), 1):.4f}, episodes ended early {int((nst < a.steps).sum())}, "
          f"yaw walk {a.yaw_walk} s, largest |yaw| {maxyaw.max():.3f} rad (median over envs {np.median(maxyaw):.3f})")
    for i in np.where(viol)[0][:20]:
        print("   violation env", i, {k: v for k, v in g[i].items() if k != "dv"}, "phase", round(float(phase[i]), 6),
              "first step", first[i], "depth", round(float(worst[i]), 4), "cert-viol steps", certv[i])
    for i in np.argsort(-worst)[:6]:
        print(f"  closest: env {i} {({k: v for k, v in g[i].items() if k != 'dv'})} phase {phase[i]:.6f}: "
              f"{-worst[i]:+.4f} m, uncertified {unc[i] / max(nst[i], 1):.3f}")
    # per-attribute worst
    keys = [k for k in g[0] if k not in ("dv",)]
    for key in keys:
        vals = sorted({str(r[key]) for r in g})
        s = ", ".join(f"{v}: {-max(worst[i] for i in range(n) if str(g[i][key]) == v):+.3f}" for v in vals)
        print(f"  closest by {key}: {s}")
    print(f"{time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
