"""Which parts of a policy's action the shield changes: per action component, the share of
steps where the applied action differs from the (clipped) policy action.

    PYTHONPATH=. python bench/shield_interventions_by_axis.py POLICY [--episodes 3] [--seed 0]

POLICY: a shipped policy's name (``python -m train --list-policies``) or a ``python -m
train`` run folder. Its benchmark task (``randomize=False``, default wind), behind the
shield, deterministic actions, 1000-step episodes from seeds ``seed``, ``seed + 1``, ...
Printed: the share of steps with any change, per component (x, y, z, yaw), and with only
the yaw command changed; the mean |policy action| per component and the share of x, y, z
commands beyond 0.95 (saturated); the median correction on changed steps; in Case I the
median and 90th percentile distance from the sphere's centre.
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from tunnelflight.train import load_policy

    policy = load_policy(args.policy)
    env = policy.make_env(shield=True)
    changed, acts, corr, dist = [], [], [], []
    lay = env.unwrapped.obs_layout
    for k in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + k)
        done = False
        while not done:
            action = np.clip(np.asarray(policy.predict(obs)[0], dtype=np.float64), -1.0, 1.0)
            obs, _, term, trunc, info = env.step(action)
            changed.append(np.asarray(info["shield_action"], dtype=np.float64) != action.astype(np.float32))
            acts.append(action)
            corr.append(float(info["shield_correction"]))
            dist.append(float(np.linalg.norm(obs[lay["sphere_center_rel_m"]])))
            done = term or trunc
    env.close()
    c = np.array(changed)
    print(f"{args.policy}: {len(c)} steps, task {policy.config.task}")
    print(f"any component changed: {c.any(axis=1).mean():.3f}")
    print("per component (x, y, z, yaw): " + ", ".join(f"{v:.3f}" for v in c.mean(axis=0)))
    print(f"only yaw changed: {(c[:, 3] & ~c[:, :3].any(axis=1)).mean():.3f}")
    a, r = np.abs(np.array(acts)), np.array(corr)
    hit = c.any(axis=1)
    print("mean |policy action| (x, y, z, yaw): " + ", ".join(f"{v:.2f}" for v in a.mean(axis=0))
          + f"; x, y, z beyond 0.95: {(a[:, :3] > 0.95).mean():.2f}")
    print(f"median correction on changed steps: {np.median(r[hit]) if hit.any() else 0.0:.3f}")
    if policy.config.task == "bounding":
        d = np.array(dist)
        print(f"distance from the sphere's centre (m): median {np.median(d):.3f}, 90th percentile "
              f"{np.percentile(d, 90):.3f}")


if __name__ == "__main__":
    main()
