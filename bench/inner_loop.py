"""What the inner loop delivers against what it is commanded (all effects off, start at rest).

Prints, one line each:
  mixer        vertical accel delivered for a_z = -3 m/s^2 while a_x flips +-1 every step
  tilt_descend delivered / commanded horizontal accel, a_x = 1.8 while a_z = -2.4
  tilt_climb   the same while a_z = +2.4
  tilt_max     largest |roll|, |pitch| under +-1 on x and y, flipped every 0.3 s (limit pi/10)
  sink         altitude lost over 1.8 s of that manoeuvre with zero vertical command
  yaw_drift    largest |yaw| over that manoeuvre with zero yaw command

Usage: python bench/inner_loop.py
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401

NO_EFFECTS = dict(wind=False, ground_effect=False, ceiling_effect=False,
                  sidewall_effect=False, corner_effect=False)


def _env(start_z_m: float = 1.0, **kw):
    env = gym.make("TunnelFlight-v1", task="bounding", **NO_EFFECTS, **kw).unwrapped
    env.reset(seed=0)
    env._state[0, 0:3] = (2.0, 1.0, start_z_m)  # start at rest at (2, 1, z)
    return env


def _accel_fit(vel: list[float], skip: int) -> float:
    """Mean acceleration from a least-squares slope of velocity after ``skip`` steps."""
    v = np.asarray(vel[skip:])
    return float(np.polyfit(np.arange(v.size) * 0.1, v, 1)[0])


def mixer() -> float:
    env = _env(start_z_m=1.6)
    vz = []
    for k in range(5):
        obs, *_ = env.step(np.array([1.0 if k % 2 else -1.0, 0.0, -1.0, 0.0], np.float32))
        vz.append(obs[5])
    return (vz[-1] - vz[0]) / 0.4


def tilt_ratio(az_mps2: float) -> float:
    env = _env(start_z_m=1.5 if az_mps2 < 0 else 0.5)
    cfg = env.config
    a = np.array([1.8 / cfg.accel_limit_xy_mps2, 0.0, az_mps2 / cfg.accel_limit_z_mps2, 0.0],
                 np.float32)
    vx = []
    for _ in range(6):
        obs, *_ = env.step(a)
        vx.append(obs[3])
    return _accel_fit(vx, 3) / 1.8


def manoeuvre() -> tuple[float, float, float]:
    """Sampled at every physics substep: the env runs with control_dt_s = physics_dt_s and
    each command is held for 20 of its steps (the same physics as one 0.1 s step)."""
    env = _env(control_dt_s=0.005)
    z0 = env._state[0, 2]
    tilt = yaw = 0.0
    for k in range(18):
        sign = 1.0 if (k // 3) % 2 == 0 else -1.0
        for _ in range(20):
            obs, *_ = env.step(np.array([sign, sign, 0.0, 0.0], np.float32))
            tilt = max(tilt, abs(obs[6]), abs(obs[7]))
            yaw = max(yaw, abs(obs[8]))
    return tilt, float(z0 - env._state[0, 2]), yaw


def main() -> None:
    print(f"mixer        {mixer():+.3f} m/s^2 (commanded -3.000)")
    print(f"tilt_descend {tilt_ratio(-2.4):.3f} x commanded")
    print(f"tilt_climb   {tilt_ratio(+2.4):.3f} x commanded")
    tilt, sink, yaw = manoeuvre()
    print(f"tilt_max     {tilt:.4f} rad (limit {math.pi / 10:.4f})")
    print(f"sink         {sink:+.3f} m over 1.8 s")
    print(f"yaw_drift    {yaw:.4f} rad")


if __name__ == "__main__":
    main()
