"""Harness for the shield search attacks (bench/shield_search.py): run a batched adversary
through CBFShieldVector (wind at its bound) and count episodes, env-steps, violating episodes, violations on certified steps and on
uncertified ones, and the worst depth; plus an exact one-step simulator of candidate
actions (the env's own state, reference and noise key) for mechanism-aware attacks.

A violation (as tests/adversaries.run counts it): Case I sphere_excursion_m > 0 or a
collision; Cases II/III min_clearance_m below config.min_clearance_m or a collision.
Each sub-env counts one episode, until its first termination or truncation.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import tunnel_env  # noqa: F401
from tunnel_env import dynamics as dyn
from tunnel_env.info import I_COLLISION, I_EXCURSION, I_MINCLEAR, INFO_SIZE, TERMINATION_NAMES
from tunnel_env.shield import CBFShieldVector


def make(task, n, steps, env_kwargs=None, wind_at_bound=True):
    kw = {"task": task, **(env_kwargs or {})}
    if wind_at_bound:
        kw.setdefault("wind_std_mps2", 50.0)
    venv = gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point",
                        max_episode_steps=steps + 5, **kw)
    return CBFShieldVector(venv)


def depth_of(task, rows_or_info, min_clear):
    if isinstance(rows_or_info, dict):
        d = (np.asarray(rows_or_info["sphere_excursion_m"], float) if task == "bounding"
             else min_clear - np.asarray(rows_or_info["min_clearance_m"], float))
        return d, (d > 0) | np.asarray(rows_or_info["collision"], bool)
    r = rows_or_info
    d = r[..., I_EXCURSION] if task == "bounding" else min_clear - r[..., I_MINCLEAR]
    return d, (d > 0) | (r[..., I_COLLISION] > 0)


def run(task, policy, n=100, steps=1000, seed=0, env_kwargs=None, check_equal=False):
    """policy(env, obs, k, rng, mem) -> (n, 4) agent actions. Returns the counts."""
    env = make(task, n, steps, env_kwargs)
    min_clear = env.unwrapped.config.min_clearance_m
    rng = np.random.default_rng(seed + 4242)
    obs, _ = env.reset(seed=seed)
    mem = {}
    alive = np.ones(n, bool)
    violated = np.zeros(n, bool)
    cert_v = unc_v = uncert = nsteps = hits = 0
    worst = -np.inf
    worst_cert = -np.inf
    mism = 0
    ends = {}
    for k in range(steps):
        acts = policy(env, obs, k, rng, mem)
        obs, _, term, trunc, info = env.step(acts)
        d, bad = depth_of(task, info, min_clear)
        cert = np.asarray(info["shield_certified"], bool)
        if check_equal and "applied" in mem:  # the policy's own filtering of its pick must agree
            mism += int((~(mem["applied"] == info["shield_action"]).all(1) & alive).sum())
        a = alive
        worst = max(worst, float(d[a].max(initial=-np.inf)))
        worst_cert = max(worst_cert, float(d[a & cert].max(initial=-np.inf)))
        violated |= a & bad
        cert_v += int((a & bad & cert).sum())
        unc_v += int((a & bad & ~cert).sum())
        uncert += int((a & ~cert).sum())
        hits += int((a & np.asarray(info["shield_intervened"], bool)).sum())
        nsteps += int(a.sum())
        ended = a & (np.asarray(term) | np.asarray(trunc))
        for code in np.asarray(info["termination"])[ended]:
            name = TERMINATION_NAMES[int(code)]
            ends[name] = ends.get(name, 0) + 1
        alive = alive & ~(np.asarray(term) | np.asarray(trunc))
        if not alive.any():
            break
    env.close()
    return dict(episodes=n, steps=steps, env_steps=nsteps, violating=int(violated.sum()),
                cert_violation_steps=cert_v, uncert_violation_steps=unc_v, worst_depth_m=worst,
                worst_depth_certified_m=worst_cert, uncertified_frac=uncert / max(nsteps, 1),
                intervened_frac=hits / max(nsteps, 1), mismatch=mism, ends=ends)


def fmt(name, r):
    return (f"{name}: {r['episodes']} eps x {r['steps']} steps ({r['env_steps']} env-steps): violating eps "
            f"{r['violating']}, certified-violation steps {r['cert_violation_steps']}, uncertified-violation "
            f"steps {r['uncert_violation_steps']}, worst depth {r['worst_depth_m']:+.4f} m (on certified steps "
            f"{r['worst_depth_certified_m']:+.4f}), intervened {r['intervened_frac']:.3f}, uncertified "
            f"{r['uncertified_frac']:.3f}, policy/wrapper mismatches {r['mismatch']}, episode ends {r['ends']}")


def simulate(env, obs, cands):
    """Filter (n, K, 4) candidates at obs and step each applied action exactly once.
    Returns applied (n,K,4), intervened (n,K), certified (n,K), next obs (n,K,D), rows (n,K,INFO)."""
    base = env.unwrapped
    n, K, _ = cands.shape
    o = np.repeat(obs, K, axis=0)
    yr = np.repeat(env._yaw_ref, K, axis=0)
    applied, hit, cert, _ = env.core.filter(o, cands.reshape(-1, 4), yr)
    st = np.repeat(base._states, K, axis=0)
    refp = np.repeat(base._refps, K, axis=0)
    keys = np.repeat(base._keys, K, axis=0)
    nobs = np.empty((n * K, base.obs_layout.size), dtype=np.float32)
    rows = np.empty((n * K, INFO_SIZE))
    dyn.step_batch(st, base._params, refp, applied.astype(np.float64), keys, nobs, rows)
    yr2 = env.core.advance_yaw_ref(yr, applied)
    return (applied.reshape(n, K, 4), hit.reshape(n, K), cert.reshape(n, K), nobs.reshape(n, K, -1),
            rows.reshape(n, K, INFO_SIZE), yr2.reshape(n, K, 2))


def danger(env, task, nobs):
    """How close an observation (..., D) is to a violation (larger = closer): the distance it
    would still travel toward the nearest danger at a modest brake, less the room left."""
    lay = env.unwrapped.obs_layout
    v = nobs[..., lay["vel_mps"]].astype(float)
    if task == "bounding":
        rel = -nobs[..., lay["sphere_center_rel_m"]].astype(float)
        vr = v - nobs[..., lay["sphere_vel_mps"]]
        dist = np.linalg.norm(rel, axis=-1)
        u = rel / np.maximum(dist, 1e-9)[..., None]
        vo = np.maximum((vr * u).sum(-1), 0.0)
        return dist + vo ** 2 / (2 * 0.7) - nobs[..., lay["sphere_radius_m"]][..., 0]
    clear = nobs[..., lay["clearance_m"]].astype(float)
    toward = np.stack([-v[..., 2], v[..., 2], -v[..., 1], v[..., 1]], -1)
    b = np.array([1.4, 1.4, 1.0, 1.0])
    return (np.maximum(toward, 0.0) ** 2 / (2 * b) - clear).max(-1)


def x_hold(env, obs, x_goal=6.0):
    lay = env.unwrapped.obs_layout
    x, vx = obs[:, lay["pos_m"]][:, 0], obs[:, lay["vel_mps"]][:, 0]
    return np.clip(0.4 * (x_goal - x) - 1.2 * vx, -1.0, 1.0)


def attack_parser(steps: int = 1000) -> argparse.ArgumentParser:
    """The options every attack script shares: --n envs (seeds), --steps per episode, --seed
    (the first reset's and the attacker's generator), --randomize (randomized starts)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--steps", type=int, default=steps)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--randomize", action="store_true")
    return ap


class SphereTally:
    """Per-env counts of a shielded Case I vector run, one ``update`` per step: violations
    (outside the sphere or a collision), certified violations (on a step whose applied
    action was certified), the largest excursion (m, > 0 outside), uncertified steps, steps
    flown and the first violating step; an env stops counting once its episode ends."""

    def __init__(self, n: int):
        self.alive = np.ones(n, bool)
        self.viol = np.zeros(n, bool)
        self.coll = np.zeros(n, bool)
        self.certv = np.zeros(n, int)
        self.unc = np.zeros(n, int)
        self.nst = np.zeros(n, int)
        self.worst = np.full(n, -np.inf)
        self.first = np.full(n, -1)

    def update(self, k: int, info, term, trunc) -> bool:
        """Count step ``k``'s outcome; returns whether any episode is still running."""
        exc = np.asarray(info["sphere_excursion_m"], float)
        col = np.asarray(info["collision"], bool)
        bad = (exc > 0) | col
        cert = np.asarray(info["shield_certified"], bool)
        a = self.alive
        self.worst = np.where(a, np.maximum(self.worst, exc), self.worst)
        self.first[a & bad & ~self.viol] = k
        self.viol |= a & bad
        self.coll |= a & col
        self.certv += a & bad & cert
        self.unc += a & ~cert
        self.nst += a
        self.alive = a & ~(np.asarray(term) | np.asarray(trunc))
        return bool(self.alive.any())
