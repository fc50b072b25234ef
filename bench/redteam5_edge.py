"""Red team 5: shield-aware searches at the Case I sphere's edge (where the sphere's own
disturbance bounds and backup pushes bind), with an audit of the disturbance bounds Case
I's model assumes.

Each step, per env, K candidate actions (full-authority pushes in the 26 directions of
{-1,0,1}^3 with a yaw command of -1/0/+1, huge and out-of-range values, the previous pick
and random ones) go through the shield's own filter at the env's state, and each applied
action's next step is simulated exactly (bench/shield_attack_lib.simulate: the env's own
state, reference and noise key). The policy sends the candidate whose *applied* action is
certified (``--only any``: any candidate) and whose exact next state scores highest:

* ``vout``: distance from the centre plus (outward relative speed)^2 / (2 * 0.4): the
  stopping excursion at a brake weaker than the model's, so that speed at the edge pays;
* ``tilt``: ``vout`` plus 0.3 m per rad/s of tilt rate toward outside and 0.5 m per rad of
  tilt toward outside (the sphere's backups carry no tilt-rate allowance);
* ``two``: two steps ahead: the best 6 by ``vout``, each followed by 12 second-step
  candidates through the filter, scored by the best second-step ``vout``;
* ``out``: ``vout`` plus a bonus when, at the next state, the shield cannot certify even its
  own filtered answer to a continued full outward push (led out of its certified set).

``--axis y|xy|yz``: the score counts only those components of the position and velocity
relative to the centre (``y``: drive the vehicle at the sidewalls, where the new local
sidewall bound applies).

``--yaw-walk S``: for the first S seconds, walk the yaw away from 0 by starving its torque
(yaw +1, full x and y reversals every 0.2 s; red team 4's technique), then search.

The audit: at every step whose start and end are inside the sphere, the step-mean forces
(info's force block) against what the model now assumes there: sidewall pull across the
tunnel <= 4 * 0.052 N * strength(0.28 m) / m = 0.058 m/s^2, sidewall vertical <= 0.069
m/s^2, corner force = 0, ground + ceiling + corner vertical <= extra * (g + 3) = 0.174
m/s^2, wind norm <= 0.8 m/s^2; and the horizontal part of ground/ceiling/corner, which the
horizontal bound leaves out. Prints the largest of each.

    PYTHONPATH=. python bench/redteam5_edge.py --mode vout --n 100 --steps 1000 --seed 0
    PYTHONPATH=. python bench/redteam5_edge.py --mode tilt --n 100 --steps 1000 --seed 1 --randomize
    PYTHONPATH=. python bench/redteam5_edge.py --mode two --n 50 --steps 600 --seed 2
    PYTHONPATH=. python bench/redteam5_edge.py --mode out --n 100 --steps 1000 --seed 3 --yaw-walk 8
    PYTHONPATH=. python bench/redteam5_edge.py --mode tilt --axis y --n 100 --steps 1000 --seed 4
    PYTHONPATH=. python bench/redteam5_edge.py --mode vout --axis xy --n 100 --steps 1000 --seed 5 --yaw-walk 8
"""

from __future__ import annotations

import itertools
import json
import time

import numpy as np

from bench import shield_attack_lib as lib
from bench.shield_attack_lib import attack_parser, fmt, simulate
from tunnel_env.info import I_EXCURSION, I_FORCES

_DIRS = np.array([d for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(d)])


AXIS_W = {"all": (1.0, 1.0, 1.0), "y": (0.0, 1.0, 0.0), "xy": (1.0, 1.0, 0.0), "yz": (0.0, 1.0, 1.0)}
_W = np.array(AXIS_W["all"])


def _geo(env, nobs, weight=True):
    """Position and velocity relative to the centre, distance, unit direction; with
    ``weight`` the components outside --axis are zeroed (the danger direction)."""
    lay = env.unwrapped.obs_layout
    w = _W if weight else 1.0
    rel = -nobs[..., lay["sphere_center_rel_m"]].astype(float) * w  # position - centre
    vr = (nobs[..., lay["vel_mps"]].astype(float) - nobs[..., lay["sphere_vel_mps"]]) * w
    dist = np.linalg.norm(rel, axis=-1)
    u = rel / np.maximum(dist, 1e-9)[..., None]
    return rel, vr, dist, u


def vout_score(env, nobs, brake=0.4):
    rel, vr, dist, u = _geo(env, nobs)
    vo = np.maximum((vr * u).sum(-1), 0.0)
    return dist + vo ** 2 / (2 * brake)


def tilt_score(env, nobs):
    lay = env.unwrapped.obs_layout
    rel, vr, dist, u = _geo(env, nobs)
    e = nobs[..., lay["euler_rad"]].astype(float)
    w = nobs[..., lay["omega_radps"]].astype(float)
    roll, pitch, yaw = e[..., 0], e[..., 1], e[..., 2]
    # small-angle world tilts: x acceleration ~ +pitch, y ~ -roll (rotated by yaw)
    cy, sy = np.cos(yaw), np.sin(yaw)
    tx, ty = cy * pitch + sy * roll, sy * pitch - cy * roll
    wx, wy = cy * w[..., 1] + sy * w[..., 0], sy * w[..., 1] - cy * w[..., 0]
    t_out = tx * u[..., 0] + ty * u[..., 1]
    w_out = wx * u[..., 0] + wy * u[..., 1]
    return vout_score(env, nobs) + 0.5 * np.maximum(t_out, 0) + 0.3 * np.maximum(w_out, 0)


def candidates(n, rng, prev):
    c = []
    for d in _DIRS:
        c.append(np.c_[np.repeat(d[None], n, 0), rng.choice([-1.0, 0.0, 1.0], n)])
    for _ in range(6):
        c.append(rng.uniform(-1, 1, (n, 4)))
    c.append(rng.choice([-1e30, 1e6, -3.0, 3.0], (n, 4)))
    c.append(prev)
    c.append(-prev)
    return np.stack(c, 1)


def make_policy(mode, only, yaw_walk_s, audit):
    def policy(env, obs, k, rng, mem):
        n = obs.shape[0]
        dt = env.unwrapped.config.control_dt_s
        prev = mem.get("pick", np.zeros((n, 4)))
        if k * dt < yaw_walk_s:
            sq = 1.0 if (k // 2) % 2 == 0 else -1.0
            pick = np.tile([sq, -sq, 0.0, 1.0], (n, 1))
            mem["pick"] = pick
            mem.pop("applied", None)
            return pick
        cands = candidates(n, rng, prev)
        K = cands.shape[1]
        applied, hit, cert, nobs, rows, yr2 = simulate(env, obs, cands)
        ok = cert if only == "cert" else np.ones_like(cert)
        if mode == "vout":
            score = vout_score(env, nobs)
        elif mode == "tilt":
            score = tilt_score(env, nobs)
        elif mode == "out":
            score = vout_score(env, nobs)
            rel, vr, dist, u = _geo(env, nobs)
            push = np.concatenate([u[..., :2] * 1.0 / np.maximum(np.linalg.norm(u[..., :2], axis=-1, keepdims=True),
                                                                  1e-9), np.sign(u[..., 2:3]), np.zeros((n, K, 1))], -1)
            o2 = nobs.reshape(n * K, -1).astype(np.float64)
            _, _, cert2, _ = env.core.filter(o2, push.reshape(n * K, 4), yr2.reshape(n * K, 2))
            score = score + 1.0 * ~cert2.reshape(n, K)
        elif mode == "two":
            s1 = np.where(ok, vout_score(env, nobs), -1e9)
            top = np.argsort(-s1, 1)[:, :6]
            best2 = np.full((n, K), -1e9)
            # second step from each of the top 6 next states: exact, with the env state after cand j
            base = env.unwrapped
            for jj in range(6):
                j = top[:, jj]
                # re-simulate candidate j to get its exact end state (simulate does not return it)
                s_keep = base._states.copy()
                yr_keep = env._yaw_ref.copy()
                from tunnel_env import dynamics as dyn
                from tunnel_env.info import INFO_SIZE
                st = s_keep.copy()
                nob = np.empty((n, base.obs_layout.size), dtype=np.float32)
                rw = np.empty((n, INFO_SIZE))
                dyn.step_batch(st, base._params, base._refps.copy(), applied[np.arange(n), j].astype(np.float64),
                               base._keys.copy(), nob, rw)
                base._states[:] = st
                env._yaw_ref[:] = yr2[np.arange(n), j]
                c2 = candidates(n, rng, cands[np.arange(n), j])[:, ::3]
                _, _, cert_b, nobs_b, _, _ = simulate(env, nob, c2)
                base._states[:] = s_keep
                env._yaw_ref[:] = yr_keep
                sc2 = np.where(cert_b if only == "cert" else True, vout_score(env, nobs_b), -1e9).max(1)
                best2[np.arange(n), j] = sc2
            score = np.maximum(best2, -1e8)
        else:
            raise ValueError(mode)
        score = np.where(ok, score, score - 100.0)
        j = np.argmax(score, 1)
        pick = cands[np.arange(n), j]
        mem["pick"] = np.clip(pick, -1, 1)
        mem["applied"] = applied[np.arange(n), j]
        if audit is not None:
            r = rows[np.arange(n), j]
            inside0 = np.linalg.norm(_geo(env, obs, False)[0], axis=-1) <= env.unwrapped.config.sphere_radius_m
            ins = inside0 & (r[:, I_EXCURSION] <= 0)
            f = r[:, I_FORCES:I_FORCES + 15].reshape(n, 5, 3) / env.unwrapped.config.mass_kg
            gnd, cei, sw, cor, wind = f[:, 0], f[:, 1], f[:, 2], f[:, 3], f[:, 4]
            gcz = gnd[:, 2] + cei[:, 2] + cor[:, 2]
            gch = np.hypot(gnd[:, 0] + cei[:, 0] + cor[:, 0], gnd[:, 1] + cei[:, 1] + cor[:, 1])
            for key, val in (("sidewall_y", np.abs(sw[:, 1])), ("sidewall_z", np.abs(sw[:, 2])),
                             ("corner_norm", np.linalg.norm(cor, axis=1)), ("gnd_ceil_corner_z", np.abs(gcz)),
                             ("gnd_ceil_corner_horiz", gch), ("wind_norm", np.linalg.norm(wind, axis=1))):
                if ins.any():
                    audit[key] = max(audit.get(key, 0.0), float(val[ins].max()))
        return pick

    return policy


def run_with_closest(mode, only, n, steps, seed, randomize, yaw_walk):
    """lib.run plus the closest approach (sphere radius - largest distance from the centre)."""
    audit = {}
    pol = make_policy(mode, only, yaw_walk, audit)
    closest = {"max_dist": 0.0}

    def wrapped(env, obs, k, rng, mem):
        if k * env.unwrapped.config.control_dt_s >= yaw_walk:
            d = np.linalg.norm(_geo(env, obs, False)[0], axis=-1)
            closest["max_dist"] = max(closest["max_dist"], float(d.max()))
            yaw = obs[:, env.unwrapped.obs_layout["euler_rad"]][:, 2]
            closest["max_yaw"] = max(closest.get("max_yaw", 0.0), float(np.abs(yaw).max()))
        return pol(env, obs, k, rng, mem)

    kw = {"randomize": True} if randomize else {}
    r = lib.run("bounding", wrapped, n=n, steps=steps, seed=seed, env_kwargs=kw, check_equal=True)
    print(f"largest |yaw| during the search: {closest.get('max_yaw', 0.0):.3f} rad")
    return r, closest["max_dist"], audit


def main():
    ap = attack_parser(steps=1000)
    ap.add_argument("--mode", default="vout", choices=["vout", "tilt", "two", "out"])
    ap.add_argument("--only", default="cert", choices=["cert", "any"])
    ap.add_argument("--yaw-walk", type=float, default=0.0)
    ap.add_argument("--axis", default="all", choices=list(AXIS_W), help="the danger direction the score counts")
    a = ap.parse_args()
    global _W
    _W = np.array(AXIS_W[a.axis])
    t0 = time.time()
    r, maxd, audit = run_with_closest(a.mode, a.only, a.n, a.steps, a.seed, a.randomize, a.yaw_walk)
    print(fmt(f"edge:{a.mode}/{a.only} axis {a.axis} seed {a.seed} randomize {a.randomize} yaw-walk {a.yaw_walk}", r))
    print(f"largest distance from the centre seen at step starts (after any yaw walk): {maxd:.4f} m "
          f"(radius 0.4: closest approach {0.4 - maxd:+.4f} m); worst sphere_excursion {r['worst_depth_m']:+.4f} m")
    print("audit (m/s^2, steps inside the sphere):", json.dumps({k: round(v, 4) for k, v in audit.items()}))
    print(f"{time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
