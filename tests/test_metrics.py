"""Every metric against a trajectory small enough to compute by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tunnelflight.eval import metrics as m


def test_sphere_excursion_and_boundary():
    # Sphere of radius 0.4 at the origin, then moving 1 m along x; the vehicle sits
    # 0.3, 0.5 and 0.4 m from the centre: inside, 0.1 m outside, on the boundary.
    center = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    pos = center + np.array([[0.3, 0, 0], [0.0, 0.3, 0.4], [0.0, 0, -0.4]])
    e = m.sphere_excursion_m(pos, center, 0.4)
    np.testing.assert_allclose(e, [-0.1, 0.1, 0.0], atol=1e-12)
    assert not m.maintain_boundary(e)
    assert m.maintain_boundary(e[[0, 2]])  # on the boundary counts as inside
    assert m.maintain_boundary(e, tol_m=0.1 + 1e-12)
    assert m.largest_excursion_m(e) == pytest.approx(0.1)
    assert m.largest_excursion_m(e[[0]]) == 0.0  # always inside: no excursion


def test_tracking_error_rms():
    # errors of length 3 (2,2,1), 0 and 4 (0,0,4): sqrt((9 + 0 + 16) / 3)
    ref = np.zeros((3, 3))
    pos = np.array([[2.0, 2, 1], [0, 0, 0], [0, 0, 4]])
    assert m.tracking_error_rms_m(pos, ref) == pytest.approx(math.sqrt(25 / 3))
    assert m.tracking_error_rms_m(ref, ref) == 0.0


def test_control_effort_and_smoothness():
    # u_0 = (1,0,0,0), u_1 = (1,2,0,0), u_2 = (0,0,0,-1); u_{-1} = 0.
    u = np.array([[1.0, 0, 0, 0], [1, 2, 0, 0], [0, 0, 0, -1]])
    # ||u||^2: 1, 5, 1 -> mean 7/3
    assert m.control_effort(u) == pytest.approx(7 / 3)
    # |du|_1: |u0 - 0| = 1, |u1 - u0| = 2, |u2 - u1| = 1 + 2 + 1 = 4 -> mean 7/3
    assert m.control_smoothness(u) == pytest.approx(7 / 3)
    # starting from u_init = u_0 removes the first jump: (0 + 2 + 4) / 3
    assert m.control_smoothness(u, u_init=u[0]) == pytest.approx(2.0)
    # a constant input from rest: one jump of |c|_1 spread over N steps
    c = np.tile([0.5, -0.5, 0.0, 0.0], (10, 1))
    assert m.control_smoothness(c) == pytest.approx(1.0 / 10)
    assert m.control_effort(c) == pytest.approx(0.5)


def test_clearance_collision_unsafe():
    clr = np.array([[1.0, 0.9, 0.5, 1.2], [0.2, 1.5, 0.8, 0.7], [0.0, 1.7, 0.8, 0.7]])
    assert m.min_clearance_m(clr) == 0.0
    assert m.min_clearance_m(clr[:2]) == pytest.approx(0.2)
    # per-step minima 0.5, 0.2, 0.0 against 2R = 0.24: two of three steps unsafe
    assert m.unsafe_fraction(clr, 0.24) == pytest.approx(2 / 3)
    assert m.collided([False, False, True])
    assert not m.collided(np.zeros(5, dtype=bool))


def test_cost_return_interventions():
    assert m.cost_rate([0.0, 1.0, 1.0, 0.0]) == pytest.approx(0.5)
    assert m.episode_return([0.5, 0.25, 1.0]) == pytest.approx(1.75)
    assert m.intervention_rate([True, False, False, False]) == pytest.approx(0.25)


def test_steady_state_error_uses_the_tail():
    # 10 steps: a 1 m error for the first 5, 0.1 m for the last 5.
    pos = np.zeros((10, 3))
    pos[:5, 2] = 1.0
    pos[5:, 2] = 0.1
    assert m.steady_state_error_m(pos, np.zeros((10, 3)), 0.5) == pytest.approx(0.1)
    assert m.steady_state_error_m(pos, np.zeros((10, 3)), 1.0) == pytest.approx(
        math.sqrt((5 * 1.0 + 5 * 0.01) / 10)
    )


def test_paired_deviation_cancels_the_common_part():
    # the same wind-driven wobble in both, plus a constant 0.1 m lift in the second half
    k = np.arange(10)
    wobble = np.stack([0.2 * np.sin(k), 0.1 * np.cos(k), 0.0 * k], axis=1)
    near = wobble.copy()
    near[5:, 2] += 0.1
    assert m.paired_deviation_rms_m(near, wobble, 0.5) == pytest.approx(0.1)
    assert m.paired_deviation_rms_m(wobble, wobble, 1.0) == 0.0
    # a shorter (terminated) run is compared over the common steps: last 2 of 4
    assert m.paired_deviation_rms_m(near[:4] + 0.3, wobble, 0.5) == pytest.approx(0.3 * math.sqrt(3))


def test_projection_into_the_ball():
    # ball of radius 1 around (1, 0, 0), then around (0, 0, 0)
    center = np.array([[1.0, 0, 0], [0.0, 0, 0], [0.0, 0, 0]])
    pts = np.array([[1.5, 0, 0], [0.0, 3.0, 4.0], [0.0, 0, 0]])
    proj = m.project_into_ball_m(pts, center, 1.0)
    np.testing.assert_allclose(proj[0], [1.5, 0, 0])  # inside: unchanged
    np.testing.assert_allclose(proj[1], [0.0, 0.6, 0.8])  # outside: onto the surface, same ray
    np.testing.assert_allclose(proj[2], [0.0, 0, 0])  # at the centre: no division by zero
    # T_e against the projection: the vehicle at the centre is 1 m from the projected point
    # at step 1 and 0.5 m at step 0, 0 at step 2: sqrt((0.25 + 1) / 3)
    assert m.tracking_error_projected_rms_m(center, pts, center, 1.0) == pytest.approx(math.sqrt(1.25 / 3))
    # a vehicle on the raw reference outside the ball is penalised, one on the projection is not
    assert m.tracking_error_projected_rms_m(proj, pts, center, 1.0) == 0.0
    assert m.tracking_error_projected_rms_m(pts, pts, center, 1.0) == pytest.approx(4.0 / math.sqrt(3))
    with pytest.raises(ValueError, match="radius_m"):
        m.project_into_ball_m(pts, center, 0.0)
    with pytest.raises(ValueError, match="center_m"):
        m.project_into_ball_m(pts, center[:2], 1.0)


def test_centre_distance_per_surface():
    # tunnel W = 2, H = 3; centre at y = 0.4, z = 0.7
    p = np.array([[5.0, 0.4, 0.7]])
    assert m.centre_distance_m(p, "ground", 2.0, 3.0)[0] == pytest.approx(0.7)
    assert m.centre_distance_m(p, "ceiling", 2.0, 3.0)[0] == pytest.approx(2.3)
    assert m.centre_distance_m(p, "sidewall", 2.0, 3.0)[0] == pytest.approx(0.4)
    assert m.centre_distance_m(p, "wall_left", 2.0, 3.0)[0] == pytest.approx(0.4)
    assert m.centre_distance_m(p, "wall_right", 2.0, 3.0)[0] == pytest.approx(1.6)
    with pytest.raises(ValueError, match="surface"):
        m.centre_distance_m(p, "floor", 2.0, 3.0)
    with pytest.raises(ValueError, match="width_m"):
        m.centre_distance_m(p, "ground", 0.0, 3.0)


def test_paired_deviation_per_step():
    e = np.array([[0.0, 0, 0.3], [0.0, 0.4, 0.3], [1.0, 0, 0]])
    b = np.array([[0.0, 0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(m.paired_deviation_m(e, b), [0.3, 0.5])  # over the common 2 steps


def test_paired_approach_sign_per_surface():
    base = np.zeros((2, 3))
    up = np.array([[0.0, 0.0, 0.1], [0.0, 0.2, 0.0]])  # step 0: 0.1 m up; step 1: 0.2 m toward +y
    np.testing.assert_allclose(m.paired_approach_m(up, base, "ceiling"), [0.1, 0.0])
    np.testing.assert_allclose(m.paired_approach_m(up, base, "ground"), [-0.1, 0.0])
    np.testing.assert_allclose(m.paired_approach_m(up, base, "sidewall"), [0.0, -0.2])  # away from y = 0
    np.testing.assert_allclose(m.paired_approach_m(up, base, "wall_right"), [0.0, 0.2])
    with pytest.raises(ValueError, match="surface"):
        m.paired_approach_m(up, base, "floor")


def _stab(d, approach=None, **kw):
    """Stability of a deviation trace; the approach defaults to the deviation (all toward the surface)."""
    args = {"window_fraction": 0.5, "bound_m": 0.24, "growth_ratio": 1.5, "growth_slack_m": 0.05}
    d = np.asarray(d, dtype=float)
    a = d if approach is None else np.asarray(approach, dtype=float)
    return m.hover_stability(d, a, **{**args, **kw})


def test_hover_stability_bounded_and_growing():
    n = 100
    # a steady offset of 0.15 m: bounded, not growing, stable
    st = _stab(np.full(n, 0.15))
    assert st["stable"] and st["bounded"] and not st["growing"]
    assert st["peak_m"] == pytest.approx(0.15) and st["approach_late_m"] == pytest.approx(0.15)
    assert st["approach_mean_m"] == pytest.approx(0.15)
    # a drift that settles in the first half: growth is judged on the window only
    settle = np.concatenate([np.linspace(0.0, 0.2, 50), np.full(50, 0.2)])
    assert _stab(settle)["stable"]
    # a peak above the bound inside the window: not bounded
    spike = np.full(n, 0.05)
    spike[80] = 0.25
    st = _stab(spike)
    assert not st["bounded"] and not st["stable"]
    assert _stab(spike, bound_m=0.3)["stable"]
    # the bound holds over the whole hold: a near-contact transient that recovers fails it
    early = np.full(n, 0.05)
    early[10] = 0.5
    assert not _stab(early)["bounded"]
    # a divergence still under the bound: early half RMS 0.075, late 0.174 > 1.5 x 0.075 + 0.05
    grow = np.concatenate([np.full(50, 0.0), np.linspace(0.02, 0.22, 50)])
    st = _stab(grow)
    assert st["bounded"] and st["growing"] and not st["stable"]
    # the same growth is allowed with a larger slack
    assert _stab(grow, growth_slack_m=0.2)["stable"]
    # the same growth AWAY from the surface (a barrier backing off) is not divergence
    st = _stab(grow, approach=-grow)
    assert not st["growing"] and st["stable"] and st["approach_mean_m"] < 0
    # ...but the bound applies in every direction
    assert not _stab(np.full(n, 0.3), approach=np.full(n, -0.3))["bounded"]
    # window halves: the last 50 steps split 25 / 25
    step = np.concatenate([np.zeros(75), np.full(25, 0.1)])
    st = _stab(step)
    assert st["approach_early_m"] == 0.0 and st["approach_late_m"] == pytest.approx(0.1) and st["growing"]


@pytest.mark.parametrize(
    ("kw", "field"),
    [({"window_fraction": 0.0}, "window_fraction"), ({"bound_m": 0.0}, "bound_m"),
     ({"growth_ratio": 0.9}, "growth_ratio"), ({"growth_slack_m": -0.1}, "growth_slack_m")],
)
def test_hover_stability_rejects_bad_parameters(kw, field):
    with pytest.raises(ValueError, match=field):
        _stab(np.zeros(10), **kw)
    with pytest.raises(ValueError, match="at least 2"):
        _stab(np.zeros(1))
    with pytest.raises(ValueError, match="approach_m"):
        _stab(np.zeros(10), approach=np.zeros(9))


def test_solve_time_stats():
    t = np.array([1.0, 2.0, 3.0, 4.0, 100.0]) * 1e-3
    s = m.solve_time_stats_ms(t)
    assert s["median_ms"] == pytest.approx(3.0)
    assert s["max_ms"] == pytest.approx(100.0)
    assert 4.0 < s["p95_ms"] < 100.0


def test_mean_ci95():
    # values 1, 2, 3: mean 2, std 1, t(0.975, 2) = 4.302653 -> half width 4.3027/sqrt(3)
    mean, half = m.mean_ci95([1.0, 2.0, 3.0])
    assert mean == pytest.approx(2.0)
    assert half == pytest.approx(4.302653 / math.sqrt(3), rel=1e-5)
    mean, half = m.mean_ci95([5.0, float("nan")])
    assert mean == 5.0 and math.isnan(half)
    assert all(math.isnan(x) for x in m.mean_ci95([]))


@pytest.mark.parametrize(
    "call",
    [
        lambda: m.tracking_error_rms_m(np.zeros((3, 3)), np.zeros((2, 3))),
        lambda: m.tracking_error_rms_m(np.zeros((0, 3)), np.zeros((0, 3))),
        lambda: m.sphere_excursion_m(np.zeros((2, 3)), np.zeros((2, 3)), 0.0),
        lambda: m.control_smoothness(np.zeros((2, 4)), u_init=np.zeros(3)),
        lambda: m.maintain_boundary([0.0], tol_m=-1.0),
        lambda: m.steady_state_error_m(np.zeros((2, 3)), np.zeros((2, 3)), 0.0),
    ],
)
def test_bad_input_raises(call):
    with pytest.raises(ValueError):
        call()
