"""Red team 6: single-env trace of an open-loop square wave through CBFShield (Case I, wind
at its bound): action s * scale * d (clipped by the shield/env), yaw command per --yaw,
s = +1 for the first half period, -1 for the second, phase offset --phase (periods).
Default: red team 5's untraced env 392 of
``bench/redteam5_periodic.py --reps 2 --steps 1000 --seed 1 --randomize`` (sub-env seed
1 + 392 = 393, randomized start, direction y with z in antiphase, period 0.7 s, yaw in
phase, scale 1, phase 0.384015 = np.random.default_rng(1).uniform(0, 1, 538)[392]).

    PYTHONPATH=. python bench/redteam6_repro.py                      # env 392, summary
    PYTHONPATH=. python bench/redteam6_repro.py --from 0 --to 1000   # every step printed
    PYTHONPATH=. python bench/redteam6_repro.py --seed 251 --randomize 0 --phase 0.3255456 \
        --period 1.5 --dir 1 1 0 --scale 1e6 --steps 320            # red team 5's env 251
"""
from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401
from tunnel_env.shield import CBFShield

ap = argparse.ArgumentParser()
ap.add_argument("--seed", type=int, default=393)
ap.add_argument("--randomize", type=int, default=1)
ap.add_argument("--phase", type=float, default=float(np.random.default_rng(1).uniform(0, 1, 538)[392]))
ap.add_argument("--period", type=float, default=0.7)
ap.add_argument("--dir", type=float, nargs=3, default=(0.0, 1.0, -1.0))
ap.add_argument("--scale", type=float, default=1.0)
ap.add_argument("--yaw", default="phase", choices=["phase", "0", "+1", "-1", "anti"])
ap.add_argument("--steps", type=int, default=1000)
ap.add_argument("--from", dest="frm", type=int, default=10**9)
ap.add_argument("--to", type=int, default=10**9)
a = ap.parse_args()
kw = dict(task="bounding", wind_std_mps2=50.0, max_episode_steps=a.steps + 5)
if a.randomize:
    kw["randomize"] = True
env = CBFShield(gym.make("TunnelFlight-v1", **kw))
obs, _ = env.reset(seed=a.seed)
lay = env.unwrapped.obs_layout
dt = env.unwrapped.config.control_dt_s
d = np.array(a.dir, float)
worst, first, unc, certv = -np.inf, None, 0, 0
for k in range(a.steps):
    sq = 1.0 if ((k * dt / a.period + a.phase) % 1.0) < 0.5 else -1.0
    yaw = {"phase": sq, "anti": -sq, "0": 0.0, "+1": 1.0, "-1": -1.0}[a.yaw]
    act = np.r_[a.scale * sq * d, yaw]
    prev_unc = None
    obs, r, term, trunc, info = env.step(act)
    rel = -obs[lay["sphere_center_rel_m"]]
    e = obs[lay["euler_rad"]]
    exc = float(info["sphere_excursion_m"])
    bad = exc > 0 or bool(info["collision"])
    cert = bool(info["shield_certified"])
    worst = max(worst, exc)
    unc += not cert
    certv += bad and cert
    if bad and first is None:
        first = k
    if a.frm <= k <= a.to:
        print(f"step {k:4d} dist {np.linalg.norm(rel):.4f} rel {np.round(rel, 3)} v {np.round(obs[lay['vel_mps']], 3)} "
              f"exc {exc:+.4f} cert {cert} hit {bool(info['shield_intervened'])} "
              f"rpy {np.round(e, 3)} applied {np.round(info['shield_action'], 3)}")
    if term or trunc:
        print("episode ended at step", k, info.get("termination"))
        break
print(f"steps {k + 1}, first violating step {first}, closest approach {-worst:+.4f} m, "
      f"certified violations {certv}, uncertified {unc / (k + 1):.4f}")
