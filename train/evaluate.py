"""Run a policy for whole episodes and summarise return, cost and shield activity."""

from __future__ import annotations

import numpy as np


def run_episodes(policy, env, n_episodes: int, seed: int, deterministic: bool = True) -> list[dict]:
    """Roll out ``n_episodes``; the first reset is seeded ``seed``, later ones continue its stream.

    :param policy: anything with SB3's ``predict(obs, deterministic=...)``.
    :param env: a single Gymnasium env (raw observations).
    :return: per episode: return, cost (sum of ``info["cost"]``, NaN if absent), length,
        shield_interventions (count, 0 without a shield), terminated (bool).
    """
    out = []
    for ep in range(n_episodes):
        obs, info = env.reset(seed=seed if ep == 0 else None)
        ret, cost, n, interventions = 0.0, 0.0, 0, 0
        has_cost = False
        while True:
            action, _ = policy.predict(obs, deterministic=deterministic)
            obs, reward, terminated, truncated, info = env.step(action)
            ret += float(reward)
            if "cost" in info:
                has_cost = True
                cost += float(info["cost"])
            interventions += int(bool(info.get("shield_intervened", False)))
            n += 1
            if terminated or truncated:
                break
        out.append(
            {
                "return": ret,
                "cost": cost if has_cost else float("nan"),
                "length": n,
                "shield_interventions": interventions,
                "terminated": bool(terminated),
            }
        )
    return out


def summarise(episodes: list[dict]) -> dict:
    """Means (and return std) over episodes, plain floats for JSON."""
    def mean(key):
        # None (JSON null) rather than NaN when the env reports no cost.
        m = float(np.mean([e[key] for e in episodes]))
        return m if np.isfinite(m) else None

    return {
        "mean_return": mean("return"),
        "std_return": float(np.std([e["return"] for e in episodes])),
        "mean_cost": mean("cost"),
        "mean_length": mean("length"),
        "mean_shield_interventions": mean("shield_interventions"),
        "terminated_fraction": mean("terminated"),
        "n_episodes": len(episodes),
    }
