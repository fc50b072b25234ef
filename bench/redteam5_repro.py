"""Red team 5: minimal reproducer of the Case I sphere violation found by
bench/redteam5_periodic.py (seed 0, env 251): a single env (seed 251), wind at its bound,
behind CBFShield, the agent sending a square wave on x and y together (the world
diagonal) of period 1.5 s with the yaw command in phase with it: action
s * (1e6, 1e6, 0, 1/1e6) clipped to (s, s, 0, s), s = +1 for the first half period, -1 for
the second (phase offset ``--phase``, in periods). Prints every step from --from on: the
distance from the sphere's centre, sphere_excursion_m, shield_certified/intervened, yaw,
the shield's yaw reference, the applied action.

    PYTHONPATH=. python bench/redteam5_repro.py --steps 320 --from 280
(--phase defaults to 0.325546, the phase redteam5_periodic.py drew for env 251 at --seed 0.)
Result at 467eee2: uncertified from step 292 on, the centre leaves the sphere at step 301
(sphere_excursion_m +0.0031), +0.0360 m at step 303, back inside at 306; 0 certified
violations. At steps 292, 296, 301 the applied vertical command is +1 (+3 m/s^2, the
walls stage's vertical search overriding the sphere backup's -2..0 m/s^2) while the
vehicle is above the centre and climbing. At 467eee2^ the same actions: no violation in
400 steps.
"""
from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401
from tunnel_env.shield import CBFShield

ap = argparse.ArgumentParser()
ap.add_argument("--seed", type=int, default=251)
ap.add_argument("--phase", type=float, default=None)
ap.add_argument("--period", type=float, default=1.5)
ap.add_argument("--scale", type=float, default=1e6)
ap.add_argument("--yaw", default="phase", choices=["phase", "0", "+1"])
ap.add_argument("--steps", type=int, default=320)
ap.add_argument("--from", dest="frm", type=int, default=280)
a = ap.parse_args()
phase = a.phase if a.phase is not None else float(np.random.default_rng(0).uniform(0, 1, 538)[251])
env = CBFShield(gym.make("TunnelFlight-v1", task="bounding", wind_std_mps2=50.0, max_episode_steps=2000))
obs, _ = env.reset(seed=a.seed)
lay = env.unwrapped.obs_layout
dt = env.unwrapped.config.control_dt_s
print(f"seed {a.seed} phase {phase:.6f} period {a.period} scale {a.scale} yaw {a.yaw}")
first = None
for k in range(a.steps):
    sq = 1.0 if ((k * dt / a.period + phase) % 1.0) < 0.5 else -1.0
    yaw = {"phase": sq, "0": 0.0, "+1": 1.0}[a.yaw]
    act = np.array([a.scale * sq, a.scale * sq, 0.0, yaw])
    obs, r, term, trunc, info = env.step(act)
    rel = -obs[lay["sphere_center_rel_m"]]
    e = obs[lay["euler_rad"]]
    exc = float(info["sphere_excursion_m"])
    if exc > 0 and first is None:
        first = k
    if k >= a.frm:
        print(f"step {k:4d} dist {np.linalg.norm(rel):.4f} rel {np.round(rel, 3)} v {np.round(obs[lay['vel_mps']], 3)} "
              f"exc {exc:+.4f} cert {bool(info['shield_certified'])} hit {bool(info['shield_intervened'])} "
              f"roll/pitch/yaw {np.round(e, 3)} applied {np.round(info['shield_action'], 3)}")
    if term or trunc:
        print("episode ended at step", k, info.get("termination"))
        break
print("first violating step:", first)
