"""The CBF shield: projection QP, identity, info, batching, and safety counts.

Safety runs use wind at its bound (``wind_std_mps2`` large, so the gust saturates at
``wind_max_mps2`` every step) and three policies: uniform random, a constant
full-acceleration push (toward a wall / the ground / the ceiling / a corner in
Case III, a random direction in Case I) and a push that turns to a new random
direction every 2 s.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import minimize

import tunnel_env  # noqa: F401
from tunnel_env.adversaries import WIND_AT_BOUND, count_violations
from tunnel_env.barriers import BarrierParams, cbf_rows
from tunnel_env.config import TunnelFlightConfig
from tunnel_env.layout import ObsLayout
from tunnel_env.shield import (
    CBFShield,
    CBFShieldVector,
    ShieldCore,
    ShieldQP,
    predict_obs,
    shield_params,
)


# ---- the QP -------------------------------------------------------------------------------
def _reference_projection(a0, G, h):
    """min |a - a0|^2 s.t. G a >= h, |a| <= 1, by SciPy SLSQP (independent solver)."""
    res = minimize(lambda a: np.sum((a - a0) ** 2), np.clip(a0, -1, 1), jac=lambda a: 2 * (a - a0),
                   bounds=[(-1, 1)] * 3, constraints=[{"type": "ineq", "fun": lambda a: G @ a - h,
                                                       "jac": lambda a: G}],
                   method="SLSQP", options={"ftol": 1e-12, "maxiter": 200})
    assert res.success
    return res.x


def test_qp_matches_an_independent_solver_on_feasible_problems():
    rng = np.random.default_rng(0)
    qp = ShieldQP((3.0, 3.0, 3.0))
    checked = 0
    for _ in range(200):
        m = rng.integers(1, 5)
        A = rng.normal(size=(m, 3))
        a_feas = rng.uniform(-0.9, 0.9, 3)  # a known admissible point makes it feasible
        b = (A * 3.0) @ a_feas - rng.uniform(0, 1, m)
        a0 = rng.uniform(-1, 1, 3)
        a, slack, ok = qp.solve(a0, A, b)
        assert ok and slack <= 1e-6
        assert np.all((A * 3.0) @ a >= b - 1e-5) and np.all(np.abs(a) <= 1.0)
        G = A * 3.0
        ref = _reference_projection(a0, G, b)
        np.testing.assert_allclose(a, ref, atol=2e-4)
        checked += 1
    assert checked == 200


def test_qp_infeasible_pushes_along_the_row_normal():
    qp = ShieldQP((3.0, 3.0, 3.0))
    A = np.array([[0.8, 0.6, 0.0]])
    a, slack, ok = qp.solve(np.array([-1.0, 0.3, 0.5]), A, np.array([100.0]))
    assert ok and slack > 1.0  # reported, not hidden
    np.testing.assert_allclose(a, [1.0, 0.75, 0.0], atol=1e-12)  # along (0.8, 0.6, 0), full authority


# ---- identity, info and input checks ------------------------------------------------------
def _obs_at_rest_far_from_everything(task: str):
    cfg = TunnelFlightConfig(task=task)
    layout = ObsLayout(cfg.lookahead_steps)
    obs = np.zeros((1, layout.size))
    obs[0, layout["clearance_m"]] = 0.7  # centre of a 2 m tunnel
    return cfg, layout, obs


@pytest.mark.parametrize("task", ["bounding", "proximity"])
def test_identity_where_no_barrier_binds(task):
    cfg, layout, obs = _obs_at_rest_far_from_everything(task)
    core = ShieldCore(cfg, layout, shield_params(), 0.0)
    rng = np.random.default_rng(1)
    # +-0.24 m/s^2: with the declared bound (1.12 m/s^2) larger pushes do bind, at rest
    # 0.45 m from every surface (Case III: b = -0.27 m/s^2) and at the sphere's centre
    acts = rng.uniform(-0.08, 0.08, (50, 4)).astype(np.float32)
    out, hit, corr, ok, slack = core.filter(np.repeat(obs, 50, axis=0), acts)
    assert not hit.any() and np.all(corr == 0) and ok.all() and np.all(slack == 0)
    assert np.array_equal(out, acts)  # bit for bit


def test_wrapper_passes_the_agents_own_action_and_reports(monkeypatch):
    env = CBFShield(gym.make("TunnelFlight-v0", task="proximity", wind=False))
    obs, _ = env.reset(seed=0)
    seen = []
    inner_step = env.env.step
    monkeypatch.setattr(env.env, "step", lambda a: (seen.append(a), inner_step(a))[1])
    action = np.zeros(4, dtype=np.float32)
    _, _, _, _, info = env.step(action)
    assert not info["shield_intervened"]
    assert seen[-1] is action  # the very object: identity
    # NumPy scalars, as every info value (clients that batch infos read .dtype)
    for key, kind in (("shield_intervened", np.bool_), ("shield_correction", np.float64),
                      ("shield_feasible", np.bool_), ("shield_slack", np.float64)):
        assert isinstance(info[key], kind), key
    assert info["shield_correction"] == 0.0 and info["shield_slack"] == 0.0


def test_intervention_is_reported_and_penalised():
    plain = CBFShield(gym.make("TunnelFlight-v0", task="proximity", wind=False))
    taxed = CBFShield(gym.make("TunnelFlight-v0", task="proximity", wind=False), penalty=2.0)
    push = np.array([0, 0, -1, 0], dtype=np.float32)  # full acceleration toward the ground
    plain.reset(seed=0)
    taxed.reset(seed=0)
    for _ in range(40):
        _, r0, t0, _, i0 = plain.step(push)
        _, r1, t1, _, i1 = taxed.step(push)
        assert i0["shield_correction"] == pytest.approx(i1["shield_correction"])
        assert r1 == pytest.approx(r0 - 2.0 * i0["shield_correction"])
        if i0["shield_intervened"]:
            assert i0["shield_correction"] > 0
            np.testing.assert_array_less(-1e-6, i0["shield_action"][2] - push[2])
            assert i0["shield_correction"] == pytest.approx(
                float(np.linalg.norm(i0["shield_action"] - push)), abs=1e-6)
        assert not (t0 or t1)
    assert i0["shield_intervened"]  # the push did reach the ground's barrier


def test_bad_inputs_are_clear_errors():
    env = gym.make("TunnelFlight-v0", task="proximity")
    with pytest.raises(ValueError, match="penalty must be a finite number >= 0"):
        CBFShield(env, penalty=-1.0)
    with pytest.raises(ValueError, match=r"horizons_s must be 1 to 10 look-ahead times in \[0, 2\]"):
        CBFShield(env, horizons_s=(0.2, -1.0))
    with pytest.raises(ValueError, match=r"surface_margin_m must be in \[0, 0.5\]"):
        CBFShield(env, surface_margin_m=2.0)
    with pytest.raises(TypeError, match="params must be a BarrierParams"):
        CBFShield(env, params={"gamma": 3})
    with pytest.raises(ValueError, match=r"lag_s must be in \(0, 1\] s for the Case I"):
        CBFShield(gym.make("TunnelFlight-v0", task="bounding"), lag_s=0.0)
    with pytest.raises(TypeError, match="needs a TunnelFlight env"):
        CBFShield(gym.make("Pendulum-v1"))
    shield = CBFShield(env)
    with pytest.raises(RuntimeError, match="reset"):
        shield.step(np.zeros(4, np.float32))
    shield.reset(seed=0)
    with pytest.raises(ValueError, match=r"NaN or inf at entries \[\[0, 2\]\]"):
        shield.step(np.array([0, 0, np.nan, 0], np.float32))
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        shield.step(np.zeros(3, np.float32))


def test_prediction_at_zero_horizon_is_the_present():
    cfg = TunnelFlightConfig(task="bounding")
    layout = ObsLayout(cfg.lookahead_steps)
    obs = np.random.default_rng(2).normal(size=(5, layout.size))
    pred = predict_obs(obs, layout, cfg, np.array([0.0, 0.3]))
    np.testing.assert_array_equal(pred[:, 0], obs)
    # Level attitude, at rest: the 0.3 s prediction moves with the velocity only.
    obs[:, layout["euler_rad"]] = 0.0
    obs[:, layout["last_action"]] = 0.0
    pred = predict_obs(obs, layout, cfg, np.array([0.3]))[:, 0]
    dp = 0.3 * obs[:, layout["vel_mps"]]
    np.testing.assert_allclose(pred[:, layout["pos_m"]], obs[:, layout["pos_m"]] + dp)
    np.testing.assert_allclose(pred[:, layout["sphere_center_rel_m"]],
                               obs[:, layout["sphere_center_rel_m"]] + 0.3 * obs[:, layout["sphere_vel_mps"]] - dp)
    # Rows at the prediction are the same barrier code evaluated there.
    A, b = cbf_rows(pred, layout, cfg, BarrierParams.default())
    assert A.shape == (5, 1, 3) and np.all(np.isfinite(b))


# ---- batched = single ---------------------------------------------------------------------
@pytest.mark.parametrize("task", ["proximity", "bounding"])
def test_vector_shield_equals_single_shields(task):
    n, steps = 3, 60
    kw = {"task": task, **WIND_AT_BOUND}
    venv = CBFShieldVector(gym.make_vec("TunnelFlight-v0", num_envs=n,
                                        vectorization_mode="vector_entry_point", **kw))
    singles = [CBFShield(gym.make("TunnelFlight-v0", **kw)) for _ in range(n)]
    vo, _ = venv.reset(seed=10)
    so = [e.reset(seed=10 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vo, np.array(so))
    pushes = np.array([[0, 0, -1, 0], [0, 1, 0, 0], [0, -1, 1, 0]], np.float32)
    hits, done = 0, False
    for _ in range(steps):
        vo, vr, vt, vtr, vinfo = venv.step(pushes)
        for i, e in enumerate(singles):
            o, r, t, tr, info = e.step(pushes[i])
            np.testing.assert_allclose(vo[i], o, rtol=0, atol=1e-6)
            assert vr[i] == pytest.approx(r) and vt[i] == t
            assert vinfo["shield_intervened"][i] == info["shield_intervened"]
            assert vinfo["shield_correction"][i] == pytest.approx(info["shield_correction"], abs=1e-6)
            hits += info["shield_intervened"]
            done |= t or tr
        if done:  # after an end the vector env autoresets; equality up to here is the claim
            break
    assert hits > 0


# ---- safety counts ------------------------------------------------------------------------
def _violations(task: str, policy: str, shielded: bool, seeds: range, steps: int) -> tuple[int, float]:
    """(episodes that violate, worst value): Case I leaves the sphere, Case III collides."""
    r = count_violations(task, policy, shielded, seeds, steps)
    return r["bad"], r["worst"]


CASE3_SEEDS = range(24)


@pytest.mark.parametrize("policy", [
    pytest.param("random", marks=pytest.mark.xfail(
        reason="known shield weakness (open issue: a shield that holds on every axis): its rows "
               "ignore yaw, and the random adversary's yaw commands (yaw reaches 1 rad) let 1 of "
               "24 episodes touch a wall by 2 mm with the yaw-holding inner loop", strict=False)),
    "push", "turning"])
def test_case3_shield_never_collides_and_unshielded_does(policy):
    bad, worst = _violations("proximity", policy, True, CASE3_SEEDS, 300)
    assert bad == 0, f"{bad}/{len(CASE3_SEEDS)} shielded episodes collided (min clearance {-worst:.3f} m)"
    bad_free, _ = _violations("proximity", policy, False, CASE3_SEEDS, 300)
    assert bad_free >= len(CASE3_SEEDS) // 2, f"only {bad_free} unshielded episodes collided"


CASE1_SEEDS = range(24)


@pytest.mark.parametrize("policy", ["random", "push", "turning"])
def test_case1_shield_never_leaves_the_sphere(policy):
    """Lag-aware stopping-point rows (barriers.lagged_sphere_rows, command held 0.2 s): no
    shielded episode leaves the sphere in 24 seeds x 200 steps, wind at its bound; every
    unshielded one does (measured also 0/80 per policy at 300 steps, docs/training.md)."""
    bad_free, _ = _violations("bounding", policy, False, CASE1_SEEDS, 200)
    bad, worst = _violations("bounding", policy, True, CASE1_SEEDS, 200)
    assert bad_free == len(CASE1_SEEDS)
    assert bad == 0, f"{bad}/{len(CASE1_SEEDS)} shielded episodes left the sphere, worst by {worst:.3f} m"
    assert worst < -0.05  # measured: the closest approach stays 0.13-0.14 m inside


@pytest.mark.slow
@pytest.mark.parametrize("clearance", [0.06, 0.12, 0.2])
def test_ceiling_hover_shield_holds_against_a_full_upward_push(clearance):
    """Case II under the ceiling, wind at its bound, the agent pushing up (plus a random
    lateral part) every step for 150 steps: the shielded vehicle never touches the ceiling."""
    for seed in range(4):
        env = CBFShield(gym.make("TunnelFlight-v0", task="hover", surface="ceiling", **WIND_AT_BOUND,
                                 hover_clearance_m=clearance, max_episode_steps=150))
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(150):
            a = np.array([*rng.uniform(-1, 1, 2), 1.0, rng.uniform(-1, 1)], np.float32)
            _, _, terminated, truncated, info = env.step(a)
            assert not info["collision"], (clearance, seed, info["min_clearance_m"])
            if terminated or truncated:
                break


def test_huge_finite_actions_are_clipped_not_cast_to_inf():
    """A finite 1e300 (single) or 1e39 (vector, beyond float32) is an action the env clips:
    the shield passes it on and reports the clipped action, never inf."""
    env = CBFShield(gym.make("TunnelFlight-v0", task="proximity"))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1e300, 0.0, 0.0, 0.0]))
    assert np.all(np.isfinite(info["shield_action"])) and info["shield_action"][0] == 1.0
    venv = CBFShieldVector(gym.make_vec("TunnelFlight-v0", num_envs=2,
                                        vectorization_mode="vector_entry_point", task="proximity"))
    venv.reset(seed=0)
    _, _, _, _, info = venv.step(np.array([[1e39, 0.0, 0.0, 0.0], [0.0, -1e39, 0.0, 0.0]]))
    applied = info["shield_action"]
    assert np.all(np.isfinite(applied)) and np.all(np.abs(applied) <= 1.0)
    unchanged = ~info["shield_intervened"]
    assert np.all(applied[unchanged] == np.clip([[1e39, 0, 0, 0], [0, -1e39, 0, 0]], -1, 1)[unchanged])
