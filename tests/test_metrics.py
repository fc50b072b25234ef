"""Every metric against a trajectory small enough to compute by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eval import metrics as m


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
