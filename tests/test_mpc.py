"""MPC controllers on their own model: model, cost, rows, QP vs SLSQP, safety, fallback."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tunnel_env.barriers import delayed_stopping_point_barrier, sphere_barrier, surface_barrier
from tunnel_env.config import TunnelFlightConfig
from tunnel_env.layout import ObsLayout
from tunnelflight.baselines import make_policy
from tunnelflight.baselines.model import condensed_matrices, simulate
from tunnelflight.baselines.model_sim import level_clearance, make_obs, step
from tunnelflight.baselines.presets import get_preset
from tunnelflight.baselines.problem import MPCProblem

DT = 0.1
CFG_I = TunnelFlightConfig(task="bounding")
CFG_III = TunnelFlightConfig(task="proximity")
CENTER = np.array([5.0, 1.0, 1.0])
CVEL = np.array([0.1, 0.0, 0.0])


def _bounding_obs(cfg, x, t=0.0, amp=0.6):
    L = ObsLayout(cfg.lookahead_steps)
    ts = t + DT * np.arange(cfg.lookahead_steps + 1)
    c = CENTER + CVEL * t
    ref = CENTER + CVEL * ts[:, None] + amp * np.sin(2 * np.pi * ts[:, None] / np.array([20.0, 13.0, 17.0]))
    return make_obs(cfg, L, x, ref, c, CVEL).astype(float)


def _state(p, v=(0, 0, 0), yaw=0.0, yaw_rate=0.0):
    return np.concatenate([p, v, [yaw, yaw_rate]]).astype(float)


def test_condensed_prediction_equals_exact_zoh_rollout():
    rng = np.random.default_rng(0)
    N = 12
    Gp, Gv = condensed_matrices(N, DT)
    x0 = rng.normal(size=8)
    U = rng.uniform(-3, 3, size=(N, 4))
    xs = simulate(x0, U, DT)
    for a, (ip, iv) in enumerate([(0, 3), (1, 4), (2, 5), (6, 7)]):
        t = DT * np.arange(N + 1)
        assert np.allclose(x0[ip] + t * x0[iv] + Gp @ U[:, a], xs[:, ip], atol=1e-12)
        assert np.allclose(x0[iv] + Gv @ U[:, a], xs[:, iv], atol=1e-12)
    # exact ZOH: constant acceleration a over t gives p = v t + a t^2 / 2
    x1 = simulate(np.zeros(8), np.array([[2.0, 0, 0, 0]]), DT)[1]
    assert x1[0] == pytest.approx(0.5 * 2.0 * DT**2) and x1[3] == pytest.approx(2.0 * DT)


def test_quadratic_cost_equals_the_paper_sums():
    params = get_preset("default", w_input=0.01)
    pr = MPCProblem(CFG_I, params, "naive_mpc")
    x0 = _state([5.1, 0.9, 1.05], [0.2, -0.1, 0.3], 0.1, -0.2)
    obs = _bounding_obs(CFG_I, x0, t=1.3)
    pr.set_state(obs)
    rng = np.random.default_rng(1)
    U = rng.uniform(-3, 3, size=pr.nu)
    J, g = pr.cost(U)
    # direct evaluation on the exact rollout, terms of g1 + g2 and the regularisation
    L = pr.layout
    ref = L.ref_rel(obs)[: pr.N + 1] + x0[:3]
    Um = U.reshape(4, pr.N).T
    xs = simulate(x0, Um, DT)
    u_prev = obs[L["last_action"]] * np.array(CFG_I.accel_limits)
    ref_err = np.sum((xs[1:, :3] - ref[1:]) ** 2, axis=1)
    vel = np.sum(xs[1:, 3:6] ** 2, axis=1)
    direct = 10 * ref_err[:-1].sum() + 50 * ref_err[-1] + 2 * vel[:-1].sum() + 10 * vel[-1]
    direct += np.sum(xs[1:, 6] ** 2) * params.w_yaw + np.sum(xs[1:, 7] ** 2) * params.w_yaw_rate
    direct += params.w_input * np.sum(U**2)
    du = np.diff(np.vstack([u_prev[:3], Um[:, :3]]), axis=0)
    direct += params.w_input_rate * np.sum(du**2)
    assert J == pytest.approx(direct, rel=1e-7)  # obs is float32
    # gradient by finite differences
    e = np.zeros_like(U)
    e[7] = 1e-6
    assert g[7] == pytest.approx((pr.cost(U + e)[0] - pr.cost(U - e)[0]) / 2e-6, rel=1e-5)


@pytest.mark.parametrize("controller,cfg", [("mpc_cbf", CFG_I), ("mpc_hc", CFG_I),
                                            ("mpc_cbf", CFG_III), ("mpc_hc", CFG_III)])
def test_safety_row_jacobian_matches_finite_differences(controller, cfg):
    pr = MPCProblem(cfg, get_preset("default"), controller)
    x0 = _state([5.2, 0.6, 0.5], [0.3, -0.4, -0.2])
    obs = _bounding_obs(cfg, x0) if cfg.task == "bounding" else _bounding_obs(cfg, x0)
    rng = np.random.default_rng(2)
    U = rng.uniform(-1, 1, size=pr.nu)
    pr.set_state(obs, U)
    c, J = pr.rows(U)
    assert c.shape == (pr.n_rows,) and J.shape == (pr.n_rows, pr.nu)
    for k in rng.choice(3 * pr.N, size=8, replace=False):
        e = np.zeros_like(U)
        e[k] = 1e-6
        fd = (pr.rows(U + e)[0] - pr.rows(U - e)[0]) / 2e-6
        assert np.allclose(J[:, k], fd, rtol=1e-4, atol=1e-5 * (1 + np.abs(J[:, k]).max()))


@pytest.mark.parametrize("form", ["stopping", "braking"])
def test_cbf_rows_evaluate_the_barriers_of_the_predicted_trajectory(form):
    """Default preset: h1d (stopping point after the lag's delay) with the linear decay
    (1 - t_s stop_gamma) h; braking form (the paper preset's h1): the capped power decay."""
    nominal = get_preset("default").barrier.with_(robust=False, sphere_form=form)
    pr = MPCProblem(CFG_I, get_preset("default").with_(barrier=nominal), "mpc_cbf")
    assert pr.sphere_stop == (form == "stopping") and np.all(pr.lag == 0)  # no lag shift on the sphere
    x0 = _state([5.1, 1.1, 0.9], [0.3, 0.2, -0.1])
    obs = _bounding_obs(CFG_I, x0)
    U = np.random.default_rng(3).uniform(-2, 2, size=pr.nu)
    pr.set_state(obs, U)
    xs = simulate(x0, U.reshape(4, pr.N).T, DT)
    t = DT * np.arange(pr.N + 1)[:, None]
    q, w = xs[:, :3] - (CENTER + CVEL * t), xs[:, 3:6] - CVEL
    bp = pr.params.barrier
    if form == "stopping":
        h, _, _ = delayed_stopping_point_barrier(q, w, CFG_I.sphere_radius_m, bp.stop_brake_mps2, bp.lag_xy_s,
                                                 bp.eps_m, bp.stop_speed_eps_mps)
        assert np.allclose(pr.rows(U)[0], h[1:] - (1 - DT * bp.stop_gamma) * h[:-1], atol=1e-10)
        return
    h, _, _ = sphere_barrier(q, w, CFG_I.sphere_radius_m, pr.accel_max, bp.eps_m)
    phi, _ = pr._phi(h[:-1])
    assert np.allclose(pr.rows(U)[0], h[1:] - phi, atol=1e-10)
    # the capped decay bound is monotone (the plain one is not for h > h*)
    hs = np.linspace(-2, 4, 601)
    assert np.all(np.diff(pr._phi(hs)[0]) >= -1e-12)


def test_default_preset_uses_the_stopping_point_sphere_rows_paper_keeps_h1():
    assert get_preset("default").barrier.sphere_form == "stopping"
    assert get_preset("default").barrier.stop_gamma == 3.0
    assert get_preset("paper").barrier.sphere_form == "braking"
    assert MPCProblem(CFG_I, get_preset("paper"), "mpc_cbf").sphere_stop is False
    with pytest.raises(ValueError, match="stop_gamma must be in"):
        MPCProblem(CFG_I, get_preset("default").with_(barrier=get_preset("default").barrier.with_(stop_gamma=20.0)),
                   "mpc_cbf")


def _qp_vs_slsqp(controller, cfg, x0, obs):
    qp = make_policy(controller, cfg, sqp_iters=100, record=False)
    # ftol 1e-7: at 1e-9 SLSQP's line search stalls ("Positive directional derivative") on
    # the stopping-point rows of case 1 at a cost 50 % above the optimum; at 1e-7 it meets it
    sl = make_policy(controller, cfg, solver="slsqp", record=False, slsqp_ftol=1e-7)
    U0 = np.zeros(qp.problem.nu)
    Uq, dq = qp.solve(obs, U0)
    Us, ds = sl.solve(obs, U0)
    assert dq["fallback"] is None and ds["fallback"] is None, (dq, ds)
    return Uq, Us, dq, ds, qp


@pytest.mark.parametrize("controller", ["naive_mpc", "mpc_hc", "mpc_cbf"])
@pytest.mark.parametrize("case", [0, 1])
def test_qp_and_slsqp_agree_on_the_same_problem(controller, case):
    """Same cost, same rows: optimal inputs within 5e-4 m/s^2 (SLSQP ftol 1e-7) and cost within 1e-6 (relative).

    The QP path is iterated to convergence (SQP) so that both solve the same nonlinear
    problem; the state (near the boundary, moving out, reference outside) makes the
    safety rows active.
    """
    q, w, r = [((0.2, 0.1, 0.0), (0.3, 0.2, 0.0), (0.9, 0.5, 0.1)),
               ((0.1, 0.1, -0.1), (0.2, 0.2, -0.2), (0.7, 0.6, -0.5))][case]
    x0 = _state(CENTER + np.array(q), CVEL + np.array(w))
    ts = DT * np.arange(CFG_I.lookahead_steps + 1)
    ref = CENTER + np.array(r) + CVEL * ts[:, None]
    obs = make_obs(CFG_I, ObsLayout(CFG_I.lookahead_steps), x0, ref, CENTER, CVEL).astype(float)
    Uq, Us, dq, ds, pol = _qp_vs_slsqp(controller, CFG_I, x0, obs)
    assert np.max(np.abs(Uq - Us)) < 5e-4
    assert dq["cost"] == pytest.approx(ds["cost"], rel=1e-6)
    if controller != "naive_mpc":
        c = pol.problem.rows(Uq)[0]
        assert c.min() > -1e-6 and np.sum(np.abs(c) < 1e-5) >= 1  # some row active, none violated


@pytest.mark.slow
def test_qp_and_slsqp_agree_case_iii_surfaces():
    x0 = _state([5.0, 0.5, 0.35], [0.1, -0.3, -0.4])
    cfg = CFG_III
    L = ObsLayout(cfg.lookahead_steps)
    ref = np.tile([5.0, 0.35, 0.03], (cfg.lookahead_steps + 1, 1))  # into the ground
    obs = make_obs(cfg, L, x0, ref).astype(float)
    for controller in ("mpc_hc", "mpc_cbf"):
        Uq, Us, dq, ds, pol = _qp_vs_slsqp(controller, cfg, x0, obs)
        assert np.max(np.abs(Uq - Us)) < 5e-4
        assert dq["cost"] == pytest.approx(ds["cost"], rel=1e-6)
        assert np.sum(np.abs(pol.problem.rows(Uq)[0]) < 1e-5) >= 1


def _hc_obs(q, w, r):
    x0 = _state(CENTER + np.array(q), CVEL + np.array(w))
    ts = DT * np.arange(CFG_I.lookahead_steps + 1)
    ref = CENTER + np.array(r) + CVEL * ts[:, None]
    return make_obs(CFG_I, ObsLayout(CFG_I.lookahead_steps), x0, ref, CENTER, CVEL).astype(float)


def test_mpc_hc_plan_meets_the_ball_not_only_its_tangent_plane():
    """The tangent plane of ||q|| <= r is an outer relaxation: one linearisation (about the
    zero plan here) returns a plan that needs no slack yet leaves the ball by 0.27 m. The
    default iterates (ball_sqp_iters) until the plan meets the ball itself."""
    obs = _hc_obs((0.3, 0.0, 0.0), (0.0, 0.8, 0.3), (0.6, 0.6, 0.6))
    one = make_policy("mpc_hc", CFG_I, ball_sqp_iters=1)
    U1, d1 = one.solve(obs, np.zeros(one.problem.nu))
    assert d1["max_slack"] < 1e-6 and one.problem.rows(U1)[0].min() < -0.2
    pol = make_policy("mpc_hc", CFG_I)
    U, d = pol.solve(obs, np.zeros(pol.problem.nu))
    assert d["fallback"] is None and d["max_slack"] < 1e-6
    assert pol.problem.rows(U)[0].min() > -1e-4


def test_mpc_hc_that_cannot_meet_its_hard_constraint_falls_back():
    """Outside the sphere and moving further out, r - ||q_1|| >= 0 cannot be met: an
    infeasible solve of the hard-constrained problem, so the fallback (brake toward the
    centre), not the least-violating plan (still available with hc_slack_is_infeasible=False)."""
    obs = _hc_obs((0.5, 0.0, 0.0), (1.5, 0.0, 0.0), (0.9, 0.0, 0.0))
    pol = make_policy("mpc_hc", CFG_I)
    a, _ = pol.predict(obs)
    d = pol.last_diagnostics
    assert d["status"].startswith("infeasible") and d["fallback"] == "brake" and d["max_slack"] > 0.1
    assert a[0] == pytest.approx(-1.0)  # full deceleration toward the centre
    soft = make_policy("mpc_hc", CFG_I, hc_slack_is_infeasible=False)
    soft.predict(obs)
    assert soft.last_diagnostics["fallback"] is None and soft.last_diagnostics["max_slack"] > 0.1
    with pytest.raises(ValueError, match="hc_slack_is_infeasible"):
        make_policy("mpc_hc", CFG_I, hc_slack_is_infeasible=1)
    with pytest.raises(ValueError, match="ball_sqp_iters"):
        make_policy("mpc_hc", CFG_I, ball_sqp_iters=0)


def test_horizon_longer_than_lookahead_and_bad_names_fail_at_construction():
    cfg = TunnelFlightConfig(lookahead_steps=10)
    with pytest.raises(ValueError, match="lookahead_steps"):
        make_policy("mpc_cbf", cfg)
    make_policy("mpc_cbf", cfg, horizon_steps=10)  # fits
    with pytest.raises(ValueError, match="controller"):
        make_policy("mpc_xyz", CFG_I)
    with pytest.raises(ValueError, match="solver"):
        make_policy("mpc_cbf", CFG_I, solver="ipopt")
    with pytest.raises(ValueError, match="preset"):
        make_policy("mpc_cbf", CFG_I, preset="fast")
    with pytest.raises(TypeError, match="horizon"):
        make_policy("mpc_cbf", CFG_I, horizn_steps=5)
    with pytest.raises(ValueError, match="horizon_steps"):
        make_policy("mpc_cbf", CFG_I, horizon_steps=0)


def test_predict_shapes_dtype_and_diagnostics():
    pol = make_policy("mpc_cbf", CFG_I)
    obs = _bounding_obs(CFG_I, _state([5.0, 1.0, 1.0])).astype(np.float32)
    a, state = pol.predict(obs)
    assert a.shape == (4,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1) and state is None
    a2, _ = pol.predict(obs[None, :], episode_start=np.array([True]))
    assert a2.shape == (1, 4) and np.allclose(a2[0], a, atol=1e-5)  # reset plan: same problem
    d = pol.diagnostics[-1]
    assert set(d) >= {"status", "iterations", "solve_time_s", "max_slack", "fallback", "h_min"}
    assert d["status"] == "solved" and d["fallback"] is None and d["h_min"] > 0
    with pytest.raises(ValueError, match="shape"):
        pol.predict(obs[:-1])
    # two envs: one plan each
    a3, _ = pol.predict(np.stack([obs, obs]))
    assert a3.shape == (2, 4)


def test_failed_solve_falls_back_and_never_raises():
    nominal = get_preset("default").barrier.with_(robust=False)
    pol = make_policy("mpc_cbf", CFG_I, barrier=nominal)
    x = _state([5.0, 1.0, 1.0])
    for k in range(10):
        a, _ = pol.predict(_bounding_obs(CFG_I, x, t=k * DT))
        x = step(x, a.astype(float) * np.array(CFG_I.accel_limits), DT)
    plan = pol._plans[0].copy()
    obs = _bounding_obs(CFG_I, x, t=10 * DT)

    def boom(U_lin):
        raise RuntimeError("solver died")

    pol.solver.solve = boom
    a, _ = pol.predict(obs)  # the state followed the plan: the shifted plan is still safe
    assert pol.last_diagnostics["fallback"] == "shifted"
    assert np.allclose(a * np.array(CFG_I.accel_limits), plan.reshape(4, -1)[:, 1], atol=1e-5)
    # near the boundary, moving out fast: the shifted plan breaks the rows -> brake inward
    x_out = _state([5.37, 1.0, 1.0], [1.5, 0, 0])
    obs_out = _bounding_obs(CFG_I, x_out)
    a, _ = pol.predict(obs_out)
    assert pol.last_diagnostics["fallback"] == "brake"
    assert a[0] == pytest.approx(-1.0)  # full deceleration toward the centre
    # a solver that returns garbage (not ok) also falls back
    pol.solver.solve = lambda U: (np.full_like(U, np.nan), {"status": "x", "ok": False, "iterations": 0, "max_slack": 0.0})
    a, _ = pol.predict(obs_out)
    assert np.all(np.isfinite(a)) and pol.last_diagnostics["fallback"] == "brake"


def _run_model(pol, cfg, x, disturb, steps, ref_fn):
    L = pol.layout
    h_min = np.inf
    for k in range(steps):
        t = k * DT
        obs = ref_fn(cfg, L, x, t)
        a, _ = pol.predict(obs)
        u = a.astype(float) * np.array(cfg.accel_limits)
        x = step(x, u, DT, disturb[k])
        h_min = min(h_min, _true_h(pol, cfg, x, t + DT))
    return h_min


def _true_h(pol, cfg, x, t):
    bp, pr = pol.params.barrier, pol.problem
    if cfg.task == "bounding":
        q, w = x[:3] - (CENTER + CVEL * t), x[3:6] - CVEL
        if pr.sphere_stop:
            h, _, _ = delayed_stopping_point_barrier(q, w, pr.radius, bp.stop_brake_mps2, bp.lag_xy_s, bp.eps_m,
                                                     bp.stop_speed_eps_mps)
        else:
            h, _, _ = sphere_barrier(q, w, pr.radius, pr.accel_max, bp.eps_m)
        return float(h)
    gap = level_clearance(cfg, x[:3]) - cfg.min_clearance_m
    vn = np.array([x[5], -x[5], x[4], -x[4]])
    return float(surface_barrier(gap, vn, pr.accel_max, bp.eps_m)[0].min())


def _disturbances(seed, steps, dmax):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(steps, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0, dmax, size=(steps, 1))


def _safe_start_i(rng, pol):
    """A start with h >= 0 that is also viable: its whole speed can be braked within the
    distance left (|w|^2 / (2 a_max) <= r - |q|). h1 >= 0 alone is not enough: h1 only
    counts the radial speed, and a fast tangential motion carries the vehicle out (it
    needs |w_t|^2 / |q| of centripetal acceleration); see docs/controllers.md."""
    pr = pol.problem
    while True:
        q = rng.uniform(-0.35, 0.35, size=3)
        w = rng.uniform(-0.8, 0.8, size=3)
        x = _state(CENTER + q, CVEL + w)
        viable = w @ w <= 2 * pr.accel_max * (pr.radius - np.linalg.norm(q))
        if viable and _true_h(pol, CFG_I, x, 0.0) >= 0:
            return x


@pytest.mark.slow
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1))
def test_mpc_cbf_keeps_h_nonnegative_on_its_model_under_bounded_disturbance_case_i(seed):
    pol = make_policy("mpc_cbf", CFG_I, record=False)
    x0 = _safe_start_i(np.random.default_rng(seed), pol)
    dmax = pol.params.barrier.disturbance(CFG_I)
    ref = lambda cfg, L, x, t: _bounding_obs(cfg, x, t, amp=0.9)  # noqa: E731
    assert _run_model(pol, CFG_I, x0, _disturbances(seed, 40, dmax), 40, ref) >= -1e-9


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1))
def test_mpc_cbf_keeps_h_nonnegative_on_its_model_near_surfaces_case_iii(seed):
    rng = np.random.default_rng(seed)
    pol = make_policy("mpc_cbf", CFG_III, record=False)
    target = np.array([5.0, rng.choice([0.15, 1.85]), rng.choice([0.03, 1.97])])  # a corner, inside the envelope
    while True:
        x0 = _state([5.0, rng.uniform(0.45, 1.55), rng.uniform(0.2, 1.8)], rng.uniform(-0.5, 0.5, size=3))
        if _true_h(pol, CFG_III, x0, 0.0) >= 0:
            break

    def ref(cfg, L, x, t):
        return make_obs(cfg, L, x, np.tile(target, (cfg.lookahead_steps + 1, 1))).astype(float)

    dmax = pol.params.barrier.disturbance(CFG_III)
    assert _run_model(pol, CFG_III, x0, _disturbances(seed, 30, dmax), 30, ref) >= -1e-9


def test_paper_lambda_cannot_be_met_in_the_sphere_default_can():
    """lambda = 8 asks h >= 2 at rest (a 0.67 m margin at a_max = 3) inside a 0.40 m
    sphere: the rows need slack even at the centre; the default preset's need none."""
    obs = _bounding_obs(CFG_I, _state(CENTER))
    paper = make_policy("mpc_cbf", CFG_I, preset="paper")
    default = make_policy("mpc_cbf", CFG_I)
    paper.predict(obs)
    default.predict(obs)
    assert paper.params.barrier.lam == 8.0 and paper.params.w_input_rate == 0.0
    assert paper.last_diagnostics["max_slack"] > 0.1 and paper.last_diagnostics["fallback"] is None
    assert default.last_diagnostics["max_slack"] < 1e-6


@pytest.mark.parametrize("preset", ["default", "paper"])
@pytest.mark.parametrize("q0,w0", [((0.45, 0, 0), (0, 0, 0)), ((0.5, 0.1, 0), (0.3, 0, 0)),
                                   ((0.0, 0.7, 0), (0, 0, 0))])
def test_mpc_cbf_steers_back_from_outside_the_sphere(preset, q0, w0):
    """h < 0 is not infeasibility: from outside (moving further out, even) the plan
    returns inside and stays there, without a fallback: within 5 steps on the model with
    the paper's h1, within 8 with the default's stopping-point rows, whose linear condition
    asks h to recover only stop_gamma t_s = 30 % of its deficit per step (from 0.3 m out
    at rest it is back in after 7 steps; bang-bang at 3 m/s^2 needs 6.3)."""
    pol = make_policy("mpc_cbf", CFG_I, preset=preset)
    x = _state(CENTER + np.array(q0), CVEL + np.array(w0))
    assert pol.problem.h_now().size == 1
    exc = []
    for k in range(40):
        a, _ = pol.predict(_bounding_obs(CFG_I, x, t=k * DT, amp=0.9))
        x = step(x, a.astype(float) * np.array(CFG_I.accel_limits), DT)
        exc.append(np.linalg.norm(x[:3] - (CENTER + CVEL * (k + 1) * DT)) - CFG_I.sphere_radius_m)
    exc = np.array(exc)
    assert np.all(exc[5 if preset == "paper" else 8:] <= 0.0), exc
    assert all(d["fallback"] is None for d in pol.diagnostics)
