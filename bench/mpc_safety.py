"""Many-seed safety counts of an MPC controller: collisions, smallest clearance, sphere excursions.

    python bench/mpc_safety.py --case 3 --seeds 100                 # Case III, 100 x 1000 steps
    python bench/mpc_safety.py --case 1 --seeds 100                 # Case I, 100 x 1000 steps
    python bench/mpc_safety.py --case 2 --seeds 20 --steps 150      # Case II, 3 surfaces x grid x seeds
    python bench/mpc_safety.py --case 2 --levels 0.06,0.10,0.28     # chosen commanded clearances
    python bench/mpc_safety.py --case 1 --env-kwargs '{"wind_std_mps2": 50}'   # wind at its bound
    python bench/mpc_safety.py --case 1 --seeds 60 --env-kwargs '{"randomize": true}'
    python bench/mpc_safety.py --case 1 --barrier '{"stop_gamma": 2}'   # preset's barrier changed

Whole episodes with every effect on (the task's defaults, or what --env-kwargs sets), seed
i for episode i, one process per worker. Prints one line per group and the worst episodes;
Case I adds the tracking error T_e against the raw reference and against the reference
projected into the sphere (mean over episodes). The counts the docs quote come from these
commands (docs/controllers.md §5).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from tunnel_env.config import HOVER_SURFACES as SURFACES
from tunnelflight.baselines.names import CONTROLLERS, PRESETS

DEFAULT_LEVELS = tuple(round(0.06 + 0.02 * i, 2) for i in range(12))  # 0.06 .. 0.28 m


def run_episode(job: tuple) -> dict:
    """One episode; job = (task, surface, clearance_m, seed, steps, controller, preset, env_kwargs)."""
    import tunnel_env  # noqa: F401  (registers the env in the worker)
    from tunnelflight.baselines import make_policy
    from tunnelflight.eval import metrics

    task, surface, clearance, seed, steps, controller, preset, env_kwargs = job
    kw = {} if task != "hover" else {"surface": surface, "hover_clearance_m": clearance}
    env = gym.make("TunnelFlight-v1", task=task, max_episode_steps=steps, **{**env_kwargs, **kw})
    policy = make_policy(controller, env.unwrapped.config, preset=preset)
    layout = env.unwrapped.obs_layout
    pos_sl, center_sl = layout["pos_m"], layout["sphere_center_rel_m"]
    obs, info = env.reset(seed=seed)
    policy.reset()
    min_clear, excursion, n = np.inf, -np.inf, 0
    pos, ref, center = [], [], []  # after each step, as eval/runner.py records them
    while n < steps:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        n += 1
        min_clear = min(min_clear, float(info["min_clearance_m"]))
        excursion = max(excursion, float(info["sphere_excursion_m"]))
        p = np.asarray(obs[pos_sl], dtype=float)
        pos.append(p)
        ref.append(np.asarray(info["ref_pos_m"], dtype=float))
        center.append(p + np.asarray(obs[center_sl], dtype=float))
        if terminated or truncated:
            break
    radius = env.unwrapped.config.sphere_radius_m
    env.close()
    from tunnel_env.info import COLLISION_SURFACE_NAMES, TERMINATION_NAMES

    te = metrics.tracking_error_rms_m(pos, ref)
    te_proj = metrics.tracking_error_projected_rms_m(pos, ref, center, radius) if task == "bounding" else np.nan

    return {"task": task, "surface": surface, "clearance": clearance, "seed": seed, "steps": n,
            "collision": bool(info["collision"]), "collision_surface": COLLISION_SURFACE_NAMES[int(info["collision_surface"])],
            "termination": TERMINATION_NAMES[int(info["termination"])], "min_clearance_m": min_clear,
            "excursion_m": excursion, "te_m": te, "te_projected_m": te_proj}


def jobs_for(args) -> list[tuple]:
    seeds = range(args.seed0, args.seed0 + args.seeds)
    kw = args.env_kwargs
    if args.case == 1:
        return [("bounding", None, None, s, args.steps or 1000, args.controller, args.preset, kw) for s in seeds]
    if args.case == 3:
        return [("proximity", None, None, s, args.steps or 1000, args.controller, args.preset, kw) for s in seeds]
    levels = DEFAULT_LEVELS if args.levels is None else tuple(float(x) for x in args.levels.split(","))
    return [("hover", surf, lvl, s, args.steps or 150, args.controller, args.preset, kw)
            for surf in args.surfaces.split(",") for lvl in levels for s in seeds]


def _json_object(text: str, option: str) -> dict:
    try:
        kw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"{option} must be a JSON object, got {text!r}: {exc}") from None
    if not isinstance(kw, dict):
        raise argparse.ArgumentTypeError(f"{option} must be a JSON object, got {text!r}")
    return kw


def env_kwargs(text: str) -> dict:
    """--env-kwargs: a JSON object of TunnelFlight-v1 keyword arguments."""
    kw = _json_object(text, "--env-kwargs")
    for key in ("task", "max_episode_steps", "surface", "hover_clearance_m"):
        if key in kw:
            raise argparse.ArgumentTypeError(f"--env-kwargs may not set {key!r}: --case/--steps/--levels set it")
    return kw


def report(rows: list[dict], case: int) -> None:
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["surface"], r["clearance"]) if case == 2 else ("all", None), []).append(r)
    for (surf, lvl), rs in sorted(groups.items(), key=lambda kv: (str(kv[0][0]), kv[0][1] or 0)):
        coll = [r for r in rs if r["collision"]]
        mc = np.array([r["min_clearance_m"] for r in rs])
        head = f"{surf:8s} {lvl:5.2f} m" if case == 2 else "episodes"
        line = (f"{head}: {len(rs):4d} episodes, collisions {len(coll):3d}, "
                f"smallest clearance {mc.min():+.4f} m (median {np.median(mc):.4f})")
        if case == 1:
            ex = np.array([r["excursion_m"] for r in rs])
            line += f", left the sphere {int((ex > 0).sum())}, largest excursion {ex.max():+.4f} m (< 0: closest to the sphere from inside)"
            te = np.array([r["te_m"] for r in rs])
            tp = np.array([r["te_projected_m"] for r in rs])
            line += f", T_e {te.mean():.3f} m (projected {tp.mean():.3f} m)"
        other = [r for r in rs if r["termination"] not in ("none", None) and not r["collision"]]
        if other:
            line += f", other terminations {len(other)}"
        print(line)
        for r in coll[:5]:
            print(f"    collision: seed {r['seed']} step {r['steps']} surface {r['collision_surface']}")
        if case == 1:
            for r in sorted((r for r in rs if r["excursion_m"] > 0), key=lambda r: -r["excursion_m"])[:5]:
                print(f"    left the sphere: seed {r['seed']} by {r['excursion_m']:.4f} m")
    total = sum(r["collision"] for r in rows)
    print(f"TOTAL: {len(rows)} episodes, {total} collisions, smallest clearance "
          f"{min(r['min_clearance_m'] for r in rows):+.4f} m")


def barrier_kwargs(text: str) -> dict:
    """--barrier: a JSON object of BarrierParams fields that replace the preset's."""
    from tunnel_env.barriers import BarrierParams

    kw = _json_object(text, "--barrier")
    unknown = sorted(set(kw) - set(BarrierParams.__dataclass_fields__))
    if unknown:
        raise argparse.ArgumentTypeError(
            f"--barrier: unknown BarrierParams field(s) {unknown}; allowed: {sorted(BarrierParams.__dataclass_fields__)}")
    return kw


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=int, choices=(1, 2, 3), required=True)
    ap.add_argument("--seeds", type=int, default=100, help="episodes (seeds) per group")
    ap.add_argument("--seed0", type=int, default=0, help="first seed")
    ap.add_argument("--steps", type=int, default=None, help="steps per episode (default 1000; Case II 150)")
    ap.add_argument("--levels", default=None, help="Case II commanded clearances, comma-separated (m)")
    ap.add_argument("--surfaces", default=",".join(SURFACES), help="Case II surfaces, comma-separated")
    ap.add_argument("--controller", default="mpc_cbf", choices=CONTROLLERS)
    ap.add_argument("--preset", default="default", choices=PRESETS)
    ap.add_argument("--env-kwargs", type=env_kwargs, default={},
                    help='TunnelFlight-v1 keyword arguments as JSON, e.g. \'{"wind_std_mps2": 50}\'')
    ap.add_argument("--barrier", type=barrier_kwargs, default={},
                    help='BarrierParams fields replacing the preset\'s, as JSON, e.g. \'{"sphere_form": "braking"}\'')
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    if args.barrier:  # an MPCParams travels to the workers in place of the preset's name
        from tunnelflight.baselines.presets import get_preset

        params = get_preset(args.preset)
        args.preset = params.with_(barrier=params.barrier.with_(**args.barrier))
    jobs = jobs_for(args)
    with mp.get_context("spawn").Pool(args.workers) as pool:
        rows = list(tqdm(pool.imap_unordered(run_episode, jobs), total=len(jobs), mininterval=5))
    report(rows, args.case)


if __name__ == "__main__":
    main()
