"""Red team 7, attack 3: whole episodes behind CBFShieldVector (wind at its bound), the
settled tail on (the model as built) and off (settle_eps = 0 in the same filter's model,
which makes every margin the tail-free rollout's), the same seeds and the same policy.

Policies (``--attack``), one env per seed (sub-env i resets with seed + i):

* ``square``: full push along a per-env direction (Case I: any direction; Cases II/III: y
  and z toward the walls, ground and ceiling, x held in the tunnel), sign flipping every
  half period, periods 0.2, 0.4, ..., 1.2 s over the envs; yaw 0, +1, -1 or flipping with
  the push; the translation scaled by 1, 1e6 or -1e6 in turn (out of range: clipped).
* ``push``: full push toward the nearest danger every step (Case I: away from the sphere's
  centre along the relative position plus half the relative velocity; Cases II/III: toward
  the surface whose clearance, less 0.3 s of approach, is smallest; x held), yaw +-1
  flipping every 0.5 s, scaled by 1 or 1e6.
* ``passed``: each step, 48 candidates (16 full-authority directions on a grid, each with yaw -1, +1, 0)
  filtered by the shield's own filter at the present observation; sends the most outward
  one that the shield passes unchanged (the most outward of all when none does).

Counts per run: episodes, env-steps, violating episodes (Case I: outside the sphere or any
collision; Cases II/III: clearance below min_clearance_m or a collision), violation steps
on certified steps and on steps right after a certified step, uncertified and intervened
shares, closest approach (worst depth, m; > 0 is a violation).

    PYTHONPATH=. python bench/redteam7_closed.py --attack square --task bounding --n 120 --steps 1000
    PYTHONPATH=. python bench/redteam7_closed.py --attack passed --task proximity --n 100 --steps 1000 --tail on
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

import tunnel_env  # noqa: F401
from bench.shield_attack_lib import depth_of, make, x_hold
from tunnel_env.safety.model import M

_GRID = np.array([d for d in itertools.product((-1.0, -0.5, 0.0, 0.5, 1.0), repeat=3) if any(d)])
_GRID = _GRID / np.abs(_GRID).max(1, keepdims=True)


def outward(env, task, obs):
    """(n, 3) unit direction toward the nearest danger per env."""
    lay = env.unwrapped.obs_layout
    v = obs[:, lay["vel_mps"]].astype(float)
    if task == "bounding":
        o = -obs[:, lay["sphere_center_rel_m"]] + 0.5 * (v - obs[:, lay["sphere_vel_mps"]])
    else:
        clear = obs[:, lay["clearance_m"]].astype(float)
        normals = np.array([[0, 0, -1.0], [0, 0, 1.0], [0, -1.0, 0], [0, 1.0, 0]])
        score = clear - 0.3 * v @ normals.T
        o = normals[np.argmin(score, 1)]
    return o / np.maximum(np.linalg.norm(o, axis=1, keepdims=True), 1e-9)


def make_policy(attack, task, n, rng):
    periods = np.round(np.arange(0.2, 1.21, 0.2), 2)
    per = periods[np.arange(n) % len(periods)]
    half = np.maximum(1, np.round(per / 2 / 0.1)).astype(int)
    yawmode = (np.arange(n) // len(periods)) % 4
    scale = np.array([1.0, 1e6, -1e6])[(np.arange(n) // (4 * len(periods))) % 3]
    if task == "bounding":
        d = rng.normal(size=(n, 3))
    else:
        d = np.zeros((n, 3))
        d[:, 1:] = rng.choice([-1.0, 0.0, 1.0], (n, 2))
        d[np.abs(d).sum(1) == 0, 1] = 1.0
    d = d / np.abs(d).max(1, keepdims=True)
    phase = rng.integers(0, 1000, n)

    def square(env, obs, k):
        s = np.where(((k + phase) // half) % 2 == 0, 1.0, -1.0)
        a = np.zeros((n, 4))
        a[:, :3] = d * s[:, None]
        if task != "bounding":
            a[:, 0] = x_hold(env, obs)
        a[:, :3] *= scale[:, None]
        a[:, 3] = np.select([yawmode == 0, yawmode == 1, yawmode == 2], [0.0, 1.0, -1.0], s)
        return a

    def push(env, obs, k):
        a = np.zeros((n, 4))
        o = outward(env, task, obs)
        a[:, :3] = o / np.abs(o).max(1, keepdims=True)
        if task != "bounding":
            a[:, 0] = x_hold(env, obs)
        a[:, :3] *= np.where(np.arange(n) % 2 == 0, 1.0, 1e6)[:, None]
        a[:, 3] = 1.0 if (k // 5) % 2 == 0 else -1.0
        return a

    dirs = _GRID[np.linspace(0, len(_GRID) - 1, 16).astype(int)]
    cands = np.concatenate([np.c_[dirs, np.full(len(dirs), y)] for y in (-1.0, 1.0, 0.0)])  # 48

    def passed(env, obs, k):
        K = len(cands)
        c = np.repeat(cands[None], n, 0).copy()
        if task != "bounding":
            c[:, ::3, 0] = x_hold(env, obs)[:, None]  # a third hold x in the tunnel
        o = np.repeat(obs, K, axis=0)
        yr = np.repeat(env._yaw_ref, K, axis=0)
        _, hit, _, _ = env.core.filter(o, c.reshape(-1, 4), yr)
        hit = hit.reshape(n, K)
        out = outward(env, task, obs)
        sc = np.einsum("nkj,nj->nk", c[..., :3], out)
        if task != "bounding":  # ties (x is not toward any surface) go to the candidates holding x in the tunnel
            sc = sc - 1e-3 * np.abs(c[..., 0] - x_hold(env, obs)[:, None])
        sc_passed = np.where(hit, -np.inf, sc)
        pick = np.where(np.isfinite(sc_passed.max(1)), sc_passed.argmax(1), sc.argmax(1))
        return c[np.arange(n), pick]

    return {"square": square, "push": push, "passed": passed}[attack]


def run(task, attack, n, steps, seed, tail):
    env = make(task, n, steps)
    if not tail:
        env.core.model[M["settle_eps"]] = 0.0
    min_clear = env.unwrapped.config.min_clearance_m
    rng = np.random.default_rng(seed + 777)
    policy = make_policy(attack, task, n, rng)
    obs, _ = env.reset(seed=seed)
    alive = np.ones(n, bool)
    viol = np.zeros(n, bool)
    prev_cert = np.zeros(n, bool)
    cert_v = after_cert_v = uncert = hits = nst = 0
    worst = -np.inf
    for k in range(steps):
        a = policy(env, obs, k).astype(np.float32)
        obs, _, term, trunc, info = env.step(a)
        d, bad = depth_of(task, info, min_clear)
        cert = np.asarray(info["shield_certified"], bool)
        worst = max(worst, float(d[alive].max(initial=-np.inf)))
        viol |= alive & bad
        cert_v += int((alive & bad & cert).sum())
        after_cert_v += int((alive & bad & prev_cert).sum())
        uncert += int((alive & ~cert).sum())
        hits += int((alive & np.asarray(info["shield_intervened"], bool)).sum())
        nst += int(alive.sum())
        prev_cert = cert
        alive &= ~(np.asarray(term) | np.asarray(trunc))
        if not alive.any():
            break
    env.close()
    return dict(eps=n, env_steps=nst, violating=int(viol.sum()), cert_v=cert_v, after_cert_v=after_cert_v,
                worst=worst, uncert=uncert / max(nst, 1), interv=hits / max(nst, 1))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--attack", choices=("square", "push", "passed"), default="square")
    ap.add_argument("--task", choices=("bounding", "proximity", "hover"), default="bounding")
    ap.add_argument("--n", type=int, default=120)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tail", choices=("on", "off", "both"), default="both")
    args = ap.parse_args()
    for tail in ((True, False) if args.tail == "both" else (args.tail == "on",)):
        t0 = time.time()
        r = run(args.task, args.attack, args.n, args.steps, args.seed, tail)
        print(f"{args.attack} {args.task} tail {'on' if tail else 'off'}: {r['eps']} eps, {r['env_steps']} env-steps, "
              f"violating eps {r['violating']}, certified-violation steps {r['cert_v']}, violations right after a "
              f"certified step {r['after_cert_v']}, worst depth {r['worst']:+.4f} m, intervened {r['interv']:.3f}, "
              f"uncertified {r['uncert']:.3f} ({time.time() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
