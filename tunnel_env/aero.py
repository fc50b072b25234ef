"""The four aerodynamic proximity effects (paper §IV-C), in SI units, one rotor at a time.

Ground and ceiling effects are thrust-ratio models; the sidewall effect is a stochastic
pull towards the nearer wall that fades with distance; the corner effect multiplies
the others by a gain where a wall and the ground or ceiling are both close. The
public functions are NumPy references; the compiled step calls their numba twins
(``ground_increment_nb``, ``ceiling_increment_nb``, ``sidewall_force_nb``,
``corner_gain_nb``), which evaluate the same expressions and are tested to agree.

Both models are singular close to the surface (ground at z = R/4, ceiling near
z + a2 = R / sqrt(a1) in cm). Below the height where the ratio would exceed ``cap``
(and for any z <= 0) the ratio is held at ``cap``: continuous, monotone and finite.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tunnel_env.fastmath import KERNEL_FASTMATH

CM_PER_M = 100.0


def ground_effect_ratio(z_m, rotor_radius_m: float, cap: float = 1.5):
    """Cheeseman-Bennett ground effect T_GE / T_inf = 1 / (1 - (R / (4 z))^2).

    :param z_m: rotor-plane height above the ground, m (scalar or array, any real).
    :param rotor_radius_m: propeller radius R, m (> 0).
    :param cap: upper bound of the ratio (> 1); applied where the model exceeds it or z <= 0.
    :return: thrust ratio in [1, cap], same shape as ``z_m`` (float for a scalar).
    """
    _check(rotor_radius_m, cap)
    z = np.asarray(z_m, dtype=np.float64)
    safe_z = np.where(z > 0.0, z, 1.0)
    with np.errstate(over="ignore"):  # huge x just means "capped"
        x = (rotor_radius_m / (4.0 * safe_z)) ** 2
    ok = (z > 0.0) & (x < 1.0 - 1.0 / cap)
    ratio = np.where(ok, 1.0 / (1.0 - np.where(ok, x, 0.0)), cap)
    ratio = np.minimum(ratio, cap)
    return float(ratio) if ratio.ndim == 0 else ratio


def ceiling_effect_ratio(
    z_m, rotor_radius_m: float, a1: float = 6.924, a2_cm: float = 3.782, cap: float = 1.5
):
    """Ceiling effect T_CE / T_inf = 1 / (1 - (1 / a1) (R / (a2 + z))^2), R, z, a2 in cm.

    The fit (Sanchez-Cuevas et al. 2017, as reproduced; unverified) works in centimetres,
    so R and z are converted from metres inside.

    :param z_m: distance from the rotor plane up to the ceiling, m (scalar or array).
    :param rotor_radius_m: propeller radius R, m (> 0).
    :param a1: dimensionless fit coefficient (> 0).
    :param a2_cm: fit offset, cm (>= 0).
    :param cap: upper bound of the ratio (> 1).
    :return: thrust ratio in [1, cap], same shape as ``z_m`` (float for a scalar).
    """
    _check(rotor_radius_m, cap)
    if not a1 > 0.0:
        raise ValueError(f"a1 must be > 0, got {a1}")
    z_cm = np.asarray(z_m, dtype=np.float64) * CM_PER_M
    r_cm = rotor_radius_m * CM_PER_M
    d = z_cm + a2_cm
    safe_d = np.where(d > 0.0, d, 1.0)
    with np.errstate(over="ignore"):
        x = (r_cm / safe_d) ** 2 / a1
    ok = (z_cm > 0.0) & (d > 0.0) & (x < 1.0 - 1.0 / cap)
    ratio = np.where(ok, 1.0 / (1.0 - np.where(ok, x, 0.0)), cap)
    ratio = np.minimum(ratio, cap)
    return float(ratio) if ratio.ndim == 0 else ratio


def _check(rotor_radius_m: float, cap: float) -> None:
    if not rotor_radius_m > 0.0:
        raise ValueError(f"rotor_radius_m must be > 0, got {rotor_radius_m}")
    if not cap > 1.0:
        raise ValueError(f"cap must be > 1, got {cap}")


@njit(cache=True)
def ground_ratio_nb(z_m: float, rotor_radius_m: float, cap: float) -> float:
    """Numba twin of :func:`ground_effect_ratio` for one rotor (scalar).

    Same formula rearranged to one division: 1 / (1 - R^2 / (16 z^2)) = 16 z^2 / (16 z^2 - R^2).
    """
    if z_m <= 0.0:
        return cap
    q = 16.0 * z_m * z_m
    r2 = rotor_radius_m * rotor_radius_m
    if r2 >= (1.0 - 1.0 / cap) * q:
        return cap
    return min(q / (q - r2), cap)


@njit(cache=True)
def ceiling_ratio_nb(z_m: float, rotor_radius_m: float, a1: float, a2_cm: float, cap: float) -> float:
    """Numba twin of :func:`ceiling_effect_ratio` for one rotor (scalar).

    Same formula rearranged to one division: a1 d^2 / (a1 d^2 - R^2), d = a2 + z (cm).
    """
    z_cm = z_m * CM_PER_M
    d = z_cm + a2_cm
    if z_cm <= 0.0 or d <= 0.0:
        return cap
    q = a1 * d * d
    r_cm = rotor_radius_m * CM_PER_M
    r2 = r_cm * r_cm
    if r2 >= (1.0 - 1.0 / cap) * q:
        return cap
    return min(q / (q - r2), cap)


@njit(cache=True)
def ground_increment_nb(z_m: float, r2_m2: float, threshold: float, cap: float) -> float:
    """Hot-path form of :func:`ground_ratio_nb` minus 1, with constants hoisted:
    ``r2_m2`` = R^2, ``threshold`` = 1 - 1/cap. Returns r_g - 1 = R^2 / (16 z^2 - R^2)."""
    if z_m <= 0.0:
        return cap - 1.0
    q = 16.0 * z_m * z_m
    if r2_m2 >= threshold * q:
        return cap - 1.0
    return min(r2_m2 / (q - r2_m2), cap - 1.0)


@njit(cache=True)
def ceiling_increment_nb(z_m: float, r2_cm2: float, a1: float, a2_cm: float, threshold: float,
                         cap: float) -> float:
    """Hot-path form of :func:`ceiling_ratio_nb` minus 1: r_c - 1 = R^2 / (a1 d^2 - R^2),
    d = a2 + z in cm, ``r2_cm2`` = R^2 in cm^2, ``threshold`` = 1 - 1/cap."""
    z_cm = z_m * CM_PER_M
    d = z_cm + a2_cm
    if z_cm <= 0.0 or d <= 0.0:
        return cap - 1.0
    q = a1 * d * d
    if r2_cm2 >= threshold * q:
        return cap - 1.0
    return min(r2_cm2 / (q - r2_cm2), cap - 1.0)


def sidewall_force(d_left_m, d_right_m, ou_lateral_n, ou_vertical_n, range_m: float,
                   max_lateral_n: float, max_vertical_n: float):
    """Sidewall force on one rotor (world y, z), N, before the corner gain (paper §IV-C3).

    Within ``range_m`` of the nearer wall the rotor is pulled towards it by
    strength * clip(max_lateral / 2 + ou_lateral, 0, max_lateral) and pushed vertically
    by strength * clip(ou_vertical, +-max_vertical), strength = 1 - d / range falling
    linearly from 1 at contact to 0 at ``range_m``; the OU states carry the randomness.

    :param d_left_m: rotor disk clearance to wall_left (y = 0), m.
    :param d_right_m: rotor disk clearance to wall_right (y = W), m.
    :return: (f_y, f_z) in N, zero where the nearer wall is ``range_m`` or farther.
    """
    dl = np.asarray(d_left_m, dtype=np.float64)
    dr = np.asarray(d_right_m, dtype=np.float64)
    d = np.minimum(dl, dr)
    strength = np.where(d < range_m, 1.0 - np.maximum(d, 0.0) / range_m, 0.0)
    lateral = strength * np.clip(0.5 * max_lateral_n + ou_lateral_n, 0.0, max_lateral_n)
    fy = np.where(dl > dr, lateral, -lateral)  # towards the nearer wall
    fz = strength * np.clip(ou_vertical_n, -max_vertical_n, max_vertical_n)
    return fy, fz


def corner_gain(d_wall_m, d_floor_m, range_m: float, gain: float):
    """Corner-effect factor on one rotor's proximity increments (paper §IV-C4).

    :param d_wall_m: clearance to the nearer wall, m.
    :param d_floor_m: clearance to the nearer of ground and ceiling, m.
    :return: ``gain`` where both are within ``range_m``, else 1.
    """
    near = (np.asarray(d_wall_m) <= range_m) & (np.asarray(d_floor_m) <= range_m)
    return np.where(near, gain, 1.0)


@njit(cache=True, fastmath=KERNEL_FASTMATH, inline="always")
def sidewall_force_nb(d_left_m: float, d_right_m: float, ou_lateral_n: float,
                      ou_vertical_n: float, range_m: float, max_lateral_n: float,
                      max_vertical_n: float, gain: float):
    """Numba twin of :func:`sidewall_force` times the corner ``gain``, for a rotor within
    range (the caller tests ``min(d_left_m, d_right_m) < range_m``: out of range the
    rotor's OU pair is not advanced either)."""
    strength = 1.0 - max(min(d_left_m, d_right_m), 0.0) / range_m
    fl = strength * min(max_lateral_n, max(0.0, 0.5 * max_lateral_n + ou_lateral_n))
    fy = gain * (fl if d_left_m > d_right_m else -fl)
    fz = gain * strength * min(max_vertical_n, max(-max_vertical_n, ou_vertical_n))
    return fy, fz


@njit(cache=True, fastmath=KERNEL_FASTMATH, inline="always")
def corner_gain_nb(d_wall_m: float, d_floor_m: float, range_m: float, gain: float,
                   on: bool) -> float:
    """Numba twin of :func:`corner_gain`; 1 when the effect is off."""
    return gain if (on and d_wall_m <= range_m and d_floor_m <= range_m) else 1.0
