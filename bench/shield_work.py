"""Where the shield's time goes, counted rather than timed: per filtered row, how many
margins the filter evaluates and how many rollout steps they take (candidate periods,
the sphere's and the walls' backup steps).

    python bench/shield_work.py [--tasks bounding proximity] [--actions uniform zero] [--settle-off]

The kernel runs as plain Python (``NUMBA_DISABLE_JIT=1``, set here before anything is
imported) with its functions wrapped by counters: 32 shielded envs, wind at its bound,
steps 10-39 of an episode under uniform random actions or the zero command. The counts
do not depend on the machine's load. ``--settle-off``: the same with the backups'
settled tail off (``settle_eps`` = 0). Slow (about a minute per row).
"""

from __future__ import annotations

import os

os.environ["NUMBA_DISABLE_JIT"] = "1"

import argparse  # noqa: E402
import collections  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import tunnel_env  # noqa: E402,F401
import tunnel_env.safety.certificate as C  # noqa: E402
from tunnel_env.safety.model import M  # noqa: E402
from tunnel_env.shield import CBFShieldVector  # noqa: E402

COUNTED = ("_filter_one", "_margin_sphere", "_margin_xy", "_margin_z", "_candidate", "_side_step", "_wall_step")


def count(task: str, actions: str, settle_off: bool, n: int = 32) -> dict[str, float]:
    calls: collections.Counter = collections.Counter()
    originals = {name: getattr(C, name) for name in COUNTED}
    for name, f in originals.items():

        def wrapped(*a, _f=f, _name=name, **k):
            calls[_name] += 1
            return _f(*a, **k)

        setattr(C, name, wrapped)
    try:
        env = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point",
                                           task=task, wind_std_mps2=50.0))
        if settle_off:
            env.core.model[M["settle_eps"]] = 0.0
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        for step in range(40):
            if step == 10:
                calls.clear()
            a = rng.uniform(-1, 1, (n, 4)) if actions == "uniform" else np.zeros((n, 4))
            env.step(a.astype(np.float32))
    finally:
        for name, f in originals.items():
            setattr(C, name, f)
    rows = calls["_filter_one"]
    return {k: calls[k] / rows for k in COUNTED[1:]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["bounding", "proximity"])
    ap.add_argument("--actions", nargs="+", default=["uniform", "zero"], choices=["uniform", "zero"])
    ap.add_argument("--settle-off", action="store_true")
    args = ap.parse_args()
    print("| task | actions | " + " | ".join(f"{k.strip('_')} per row" for k in COUNTED[1:]) + " |")
    print("|---|---|" + "---|" * (len(COUNTED) - 1))
    for task in args.tasks:
        for kind in args.actions:
            c = count(task, kind, args.settle_off)
            print(f"| {task} | {kind} | " + " | ".join(f"{c[k]:.2f}" for k in COUNTED[1:]) + " |", flush=True)


if __name__ == "__main__":
    main()
