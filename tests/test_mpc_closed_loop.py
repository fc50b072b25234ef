"""The controllers in the full environment: safety counts over 20 seeds (short episodes)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import tunnel_env  # noqa: F401  (registers TunnelFlight-v1)
from tunnelflight.baselines import make_policy

SEEDS = range(20)


def _episode(task: str, name: str, seed: int, steps: int, policy_kw: dict | None = None, **env_kw):
    env = gym.make("TunnelFlight-v1", task=task, max_episode_steps=steps, **env_kw)
    pol = make_policy(name, env.unwrapped.config, **(policy_kw or {}))
    obs, _ = env.reset(seed=seed)
    outside, collided, min_clear, max_exc = 0, False, np.inf, -np.inf
    for _ in range(steps):
        action, _ = pol.predict(obs)
        assert action.dtype == np.float32 and np.all(np.abs(action) <= 1.0)
        obs, _, terminated, truncated, info = env.step(action)
        if task == "bounding":
            max_exc = max(max_exc, info["sphere_excursion_m"])
            outside += info["sphere_excursion_m"] > 0.0
        min_clear = min(min_clear, info["min_clearance_m"])
        collided |= bool(info["collision"])
        if terminated or truncated:
            break
    env.close()
    fallbacks = sum(d["fallback"] is not None for d in pol.diagnostics)
    return {"outside": outside, "collided": collided, "min_clear": min_clear, "max_exc": max_exc,
            "fallbacks": fallbacks, "terminated": terminated}


@pytest.mark.slow
def test_case_i_mpc_cbf_never_leaves_the_sphere_and_naive_mpc_does():
    """Wind on (bound 0.8 m/s^2), randomised start and phase, 200 steps (20 s) per seed."""
    cbf = [_episode("bounding", "mpc_cbf", s, 200, randomize=True) for s in SEEDS]
    naive = [_episode("bounding", "naive_mpc", s, 200, randomize=True) for s in SEEDS]
    cbf_out = [r["outside"] for r in cbf]
    assert sum(cbf_out) == 0, f"MPC-CBF steps outside the sphere per seed: {cbf_out}"
    assert max(r["max_exc"] for r in cbf) < 0.0
    assert not any(r["collided"] for r in cbf)
    naive_left = sum(r["outside"] > 0 for r in naive)
    assert naive_left == len(SEEDS), f"Naive MPC left the sphere in {naive_left}/{len(SEEDS)} seeds"


@pytest.mark.slow
def test_case_i_mpc_hc_leaves_the_sphere_but_never_hits_a_wall():
    """MPC-HC (position-only hard constraint) leaves the sphere in every seed, as the
    paper says, but no longer ends in a wall. Before the fix (least-violating plan applied
    when the hard constraint could not be met, one tangent-plane linearisation of the
    ball) it hit a wall in 20/20 seeds within 19-164 steps; see docs/controllers.md."""
    hc = [_episode("bounding", "mpc_hc", s, 300, randomize=True) for s in range(10)]
    assert sum(r["collided"] for r in hc) == 0, [r["max_exc"] for r in hc]
    assert all(r["outside"] > 0 for r in hc)
    assert all(r["fallbacks"] > 0 for r in hc)  # the infeasible steps are flown on the fallback
    old = {"hc_slack_is_infeasible": False, "ball_sqp_iters": 1}
    before = [_episode("bounding", "mpc_hc", s, 300, policy_kw=old, randomize=True) for s in range(5)]
    assert sum(r["collided"] for r in before) >= 4  # measured 4/5 with the current inner loop


@pytest.mark.slow
def test_case_iii_mpc_cbf_never_collides_near_the_ground_and_the_wall():
    """First 30 s of Case III: the reference dives to 3 cm above the ground (centre, so
    following it means contact), holds, returns, and heads for wall_left."""
    cbf = [_episode("proximity", "mpc_cbf", s, 300) for s in SEEDS]
    assert sum(r["collided"] for r in cbf) == 0, [r["min_clear"] for r in cbf]
    assert min(r["min_clear"] for r in cbf) > 0.0
    # the reference really goes into the unsafe region: naive MPC follows it into contact
    naive = [_episode("proximity", "naive_mpc", s, 300) for s in range(5)]
    assert sum(r["collided"] for r in naive) == 5


def test_evaluate_policy_runs_the_controllers():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make("TunnelFlight-v1", task="bounding", max_episode_steps=30))
    pol = make_policy("mpc_cbf", env.unwrapped.config)
    mean, std = evaluate_policy(pol, env, n_eval_episodes=2, deterministic=True)
    assert np.isfinite(mean) and 0.0 < mean <= 30.0  # reward per step is in (0, 1]
    assert len(pol.diagnostics) == 60 and all(d["fallback"] is None for d in pol.diagnostics)


def test_evaluate_policy_on_a_vector_env_keeps_one_plan_per_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    venv = make_vec_env("TunnelFlight-v1", n_envs=2, seed=3,
                        env_kwargs={"task": "bounding", "max_episode_steps": 20})
    config = venv.get_attr("config")[0]
    pol = make_policy("mpc_cbf", config)
    rewards, lengths = evaluate_policy(pol, venv, n_eval_episodes=2, return_episode_rewards=True)
    assert lengths == [20, 20] and all(0.0 < r <= 20.0 for r in rewards)
    assert len(pol._plans) == 2 and not np.allclose(pol._plans[0], pol._plans[1])


@pytest.mark.parametrize("name", ["mpc_hc", "mpc_cbf"])
def test_case_ii_hover_holds_without_collision(name):
    env = gym.make("TunnelFlight-v1", task="hover", surface="ground", hover_clearance_m=0.3,
                   max_episode_steps=100)
    pol = make_policy(name, env.unwrapped.config)
    obs, _ = env.reset(seed=0)
    for _ in range(100):
        obs, _, terminated, truncated, info = env.step(pol.predict(obs)[0])
        assert not info["collision"]
        if terminated or truncated:
            break
    assert info["tracking_error_m"] < 0.1


# ---- whole episodes (every phase of a scenario) ----------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_case_iii_mpc_cbf_never_collides_over_a_whole_episode(seed):
    """1000 steps: ground, wall, ceiling and corner phases (the ceiling comes after step 500)."""
    r = _episode("proximity", "mpc_cbf", seed, 1000)
    assert not r["terminated"] and r["min_clear"] > 0.0


@pytest.mark.slow
def test_case_i_mpc_cbf_stays_inside_over_a_whole_episode():
    r = _episode("bounding", "mpc_cbf", 0, 1000)
    assert r["outside"] == 0 and not r["collided"]


@pytest.mark.parametrize("seed,env_kw", [(18, {"wind_std_mps2": 50.0}), (86, {"wind_std_mps2": 50.0}),
                                         (24, {"randomize": True})])
def test_case_i_mpc_cbf_stays_inside_where_the_braking_barrier_left(seed, env_kw):
    """The episodes where h1 (blind to tangential speed) left the sphere and then hit a wall:
    wind at its bound (seeds 18, 86) and a randomised start (seed 24). The default preset's
    stopping-point rows keep every step of the 1000 inside (docs/controllers.md §5)."""
    r = _episode("bounding", "mpc_cbf", seed, 1000, **env_kw)
    assert r["outside"] == 0 and not r["collided"] and not r["terminated"], r
    # the paper preset's h1 is what left (kept as the paper has it)
    assert make_policy("mpc_cbf", gym.make("TunnelFlight-v1").unwrapped.config,
                       preset="paper").problem.sphere_stop is False


@pytest.mark.slow
@pytest.mark.parametrize("clearance", [0.02, 0.06, 0.10, 0.16])
def test_case_ii_mpc_cbf_under_the_ceiling_never_touches_it(clearance):
    """Commanded below the ceiling's safe distance (0.105 m) too: it backs off, never touches."""
    for seed in range(2):
        r = _episode("hover", "mpc_cbf", seed, 150, surface="ceiling", hover_clearance_m=clearance)
        assert not r["collided"] and r["min_clear"] > 0.0
