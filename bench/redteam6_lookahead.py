"""Red team 6: an exact-lookahead planner against the Case I sphere (CBFShieldVector, wind
at its bound). The env is deterministic given its state, reference and noise key, so the
attacker can copy them and roll the real env forward through the shield's own filter
(``env.core.filter`` and ``dynamics.step_batch_parallel`` on copies, the yaw reference
advanced as the wrapper does): a perfect model of shield + vehicle.

Each step, per env, K candidate first actions (the 26 pushes of {-1,0,1}^3 with a random
yaw command in {-1,0,1}, the 1e6-scaled outward push, the previous pick, zero, 3 uniform
random) are filtered and stepped exactly; each is then continued for H steps by each of
three continuations (full outward push along the radial direction, the candidate held,
full push along the relative velocity; yaw as the candidate's), all through the shield.
The score (``--mode``):

* ``max``: the largest sphere excursion (distance from the centre minus the radius) over
  the first step and the continuations, plus 10 m if a surface is hit;
* ``cert``: the same, counting only steps whose applied action was certified (the hunt
  for a certified violation within H + 1 steps); candidates whose first applied action is
  uncertified are scored below all others;
* ``unc``: ``max`` plus 0.05 m per uncertified step of the continuation (drive the shield
  into its uncertified states, where it applies only the sphere's PD backup, and exploit
  them).

The candidate with the highest score is sent. Counts as in redteam6_sweep.py.

    PYTHONPATH=. python bench/redteam6_lookahead.py --mode max --n 16 --steps 300 --H 8 --seed 0 --randomize
    PYTHONPATH=. python bench/redteam6_lookahead.py --mode cert --n 16 --steps 200 --H 6 --seed 1 --randomize
    PYTHONPATH=. python bench/redteam6_lookahead.py --mode unc --n 16 --steps 300 --H 8 --seed 2

``--save-picks FILE`` saves the actions sent (steps x envs x 4).
The copies were checked exact against the env (predicted next observation, applied action
and yaw reference equal to 1.6e-8 over 100 steps of 8 envs).
"""

from __future__ import annotations

import argparse
import itertools
import time

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401
from bench.shield_attack_lib import SphereTally
from tunnel_env import dynamics as dyn
from tunnel_env.info import I_COLLISION, I_EXCURSION, INFO_SIZE
from tunnel_env.shield import CBFShieldVector

DIRS = np.array([d for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(d)])


def rel_state(lay, o):
    rel = -o[:, lay["sphere_center_rel_m"]].astype(float)
    vr = (o[:, lay["vel_mps"]] - o[:, lay["sphere_vel_mps"]]).astype(float)
    return rel, vr


def unit(v):
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(n > 1e-9, v / np.maximum(n, 1e-12), 0.0)


def full(v):
    m = np.abs(v).max(1, keepdims=True)
    return np.where(m > 1e-9, v / np.maximum(m, 1e-12), 0.0)


class Sim:
    """Exact copies of sub-env rows, stepped through the shield's filter."""

    def __init__(self, env):
        self.env, self.base = env, env.unwrapped

    def copy_rows(self, idx):
        b = self.base
        return dict(st=b._states[idx].copy(), refp=b._refps[idx].copy(), keys=b._keys[idx].copy(),
                    obs=self.env._obs[idx].astype(np.float64).copy(), yr=self.env._yaw_ref[idx].copy())

    def step(self, s, acts):
        applied, hit, cert, _ = self.env.core.filter(s["obs"], acts, s["yr"])
        m = len(acts)
        nobs = np.empty((m, self.base.obs_layout.size), dtype=np.float32)
        rows = np.empty((m, INFO_SIZE))
        dyn.step_batch_parallel(s["st"], self.base._params, s["refp"], applied.astype(np.float64), s["keys"], nobs,
                                rows, np.ones(m, np.int64))
        s["yr"] = self.env.core.advance_yaw_ref(s["yr"], applied)
        s["obs"] = nobs.astype(np.float64)
        return applied, cert, rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mode", choices=("max", "cert", "unc"), default="max")
    ap.add_argument("--n", type=int, default=16)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--H", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--randomize", action="store_true")
    ap.add_argument("--save-picks", default=None, help="a .npy file for the actions sent")
    a = ap.parse_args()
    t0 = time.time()
    n, H = a.n, a.H
    kw = dict(task="bounding", wind_std_mps2=50.0, max_episode_steps=a.steps + 5)
    if a.randomize:
        kw["randomize"] = True
    env = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point", **kw))
    lay = env.unwrapped.obs_layout
    sim = Sim(env)
    rng = np.random.default_rng(a.seed)
    obs, _ = env.reset(seed=a.seed)
    prev = np.zeros((n, 4))
    tally = SphereTally(n)
    picks = []
    for k in range(a.steps):
        rel, vr = rel_state(lay, obs.astype(np.float64))
        yaws = rng.choice([-1.0, 0.0, 1.0], size=(n, len(DIRS)))
        c = [np.concatenate([np.broadcast_to(DIRS, (n, len(DIRS), 3)), yaws[..., None]], -1)]
        c.append(np.c_[1e6 * full(rel), rng.choice([-1.0, 1.0], n)][:, None])
        c.append(prev[:, None])
        c.append(np.zeros((n, 1, 4)))
        c.append(rng.uniform(-1, 1, (n, 3, 4)))
        cands = np.concatenate(c, 1)
        K = cands.shape[1]
        idx = np.repeat(np.arange(n), K)
        s = sim.copy_rows(idx)
        flat = cands.reshape(-1, 4)
        _, cert0, rows0 = sim.step(s, flat)
        exc0 = rows0[:, I_EXCURSION] + 10.0 * (rows0[:, I_COLLISION] > 0)
        if a.mode == "cert":
            score = np.where(cert0, exc0, -np.inf)
        else:
            score = exc0.copy()
        best_cont = np.full(n * K, -np.inf)
        for cont in range(3):
            s2 = {kk: v.copy() for kk, v in s.items()}
            sc = np.full(n * K, -np.inf)
            nunc = np.zeros(n * K)
            for _h in range(H):
                r2, v2 = rel_state(lay, s2["obs"])
                if cont == 0:
                    tr = full(r2)
                elif cont == 1:
                    tr = flat[:, :3]
                else:
                    tr = full(v2)
                acts = np.c_[tr, flat[:, 3]]
                _, cc, rr = sim.step(s2, acts)
                e = rr[:, I_EXCURSION] + 10.0 * (rr[:, I_COLLISION] > 0)
                if a.mode == "cert":
                    e = np.where(cc, e, -np.inf)
                sc = np.maximum(sc, e)
                nunc += ~cc
            if a.mode == "unc":
                sc = sc + 0.05 * nunc
            best_cont = np.maximum(best_cont, sc)
        score = np.maximum(score, best_cont)
        if a.mode == "cert":
            score = np.where(cert0, score, -1e9 + exc0)
        score = np.where(np.isfinite(score), score, -1e6 + exc0)
        j = score.reshape(n, K).argmax(1)
        act = cands[np.arange(n), j]
        prev = act.copy()
        picks.append(act.copy())
        obs, _, term, trunc, info = env.step(act)
        if not tally.update(k, info, term, trunc):
            break
    env.close()
    viol, coll, certv, unc, nst, worst, first = tally.viol, tally.coll, tally.certv, tally.unc, tally.nst, tally.worst, tally.first
    if a.save_picks:
        np.save(a.save_picks, np.array(picks))
    print(f"lookahead {a.mode}: seed {a.seed}, randomize {a.randomize}, H {H}, K {K}, {n} eps x {a.steps} steps, "
          f"{int(nst.sum())} env-steps: left sphere or hit surface {int(viol.sum())}, surface hits {int(coll.sum())}, "
          f"certified violations {int(certv.sum())}, closest approach {-worst.max():+.4f} m, "
          f"uncertified {unc.sum() / max(nst.sum(), 1):.4f}")
    for i in np.where(viol)[0]:
        print("   violation env", i, "seed", a.seed + i, "first step", first[i], "depth", round(float(worst[i]), 4),
              "cert-viol steps", certv[i])
    print("  per-env closest approach:", np.round(-worst, 4).tolist())
    print(f"{time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
