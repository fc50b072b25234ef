"""Disturbance stiffness of the scripted MPCs: the steady offset under a constant push.

A constant disturbance acceleration d (m/s^2, world frame, one axis) is added to every
command the controller sends (``BiasedCommand``): with the inner loop tracking its
command, the vehicle then feels ``u + d``, which in steady state is what a constant
world force ``m d`` does. The wrapper reports the controller's own previous command in
the observation's ``last_action`` (not ``u + d``), so the input-rate term of the MPC sees
what it commanded, as it would under a real external force.

The episode is Case II's hover (``task="hover"``) far from every surface with every
effect off (no wind, no proximity effects), so the only disturbance is d. After
``--settle-steps`` control steps the offset is the mean position error along the pushed
axis over the last ``--window-steps``; reported per unit of d (m per m/s^2) and as a
stiffness d / offset (s^-2), with the time the error takes to reach 90 % of that offset
and the standard deviation of the error over the window (a limit cycle shows there).

    python bench/mpc_stiffness.py                         # naive_mpc, mpc_cbf; w_input_rate 0, 0.1, 0.3, 1
    python bench/mpc_stiffness.py --axes x z --accels 0.5 1.0 --settle-steps 400
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401  (registers TunnelFlight-v1)
from tunnelflight.baselines import make_policy

AXES = {"x": 0, "y": 1, "z": 2}
# Hover at mid-height (centre 0.94 m above the ground), every effect off.
CALM = dict(task="hover", surface="ground", hover_clearance_m=0.9, wind=False, ground_effect=False,
            ceiling_effect=False, sidewall_effect=False, corner_effect=False)


class BiasedCommand(gym.Wrapper):
    """Adds a constant acceleration ``accel_mps2`` (3,) to every command (see module doc)."""

    def __init__(self, env: gym.Env, accel_mps2) -> None:
        super().__init__(env)
        cfg = env.unwrapped.config
        self._limits = np.asarray(cfg.accel_limits, dtype=float)
        self._bias = np.zeros(4)
        self._bias[:3] = np.asarray(accel_mps2, dtype=float) / self._limits[:3]
        if np.any(np.abs(self._bias) >= 1.0):
            raise ValueError(f"accel_mps2 {accel_mps2} must stay inside the command limits {self._limits[:3]}")
        self._last = env.unwrapped.obs_layout["last_action"]

    def step(self, action):
        own = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        obs, reward, terminated, truncated, info = self.env.step((own + self._bias).astype(np.float32))
        obs = obs.copy()
        obs[self._last] = own  # the controller's own command, not the disturbed one
        return obs, reward, terminated, truncated, info


def measure(controller: str, axis: str, accel_mps2: float, settle_steps: int, window_steps: int,
            **overrides) -> dict:
    """Fly one calm hover under a constant push; return the offset and settling time."""
    d = np.zeros(3)
    d[AXES[axis]] = accel_mps2
    env = BiasedCommand(gym.make("TunnelFlight-v1", max_episode_steps=settle_steps, **CALM), d)
    cfg = env.unwrapped.config
    policy = make_policy(controller, cfg, record=False, **overrides)
    obs, _ = env.reset(seed=0)
    policy.reset()
    pos_sl = env.unwrapped.obs_layout["pos_m"]
    err = []
    for _ in range(settle_steps):
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        err.append(float(obs[pos_sl][AXES[axis]] - info["ref_pos_m"][AXES[axis]]))
        if terminated or truncated:
            break
    env.close()
    e = np.asarray(err)
    if len(e) < settle_steps:
        return {"offset_m": float("nan"), "steps": len(e)}
    offset = float(e[-window_steps:].mean())
    # first step after which the error stays beyond 90 % of the final offset
    inside = np.abs(e) >= 0.9 * abs(offset)
    k90 = next((k for k in range(len(e)) if inside[k:].all()), len(e))
    return {"offset_m": offset, "ripple_m": float(e[-window_steps:].std()),
            "t90_s": (k90 + 1) * cfg.control_dt_s, "steps": len(e)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controllers", nargs="+", default=["naive_mpc", "mpc_cbf"])
    p.add_argument("--w-input-rate", nargs="+", type=float, default=[0.0, 0.1, 0.3, 1.0],
                   help="MPCParams.w_input_rate values (default preset: 1)")
    p.add_argument("--axes", nargs="+", choices=sorted(AXES), default=["x", "z"])
    p.add_argument("--accels", nargs="+", type=float, default=[0.5, 1.0], help="push, m/s^2")
    p.add_argument("--settle-steps", type=int, default=400, help="steps flown (40 s at 10 Hz)")
    p.add_argument("--window-steps", type=int, default=100, help="tail steps averaged")
    p.add_argument("--json", default=None, help="also write the rows to this JSON file")
    a = p.parse_args()
    if not 1 <= a.window_steps <= a.settle_steps:
        p.error(f"--window-steps must be in [1, --settle-steps={a.settle_steps}], got {a.window_steps}")
    rows = []
    print("| controller | w_input_rate | axis | d (m/s^2) | offset (m) | offset/d (m per m/s^2) "
          "| stiffness d/offset (s^-2) | t90 (s) | ripple std (m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for ctrl in a.controllers:
        for w in a.w_input_rate:
            for axis in a.axes:
                for acc in a.accels:
                    r = measure(ctrl, axis, acc, a.settle_steps, a.window_steps, w_input_rate=w)
                    r.update(controller=ctrl, w_input_rate=w, axis=axis, accel_mps2=acc)
                    rows.append(r)
                    off = r["offset_m"]
                    print(f"| {ctrl} | {w:g} | {axis} | {acc:g} | {off:.4f} | {off / acc:.4f} "
                          f"| {acc / off:.2f} | {r.get('t90_s', float('nan')):.1f} "
                          f"| {r.get('ripple_m', float('nan')):.4f} |", flush=True)
    if a.json:
        import os
        import tempfile

        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(a.json)) or ".")
        with os.fdopen(fd, "w") as f:
            json.dump(rows, f, indent=1)
        os.replace(tmp, a.json)


if __name__ == "__main__":
    main()
