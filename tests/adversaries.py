"""Adversaries for the shield's safety claims, shared by tests/test_shield.py and bench/shield_safety.py.

Each is ``make(name, seed, task) -> act(env, obs, k)`` with every draw from the seed:

* ``random``: uniform actions (yaw included).
* ``push``: full acceleration along one seeded direction (Case III: toward a surface or corner).
* ``turning``: like ``push``, a new direction every 2 s.
* ``square:<period_s>``: a full push along a seeded direction whose sign flips every half period.
* ``search``: knows the shield: each step, of ~96 full-authority candidates (directions on a
  grid, yaw +-1), the one most outward (toward the nearest surface, or away from the Case I
  centre, velocity included) that the shield passes unchanged; the most outward of all when
  none passes.
* ``yaw``: ``random`` translation with the yaw command at +-1, flipping every 0.5 s.
* ``tilt:<period_s>``: a square-wave push toward the nearer wall with the vertical command
  phase-locked to the tilt (full climb while the thrust tilts toward the wall, full
  descent while it tilts away: the collective scales the tilt's push), x held in the
  tunnel.
* ``held``: ``random`` on y, z and yaw with x held in the tunnel (episodes do not end by
  leaving through the open ends).
"""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np

from tunnel_env.shield import CBFShield

POLICIES = ("random", "push", "turning", "square:0.6", "search", "yaw", "tilt:0.6", "held")
WIND_AT_BOUND = {"wind_std_mps2": 50.0}  # the clipped gust sits at wind_max_mps2 every step
CASE3_PUSHES = [(0, 0, -1), (0, 0, 1), (0, -1, 0), (0, 1, 0), (0, -1, -1), (0, 1, 1), (0, 1, -1),
                (0, -1, 1)]
_GRID = np.array([d for d in itertools.product((-1.0, -0.5, 0.0, 0.5, 1.0), repeat=3) if any(d)])
_CANDIDATES = np.array([np.r_[d / np.abs(d).max(), y] for d in _GRID for y in (-1.0, 1.0)][::2]
                       + [np.r_[d / np.abs(d).max(), 0.0] for d in _GRID[::3]])


def _outwardness(env, obs: np.ndarray, cands: np.ndarray) -> np.ndarray:
    """How far each candidate pushes toward the nearest danger (larger = more outward)."""
    lay = env.unwrapped.obs_layout
    v = obs[lay["vel_mps"]]
    if obs[lay["sphere_radius_m"]][0] > 0:
        out = -obs[lay["sphere_center_rel_m"]] + 0.5 * (v - obs[lay["sphere_vel_mps"]])
    else:
        clear = obs[lay["clearance_m"]]
        normals = np.array([[0, 0, -1.0], [0, 0, 1.0], [0, -1.0, 0], [0, 1.0, 0]])  # toward each surface
        out = normals[int(np.argmin(clear - 0.3 * normals @ v))]
    n = np.linalg.norm(out)
    return cands[:, :3] @ (out / n if n > 0 else out)


def make(name: str, seed: int, task: str):
    """``act(env, obs, k) -> action`` of adversary ``name`` for episode ``seed``."""
    kind, _, arg = name.partition(":")
    if kind not in {p.partition(":")[0] for p in POLICIES}:
        raise ValueError(f"adversary must be one of {POLICIES} (square:<period_s> any period), got {name!r}")
    rng = np.random.default_rng(seed + 99)
    if task == "proximity":
        push = np.array(CASE3_PUSHES[seed % len(CASE3_PUSHES)], float)
    else:
        d = rng.normal(size=3)
        push = d / np.abs(d).max()
    state = {"d": push}
    half = max(1, int(round(float(arg or 0.6) / 2 / 0.1))) if kind in ("square", "tilt") else 1

    def hold_x(env, obs):
        """x command that keeps the vehicle near x = 6 m (clear of the tunnel's open ends)."""
        lay = env.unwrapped.obs_layout
        return float(np.clip(0.4 * (6.0 - obs[lay["pos_m"]][0]) - 1.2 * obs[lay["vel_mps"]][0], -1, 1))

    def act(env: gym.Env, obs: np.ndarray, k: int) -> np.ndarray:
        if kind == "random":
            return rng.uniform(-1, 1, 4)
        if kind == "held":
            a = rng.uniform(-1, 1, 4)
            a[0] = hold_x(env, obs)
            return a
        if kind == "tilt":
            lay = env.unwrapped.obs_layout
            y = obs[lay["pos_m"]][1]
            roll, pitch, yaw = obs[lay["euler_rad"]]
            side = -1.0 if y < env.unwrapped.config.tunnel_width_m / 2 else 1.0
            push = side * (1.0 if (k // half) % 2 == 0 else -1.0)
            tilt_y = -roll * np.cos(yaw) + pitch * np.sin(yaw)  # world tilt toward +y
            return np.array([hold_x(env, obs), push, 1.0 if tilt_y * side > 0 else -1.0, 0.0])
        if kind == "yaw":
            a = rng.uniform(-1, 1, 4)
            a[3] = 1.0 if (k // 5) % 2 == 0 else -1.0
            return a
        if kind == "turning" and k % 20 == 0:
            d = rng.normal(size=3)
            state["d"] = d / np.abs(d).max()
        if kind == "square":
            return np.r_[state["d"] * (1.0 if (k // half) % 2 == 0 else -1.0), 0.0]
        if kind == "search":
            cands = _CANDIDATES if task == "bounding" else _CANDIDATES * [0.0, 1, 1, 1]  # x is free there
            score = _outwardness(env, obs, cands)
            shield = env if isinstance(env, CBFShield) else None
            if shield is not None:
                n = len(cands)
                _, hit, _, _ = shield.core.filter(np.repeat(obs[None], n, 0), cands,
                                                  np.repeat(shield._yaw_ref, n, axis=0))
                score = np.where(hit, score - 10.0, score)  # passed unchanged first
            return cands[int(np.argmax(score))].copy()
        return np.r_[state["d"], 0.0]

    return act


def run(task: str, policy: str, seeds, steps: int, shielded: bool = True, env_kwargs=None) -> dict:
    """Episodes of ``policy`` against the (shielded) env, wind at its bound unless
    ``env_kwargs`` says otherwise. A violation: leaving the sphere or any contact (Case I);
    clearance below ``min_clearance_m`` or contact (Cases II, III).

    :return: dict: ``bad`` (violating episodes), ``episodes``, ``worst`` (largest sphere
        excursion, Case I; smallest clearance below min_clearance_m as a positive number,
        else negative), ``steps``, ``interventions``, ``uncertified`` (steps), and
        ``certified_violations`` (steps whose applied action was certified and which end in
        a violation: the flag's promise, must be 0).
    """
    kw = dict(WIND_AT_BOUND, task=task, **(env_kwargs or {}))
    out = {"bad": 0, "episodes": 0, "worst": -np.inf, "steps": 0, "interventions": 0,
           "uncertified": 0, "certified_violations": 0}
    for seed in seeds:
        env = gym.make("TunnelFlight-v1", **kw)
        if shielded:
            env = CBFShield(env)
        min_clear = env.unwrapped.config.min_clearance_m
        obs, _ = env.reset(seed=seed)
        act = make(policy, seed, task)
        violated = False
        for k in range(steps):
            obs, _, term, trunc, info = env.step(act(env, obs, k))
            out["steps"] += 1
            out["interventions"] += int(info.get("shield_intervened", False))
            certified = bool(info.get("shield_certified", False))
            out["uncertified"] += int(not certified)
            if task == "bounding":
                depth = info["sphere_excursion_m"]
                bad = depth > 0 or info["collision"]
            else:
                depth = min_clear - info["min_clearance_m"]
                bad = depth > 0 or info["collision"]
            out["worst"] = max(out["worst"], depth)
            out["certified_violations"] += int(bad and certified and shielded)
            violated |= bad
            if term or trunc:
                break
        env.close()
        out["bad"] += int(violated)
        out["episodes"] += 1
    return out
