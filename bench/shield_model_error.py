"""The shield's one-period model error against the env: the certificate's candidate rollout
(certificate._candidate, from the state and motor-state estimate it packs from the
observation) against the state the env reaches, over bang-bang commands that flip at
random (x, y and yaw among -1/0/+1, the collective uniform), through the shield. Prints the
median, 99th, 99.9th percentile and largest error of the tilt rate and the velocity per
horizontal axis, and the largest yaw lag behind its reference (docs/shield.md, "The model").

    PYTHONPATH=. python bench/shield_model_error.py --task proximity --wind-std 0
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401
from tunnel_env.safety import certificate as C
from tunnel_env.safety.model import M
from tunnel_env.shield import CBFShieldVector


def errors(task: str, wind_std: float, n: int, steps: int, seed: int, at_rest: bool) -> dict[str, np.ndarray]:
    env = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point",
                                       task=task, wind_std_mps2=wind_std, max_episode_steps=steps + 5))
    mv, oi = env.core.model, env.core.obs_index
    limits = np.array([mv[M["act_x"]], mv[M["act_y"]], mv[M["act_z"]]])
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    prev, fresh = np.zeros((n, 4)), np.zeros(n, bool)
    st0, st1, cs = np.zeros(C._NST), np.zeros(C._NST), np.zeros(14)
    rows = []
    for _ in range(steps):
        before, yaw_ref = env._obs.astype(np.float64), env._yaw_ref.copy()
        new = rng.choice([-1.0, 0.0, 1.0], (n, 4))
        new[:, 2] = rng.uniform(-1.0, 1.0, n)
        prev = np.where((rng.random(n) < 0.5)[:, None], new, prev)
        _, _, term, trunc, info = env.step(prev)
        applied = np.asarray(info["shield_action"], np.float64)
        skip, fresh = fresh | term | trunc, term | trunc  # the step after an autoreset starts anew
        for i in np.flatnonzero(~skip):
            if not C.pack_state(before[i], yaw_ref[i, 0], yaw_ref[i, 1], oi, mv, st0):
                continue  # outside the model's assumptions: nothing is certified there
            if at_rest:
                st0[C._AX0] = st0[C._AY0] = 0.0
            C.pack_state(env._obs[i].astype(np.float64), 0.0, 0.0, oi, mv, st1)
            u = applied[i, :3] * limits
            dx, dy, _ = C._delivered(u[0], u[1], u[2], st0[C._CPSI], st0[C._SPSI], mv)
            C._candidate(st0[C._PX], st0[C._VX], st0[C._TX], st0[C._WX], st0[C._PY], st0[C._VY], st0[C._TY],
                         st0[C._WY], dx, dy, mv[M["gravity_mps2"]] + u[2], st0[C._CPSI], st0[C._SPSI],
                         st0[C._AX0], st0[C._AY0], mv, cs)
            rows.append((st1[C._WX] - cs[3], st1[C._WY] - cs[8], st1[C._VX] - cs[1], st1[C._VY] - cs[6],
                         st0[C._YAWERR]))
    env.close()
    r = np.abs(np.array(rows))
    return {"tilt rate x (rad/s)": r[:, 0], "tilt rate y (rad/s)": r[:, 1], "velocity x (m/s)": r[:, 2],
            "velocity y (m/s)": r[:, 3], "yaw lag (rad)": r[:, 4]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="proximity", choices=["bounding", "hover", "proximity"])
    ap.add_argument("--wind-std", type=float, default=0.0, help="wind_std_mps2 (50: at its bound)")
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--motor-at-rest", action="store_true",
                    help="start the candidate's motor state at rest instead of the shield's estimate")
    args = ap.parse_args()
    res = errors(args.task, args.wind_std, args.n, args.steps, args.seed, args.motor_at_rest)
    print(f"{args.task}, wind_std_mps2={args.wind_std}, motor state "
          f"{'at rest' if args.motor_at_rest else 'estimated'}: {len(next(iter(res.values())))} periods")
    print("| error | median | 99 % | 99.9 % | largest |\n|---|---|---|---|---|")
    for name, a in res.items():
        q = np.quantile(a, [0.5, 0.99, 0.999])
        print(f"| {name} | {q[0]:.3f} | {q[1]:.3f} | {q[2]:.3f} | {a.max():.3f} |")


if __name__ == "__main__":
    main()
