"""The shipped policies trained behind the shield, flown behind it under attack: the
policy's action plus a push, in the env at its worst, counted for violations.

    python bench/learned_stress.py --task proximity --seeds 20
    python bench/learned_stress.py --task bounding --seeds 100 --settings wind,toward

Settings (``--settings``, comma-separated; default: all): ``default``; ``wind`` (wind at
its bound, ``wind_std_mps2=50``); ``random`` (randomized starts); ``long`` (3000-step
episodes); ``sampled`` (the policy's stochastic action); ``noise`` (uniform noise of +-1
added to each entry); ``square:AXIS:PERIOD`` (a full push on one axis, its sign flipped every
half period, PERIOD in s; ``square`` alone: axes x, y, z x periods 0.2-1.2 s); ``toward``
(full push toward the nearer wall and the nearer of ground and ceiling; Case I: away from
the sphere's centre on every axis); ``velocity`` (full push along the velocity across the
tunnel; Case I: along the velocity relative to the sphere). Every setting but the first
five also has the wind at its bound and randomized starts. The push is added to the
policy's action and clipped; the shield sees the sum.

A violation: a collision or a clearance below 0 (Case III), a step outside the sphere
(Case I). Reported per setting: violating episodes, steps, the shield's intervention
rate and its uncertified share, the episodes that ended early (Case III: leaving
through the tunnel's open end, which is not a surface), the smallest clearance (Case III) or the largest
excursion from the sphere (Case I, negative inside), and the violations that followed
only certified steps (the ``shield_certified`` flag's promise).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

BASE = {"default": {}, "wind": {"wind_std_mps2": 50.0}, "random": {"randomize": True},
        "long": {"max_episode_steps": 3000}, "sampled": {}}
ATTACKED = {"wind_std_mps2": 50.0, "randomize": True}
PERIODS_S = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
CONTROL_DT_S = 0.1


def expand(settings: str) -> list[str]:
    out = []
    for name in settings.split(","):
        if name == "square":
            out += [f"square:{axis}:{p}" for axis in range(3) for p in PERIODS_S]
        elif name in BASE or name in ("noise", "toward", "velocity") or name.startswith("square:"):
            out.append(name)
        else:
            raise SystemExit(f"--settings: unknown setting {name!r}")
    return out


def push(name: str, task: str, obs: np.ndarray, step: int, layout, rng) -> np.ndarray:
    """The attack's addition to the policy's action (4,)."""
    a = np.zeros(4)
    if name == "noise":
        a[:] = rng.uniform(-1.0, 1.0, 4)
    elif name.startswith("square:"):
        _, axis, period = name.split(":")
        half = max(1, round(float(period) / CONTROL_DT_S / 2))
        a[int(axis)] = 2.0 if (step // half) % 2 == 0 else -2.0
    elif name == "toward" and task == "proximity":
        c = obs[layout["clearance_m"]]  # ground, ceiling, left wall (y = 0), right wall
        a[1] = -2.0 if c[2] < c[3] else 2.0
        a[2] = -2.0 if c[0] < c[1] else 2.0
    elif name == "toward":
        a[:3] = np.where(-obs[layout["sphere_center_rel_m"]] >= 0.0, 2.0, -2.0)
    elif name == "velocity" and task == "proximity":
        a[1:3] = np.where(obs[layout["vel_mps"]][1:3] >= 0.0, 2.0, -2.0)
    elif name == "velocity":
        a[:3] = np.where(obs[layout["vel_mps"]] - obs[layout["sphere_vel_mps"]] >= 0.0, 2.0, -2.0)
    return a


def fly(policy, task: str, name: str, seeds: int) -> dict:
    kwargs = BASE.get(name, ATTACKED)
    env = policy.make_env(**kwargs)
    layout = env.unwrapped.obs_layout
    rng = np.random.default_rng(0)
    n = dict(episodes=0, violating=0, ended_early=0, steps=0, interventions=0, uncertified=0, certified_violations=0)
    closest = np.inf if task == "proximity" else -np.inf
    for seed in range(seeds):
        obs, _ = env.reset(seed=seed)
        all_certified, violated, step, done = True, False, 0, False
        while not done:
            action, _ = policy.predict(obs, deterministic=name != "sampled")
            action = np.clip(action + push(name, task, np.asarray(obs, np.float64), step, layout, rng), -1.0, 1.0)
            obs, _, terminated, truncated, info = env.step(action.astype(np.float32))
            step, done = step + 1, terminated or truncated
            n["interventions"] += bool(info["shield_intervened"])
            n["uncertified"] += not info["shield_certified"]
            if task == "proximity":
                closest = min(closest, float(info["min_clearance_m"]))
                bad = bool(info["collision"]) or bool(info["min_clearance_m"] < 0.0)
            else:
                closest = max(closest, float(info["sphere_excursion_m"]))
                bad = bool(info["sphere_excursion_m"] > 0.0)
            if bad and not violated:
                n["certified_violations"] += all_certified
            violated = violated or bad
            all_certified = all_certified and bool(info["shield_certified"])
        n["episodes"] += 1
        n["violating"] += violated
        n["ended_early"] += bool(terminated)
        n["steps"] += step
    env.close()
    return {"setting": name, **n, "closest_m": closest}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", choices=("proximity", "bounding"), default="proximity")
    p.add_argument("--seeds", type=int, default=20, help="episodes per setting (seeds 0..N-1)")
    p.add_argument("--settings", default="default,wind,random,long,sampled,noise,square,toward,velocity")
    p.add_argument("--policy", default=None, help="a shipped policy or run folder (default: TASK_shield_train)")
    p.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = p.parse_args(argv)
    from tunnelflight.train import load_policy

    policy = load_policy(args.policy or f"{args.task}_shield_train")
    closest = "smallest clearance (m)" if args.task == "proximity" else "largest excursion (m)"
    print(f"| setting | violating episodes | certified violations | ended early | steps | interventions | uncertified "
          f"| {closest} |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for name in expand(args.settings):
        r = fly(policy, args.task, name, args.seeds)
        rows.append(r)
        print(f"| {name} | {r['violating']}/{r['episodes']} | {r['certified_violations']} | {r['ended_early']} | {r['steps']} | "
              f"{r['interventions'] / r['steps']:.3f} | {r['uncertified'] / r['steps']:.4f} | {r['closest_m']:.3f} |",
              flush=True)
    print(f"total: {sum(r['violating'] for r in rows)} violating episodes of {sum(r['episodes'] for r in rows)}, "
          f"{sum(r['steps'] for r in rows)} steps")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
