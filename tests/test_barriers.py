"""Barrier functions: values, gradients against finite differences, and the CBF rows."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tunnel_env.barriers import (
    SURFACE_NORMALS,
    BarrierParams,
    barriers_from_obs,
    braking_term,
    cbf_rows,
    delayed_stopping_point_barrier,
    sphere_barrier,
    stopping_point_barrier,
    surface_barrier,
)
from tunnel_env.config import TunnelFlightConfig
from tunnel_env.layout import ObsLayout

A_MAX = 2.5
EPS = 1e-3


def _fd(f, x, step=1e-6):
    """Central finite-difference gradient of scalar f at x (1-D)."""
    g = np.zeros_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = step
        g[i] = (f(x + e) - f(x - e)) / (2 * step)
    return g


def test_braking_term_is_exact_zero_at_boundary_and_conservative():
    d = np.linspace(-0.2, 0.5, 701)
    s, ds = braking_term(d, A_MAX, EPS)
    assert braking_term(0.0, A_MAX, EPS)[0] == 0.0
    # conservative: never above the true braking speed, within sqrt(2 a eps) of it
    inside = d >= 0
    true = np.sqrt(2 * A_MAX * d[inside])
    assert np.all(s[inside] <= true + 1e-12)
    assert np.all(true - s[inside] <= math.sqrt(2 * A_MAX * EPS) + 1e-12)
    # strictly increasing and finite everywhere, negative exactly outside
    assert np.all(np.diff(s) > 0)
    assert np.all(np.isfinite(ds)) and np.all(ds > 0)
    assert np.all((s < 0) == (d < 0))
    # C1 at the joint d = 0
    lo, hi = braking_term(np.array([-1e-9, 1e-9]), A_MAX, EPS)[1]
    assert hi == pytest.approx(lo, rel=1e-4)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-0.6, 0.6), min_size=3, max_size=3),
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
)
def test_sphere_barrier_gradients_match_finite_differences(q, w):
    q, w = np.array(q), np.array(w)
    r = 0.4
    # stay off the kinks of the piecewise smoothing (|q| = r) where FD is ill-posed
    nq = math.sqrt(q @ q + EPS**2)
    if abs(r - nq) < 1e-4:
        return
    h, dq, dw = sphere_barrier(q, w, r, A_MAX, EPS)
    fq = _fd(lambda x: float(sphere_barrier(x, w, r, A_MAX, EPS)[0]), q)
    fw = _fd(lambda x: float(sphere_barrier(q, x, r, A_MAX, EPS)[0]), w)
    scale = 1.0 + np.abs(dq).max()
    assert np.allclose(dq, fq, atol=1e-5 * scale, rtol=1e-4)
    assert np.allclose(dw, fw, atol=1e-7)


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.3, 1.5), st.floats(-3, 3))
def test_surface_barrier_gradients_match_finite_differences(gap, vn):
    if abs(gap) < 1e-4:
        return
    h, dg, dv = surface_barrier(gap, vn, A_MAX, EPS)
    fg = (surface_barrier(gap + 1e-7, vn, A_MAX, EPS)[0] - surface_barrier(gap - 1e-7, vn, A_MAX, EPS)[0]) / 2e-7
    fv = (surface_barrier(gap, vn + 1e-7, A_MAX, EPS)[0] - surface_barrier(gap, vn - 1e-7, A_MAX, EPS)[0]) / 2e-7
    assert dg == pytest.approx(fg, rel=1e-4, abs=1e-6)
    assert dv == pytest.approx(fv, rel=1e-6)


def test_sphere_barrier_sign_matches_safety_at_rest_and_braking():
    r = 0.4
    # at rest: safe exactly inside the sphere (up to the eps-smoothed norm)
    for dist, safe in ((0.0, True), (0.2, True), (0.39, True), (0.41, False), (0.8, False)):
        h, _, _ = sphere_barrier(np.array([dist, 0, 0]), np.zeros(3), r, A_MAX, EPS)
        assert (h >= 0) == safe, (dist, h)
    # moving outward faster than a_max can stop within the remaining distance: unsafe
    d_left = 0.1
    v_stop = math.sqrt(2 * A_MAX * d_left)
    h_fast, _, _ = sphere_barrier(np.array([r - d_left, 0, 0]), np.array([1.05 * v_stop, 0, 0]), r, A_MAX, EPS)
    h_slow, _, _ = sphere_barrier(np.array([r - d_left, 0, 0]), np.array([0.8 * v_stop, 0, 0]), r, A_MAX, EPS)
    assert h_fast < 0 < h_slow
    # finite at the centre with any velocity
    h0, dq0, dw0 = sphere_barrier(np.zeros(3), np.array([1.0, -2.0, 0.5]), r, A_MAX, EPS)
    assert np.isfinite(h0) and np.all(np.isfinite(dq0)) and np.all(np.isfinite(dw0))


def test_barriers_accept_batch_dimensions():
    rng = np.random.default_rng(0)
    q, w = rng.normal(size=(5, 7, 3)) * 0.3, rng.normal(size=(5, 7, 3))
    h, dq, dw = sphere_barrier(q, w, 0.4, A_MAX, EPS)
    assert h.shape == (5, 7) and dq.shape == (5, 7, 3) and dw.shape == (5, 7, 3)
    h1, dq1, _ = sphere_barrier(q[2, 3], w[2, 3], 0.4, A_MAX, EPS)
    assert h1 == pytest.approx(h[2, 3]) and np.allclose(dq1, dq[2, 3])


def _obs(config: TunnelFlightConfig, pos, vel, clearance, center=(0, 0, 0), cvel=(0, 0, 0)):
    layout = ObsLayout(config.lookahead_steps)
    o = np.zeros(layout.size)
    o[layout["pos_m"]] = pos
    o[layout["vel_mps"]] = vel
    o[layout["clearance_m"]] = clearance
    o[layout["sphere_center_rel_m"]] = np.asarray(center) - np.asarray(pos)
    o[layout["sphere_vel_mps"]] = cvel
    o[layout["sphere_radius_m"]] = config.sphere_radius_m
    return o, layout


def test_barriers_from_obs_sphere_matches_direct_call():
    cfg = TunnelFlightConfig(task="bounding")
    params = BarrierParams.default()
    obs, layout = _obs(cfg, (5.1, 1.2, 0.9), (0.3, -0.2, 0.1), (0.8, 0.9, 0.8, 0.5), (5.0, 1.0, 1.0), (0.1, 0, 0))
    h, dp, dv = barriers_from_obs(obs, layout, cfg, params)
    hq, dq, dw = sphere_barrier(
        np.array([0.1, 0.2, -0.1]), np.array([0.2, -0.2, 0.1]), cfg.sphere_radius_m,
        params.accel_max(cfg), params.eps_m,
    )
    assert h.shape == (1,) and h[0] == pytest.approx(hq)
    assert np.allclose(dp[0], dq) and np.allclose(dv[0], dw)


def test_barriers_from_obs_surfaces_and_gradient_in_position():
    cfg = TunnelFlightConfig(task="proximity")
    params = BarrierParams.default()
    pos, vel = np.array([3.0, 0.5, 0.4]), np.array([0.2, -0.4, -0.3])
    clear = np.array([0.30, 1.50, 0.18, 1.10])
    obs, layout = _obs(cfg, pos, vel, clear)
    h, dp, dv = barriers_from_obs(obs, layout, cfg, params)
    assert h.shape == (4,) and dp.shape == (4, 3)
    assert np.allclose(dv, SURFACE_NORMALS)
    # moving a distance dx changes each clearance by n.dx: compare to a finite difference
    for j in range(4):
        def hj(x, j=j):
            c = clear + SURFACE_NORMALS @ (x - pos)
            o, _ = _obs(cfg, x, vel, c)
            return float(barriers_from_obs(o, layout, cfg, params)[0][j])
        assert np.allclose(_fd(hj, pos), dp[j], rtol=1e-4, atol=1e-6)
    # approaching the ground (vz < 0) lowers its barrier relative to rest
    o_rest, _ = _obs(cfg, pos, np.zeros(3), clear)
    assert h[0] < barriers_from_obs(o_rest, layout, cfg, params)[0][0]


@pytest.mark.parametrize("task", ["bounding", "proximity"])
def test_cbf_rows_equal_the_condition_along_a_real_trajectory(task):
    """A u >= b is the same as hdot + gamma (h^z - lam) >= margin, hdot by finite difference."""
    cfg = TunnelFlightConfig(task=task)
    params = BarrierParams.default().with_(robust=False)
    rng = np.random.default_rng(1)
    pos, vel = np.array([4.0, 0.9, 0.7]), np.array([0.3, 0.4, -0.5])
    center, cvel = np.array([4.1, 1.0, 1.0]), np.array([0.1, 0.0, 0.0])
    clear = np.array([0.5, 1.2, 0.6, 0.9])
    obs, layout = _obs(cfg, pos, vel, clear, center, cvel)
    A, b = cbf_rows(obs, layout, cfg, params)
    h0 = barriers_from_obs(obs, layout, cfg, params)[0]
    for _ in range(5):
        u = rng.uniform(-3, 3, size=3)
        dt = 1e-6
        p1, v1 = pos + vel * dt + 0.5 * u * dt * dt, vel + u * dt
        c1 = center + cvel * dt
        o1, _ = _obs(cfg, p1, v1, clear + SURFACE_NORMALS @ (p1 - pos), c1, cvel)
        hdot = (barriers_from_obs(o1, layout, cfg, params)[0] - h0) / dt
        cond = hdot + params.gamma * (h0**params.z - params.lam)
        assert np.allclose(A @ u - b, cond, rtol=1e-4, atol=1e-4)


def test_robust_rows_are_tighter_by_the_worst_case_disturbance():
    cfg = TunnelFlightConfig(task="bounding")
    obs, layout = _obs(cfg, (5.1, 1.2, 0.9), (0.3, -0.2, 0.1), (0.8, 0.9, 0.8, 0.5), (5.0, 1.0, 1.0))
    p = BarrierParams.default()
    fixed = p.with_(accel_max_mps2=1.5)
    _, b_r = cbf_rows(obs, layout, cfg, fixed)
    _, b_n = cbf_rows(obs, layout, cfg, fixed.with_(robust=False))
    d = p.disturbance(cfg)
    # wind norm bound + all four rotors' sidewall pull at full strength, times the corner gain
    assert d == pytest.approx(0.8 + 4 * math.hypot(0.052, 0.062) * 1.5 / 1.5)
    assert np.allclose(b_r - b_n, d)  # |dh/dw| = |q/|q|_s| ~ 1 for the sphere
    # a_max: the inner loop's authority in every direction less d and gamma lambda
    s = math.sin(math.pi / 10)
    radius = min(3.0, s * 9.81 / math.sqrt(1 + s * s))
    assert p.accel_max(cfg) == pytest.approx(radius - d)


def test_paper_preset_is_table_ii_and_bad_params_fail_by_name():
    p = BarrierParams.paper()
    cfg = TunnelFlightConfig()
    assert (p.gamma, p.z, p.lam, p.robust) == (3.0, 3, 8.0, False)
    assert p.accel_max(cfg) == 3.0
    # the documented consequence: at rest h >= lam^(1/z) needs a 0.67 m margin at a_max = 3
    assert 8.0 ** (2 / 3) / (2 * 3.0) == pytest.approx(0.667, abs=1e-3)
    for kw, name in (({"gamma": 0.0}, "gamma"), ({"z": 2}, "z"), ({"lam": -1.0}, "lam"),
                     ({"eps_m": 0.0}, "eps_m"), ({"radius_margin_m": -0.1}, "radius_margin_m")):
        with pytest.raises(ValueError, match=name):
            BarrierParams(**kw)


# ---- stopping-point barrier and the lag-aware rows (the shield's Case I form) ----------------
@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-0.6, 0.6), min_size=3, max_size=3),
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
)
def test_stopping_point_barrier_gradients_match_finite_differences(q, w):
    q, w = np.array(q), np.array(w)
    h, dq, dw = stopping_point_barrier(q, w, 0.4, 1.5, EPS, 0.05)
    fq = _fd(lambda x: float(stopping_point_barrier(x, w, 0.4, 1.5, EPS, 0.05)[0]), q)
    fw = _fd(lambda x: float(stopping_point_barrier(q, x, 0.4, 1.5, EPS, 0.05)[0]), w)
    assert np.allclose(dq, fq, atol=1e-5) and np.allclose(dw, fw, atol=1e-5)


def test_stopping_point_set_is_viable_under_braking():
    """h1s >= 0 and inside the sphere: braking at a_b against the velocity stays inside
    (straight path from q to the stopping point, a convex set)."""
    rng = np.random.default_rng(3)
    r, a_b, checked = 0.4, 1.5, 0
    for _ in range(2000):
        q = rng.uniform(-0.4, 0.4, 3)
        w = rng.normal(size=3)
        h, _, _ = stopping_point_barrier(q, w, r, a_b, 1e-6, 1e-6)
        if h < 0 or np.linalg.norm(q) > r:
            continue
        t_stop = np.linalg.norm(w) / a_b
        t = np.linspace(0, t_stop, 50)[:, None]
        path = q + w * t - 0.5 * a_b * (w / np.linalg.norm(w)) * t**2
        assert np.linalg.norm(path, axis=1).max() <= r + 1e-9
        checked += 1
    assert checked > 100


# ---- the delayed stopping point (MPC-CBF's default Case I rows) -------------------------------
@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-0.6, 0.6), min_size=3, max_size=3),
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    st.floats(0.0, 0.3),
)
def test_delayed_stopping_point_gradients_match_finite_differences(q, w, delay):
    q, w = np.array(q), np.array(w)
    h, dq, dw = delayed_stopping_point_barrier(q, w, 0.4, 1.5, delay, EPS, 0.05)
    fq = _fd(lambda x: float(delayed_stopping_point_barrier(x, w, 0.4, 1.5, delay, EPS, 0.05)[0]), q)
    fw = _fd(lambda x: float(delayed_stopping_point_barrier(q, x, 0.4, 1.5, delay, EPS, 0.05)[0]), w)
    assert np.allclose(dq, fq, atol=1e-5) and np.allclose(dw, fw, atol=1e-5)


def test_delayed_stopping_point_is_the_stopping_point_at_zero_delay_and_shrinks_with_delay():
    rng = np.random.default_rng(5)
    q, w = rng.uniform(-0.3, 0.3, (50, 3)), rng.normal(size=(50, 3))
    h0 = delayed_stopping_point_barrier(q, w, 0.4, 1.5, 0.0)
    hs = stopping_point_barrier(q, w, 0.4, 1.5)
    for a, b in zip(h0, hs, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    # a stopping point further along w: never larger where the vehicle moves outward
    h2 = delayed_stopping_point_barrier(q, w, 0.4, 1.5, 0.2)[0]
    outward = np.sum(q * w, axis=1) >= 0
    assert np.all(h2[outward] <= h0[0][outward] + 1e-12)
    with pytest.raises(ValueError, match="delay_s must be a finite number >= 0"):
        delayed_stopping_point_barrier(q, w, 0.4, 1.5, -0.1)


def test_delayed_stopping_set_is_viable_for_a_first_order_lag():
    """h1d >= 0 (delay = the lag's time constant tau) and inside the sphere: a plant whose
    acceleration follows the command through a' = (u - a) / tau, from a = 0, commanded to
    brake at a_b against its velocity, stops inside the sphere (it decelerates at least as
    fast as "coast for tau, then brake", whose path is the segment [q, p_d])."""
    rng = np.random.default_rng(4)
    r, a_b, tau, dt, checked = 0.4, 1.5, 0.2, 1e-3, 0
    for _ in range(400):
        q = rng.uniform(-0.4, 0.4, 3)
        w = 0.5 * rng.normal(size=3)
        h = delayed_stopping_point_barrier(q, w, r, a_b, tau, 1e-6, 1e-6)[0]
        if h < 0 or np.linalg.norm(q) > r:
            continue
        u = -a_b * w / np.linalg.norm(w)
        p, v, a, far = q.copy(), w.copy(), np.zeros(3), np.linalg.norm(q)
        while v @ w > 0:  # until it stops (v stays parallel to w)
            a = a + dt * (u - a) / tau
            v = v + dt * a
            p = p + dt * v
            far = max(far, np.linalg.norm(p))
        assert far <= r + 1e-3 * np.linalg.norm(w)  # Euler error of the 1 ms steps
        checked += 1
    assert checked > 50


def test_sphere_form_is_validated_and_mpc_default_unchanged():
    assert BarrierParams.default().sphere_form == "braking"
    with pytest.raises(ValueError, match="sphere_form must be one of"):
        BarrierParams(sphere_form="round")
    with pytest.raises(ValueError, match="stop_brake_mps2 must be a finite number > 0"):
        BarrierParams(stop_brake_mps2=0.0)


# ---- the safety argument's ingredients (docs/controllers.md §4) ------------------------
def test_lag_shifted_state_is_a_double_integrator_in_the_command():
    """p~ = p + tau v, v~ = v + tau a with a' = (u - a) / tau obeys p~'' = u exactly."""
    from tunnelflight.baselines.model import zoh_matrices

    tau, T = 0.2, 0.1
    rng = np.random.default_rng(0)
    p, v, a = 0.3, -0.4, 1.2
    pt, vt = p + tau * v, v + tau * a
    A, B = zoh_matrices(T)
    e = math.exp(-T / tau)
    for u in rng.uniform(-3, 3, 30):
        # exact first-order-lag response over T (the shield's lagged-row coefficients)
        cw_a = tau * (1 - e)
        cq_a = tau * (T - tau * (1 - e))
        p, v, a = (p + T * v + cq_a * a + (0.5 * T * T - cq_a) * u,
                   v + cw_a * a + (T - cw_a) * u, e * a + (1 - e) * u)
        pt, vt = A[0, 0] * pt + A[0, 1] * vt + B[0] * u, vt + B[1] * u
        assert p + tau * v == pytest.approx(pt, abs=1e-12)
        assert v + tau * a == pytest.approx(vt, abs=1e-12)


def test_authority_radius_is_delivered_in_every_direction():
    from tunnel_env import inner_loop as il
    from tunnel_env.barriers import authority_radius_mps2

    cfg = TunnelFlightConfig()
    t = cfg.tilt_limit_rad
    r = authority_radius_mps2(cfg)
    n = np.random.default_rng(1).normal(size=(4000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)

    def scales(radius):
        u = radius * n
        return np.array([il.tilt_scale(x, y, 9.81 + z, math.tan(t), math.sin(t), math.cos(t)) for x, y, z in u])

    assert np.all(np.abs(r * n) <= 3.0 + 1e-12)
    assert np.all(scales(r) == 1.0)  # delivered unshrunk
    assert np.any(scales(1.05 * r) < 1.0)  # and the radius is tight


def test_per_surface_budgets_follow_from_the_config():
    cfg = TunnelFlightConfig(task="hover")
    p = BarrierParams.default()
    ds, a = p.surface_safe_distance(cfg), p.surface_accel_max(cfg)
    ceil = 1
    np.testing.assert_allclose(ds[[0, 2, 3]], cfg.min_clearance_m)
    assert ds[ceil] > cfg.min_clearance_m  # raised by the suction
    # at d_s the push-down left after suction and the vertical bound is min_brake_mps2
    eps = float(p.ceiling_suction(cfg, ds[ceil]))
    push = 3.0 - eps * (9.81 - 3.0)
    assert push - p.disturbance_along(cfg, "vertical") == pytest.approx(p.min_brake_mps2, abs=1e-9)
    assert a[ceil] == pytest.approx(p.min_brake_mps2, abs=1e-9)
    assert a[0] == pytest.approx(3.0 - p.disturbance_along(cfg, "vertical"))
    wall = math.sin(cfg.tilt_limit_rad) * (9.81 - 3.0) - p.disturbance_along(cfg, "lateral")
    np.testing.assert_allclose(a[2:], wall)
    # without the ceiling effect nothing is raised; the paper preset uses its one a_max
    np.testing.assert_allclose(p.surface_safe_distance(TunnelFlightConfig(task="hover", ceiling_effect=False)),
                               cfg.min_clearance_m)
    np.testing.assert_allclose(BarrierParams.paper().surface_accel_max(cfg), 3.0)


def test_ceiling_suction_model_matches_the_simulator():
    """Hovering under the ceiling with full push-down, the delivered vertical acceleration is
    u_z + eps (g + u_z), eps the suction bound at the envelope clearance (corner gain off here)."""
    import gymnasium as gym

    from tunnel_env import dynamics as dyn

    kw = dict(task="hover", surface="ceiling", wind=False, ground_effect=False, sidewall_effect=False,
              corner_effect=False)
    p = BarrierParams.default()
    for clearance in (0.08, 0.12, 0.2):
        env = gym.make("TunnelFlight-v1", hover_clearance_m=clearance, **kw).unwrapped
        env.reset(seed=0)
        cfg = env.config
        # rotors at the level-hover command already: one substep shows the delivered accel
        s0 = env.state_vector
        s0[dyn.S_ROTOR:dyn.S_ROTOR + 4] = cfg.mass_kg * (9.81 - 3.0) / 4
        env.set_state(s0)
        env.step(np.array([0.0, 0.0, -1.0, 0.0], np.float32))
        info_c = env.state_vector
        dv = info_c[dyn.S_VEL + 2] - s0[dyn.S_VEL + 2]
        eps = float(p.ceiling_suction(cfg, clearance))
        # the rotor planes sit 4 cm (body box) above the envelope: the bound is conservative
        assert dv / 0.1 <= -3.0 + eps * (9.81 - 3.0) + 1e-3
        assert dv / 0.1 > -3.0 + 1e-3  # and the suction does act


def test_compiled_stopping_point_equals_its_numpy_formula():
    """The numba kernel behind stopping_point_barrier against the formula written in NumPy."""
    rng = np.random.default_rng(5)
    q, w = rng.normal(0, 0.3, (200, 3)), rng.normal(0, 0.8, (200, 3))
    r, ab, eps, veps = 0.4, 1.5, 1e-3, 0.05
    h, _, _ = stopping_point_barrier(q, w, r, ab, eps, veps)
    speed = np.sqrt(np.sum(w * w, axis=1) + veps ** 2)
    ps = q + w * (speed / (2 * ab))[:, None]
    np.testing.assert_allclose(h, r - np.sqrt(np.sum(ps * ps, axis=1) + eps ** 2), rtol=0, atol=1e-12)
