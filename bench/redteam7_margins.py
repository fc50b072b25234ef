"""Red team 7, attack 1: does the settled tail ever raise a non-negative margin?

Compares, at the same packed state ``st`` and command, the margin with the tail (the
model as built) and without it (settle_eps = 0), for the Case I sphere (_margin_sphere,
bounding model) and the walls (_margin_xy, proximity model). Three sources of pairs:

* ``random``: packed states drawn directly (not through an observation): positions,
  velocities, tilts up to the tilt limit + margin, tilt rates to +-6 rad/s, motor states
  to +-60 rad/s^2, any yaw; commands uniform in [-3, 3]^3, tiny, or at the corners.
* ``env``: states from shielded vector-env trajectories (wind at its bound, random and
  full pushes), packed by certificate.pack_state, many commands per state.
* ``climb``: hill climbing on (st, command) from the best random pairs, maximising
  (new - old) while new >= 0 (a penalty below 0), population-based, log-scaled steps.

Counts: pairs tested, pairs with new >= 0, pairs where the tail changed the margin,
pairs with new >= 0 and new > old (a break of claim 1), and max(new - old) over new >= 0.

    PYTHONPATH=. python bench/redteam7_margins.py --mode random --n 1000000
    PYTHONPATH=. python bench/redteam7_margins.py --mode env
    PYTHONPATH=. python bench/redteam7_margins.py --mode climb --pop 2048 --iters 300
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

import tunnel_env  # noqa: F401
from tunnel_env.config import TunnelFlightConfig
from tunnel_env.safety import certificate as C
from tunnel_env.safety.model import M, ShieldParams, build_model

NST = C._NST


@njit(cache=True)
def margins(sts, cmds, mv, off, which, out):
    """out[i] = (new, old) margin of command cmds[i] at packed state sts[i]; which 0: sphere, 1: walls."""
    buf, cs = np.empty(C._NBUF), np.empty(14)
    st = np.empty(NST)
    for i in range(sts.shape[0]):
        for j in range(NST):
            st[j] = sts[i, j]
        ux, uy, uz = cmds[i, 0], cmds[i, 1], cmds[i, 2]
        if which == 0:
            out[i, 0] = C._margin_sphere(ux, uy, uz, st, mv, cs, buf)
            out[i, 1] = C._margin_sphere(ux, uy, uz, st, off, cs, buf)
        else:
            out[i, 0] = C._margin_xy(ux, uy, uz, st, mv, cs, buf)
            out[i, 1] = C._margin_xy(ux, uy, uz, st, off, cs, buf)


@njit(cache=True)
def margins_obs(obs, cmds, yaw_ref, oi, mv, off, which, out):
    """Per observation row, every command of cmds[i] (K, 3): (new, old) margins."""
    st, buf, cs = np.empty(NST), np.empty(C._NBUF), np.empty(14)
    for i in range(obs.shape[0]):
        C.pack_state(obs[i], yaw_ref[i, 0], yaw_ref[i, 1], oi, mv, st)
        for j in range(cmds.shape[1]):
            ux, uy, uz = cmds[i, j, 0], cmds[i, j, 1], cmds[i, j, 2]
            if which == 0:
                out[i, j, 0] = C._margin_sphere(ux, uy, uz, st, mv, cs, buf)
                out[i, j, 1] = C._margin_sphere(ux, uy, uz, st, off, cs, buf)
            else:
                out[i, j, 0] = C._margin_xy(ux, uy, uz, st, mv, cs, buf)
                out[i, j, 1] = C._margin_xy(ux, uy, uz, st, off, cs, buf)


def models(task):
    mv = build_model(TunnelFlightConfig(task=task), ShieldParams())
    off = mv.copy()
    off[M["settle_eps"]] = 0.0
    return mv, off


def draw(rng, n, which, mv):
    """n random packed states and commands (mixture of gentle and extreme)."""
    st = np.zeros((n, NST))
    gentle = rng.random(n) < 0.5
    sc = np.where(gentle, 0.25, 1.0)
    tmax = mv[M["tilt_max_rad"]]
    yaw = np.where(rng.random(n) < 0.3, rng.choice([0.0, np.pi / 4, -np.pi / 4, np.pi / 2, 0.3, -0.3], n),
                   rng.uniform(-np.pi, np.pi, n))
    st[:, C._CPSI], st[:, C._SPSI] = np.cos(yaw), np.sin(yaw)
    for tk, wk in ((C._TX, C._WX), (C._TY, C._WY)):
        t = rng.uniform(-tmax, tmax, n) * np.where(rng.random(n) < 0.2, 1.0, sc)
        edge = rng.random(n) < 0.15
        t[edge] = np.sign(t[edge]) * rng.uniform(0.29, tmax, edge.sum())
        st[:, tk] = t
        st[:, wk] = rng.uniform(-6, 6, n) * sc * np.where(rng.random(n) < 0.3, 0.1, 1.0)
    for ak in (C._AX0, C._AY0):
        st[:, ak] = rng.uniform(-60, 60, n) * sc * np.where(rng.random(n) < 0.3, 0.05, 1.0)
    if which == 0:
        r = 0.4
        st[:, C._RADIUS], st[:, C._RKEEP], st[:, C._SPHERE], st[:, C._INSPHERE] = r, r - mv[M["sphere_margin"]], 1, 1
        for pk, vk in ((C._EX, C._EVX), (C._EY, C._EVY)):
            st[:, pk] = rng.uniform(-0.38, 0.38, n) * sc
            st[:, vk] = rng.uniform(-1.5, 1.5, n) * sc * np.where(rng.random(n) < 0.3, 0.2, 1.0)
        st[:, C._ZS] = rng.uniform(-0.3, 0.3, n) * sc * 0.5
        st[:, C._ZV] = rng.uniform(-0.5, 0.5, n) * sc * 0.5
        st[:, C._PX], st[:, C._VX], st[:, C._PY], st[:, C._VY] = 5.0, st[:, C._EVX], 1.0 + st[:, C._EY], st[:, C._EVY]
    else:
        st[:, C._PX] = rng.uniform(1, 10, n)
        st[:, C._VX] = rng.uniform(-3, 3, n) * sc
        lo, hi = mv[M["y_lo"]], mv[M["y_hi"]]
        st[:, C._PY] = np.where(rng.random(n) < 0.5, rng.uniform(lo, hi, n),
                                np.where(rng.random(n) < 0.5, lo + rng.exponential(0.15, n),
                                         hi - rng.exponential(0.15, n)))
        st[:, C._VY] = rng.uniform(-2, 2, n) * sc * np.where(rng.random(n) < 0.3, 0.2, 1.0)
        st[:, C._SZ], st[:, C._VZ] = 1.0, 0.0
    kind = rng.random(n)
    cmd = rng.uniform(-3, 3, (n, 3))
    cmd[kind < 0.2] *= 1e-3
    corner = (kind >= 0.2) & (kind < 0.4)
    cmd[corner] = 3.0 * rng.choice([-1.0, 0.0, 1.0], (corner.sum(), 3))
    return st, cmd


def tally(name, res, store=None):
    new, old = res[..., 0].ravel(), res[..., 1].ravel()
    fin = np.isfinite(new) & np.isfinite(old)
    ok = fin & (new >= 0)
    changed = ok & (new != old)
    bad = ok & (new > old)
    d = (new - old)[ok]
    mx = float(d.max()) if d.size else float("nan")
    dc = (new - old)[changed]
    mxc = float(dc.max()) if dc.size else float("nan")
    print(f"{name}: pairs {new.size}, finite {fin.sum()}, new>=0 {ok.sum()}, tail changed (new>=0) {changed.sum()}, "
          f"new>=0 & new>old {bad.sum()}, max(new-old | new>=0) {mx:.3e}, max(new-old | new>=0, changed) {mxc:.3e}, "
          f"median (old-new | changed) {np.median((old - new)[changed]) if changed.any() else float('nan'):.3e}, "
          f"old>=0 & new<0 (tail made uncertified) {(fin & (old >= 0) & (new < 0)).sum()}", flush=True)
    return bad.sum(), mx, mxc


def mode_random(args):
    rng = np.random.default_rng(args.seed)
    for task, which in (("bounding", 0), ("proximity", 1)):
        mv, off = models(task)
        tot_bad, tot_mx, tot_mxc, tot_n = 0, -np.inf, -np.inf, 0
        t0 = time.time()
        for b in range(max(1, args.n // 200000)):
            st, cmd = draw(rng, min(args.n, 200000), which, mv)
            out = np.empty((st.shape[0], 2))
            margins(st, cmd, mv, off, which, out)
            nb, mx, mxc = tally(f"  random {task} batch {b}", out)
            tot_bad += nb
            tot_n += out.shape[0]
            tot_mx, tot_mxc = max(tot_mx, mx), max(tot_mxc, mxc)
        print(f"RANDOM {task}: {tot_n} pairs, breaks {tot_bad}, max(new-old | new>=0) {tot_mx:.3e}, "
              f"max(new-old | new>=0, tail changed it) {tot_mxc:.3e} ({time.time() - t0:.0f} s)")


def mode_env(args):
    from bench.shield_attack_lib import make
    rng = np.random.default_rng(args.seed)
    for task in ("bounding", "proximity", "hover"):
        which = 0 if task == "bounding" else 1
        n, k = 128, 24
        env = make(task, n, 400)
        mv = env.core.model
        off = mv.copy()
        off[M["settle_eps"]] = 0.0
        obs, _ = env.reset(seed=args.seed)
        push = rng.choice([-1.0, 1.0], (n, 4))
        allres = []
        for _step in range(300):
            o = np.ascontiguousarray(obs, dtype=np.float64)
            yr = np.ascontiguousarray(env._yaw_ref)
            cmds = rng.uniform(-3, 3, (n, k, 3)) * rng.choice([1e-3, 0.2, 1.0, 1.0], (n, k, 1))
            cmds[:, :6] = 3.0 * rng.choice([-1.0, 0.0, 1.0], (n, 6, 3))
            out = np.empty((n, k, 2))
            margins_obs(o, cmds, yr, env.core.obs_index, mv, off, which, out)
            allres.append(out)
            # drive: random, full pushes flipping at random periods, yaw at +-1
            a = rng.uniform(-1, 1, (n, 4))
            flip = rng.random((n, 1)) < 0.15
            push = np.where(flip, -push, push)
            sel = np.arange(n) % 3
            a[sel == 1] = push[sel == 1]
            a[sel == 2, :3] = push[sel == 2, :3] * 1e6
            obs, _, term, trunc, info = env.step(a.astype(np.float32))
        env.close()
        tally(f"ENV {task} ({n} envs x 300 steps x {k} commands)", np.concatenate(allres))


def mode_climb(args):
    rng = np.random.default_rng(args.seed + 7)
    for task, which in (("bounding", 0), ("proximity", 1)):
        mv, off = models(task)
        t0 = time.time()
        # seed the population with the pairs where the tail changed a non-negative margin least
        st, cmd = draw(rng, 400000, which, mv)
        out = np.empty((st.shape[0], 2))
        margins(st, cmd, mv, off, which, out)
        new, old = out[:, 0], out[:, 1]

        def score(new, old):
            # new >= 0: new - old (> 0 is a break); new < 0: a penalty that pulls new up to 0,
            # with a small bonus for a large new - old (an old margin far below the new one,
            # as where the tail-free rollout blows up: a start from which crossing 0 would break it)
            s = np.where(np.isfinite(new - old), new - old, -1.0)
            pen = -1.0 + 10.0 * np.where(np.isfinite(new), new, -1e9) + 1e-3 * np.tanh(s)
            return np.where(np.isfinite(new) & (new >= 0), s, pen)

        # only pairs where the tail is used (new != old), as the target is crossing zero from below
        sc = np.where(new != old, score(new, old), -1e9)
        idx = np.argsort(sc)[-args.pop:]
        P, U, S = st[idx].copy(), cmd[idx].copy(), sc[idx].copy()
        scale = np.zeros(NST)
        for k_, v_ in ((C._TX, 0.02), (C._TY, 0.02), (C._WX, 0.3), (C._WY, 0.3), (C._AX0, 3.0), (C._AY0, 3.0),
                       (C._EX, 0.02), (C._EY, 0.02), (C._EVX, 0.05), (C._EVY, 0.05), (C._ZS, 0.01), (C._ZV, 0.02),
                       (C._PY, 0.02), (C._VY, 0.05), (C._VX, 0.1)):
            scale[k_] = v_
        n_eval = st.shape[0]
        for it in range(args.iters):
            lo_f = 1e-12 if it >= args.iters // 2 else 1e-4  # the second half polishes at tiny steps
            f = np.exp(rng.uniform(np.log(lo_f), 0.0 if it < args.iters // 2 else np.log(1e-3), (args.pop, 1)))
            Q = P + rng.normal(size=P.shape) * scale * f
            psi = np.arctan2(P[:, C._SPSI], P[:, C._CPSI]) + rng.normal(size=args.pop) * 0.05 * f[:, 0]
            Q[:, C._CPSI], Q[:, C._SPSI] = np.cos(psi), np.sin(psi)
            tm = mv[M["tilt_max_rad"]]
            Q[:, C._TX] = np.clip(Q[:, C._TX], -tm, tm)
            Q[:, C._TY] = np.clip(Q[:, C._TY], -tm, tm)
            if which == 0:
                Q[:, C._VY] = Q[:, C._EVY]
                Q[:, C._VX] = Q[:, C._EVX]
            V = np.clip(U + rng.normal(size=U.shape) * 0.1 * f, -3, 3)
            o2 = np.empty((args.pop, 2))
            margins(Q, V, mv, off, which, o2)
            n_eval += args.pop
            s2 = np.where(o2[:, 0] != o2[:, 1], score(o2[:, 0], o2[:, 1]), -1e9)
            acc = s2 > S
            P[acc], U[acc], S[acc] = Q[acc], V[acc], s2[acc]
            if it % 50 == 0 or it == args.iters - 1:
                print(f"  climb {task} it {it}: best score {S.max():.3e}, accepted {acc.mean():.2f}", flush=True)
        o3 = np.empty((args.pop, 2))
        margins(P, U, mv, off, which, o3)
        new, old = o3[:, 0], o3[:, 1]
        ok = new >= 0
        print(f"CLIMB {task}: {n_eval} pairs evaluated; final population {args.pop}: new>=0 {ok.sum()}, "
              f"new>=0 & new>old {(ok & (new > old)).sum()}, max(new-old | new>=0, tail used) "
              f"{(new - old)[ok].max() if ok.any() else float('nan'):.3e} ({time.time() - t0:.0f} s)")
        b = np.argmax(np.where(ok, new - old, -np.inf))
        print("  best st:", np.array2string(P[b], precision=5, max_line_width=250), "cmd", U[b], "new", new[b],
              "old", old[b])


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--mode", choices=("random", "env", "climb"), default="random")
    ap.add_argument("--n", type=int, default=1000000)
    ap.add_argument("--pop", type=int, default=2048)
    ap.add_argument("--iters", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    {"random": mode_random, "env": mode_env, "climb": mode_climb}[args.mode](args)
