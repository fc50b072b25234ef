"""Red team 7: the in-process tail-off model (settle_eps = 0) against the tree before the
tail (PYTHONPATH=/tmp/old_tree), on the same observations and actions: the filter's applied
action, intervened and certified flags must agree bit for bit, so that "tail off" in
redteam7_closed.py stands for the old shield.

    PYTHONPATH=. python bench/redteam7_oldtree.py dump /tmp/rt7_obs.npz        # this tree: states + tail-off answers
    PYTHONPATH=/tmp/old_tree python bench/redteam7_oldtree.py check /tmp/rt7_obs.npz
"""
import sys

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401
from tunnel_env.shield import CBFShieldVector

mode, path = sys.argv[1], sys.argv[2]
tasks = ("bounding", "proximity", "hover")
if mode == "dump":
    from tunnel_env.safety.model import M
    data = {}
    for task in tasks:
        n = 64
        env = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point",
                                           task=task, wind_std_mps2=50.0))
        rng = np.random.default_rng(5)
        obs, _ = env.reset(seed=11)
        obs_rows, Y, A = [], [], []
        for _k in range(150):
            acts = rng.uniform(-1, 1, (n, 4)) * rng.choice([1.0, 1e3], (n, 1))
            obs_rows.append(obs.copy()), Y.append(env._yaw_ref.copy()), A.append(acts.copy())
            obs, *_ = env.step(np.clip(acts, -1, 1).astype(np.float32))
        O_, Y, A = np.concatenate(obs_rows), np.concatenate(Y), np.concatenate(A)
        env.core.model[M["settle_eps"]] = 0.0
        applied, hit, cert, _ = env.core.filter(O_, A, Y)
        data.update({f"{task}_obs": O_, f"{task}_yr": Y, f"{task}_act": A, f"{task}_applied": applied,
                     f"{task}_hit": hit, f"{task}_cert": cert})
    np.savez(path, **data)
    print("dumped", {t: len(data[f"{t}_obs"]) for t in tasks})
else:
    d = np.load(path)
    for task in tasks:
        env = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=4, vectorization_mode="vector_entry_point",
                                           task=task, wind_std_mps2=50.0))
        applied, hit, cert, _ = env.core.filter(d[f"{task}_obs"], d[f"{task}_act"], d[f"{task}_yr"])
        same = (applied == d[f"{task}_applied"]).all(1)
        print(f"{task}: rows {len(same)}, applied equal {same.sum()}, intervened equal "
              f"{(hit == d[f'{task}_hit']).sum()}, certified equal {(cert == d[f'{task}_cert']).sum()}, "
              f"certified share old {cert.mean():.3f}")
