"""Share of Case I steps the shield certifies, per tilt-rate allowance in the sphere's
backups (``ShieldParams.sphere_rate_err_radps``): 64 envs x 300 steps, wind at its bound,
half the envs holding a random command and half alternating it with fresh random ones
(seeded); also the steps spent outside the sphere (docs/shield.md, "The model").

    PYTHONPATH=. python bench/shield_certified_share.py --sphere-rate 0 0.1 0.3
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401
from tunnel_env.shield import CBFShieldVector, ShieldParams


def certified_share(sphere_rate: float, n: int = 64, steps: int = 300, seed: int = 0) -> tuple[float, int]:
    """(share of certified steps, env-steps outside the sphere)."""
    env = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point",
                                       task="bounding", wind_std_mps2=50.0),
                          params=ShieldParams(sphere_rate_err_radps=sphere_rate))
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    held = rng.uniform(-1, 1, (n, 4))
    cert = outside = 0
    for k in range(steps):
        a = held if k % 2 == 0 else rng.uniform(-1, 1, (n, 4))
        a[: n // 2] = held[: n // 2]
        _, _, _, _, info = env.step(a)
        cert += int(np.sum(info["shield_certified"]))
        outside += int(np.sum(np.asarray(info["sphere_excursion_m"]) > 0))
    env.close()
    return cert / (n * steps), outside


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sphere-rate", type=float, nargs="+", default=[0.0, 0.1, 0.3])
    for rate in ap.parse_args().sphere_rate:
        share, outside = certified_share(rate)
        print(f"sphere_rate_err_radps {rate}: certified {share:.3f}, steps outside the sphere {outside}", flush=True)


if __name__ == "__main__":
    main()
