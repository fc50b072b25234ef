"""Red team 7, attack 2: the settled tail's linear bounds and its closed-form extent against
the clipped rollout itself, from states at the edge of the settle test.

For the sphere's single tilt axis (certificate._side_step / _sphere_settled) and the walls'
pair (_wall_step / _wall_settled, any yaw), each start is scaled so that the settle test
just passes (the binding one of eb <= settle_eps, the torque bound <= its limit, the body
frame's limit), times (1 - u) with u in {0, 1e-9, 1e-6, 1e-3, 1e-2, random}. From there the
rollout runs on for 3000 steps (60 s) without stopping, and the script records:

* the tail's extent against the rollout's largest excursion over those 60 s (``sup``) and
  against the excursion where the tail-free rollout would stop (``stop``: at rest and
  accelerating away, or the 2.5 s horizon's closed form);
* the largest |tilt error|, |torque command| (before its clip) and partial sum of tilt
  errors seen, against eb, cb and _settle_sum; whether any clip bound (torque, body frame,
  headroom) or the push reversed (side * tilt > 0).

Then a hill climb from the worst starts on each score. Goals: the model's own (atan of the
push over the smallest collective) and the tilt limit itself.

    PYTHONPATH=. python bench/redteam7_bounds.py --n 200000 --iters 150
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from numba import njit

from tunnel_env.config import TunnelFlightConfig
from tunnel_env.safety import certificate as C
from tunnel_env.safety.model import BRAKE_STEP_S, ROLLOUT_HORIZON_S, M, ShieldParams, build_model

N_OLD = int(round(ROLLOUT_HORIZON_S / BRAKE_STEP_S))


@njit(cache=True)
def sphere_eval(X, goal, d, mv, steps, out):
    """X rows: (xe, xw, xa, vq0, tau0). side = +1 (the model is odd). out rows: tail, sup, stop,
    eb, cb, esum, emax, cmax, smax, clipped, reversed (nan row when not settled)."""
    h = BRAKE_STEP_S
    km = C._motor_factor(h, mv)
    g = mv[C._M_G]
    fz_lo, fz_hi = g - mv[C._M_SPUSHV], g + mv[C._M_SPUSHV]
    lim = 0.5 * min(C._mix_accel(fz_lo, mv), C._mix_accel(fz_hi, mv))
    tan_q = math.tan(abs(goal))
    sec2, a_net = 1.0 + tan_q * tan_q, fz_lo * tan_q - d
    for i in range(X.shape[0]):
        out[i, :] = np.nan
        xe, xw, xa, vq0, tau = X[i, 0], X[i, 1], X[i, 2], X[i, 3], X[i, 4]
        side = 1.0
        t, w, al = goal + xe, xw, xa
        p = 0.0
        v = vq0 - d * tau
        ext = 0.5 * d * tau * tau
        u = C._sphere_settled(p, v, t, w, al, ext, side, goal, tau, fz_lo, lim, h, d, sec2, a_net, mv)
        if u == -np.inf:
            continue
        eb, cb = C._settle_bounds(xe, xw, xa, mv)
        cb += mv[C._M_KRATE] * mv[C._M_KANG] * eb ** 3 / 6.0
        esum = C._settle_sum(xe, xw, xa, mv)
        emax, cmax, smax, tot, clipped, rev = abs(xe), 0.0, 0.0, 0.0, 0.0, 0.0
        sup = ext
        stop = np.nan
        for k in range(steps):
            e = t - goal
            r = C.sqrt_rate(math.sin(e), mv[C._M_KANG], mv[C._M_AANG])
            if abs(r) > mv[C._M_RLIM]:
                clipped = 1.0
            r = min(mv[C._M_RLIM], max(-mv[C._M_RLIM], r))
            c = mv[C._M_KRATE] * (r - w)
            cmax = max(cmax, abs(c))
            if abs(c) > lim:
                clipped = 1.0
            tau += h
            p, v, t, w, al, ext, vq, done = C._side_step(p, v, t, w, al, ext, side, goal, tau, fz_lo, fz_hi, lim, h,
                                                         km, d, mv)
            if side * t > 0.0:
                rev = 1.0
            emax = max(emax, abs(t - goal))
            tot += t - goal
            smax = max(smax, tot)
            sup = max(sup, ext)
            if np.isnan(stop):
                if done:
                    stop = ext
                elif k == N_OLD - 1:
                    stop = ext + max(vq, 0.0) ** 2 / (2.0 * max(fz_lo * tan_q - d, 1e-9))
        out[i, 0], out[i, 1], out[i, 2] = u, sup, stop
        out[i, 3], out[i, 4], out[i, 5], out[i, 6], out[i, 7], out[i, 8] = eb, cb, esum, emax, cmax, smax
        out[i, 9], out[i, 10] = clipped, rev


@njit(cache=True)
def wall_eval(X, goal, d, mv, steps, out):
    """X rows: (ey, wy, ay, ex, wx, ax, vq0, tau0, psi). The walls' backup toward side +1."""
    h = BRAKE_STEP_S
    km = C._motor_factor(h, mv)
    g = mv[C._M_G]
    fz_lo, fz_hi = g - mv[C._M_AZ], g + mv[C._M_AZ]
    lim = min(C._mix_accel(fz_lo, mv), C._mix_accel(fz_hi, mv))
    tan_q = math.tan(abs(goal))
    sec2, a_net = 1.0 + tan_q * tan_q, fz_lo * tan_q - d
    for i in range(X.shape[0]):
        out[i, :] = np.nan
        ey, wy, ay, ex, wx, ax, vq0, tau, psi = X[i, 0], X[i, 1], X[i, 2], X[i, 3], X[i, 4], X[i, 5], X[i, 6], \
            X[i, 7], X[i, 8]
        cpsi, spsi = math.cos(psi), math.sin(psi)
        side = 1.0
        t, w, al, tx = goal + ey, wy, ay, ex
        p = 0.0
        v = vq0 - d * tau
        ext = 0.5 * d * tau * tau
        u = C._wall_settled(p, v, t, w, al, tx, wx, ax, ext, side, goal, tau, fz_lo, lim, h, d, sec2, a_net, mv)
        if u == -np.inf:
            continue
        eb, cb = C._settle_bounds(ey, wy, ay, mv)
        esum = C._settle_sum(ey, wy, ay, mv)
        ebx, cbx = C._settle_bounds(ex, wx, ax, mv)
        kk = mv[C._M_KRATE] * mv[C._M_KANG] * (eb * eb + ebx * ebx) / 6.0
        cb = math.sqrt((cb + kk * eb) ** 2 + (cbx + kk * ebx) ** 2)  # the pair's bound on |(c_x, c_y)|
        emax, exmax, cmax, smax, tot, clipped, rev = abs(ey), abs(ex), 0.0, 0.0, 0.0, 0.0, 0.0
        sup = ext
        stop = np.nan
        for k in range(steps):
            ux, uy = C._torque_command(tx, t - goal, wx, w, np.inf, cpsi, spsi, mv)
            lx, ly = C._torque_command(tx, t - goal, wx, w, lim, cpsi, spsi, mv)
            bx, by = cpsi * ux + spsi * uy, -spsi * ux + cpsi * uy
            if lx != ux or ly != uy or max(abs(bx), abs(by)) > mv[C._M_TACC] or abs(bx) + abs(by) > lim:
                clipped = 1.0
            cmax = max(cmax, math.sqrt(ux * ux + uy * uy))
            tau += h
            p, v, t, w, al, tx, wx, ax, ext, vq, done = C._wall_step(p, v, t, w, al, tx, wx, ax, ext, side, goal, tau,
                                                                     fz_lo, fz_hi, lim, cpsi, spsi, h, km, d, mv)
            if side * t > 0.0:
                rev = 1.0
            emax, exmax = max(emax, abs(t - goal)), max(exmax, abs(tx))
            tot += t - goal
            smax = max(smax, tot)
            sup = max(sup, ext)
            if np.isnan(stop):
                if done:
                    stop = ext
                elif k == N_OLD - 1:
                    stop = ext + max(vq, 0.0) ** 2 / (2.0 * max(fz_lo * tan_q - d, 1e-9))
        out[i, 0], out[i, 1], out[i, 2] = u, sup, stop
        out[i, 3], out[i, 4], out[i, 5], out[i, 6], out[i, 7], out[i, 8] = eb, cb, esum, emax, cmax, smax
        out[i, 9], out[i, 10] = clipped, rev
        out[i, 11], out[i, 12] = ebx, exmax


def edge_scale(mv, axes, lim):
    """Scale factor that puts start rows (n, 3*len(axes)) on the settle test's edge."""
    ge = np.array([mv[M["settle_ge0"]], mv[M["settle_ge1"]], mv[M["settle_ge2"]]])
    gc = np.array([mv[M["settle_gc0"]], mv[M["settle_gc1"]], mv[M["settle_gc2"]]])
    kk = mv[M["att_rate_gain"]] * mv[M["att_gain"]] / 6.0
    eps, tacc = mv[M["settle_eps"]], mv[M["att_torque_accel"]]

    def ok(x):
        eb = [np.abs(x[:, 3 * a:3 * a + 3]) @ ge for a in range(axes)]
        cb = [np.abs(x[:, 3 * a:3 * a + 3]) @ gc for a in range(axes)]
        if axes == 1:
            return (eb[0] <= eps) & (cb[0] + kk * eb[0] ** 3 <= lim)
        k = kk * (eb[0] ** 2 + eb[1] ** 2)
        c = np.sqrt((cb[0] + k * eb[0]) ** 2 + (cb[1] + k * eb[1]) ** 2)
        return (eb[0] <= eps) & (eb[1] <= eps) & (np.sqrt(2) * c <= lim) & (c <= tacc)

    return ok


def starts(rng, n, axes, ok):
    x = np.zeros((n, 3 * axes))
    for a in range(axes):
        mag = np.exp(rng.uniform(np.log(1e-4), 0, (n, 3))) * np.array([0.1, 3.0, 60.0])
        mag[rng.random((n, 3)) < 0.25] = 0.0
        x[:, 3 * a:3 * a + 3] = mag * rng.choice([-1.0, 1.0], (n, 3))
    lo, hi = np.zeros(n), np.full(n, 1e4)
    for _ in range(60):  # bisection on the scale
        mid = 0.5 * (lo + hi)
        good = ok(x * mid[:, None])
        lo, hi = np.where(good, mid, lo), np.where(good, hi, mid)
    u = rng.choice([0.0, 1e-9, 1e-6, 1e-3, 1e-2, -1.0], n)
    u = np.where(u < 0, rng.random(n), u)
    return x * (lo * (1 - u))[:, None]


def summarize(name, o, wall=False):
    o = o[~np.isnan(o[:, 0])]
    tail, sup, stop, eb, cb, esum, emax, cmax, smax, clipped, rev = o[:, :11].T
    line = (f"{name}: settled starts {len(o)}; sup - tail: max {np.max(sup - tail):.3e} (count > 0: "
            f"{(sup > tail).sum()}); stop - tail: max {np.nanmax(stop - tail):.3e} (count > 0: {(stop > tail).sum()}); "
            f"emax/eb max {np.max(emax / np.maximum(eb, 1e-300)):.4f}; cmax/cb max "
            f"{np.max((cmax / np.maximum(cb, 1e-300))[cb > 1e-6]):.4f} (cmax - cb max {np.max(cmax - cb):.2e}); smax - esum max {np.max(smax - esum):.3e} "
            f"(count > 0: {(smax > esum).sum()}); clipped {int(clipped.sum())}; push reversed {int(rev.sum())}")
    if wall:
        ebx, exmax = o[:, 11], o[:, 12]
        line += (f"; x: exmax - ebx max {np.max(exmax - ebx):.3e}, exmax/ebx max (ebx > 1e-6) "
                 f"{np.max((exmax / np.maximum(ebx, 1e-300))[ebx > 1e-6]):.4f}")
    bad = stop > tail
    if bad.any():
        i = np.argmax(stop - tail)
        print(f"    stop > tail cases: {bad.sum()}, of them esum == 0: {(esum[bad] == 0).sum()}; worst: tail {tail[i]!r} "
              f"stop {stop[i]!r} sup {sup[i]!r} esum {esum[i]:.3e} eb {eb[i]:.3e}")
    print(line, flush=True)
    return o


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200000)
    ap.add_argument("--iters", type=int, default=150)
    ap.add_argument("--pop", type=int, default=1024)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    steps = 3000
    mvs = build_model(TunnelFlightConfig(task="bounding"), ShieldParams())
    mvw = build_model(TunnelFlightConfig(task="proximity"), ShieldParams())
    g = mvs[M["gravity_mps2"]]
    tl = mvs[M["tilt_limit_rad"]]
    fz_s = g - mvs[M["sphere_push_v"]]
    goal_s = -math.atan(mvs[M["sphere_push_h"]] / math.sqrt(2) / fz_s)
    goal_w = -math.atan((mvw[M["brake_wall"]] + mvw[M["d_wall"]]) / (g - mvw[M["act_z"]]))
    lim_s = 0.5 * min(C._mix_accel(g - mvs[M["sphere_push_v"]], mvs), C._mix_accel(g + mvs[M["sphere_push_v"]], mvs))
    lim_w = min(C._mix_accel(g - mvw[M["act_z"]], mvw), C._mix_accel(g + mvw[M["act_z"]], mvw))
    print(f"sphere goal {goal_s:.4f} rad, per-axis torque limit {lim_s:.2f}; walls goal {goal_w:.4f}, "
          f"limit {lim_w:.2f}; tilt limit {tl:.4f}")
    t0 = time.time()
    cases = []
    for goal, d in ((goal_s, mvs[M["sphere_d_h"]]), (goal_s, mvs[M["d_along"]]), (-tl, mvs[M["sphere_d_h"]])):
        cases.append(("sphere", goal, d))
    cases.append(("walls", goal_w, mvw[M["d_wall"]]))
    cases.append(("walls", -tl, mvw[M["d_wall"]]))
    for kind, goal, d in cases:
        wall = kind == "walls"
        mv, lim = (mvw, lim_w) if wall else (mvs, lim_s)
        ok = edge_scale(mv, 2 if wall else 1, lim)
        x = starts(rng, args.n, 2 if wall else 1, ok)
        extra = np.c_[rng.uniform(-2.0, 2.0, args.n) * rng.choice([1.0, 0.1, 0.01], args.n),
                      rng.uniform(0.12, 2.5, args.n)]
        if wall:
            psi = np.where(rng.random(args.n) < 0.3, rng.choice([0.0, np.pi / 4, -np.pi / 4, 0.3, -0.3], args.n),
                           rng.uniform(-np.pi, np.pi, args.n))
            X = np.c_[x, extra, psi]
        else:
            X = np.c_[x, extra]
        fn = wall_eval if wall else sphere_eval
        out = np.empty((X.shape[0], 13))
        fn(X, goal, d, mv, steps, out)
        name = f"{kind} goal {goal:+.4f} d {d:.3f}"
        summarize(f"EDGE {name}", out, wall)
        # hill climbing on each score from the worst starts
        good = ~np.isnan(out[:, 0])
        Xg, og = X[good], out[good]
        scores = {
            "sup-tail": lambda o: o[:, 1] - o[:, 0],
            "stop-tail": lambda o: o[:, 2] - o[:, 0],
            "emax/eb": lambda o: np.where(o[:, 3] > 1e-6, o[:, 6] / np.maximum(o[:, 3], 1e-300), -np.inf),
            "cmax/cb": lambda o: np.where(o[:, 4] > 1e-6, o[:, 7] / np.maximum(o[:, 4], 1e-300), -np.inf),
            "smax-esum": lambda o: o[:, 8] - o[:, 5],
        }
        step_scale = np.r_[np.array([0.01, 0.3, 6.0] * (2 if wall else 1)), 0.1, 0.1] if True else None
        if wall:
            step_scale = np.r_[step_scale, 0.1]
        for sname, sf in scores.items():
            s0 = np.nan_to_num(sf(og), nan=-np.inf)
            idx = np.argsort(s0)[-args.pop:]
            P, S = Xg[idx].copy(), s0[idx].copy()
            for _it in range(args.iters):
                f = np.exp(rng.uniform(np.log(1e-5), 0.0, (len(P), 1)))
                Q = P + rng.normal(size=P.shape) * step_scale * f
                Q[:, -2 if not wall else -2] = np.clip(Q[:, -2 if not wall else -2], 0.1, 3.0)  # tau
                o2 = np.empty((len(Q), 13))
                fn(Q, goal, d, mv, steps, o2)
                s2 = np.nan_to_num(sf(o2), nan=-np.inf)
                acc = s2 > S
                P[acc], S[acc] = Q[acc], s2[acc]
            print(f"  CLIMB {name} {sname}: best {S.max():.4e} ({args.iters} x {len(P)} evaluations)", flush=True)
    print(f"done in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
