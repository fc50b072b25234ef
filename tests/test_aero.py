"""The four proximity effects: formulas at known distances, caps, limits, and the numba twins."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tunnel_env  # noqa: F401
from tunnel_env.aero import (
    ceiling_effect_ratio,
    ceiling_increment_nb,
    ceiling_ratio_nb,
    corner_gain,
    corner_gain_nb,
    ground_effect_ratio,
    ground_increment_nb,
    ground_ratio_nb,
    sidewall_force,
    sidewall_force_nb,
)
from tunnel_env.info import FORCE_NAMES

R = 0.12


def test_ground_ratio_at_known_heights():
    # Cheeseman-Bennett: 1 / (1 - (R / 4z)^2).
    assert ground_effect_ratio(R, R) == pytest.approx(1.0 / (1.0 - 1.0 / 16.0))
    assert ground_effect_ratio(2 * R, R) == pytest.approx(1.0 / (1.0 - 1.0 / 64.0))
    assert ground_effect_ratio(0.5 * R, R) == pytest.approx(1.0 / (1.0 - 0.25))
    z = np.array([0.5, 1.0, 2.0]) * R
    np.testing.assert_allclose(ground_effect_ratio(z, R), 1 / (1 - (R / (4 * z)) ** 2))


def test_ceiling_ratio_at_known_heights_in_centimetres():
    # Fit in cm: 1 / (1 - (1/a1) (R / (a2 + z))^2) with R = 12 cm.
    for z_m in (0.06, 0.12, 0.24):
        z_cm = 100 * z_m
        expected = 1.0 / (1.0 - (12.0 / (3.782 + z_cm)) ** 2 / 6.924)
        assert ceiling_effect_ratio(z_m, R) == pytest.approx(expected)
    # the fit's checkpoints (docs/model.md §4): about +3 % at 2R and +28 % at R/2.
    assert ceiling_effect_ratio(2 * R, R) == pytest.approx(1.03, abs=0.01)
    assert ceiling_effect_ratio(R / 2, R) == pytest.approx(1.28, abs=0.02)


def test_both_raise_thrust_near_and_vanish_far():
    z = np.linspace(0.02, 2.0, 200)
    g = ground_effect_ratio(z, R)
    c = ceiling_effect_ratio(z, R)
    assert np.all(g >= 1.0) and np.all(c >= 1.0)
    assert np.all(np.diff(g) <= 0) and np.all(np.diff(c) <= 0)  # monotone in distance
    assert ground_effect_ratio(10 * R, R) - 1 < 1e-3
    assert ceiling_effect_ratio(2.0, R) - 1 < 1e-3
    assert ground_effect_ratio(0.05, R) > 1.2


def test_caps_hold_at_and_below_the_singularity():
    for z in (-0.1, 0.0, R / 4, R / 4 + 1e-9, 1e-6):
        assert ground_effect_ratio(z, R, cap=1.5) == 1.5
        assert ceiling_effect_ratio(z, R, cap=1.5) == 1.5
    # Continuous at the cap: just above the switching height the ratio is just below it.
    z_switch = R / (4 * np.sqrt(1 - 1 / 1.5))
    assert ground_effect_ratio(z_switch * 1.0001, R) == pytest.approx(1.5, abs=1e-3)


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="rotor_radius_m"):
        ground_effect_ratio(0.1, -1.0)
    with pytest.raises(ValueError, match="cap"):
        ceiling_effect_ratio(0.1, R, cap=0.9)


@settings(max_examples=300, deadline=None)
@given(z=st.floats(-1.0, 5.0), cap=st.floats(1.01, 5.0), radius=st.floats(0.01, 0.5))
def test_numba_twins_agree_with_the_public_functions(z, cap, radius):
    assert ground_ratio_nb(z, radius, cap) == pytest.approx(ground_effect_ratio(z, radius, cap),
                                                            rel=1e-12)
    assert ceiling_ratio_nb(z, radius, 6.924, 3.782, cap) == pytest.approx(
        ceiling_effect_ratio(z, radius, 6.924, 3.782, cap), rel=1e-12)
    # The simulator's hot-path increments (ratio - 1, constants hoisted) are the same.
    thr = 1.0 - 1.0 / cap
    assert 1.0 + ground_increment_nb(z, radius**2, thr, cap) == pytest.approx(
        ground_effect_ratio(z, radius, cap), rel=1e-12)
    assert 1.0 + ceiling_increment_nb(z, (100 * radius) ** 2, 6.924, 3.782, thr, cap) == (
        pytest.approx(ceiling_effect_ratio(z, radius, 6.924, 3.782, cap), rel=1e-12))


def _hover_forces(surface: str, clearance: float, **kw):
    env = gym.make("TunnelFlight-v1", task="hover", surface=surface,
                   hover_clearance_m=clearance, wind=False, **kw)
    _, _ = env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(4, np.float32))
    return {name: info[f"force_{name}_n"] for name in FORCE_NAMES}


def test_simulator_ground_force_matches_the_formula_at_hover():
    # First substep starts level at hover thrust; the mean over the step stays close.
    env = gym.make("TunnelFlight-v1", task="hover", surface="ground", hover_clearance_m=0.2,
                   wind=False, ceiling_effect=False, sidewall_effect=False, corner_effect=False,
                   motor_time_constant_s=0.0)
    env.reset(seed=0)
    z_rotor = env.unwrapped.state_vector[2]  # rotor planes at the centre height when level
    _, _, _, _, info = env.step(np.zeros(4, np.float32))
    expected = 1.5 * 9.81 * (ground_effect_ratio(z_rotor, R) - 1.0)
    assert info["force_ground_n"][2] == pytest.approx(expected, rel=0.05)
    assert info["force_ground_n"][2] > 0


def test_effects_are_switchable_and_signed():
    on = _hover_forces("ceiling", 0.1)
    off = _hover_forces("ceiling", 0.1, ceiling_effect=False)
    assert on["ceiling"][2] > 0.5  # pulls up towards the ceiling
    assert np.all(off["ceiling"] == 0.0)
    side = _hover_forces("sidewall", 0.05)
    assert side["sidewall"][1] < 0  # pulled towards wall_left (y = 0)
    assert np.all(_hover_forces("sidewall", 0.05, sidewall_effect=False)["sidewall"] == 0.0)
    far = _hover_forces("ground", 0.9)
    assert np.all(far["sidewall"] == 0.0) and np.all(far["corner"] == 0.0)
    assert 0.0 < far["ground"][2] < 0.02


def test_corner_gain_multiplies_the_increments():
    kw = dict(task="proximity", wind=False, ceiling_effect=False)
    # Put the vehicle in the lower-right corner by hand and compare gain 1.5 with 1.0.
    out = {}
    for gain in (1.0, 2.0):
        env = gym.make("TunnelFlight-v1", corner_gain=gain, **kw)
        env.reset(seed=0)
        u = env.unwrapped
        s = u.state_vector
        s[1] = 2.0 - 0.30  # wall_right clearance about 0.04 m
        s[2] = 0.10  # ground clearance 0.06 m
        u.set_state(s)
        _, _, _, _, info = env.step(np.zeros(4, np.float32))
        out[gain] = {name: info[f"force_{name}_n"] for name in FORCE_NAMES}
    assert np.all(out[1.0]["corner"] == 0.0)
    # Only the two right-hand rotors are within corner range of the wall, so the extra
    # force is positive but at most (gain - 1) x the ground increment of all four.
    assert 0.1 < out[2.0]["corner"][2] < out[2.0]["ground"][2]
    assert out[2.0]["corner"][1] > 0  # extra sidewall pull towards wall_right (+y)


def test_ground_effect_lifts_a_low_hover_and_vanishes_higher_up():
    def climb(clearance, on):
        env = gym.make("TunnelFlight-v1", task="hover", surface="ground",
                       hover_clearance_m=clearance, wind=False, ground_effect=on,
                       sidewall_effect=False, corner_effect=False, ceiling_effect=False)
        obs, _ = env.reset(seed=0)
        z0 = obs[2]
        for _ in range(3):
            obs, *_ = env.step(np.zeros(4, np.float32))
        return obs[2] - z0

    assert climb(0.05, True) > 0.02  # pushed away from the ground (inner loop does not see it)
    assert climb(0.05, False) == pytest.approx(0.0, abs=1e-9)
    assert 0 < climb(0.8, True) < 0.05 * climb(0.05, True)


def test_sidewall_force_pulls_towards_the_nearer_wall_and_fades_with_distance():
    kw = dict(range_m=0.48, max_lateral_n=0.052, max_vertical_n=0.062)
    # OU states at 0: the lateral pull is half its maximum times the strength.
    fy, fz = sidewall_force(0.0, 1.5, 0.0, 0.0, **kw)  # touching wall_left
    assert fy == pytest.approx(-0.026) and fz == 0.0
    fy, _ = sidewall_force(1.5, 0.12, 0.0, 0.0, **kw)  # a quarter of the range from wall_right
    assert fy == pytest.approx(0.75 * 0.026)
    assert sidewall_force(0.48, 1.0, 0.01, 0.01, **kw) == (0.0, 0.0)  # out of range
    fy, fz = sidewall_force(0.0, 1.5, 1.0, -1.0, **kw)  # OU states beyond the bounds: clipped
    assert (fy, fz) == (pytest.approx(-0.052), pytest.approx(-0.062))


@settings(max_examples=200, deadline=None)
@given(dl=st.floats(-0.05, 0.47), dr=st.floats(-0.05, 2.0), lat=st.floats(-0.1, 0.1),
       vert=st.floats(-0.1, 0.1), gain=st.sampled_from([1.0, 1.5]))
def test_sidewall_and_corner_numba_twins_agree_with_the_public_functions(dl, dr, lat, vert, gain):
    kw = dict(range_m=0.48, max_lateral_n=0.052, max_vertical_n=0.062)
    fy, fz = sidewall_force(dl, dr, lat, vert, **kw)
    fy_nb, fz_nb = sidewall_force_nb(dl, dr, lat, vert, kw["range_m"], kw["max_lateral_n"],
                                     kw["max_vertical_n"], gain)
    assert fy_nb == pytest.approx(gain * fy, abs=1e-15)
    assert fz_nb == pytest.approx(gain * fz, abs=1e-15)
    assert corner_gain_nb(min(dl, dr), vert + 0.2, 0.24, gain, True) == corner_gain(
        min(dl, dr), vert + 0.2, 0.24, gain)
    assert corner_gain_nb(0.0, 0.0, 0.24, gain, False) == 1.0
