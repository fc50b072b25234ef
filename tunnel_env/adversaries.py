"""Scripted adversaries for the shield's safety claims, shared by tests and bench/.

One definition, so the counts that ``bench/shield_step.py`` reports are the counts that
``tests/test_shield.py`` asserts.

* ``random``: uniform actions from the seeded action space.
* ``push``: full acceleration along one fixed direction (Case I: random per seed;
  Case III: toward a surface or a corner, cycling through ``CASE3_PUSHES``).
* ``turning``: like ``push``, a new random direction every 20 steps (2 s).
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from tunnel_env.shield import CBFShield

POLICIES = ("random", "push", "turning")
# Wind std far above its bound, so the clipped gust sits at wind_max_mps2 (0.8 m/s^2).
WIND_AT_BOUND = {"wind_std_mps2": 50.0}
# Case III push directions (x, y, z): down, up, the two walls, and the four corners.
CASE3_PUSHES = [(0, 0, -1), (0, 0, 1), (0, -1, 0), (0, 1, 0), (0, -1, -1), (0, 1, 1), (0, 1, -1),
                (0, -1, 1)]


def adversary(name: str, seed: int, task: str) -> Callable[[gym.Env, int], np.ndarray]:
    """``act(env, k) -> action`` of policy ``name`` for episode ``seed`` (all draws seeded)."""
    if name not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {name!r}")
    rng = np.random.default_rng(seed + 99)
    if task == "proximity":
        push = np.array(CASE3_PUSHES[seed % len(CASE3_PUSHES)], float)
    else:
        d = rng.normal(size=3)
        push = d / np.abs(d).max()
    state = {"d": push}

    def act(env: gym.Env, k: int) -> np.ndarray:
        if name == "random":
            return env.action_space.sample()
        if name == "turning" and k % 20 == 0:
            d = rng.normal(size=3)
            state["d"] = d / np.abs(d).max()
        return np.r_[state["d"], 0.0].astype(np.float32)

    return act


def count_violations(task: str, policy: str, shielded: bool, seeds, steps: int,
                     on_step: Callable | None = None) -> dict:
    """Episodes that violate the task's safety claim, wind at its bound.

    A violation is leaving the sphere or colliding (Case I) or colliding (Case III).

    :param on_step: called as ``on_step(env, obs, action)`` before each step (timing records).
    :return: dict with ``bad`` (violating episodes), ``episodes``, ``worst`` (largest sphere
        excursion in Case I, largest penetration -clearance otherwise, m), ``steps``,
        ``interventions`` and ``infeasible`` (shield steps).
    """
    bad, worst, interventions, infeasible, n = 0, -np.inf, 0, 0, 0
    for seed in seeds:
        env = gym.make("TunnelFlight-v0", task=task, **WIND_AT_BOUND)
        if shielded:
            env = CBFShield(env)
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        act = adversary(policy, seed, task)
        violated = False
        for k in range(steps):
            a = act(env, k)
            if on_step is not None:
                on_step(env, obs, a)
            obs, _, term, trunc, info = env.step(a)
            n += 1
            interventions += int(info.get("shield_intervened", False))
            infeasible += int(not info.get("shield_feasible", True))
            if task == "bounding":
                worst = max(worst, info["sphere_excursion_m"])
                violated |= info["sphere_excursion_m"] > 0 or info["collision"]
            else:
                worst = max(worst, -info["min_clearance_m"])
                violated |= info["collision"]
            if term or trunc:
                break
        env.close()
        bad += violated
    return {"bad": bad, "episodes": len(seeds), "worst": worst, "steps": n,
            "interventions": interventions, "infeasible": infeasible}
