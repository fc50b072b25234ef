"""How much of the Case I sphere the shield certifies: the zero command at rest-level
attitude, from the sphere's centre and from offsets toward +y, at outward speeds.

    PYTHONPATH=. python bench/shield_sphere_probe.py [--offsets 0 0.1 0.2] [--speeds 0 0.1 0.2 0.3 0.4]

Each cell: the observation of a reset Case I env (default config) with the attitude,
body rates and last action set to zero, the vehicle ``offset`` m from the sphere's centre
along +y moving outward (+y) at ``speed`` m/s, the centre moving at the sphere's speed
along x; one call of the shield's filter on the zero action. Printed: whether it
intervened (I) or passed (-), whether the applied action is certified (c) or not (U),
and the correction (action units).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offsets", type=float, nargs="+", default=[0.0, 0.1, 0.2], help="m from the centre along +y")
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.4], help="outward, m/s")
    args = ap.parse_args()
    import tunnel_env  # noqa: F401
    from tunnel_env.shield import CBFShield

    env = CBFShield(gym.make("TunnelFlight-v1", task="bounding"))
    obs, _ = env.reset(seed=0)
    lay, cfg = env.unwrapped.obs_layout, env.unwrapped.config
    print(f"sphere radius {cfg.sphere_radius_m} m, wind bound {cfg.wind_max_mps2} m/s^2")
    print("| offset (m) | " + " | ".join(f"{v} m/s" for v in args.speeds) + " |")
    print("|---|" + "---|" * len(args.speeds))
    for off in args.offsets:
        cells = []
        for v in args.speeds:
            o = np.array(obs, dtype=np.float64)
            o[lay["vel_mps"]] = [cfg.sphere_speed_mps, v, 0.0]
            o[lay["euler_rad"]] = o[lay["omega_radps"]] = o[lay["last_action"]] = 0.0
            o[lay["sphere_center_rel_m"]] = [0.0, -off, 0.0]  # centre - position
            o[lay["sphere_vel_mps"]] = [cfg.sphere_speed_mps, 0.0, 0.0]
            _, hit, cert, corr = env.core.filter(o[None], np.zeros((1, 4)), None)
            cells.append(f"{'I' if hit[0] else '-'}{'c' if cert[0] else 'U'} {corr[0]:.2f}")
        print(f"| {off} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
