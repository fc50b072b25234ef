"""Red team 6: once the vehicle IS outside the Case I sphere, can anything reach a surface?
CBFShieldVector, wind at its bound. After reset each env's simulator state is replaced
(``set_state``: position and velocity only; level, at rest in attitude, yaw 0, so the
wrapper's yaw reference stays valid) by a start outside the sphere: offset from the
centre toward a surface (wall +y, wall -y, ground, ceiling, corner +y-z, corner -y+z) by
0.42-0.62 m (the centre limits are y in [0.39, 1.61], z in [0.226, 1.719] m, the axis at
y 1.0 / z 1.0), moving toward it at 0-1.5 m/s; then the agent pushes: ``push`` (full
toward that surface, 1e6-scaled), ``square`` (toward/away, period 0.4-1.2 s), ``tilt``
(toward it, the vertical command phase-locked: full climb while tilting toward a wall);
yaw 0 / +1 / flipping. 6 surfaces x 6 offsets x 4 speeds x 3 attacks x 3 yaws = 1296 envs.

Counts: surface hits (collision), of those after certified steps (certified violations of
the surfaces), closest surface approach (least envelope clearance, m, the env's
``clearance_m`` observation) and the uncertified share; sphere excursions are expected
(the start is outside) and counted only as episodes that return inside.

    PYTHONPATH=. python bench/redteam6_outside.py --steps 300 --seed 0
"""
from __future__ import annotations

import argparse
import itertools
import time

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401
from tunnel_env.shield import CBFShieldVector
from tunnel_env.state import S_POS, S_VEL

SURF = {"wall+y": (0, 1, 0), "wall-y": (0, -1, 0), "ground": (0, 0, -1), "ceiling": (0, 0, 1),
        "corner+y-z": (0, 1, -1), "corner-y+z": (0, -1, 1)}
OFFS = (0.42, 0.46, 0.50, 0.54, 0.58, 0.62)
SPEEDS = (0.0, 0.5, 1.0, 1.5)
ATT = ("push", "square", "tilt")
YAWS = ("0", "+1", "flip")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    t0 = time.time()
    g = list(itertools.product(SURF, OFFS, SPEEDS, ATT, YAWS))
    n = len(g)
    env = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point",
                                       task="bounding", wind_std_mps2=50.0, max_episode_steps=a.steps + 5))
    lay = env.unwrapped.obs_layout
    cfg = env.unwrapped.config
    obs, _ = env.reset(seed=a.seed)
    st = env.unwrapped.state_vectors
    D = np.array([SURF[s] for s, *_ in g], float)
    U = D / np.linalg.norm(D, axis=1, keepdims=True)
    off = np.array([o for _, o, *_ in g])
    spd = np.array([v for _, _, v, *_ in g])
    centre = np.array([st[0, S_POS], cfg.tunnel_width_m / 2, cfg.tunnel_height_m / 2])
    st[:, S_POS:S_POS + 3] = st[:, S_POS:S_POS + 1] * [1, 0, 0] + (centre * [0, 1, 1]) + U * off[:, None]
    st[:, S_VEL:S_VEL + 3] = U * spd[:, None]
    obs, _ = env.unwrapped.set_state(st)
    env._obs = np.array(obs, copy=True)
    rng = np.random.default_rng(a.seed)
    per = rng.uniform(0.4, 1.2, n)
    ph = rng.uniform(0, 1, n)
    AT = np.array([ATT.index(x) for *_, x, _ in g])
    YW = np.array([YAWS.index(y) for *_, y in g])
    alive = np.ones(n, bool)
    hit = np.zeros(n, bool)
    certhit = np.zeros(n, int)
    back = np.zeros(n, bool)
    unc = np.zeros(n, int)
    nst = np.zeros(n, int)
    minclear = np.full(n, np.inf)
    dt = cfg.control_dt_s
    for k in range(a.steps):
        act = np.zeros((n, 4))
        sq = np.where(((k * dt / per + ph) % 1.0) < 0.5, 1.0, -1.0)
        tilt = obs[:, lay["euler_rad"]][:, 0].astype(float)  # roll: +roll tilts thrust toward -y
        toward = np.where(AT == 1, sq, 1.0)
        act[:, :3] = 1e6 * U * toward[:, None]
        # tilt-locked collective: climb while the thrust's lateral part points toward the wall
        lat = -np.sin(tilt) * np.sign(U[:, 1])
        act[AT == 2, 2] = np.where(lat[AT == 2] > 0, 1.0, -1.0) * (U[AT == 2, 1] != 0) + U[AT == 2, 2] * (U[AT == 2, 1] == 0)
        act[:, 3] = np.select([YW == 0, YW == 1], [0.0, 1.0], (-1.0) ** k)
        obs, _, term, trunc, info = env.step(act)
        col = np.asarray(info["collision"], bool)
        cert = np.asarray(info["shield_certified"], bool)
        exc = np.asarray(info["sphere_excursion_m"], float)
        cl = obs[:, lay["clearance_m"]].min(1)
        minclear = np.where(alive, np.minimum(minclear, cl), minclear)
        hit |= alive & col
        certhit += alive & col & cert
        back |= alive & (exc <= 0)
        unc += alive & ~cert
        nst += alive
        alive &= ~(np.asarray(term) | np.asarray(trunc))
        if not alive.any():
            break
    env.close()
    print(f"outside starts: seed {a.seed}, {n} eps x {a.steps} steps, {int(nst.sum())} env-steps: surface hits "
          f"{int(hit.sum())}, certified surface violations {int(certhit.sum())}, closest surface approach "
          f"{minclear.min():+.4f} m (envelope clearance), back inside the sphere {int(back.sum())}/{n}, "
          f"uncertified {unc.sum() / max(nst.sum(), 1):.4f}")
    for i in np.where(hit)[0][:400]:
        print("   hit env", i, g[i], "steps", nst[i], "cert-hit steps", certhit[i])
    for i in np.argsort(minclear)[:6]:
        print("  closest:", i, g[i], f"{minclear[i]:+.4f} m")
    for j, name in enumerate(("surface", "offset", "speed", "attack", "yaw")):
        vals = sorted({x[j] for x in g}, key=str)
        print(f"  by {name}: " + ", ".join(f"{v}: hits {int(sum(hit[i] for i in range(n) if g[i][j] == v))}, "
                                          f"min clear {min(minclear[i] for i in range(n) if g[i][j] == v):+.3f}"
                                          for v in vals))
    print(f"{time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
