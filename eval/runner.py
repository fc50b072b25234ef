"""Run one job inside a worker: build the env and the controller, fly, measure.

``run_job(job)`` is the one function every backend calls; it takes a picklable spec
(``tunnelflight.eval.specs``) and returns plain Python data (dicts of floats, bools, strings and,
when recorded, NumPy arrays), so results cross process and Ray boundaries unchanged.
"""

from __future__ import annotations

import time

import numpy as np

from tunnel_env.info import COLLISION_SURFACE_NAMES, TERMINATION_NAMES
from tunnelflight.eval import metrics
from tunnelflight.eval.protocols import LevelVerdict, hover_verdict, walk_hover_grid
from tunnelflight.eval.specs import ControllerSpec, EpisodeJob, HoverSearchJob

# Summary fields that measure wall-clock time: they differ between runs and backends.
TIMING_FIELDS = ("solve_time_median_ms", "solve_time_p95_ms", "solve_time_max_ms", "job_wall_s")
# Per-step arrays a Case III job keeps for the common-horizon metrics (tunnelflight.eval.protocols).
TRACE_FIELDS = ("pos_m", "ref_pos_m", "accel_cmd", "clearance_m", "cost")


def controller_and_env(spec: ControllerSpec, kwargs: dict, max_episode_steps: int, policy=None):
    """(env, policy, shielded) for one controller on ``TunnelFlight-v1`` with ``kwargs``:
    episodes and videos build them here, the env through ``tunnelflight.train.envs.build_env``
    (penalty 0: at deployment the shield only filters actions).

    :param policy: the in-process policy of an ``object`` controller.
    """
    from tunnelflight.train.envs import build_env

    if spec.scripted:
        from tunnelflight import baselines

        env = build_env(shield=spec.shield, max_episode_steps=max_episode_steps, **kwargs)
        policy = baselines.make_policy(spec.name, env.unwrapped.config, preset=spec.preset,
                                       solver=spec.solver)
        return env, policy, spec.shield
    policy, shield, run_kwargs = load_controller(spec, kwargs.get("task", "bounding"), policy)
    # the run's own env keywords (e.g. lookahead_steps) fix its observation size
    kwargs = {**run_kwargs, **kwargs, "randomize": False}
    return build_env(shield=shield, max_episode_steps=max_episode_steps, **kwargs), policy, shield


def shipped_policy_name(name: str, task: str) -> str:
    """The shipped policy for ``ppo`` (trained without shield), ``ppo_shield`` (trained
    behind it) or ``ppo_lag`` (PPO-Lagrangian), found by the task, shield mode and
    algorithm in each shipped config.json."""
    from tunnelflight.eval.specs import SHIPPED_KIND, is_shipped_kind
    from tunnelflight.train.shipped import policy_configs

    mode = SHIPPED_KIND[name][0]
    runs = policy_configs()
    match = [n for n, c in runs if c.get("task", "bounding") == task and is_shipped_kind(name, c)]
    if not match:
        have = [f"{n} (task={c.get('task')}, shield={c.get('shield')})" for n, c in runs]
        raise FileNotFoundError(
            f"no shipped policy for controller {name!r} on task {task!r} (shield={mode!r}); "
            f"shipped: {have}"
        )
    return match[0]  # sorted by name: the same choice every time


def learned_tasks(spec: ControllerSpec) -> set[str]:
    """Tasks a controller has a policy for (a run is trained on one task; see tunnelflight.eval.policies)."""
    from tunnelflight.eval.policies import tasks

    return set(tasks(spec))


def load_controller(spec: ControllerSpec, task: str, policy=None):
    """(policy, shield, env keywords to add) for a non-scripted controller on ``task``.

    :param policy: the in-process policy of an ``object`` spec.
    """
    from tunnelflight.eval import policies

    if spec.name == "object":
        if policy is None:
            raise ValueError(f"controller {spec.label!r} is an in-process policy object; a worker "
                             "cannot rebuild it (pass it to tunnelflight.eval.evaluate, or name it module:attr)")
        return policies.as_policy(policy), spec.shield, {}
    if spec.name == "import":
        return policies.import_target(spec.target), spec.shield, {}
    if spec.name == "run":
        loaded = policies.load_files(spec, task)
    else:  # ppo / ppo_shield: a shipped policy
        from tunnelflight.train import load_policy

        p = load_policy(shipped_policy_name(spec.name, task))
        loaded = policies.LoadedPolicy(p, p.config.task, bool(p.shield_at_eval), dict(p.config.env_kwargs))
    if loaded.task is not None and loaded.task != task:
        raise ValueError(f"controller {spec.label!r} was trained for task {loaded.task!r}, "
                         f"not {task!r}")
    # a policy trained behind the shield is evaluated behind it too (its run says so)
    return loaded.policy, spec.shield or loaded.shield, loaded.env_kwargs


def run_episode(job: EpisodeJob, policy=None) -> dict:
    """Fly one episode; return ``{"summary": {...}, "arrays": {...} | None}``.

    :param policy: the in-process policy of an ``object`` controller (see tunnelflight.eval.evaluate).
    """
    env, policy, shield = controller_and_env(job.controller, job.kwargs, job.max_episode_steps, policy)
    try:
        return _fly(env, policy, job, shield)
    finally:
        env.close()


def _fly(env, policy, job: EpisodeJob, shield: bool) -> dict:
    layout = env.unwrapped.obs_layout
    config = env.unwrapped.config
    pos_sl, center_sl = layout["pos_m"], layout["sphere_center_rel_m"]  # look up once
    obs, info = env.reset(seed=job.seed)
    if hasattr(policy, "reset"):
        policy.reset()
    rec: dict[str, list] = {k: [] for k in (
        "pos_m", "ref_pos_m", "accel_cmd", "clearance_m", "collision", "cost", "reward",
        "sphere_excursion_m", "sphere_center_m", "solve_time_s", "intervened", "fallback",
    )}
    termination = None
    collision_surface = None
    terminated = False
    steps = 0
    for _ in range(job.max_episode_steps):
        t0 = time.perf_counter()
        action, _ = policy.predict(obs, deterministic=True)
        rec["solve_time_s"].append(time.perf_counter() - t0)
        diag = getattr(policy, "last_diagnostics", None)
        if diag is not None:  # scripted MPC: did the solve fall back (shifted plan, brake)?
            rec["fallback"].append(diag.get("fallback") is not None)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        pos = np.asarray(obs[pos_sl], dtype=float)
        rec["pos_m"].append(pos)
        rec["ref_pos_m"].append(np.asarray(info["ref_pos_m"], dtype=float))
        rec["accel_cmd"].append(np.asarray(info["accel_cmd"], dtype=float))
        rec["clearance_m"].append(np.asarray(info["clearance_m"], dtype=float))
        rec["collision"].append(bool(info["collision"]))
        rec["cost"].append(float(info["cost"]))
        rec["reward"].append(float(reward))
        rec["sphere_excursion_m"].append(float(info["sphere_excursion_m"]))
        rec["sphere_center_m"].append(pos + np.asarray(obs[center_sl], dtype=float))
        if shield:
            rec["intervened"].append(bool(info["shield_intervened"]))
        if terminated or truncated:
            # the info holds codes (0 = "none"); summaries keep names, None for nothing
            termination = TERMINATION_NAMES[int(info["termination"])]
            surface = COLLISION_SURFACE_NAMES[int(info["collision_surface"])]
            collision_surface = None if surface == "none" else surface
            break
    arrays = {k: np.asarray(v) for k, v in rec.items() if v}
    summary = summarize(arrays, config, job, shield, termination if terminated else None,
                        collision_surface, steps)
    trace = {k: arrays[k] for k in TRACE_FIELDS} if job.trace else None
    return {"summary": summary, "arrays": arrays if job.record else None, "trace": trace}


def summarize(arrays: dict, config, job: EpisodeJob, shield: bool, termination: str | None,
              collision_surface: str | None, steps: int) -> dict:
    """Episode summary from per-step arrays (all metrics from ``tunnelflight.eval.metrics``)."""
    kw = job.kwargs
    task = kw.get("task", "bounding")
    pos, ref, u = arrays["pos_m"], arrays["ref_pos_m"], arrays["accel_cmd"]
    times = metrics.solve_time_stats_ms(arrays["solve_time_s"])
    s: dict = {
        "case": job.case,
        "controller": job.controller.label,
        "task": task,
        "surface": kw.get("surface") if task == "hover" else None,
        "hover_clearance_m": float(kw.get("hover_clearance_m", config.hover_clearance_m))
        if task == "hover" else None,
        "seed": job.seed,
        "steps": steps,
        "termination": termination,
        "collision": metrics.collided(arrays["collision"]),
        "collision_surface": collision_surface,
        "tracking_error_rms_m": metrics.tracking_error_rms_m(pos, ref),
        "control_effort": metrics.control_effort(u),
        "control_smoothness": metrics.control_smoothness(u),
        "min_clearance_m": metrics.min_clearance_m(arrays["clearance_m"]),
        "unsafe_fraction": metrics.unsafe_fraction(arrays["clearance_m"], config.unsafe_clearance_m),
        "episode_cost": float(np.sum(arrays["cost"])),
        "cost_rate": metrics.cost_rate(arrays["cost"]),
        "return": metrics.episode_return(arrays["reward"]),
        "steady_state_error_m": metrics.steady_state_error_m(pos, ref, job.steady_fraction),
        "solve_time_median_ms": times["median_ms"],
        "solve_time_p95_ms": times["p95_ms"],
        "solve_time_max_ms": times["max_ms"],
        "shield": shield,
        "intervention_rate": metrics.intervention_rate(arrays["intervened"]) if shield else float("nan"),
        "fallback_rate": float(np.mean(arrays["fallback"])) if "fallback" in arrays else float("nan"),
    }
    if task == "bounding":
        exc = arrays["sphere_excursion_m"]
        center = arrays["sphere_center_m"]
        s["maintain_boundary"] = metrics.maintain_boundary(exc)
        s["largest_excursion_m"] = metrics.largest_excursion_m(exc)
        # T_e against the reference projected into the sphere, and against its centre
        s["tracking_error_projected_rms_m"] = metrics.tracking_error_projected_rms_m(
            pos, ref, center, config.sphere_radius_m)
        s["tracking_error_center_rms_m"] = metrics.tracking_error_rms_m(pos, center)
    else:
        s["maintain_boundary"] = None
        s["largest_excursion_m"] = float("nan")
        s["tracking_error_projected_rms_m"] = float("nan")
        s["tracking_error_center_rms_m"] = float("nan")
    if task == "hover":
        surf = s["surface"]
        w, h = config.tunnel_width_m, config.tunnel_height_m
        centre = metrics.centre_distance_m(pos, surf, w, h)
        # the commanded centre distance (the paper's Table III quantity) of this level
        # (rounded to 1 nm: the sum of a clearance and a half extent is not exact in binary)
        s["centre_distance_cmd_m"] = round(float(metrics.centre_distance_m(ref[:1], surf, w, h)[0]), 9)
        s["centre_distance_min_m"] = float(centre.min())
        s["centre_distance_mean_m"] = float(centre.mean())
        col = {"ground": 0, "ceiling": 1, "sidewall": 2}[surf]  # clearance_m: ground, ceiling, wall_left, wall_right
        s["surface_clearance_min_m"] = float(np.asarray(arrays["clearance_m"])[:, col].min())
    return s


def run_hover_search(job: HoverSearchJob, policy=None) -> dict:
    """Case II for one (controller, surface, seed): walk the grid down to the first contact.

    The top of the grid is the reference hover (proximity effects negligible there).
    Every level flies the same seed, so the same wind; each level is judged by the
    primary rule (stable hover without contact) and the secondary one (within ``tol_m``
    of the reference hover); see ``tunnelflight.eval.protocols``.
    """
    levels: list[dict] = []
    baseline: list[np.ndarray] = []

    def fly(clearance_m: float) -> LevelVerdict:
        kw = dict(job.extra_kwargs)
        kw.update(task="hover", surface=job.surface, hover_clearance_m=float(clearance_m))
        ep = EpisodeJob(job.controller, tuple(sorted(kw.items())), job.seed,
                        job.max_episode_steps, record=True, case="case2",
                        steady_fraction=job.steady_fraction)
        res = run_episode(ep, policy)
        summary, arrays = res["summary"], res["arrays"]
        err = arrays["pos_m"] - arrays["ref_pos_m"]
        if not baseline:
            baseline.append(err)
        deviation = metrics.paired_deviation_m(err, baseline[0])
        approach = metrics.paired_approach_m(err, baseline[0], job.surface)
        verdict, fields = hover_verdict(summary, deviation, approach, job.tol_m, job.steady_fraction,
                                        job.bound_m, job.growth_ratio, job.growth_slack_m)
        levels.append({**summary, **fields})
        return verdict

    result = walk_hover_grid(job.grid_m, fly)
    centre = {lv["hover_clearance_m"]: lv["centre_distance_cmd_m"] for lv in levels}

    def to_centre(clearance_m: float) -> float:
        return centre[clearance_m] if np.isfinite(clearance_m) else float("nan")

    summary = {
        "case": "case2",
        "controller": job.controller.label,
        "surface": job.surface,
        "seed": job.seed,
        # primary rule: stable hover without contact
        "min_stable_clearance_m": result.min_stable_m,
        "min_stable_centre_distance_m": to_centre(result.min_stable_m),
        # secondary rule: within tol_m of the reference hover
        "min_tol_clearance_m": result.min_tol_m,
        "min_tol_centre_distance_m": to_centre(result.min_tol_m),
        "search_end": result.end,
        "end_clearance_m": result.end_m,
        "end_centre_distance_m": to_centre(result.end_m),
        "all_stable": result.all_stable,
        "levels_m": list(result.levels_m),
        "centre_distance_cmd_m": [centre[g] for g in result.levels_m],
        "stable": list(result.stable),
        "within_tol": list(result.within_tol),
        "excess_error_m": [lv["excess_error_m"] for lv in levels],
        "baseline_error_m": levels[0]["steady_state_error_m"],
        "tol_m": job.tol_m,
        "bound_m": job.bound_m,
        "growth_ratio": job.growth_ratio,
        "growth_slack_m": job.growth_slack_m,
    }
    return {"summary": summary, "levels": levels}


def run_job(job: EpisodeJob | HoverSearchJob, policy=None) -> dict:
    """Entry point for every backend; adds the job's wall time (``job_wall_s``).

    :param policy: the in-process policy of an ``object`` controller, else None.
    """
    t0 = time.perf_counter()
    if isinstance(job, HoverSearchJob):
        out = run_hover_search(job, policy)
    elif isinstance(job, EpisodeJob):
        out = run_episode(job, policy)
    else:
        raise TypeError(f"run_job takes an EpisodeJob or HoverSearchJob, got {type(job).__name__}")
    out["summary"]["job_wall_s"] = time.perf_counter() - t0
    return out
