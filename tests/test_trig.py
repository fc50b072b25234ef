"""The certificate's polynomial tan and sin agree with libm to one unit in the last place."""

import math

import numpy as np
import pytest
from numba import njit

from tunnel_env.safety.trig import SIN_MAX_RAD, TAN_MAX_RAD, sin_small, sinc_of_square, tan_small


@njit(cache=True)
def _apply(kind, xs, out):
    for i in range(xs.size):
        x = xs[i]
        out[i] = tan_small(x) if kind == 0 else (sin_small(x) if kind == 1 else sinc_of_square(x * x))


def _reference(kind, xs):
    if kind == 0:
        return np.tan(xs)
    if kind == 1:
        return np.sin(xs)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(xs == 0.0, 1.0, np.sin(xs) / xs)


@pytest.mark.parametrize("kind, x_max", [(0, TAN_MAX_RAD), (1, SIN_MAX_RAD), (2, SIN_MAX_RAD)])
def test_within_one_ulp_on_the_polynomial_range_and_libm_beyond(kind, x_max):
    inside = np.linspace(-x_max, x_max, 200_001)
    outside = np.concatenate([np.linspace(x_max, 1.4, 1001)[1:], -np.linspace(x_max, 1.4, 1001)[1:]])
    ulps = 2.0 if kind == 2 else 1.0  # sin(x) / x: the polynomial against libm's quotient, two roundings
    for xs in (inside, outside):
        got = np.empty_like(xs)
        _apply(kind, xs, got)
        ref = _reference(kind, xs)
        err = np.abs(got - ref) / np.spacing(np.abs(ref))
        assert err.max() <= ulps, (kind, float(xs[np.argmax(err)]), float(err.max()))
    # odd functions stay odd, exactly (the rollouts' two sides mirror each other)
    got, mirrored = np.empty_like(inside), np.empty_like(inside)
    _apply(kind, inside, got)
    _apply(kind, -inside, mirrored)
    assert np.array_equal(got, mirrored if kind == 2 else -mirrored)


def test_special_points():
    out = np.empty(3)
    _apply(0, np.array([0.0, -0.0, math.inf]), out)
    assert out[0] == 0.0 and math.copysign(1.0, out[1]) == -1.0 and math.isnan(out[2])
    _apply(2, np.array([0.0, 1e-9, 1e-200]), out)
    assert np.all(out == 1.0)
