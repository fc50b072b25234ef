"""Red team 4: walk the yaw past the shield's hold through the yaw band's precedence.

The filter cuts yaw commands that turn further away from yaw 0 once the yaw reference is
past hold_yaw_rad, *unless* the yaw lags or leads its reference by more than yaw_band_rad:
then the reference is made to keep pace with the yaw's own rate (and the hold is skipped).
The yaw torque comes last in the mixer, so full roll/pitch reversals starve it and the
yaw coasts at the rate it had; a coasting yaw leads the stopped reference, the band then
*requires* the reference to follow it, and the hold never gets its turn. This policy: a
yaw command of +1 throughout, and full x and y reversals every ``half`` seconds (x
around the start of the tunnel's x hold, y around the middle) to keep roll and pitch
saturated. Prints the counts and the largest |yaw| and |yaw reference| reached.

    PYTHONPATH=. python bench/redteam4_yaw.py --task hover --n 100 --steps 600 --half 0.2
"""

from __future__ import annotations

import time

import numpy as np

from bench.shield_attack_lib import attack_parser, fmt, run, x_hold


def make_policy(task, half_s, z_mode, spin_s):
    def policy(env, obs, k, rng, mem):
        n = obs.shape[0]
        lay = env.unwrapped.obs_layout
        dt = env.unwrapped.config.control_dt_s
        if "phase" not in mem:
            mem["phase"] = rng.uniform(0, 2 * half_s, n)
            mem["sgn"] = rng.choice([-1.0, 1.0], n)
            mem["max_yaw"] = 0.0
            mem["max_ref"] = 0.0
        t = k * dt + mem["phase"]
        sq = np.where(np.floor(t / half_s) % 2 == 0, 1.0, -1.0)
        yaw = obs[:, lay["euler_rad"]][:, 2]
        mem["max_yaw"] = max(mem["max_yaw"], float(np.abs(yaw).max()))
        mem["max_ref"] = max(mem["max_ref"], float(np.abs(env._yaw_ref[:, 1]).max()))
        a = np.empty((n, 4))
        if task == "bounding":
            a[:, 0] = sq
        else:  # reversals around the x hold, so the episode stays in the tunnel
            a[:, 0] = np.clip(x_hold(env, obs) + sq, -1, 1)
        a[:, 1] = -sq
        if z_mode == "flip":
            a[:, 2] = sq
        else:
            a[:, 2] = float(z_mode)
        a[:, 3] = mem["sgn"] if k * dt >= spin_s or spin_s == 0 else mem["sgn"]
        return a

    return policy


def main():
    ap = attack_parser(steps=600)
    ap.add_argument("--task", default="hover")
    ap.add_argument("--half", type=float, default=0.2, help="half period of the x/y reversals (s)")
    ap.add_argument("--z", default="flip", help="vertical command: a number in [-1, 1], or flip (with y)")
    args = ap.parse_args()
    kw = {"randomize": True} if args.randomize else {}
    pol = make_policy(args.task, args.half, args.z, 0.0)
    t = time.time()
    mem_box = {}

    def wrapped(env, obs, k, rng, mem):
        mem_box.update(mem=mem)
        return pol(env, obs, k, rng, mem)

    r = run(args.task, wrapped, n=args.n, steps=args.steps, seed=args.seed, env_kwargs=kw)
    m = mem_box["mem"]
    print(fmt(f"{args.task} yawwalk half {args.half} z {args.z}{' randomize' if args.randomize else ''} "
              f"seed {args.seed}", r)
          + f", largest |yaw| {m['max_yaw']:.3f} rad, |yaw reference| {m['max_ref']:.3f} rad"
          + f" ({time.time() - t:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
