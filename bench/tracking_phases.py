"""Where along an episode a trained policy loses the reference, and how often the shield steps in.

    PYTHONPATH=. python bench/tracking_phases.py POLICY [--episodes 2] [--seed 0] [--window 100]

POLICY: a shipped policy's name or a ``python -m train`` run folder. Its benchmark task
(``randomize=False``), behind the shield when the policy's config says so, deterministic
actions, evaluation seeds ``10_000 + seed``, ... Printed per window of steps: the RMS
tracking error per axis (m), the mean speed along the tunnel (m/s), the share of steps
the shield changed, and where the reference is (its mean y and z, m): in Case III the
ground and ceiling visits put the reference 0.03 m from the surface, inside the shield's
margins, so a policy that chases it there is corrected on every step.
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy")
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--window", type=int, default=100)
    args = ap.parse_args()
    from tunnelflight.train import load_policy

    policy = load_policy(args.policy)
    env = policy.make_env()
    layout = env.unwrapped.obs_layout
    print("| episode | steps | e_x | e_y | e_z (RMS, m) | v_x (m/s) | shield changed | ref y, z (m) |")
    print("|---|---|---|---|---|---|---|---|")
    for ep in range(args.episodes):
        obs, _ = env.reset(seed=10_000 + args.seed + ep)
        policy.reset()
        rows = []
        done = False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            err = layout.ref_rel(obs)[0]
            ref = obs[layout["pos_m"]] + err
            rows.append((*err, obs[layout["vel_mps"]][0], float(info.get("shield_intervened", False)), ref[1], ref[2]))
        r = np.array(rows)
        for k in range(0, len(r), args.window):
            w = r[k:k + args.window]
            e = np.sqrt((w[:, :3] ** 2).mean(axis=0))
            print(f"| {ep} | {k}-{k + len(w) - 1} | {e[0]:.2f} | {e[1]:.2f} | {e[2]:.2f} | {w[:, 3].mean():.2f} | "
                  f"{w[:, 4].mean():.2f} | {w[:, 5].mean():.2f}, {w[:, 6].mean():.2f} |")


if __name__ == "__main__":
    main()
