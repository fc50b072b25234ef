"""Seeded in-step noise: a counter-based generator and Ornstein-Uhlenbeck updates.

Why counter-based: the single env and the vector env must draw the very same numbers
for the same seed, and the vector env must not call a Python ``Generator`` per env per
step. So every in-step normal is a pure function of (episode key, counter):

    counter = (control_step * n_substeps + substep) * CHANNELS_PER_SUBSTEP + pair
    u       = (SplitMix64(key + counter * golden_gamma) >> 11 + 1) * 2**-53   in (0, 1]
    n1, n2  = Box-Muller(u(2 * counter), u(2 * counter + 1))

The 64-bit episode key is drawn from the env's ``np_random`` at reset, so the whole
episode flows from the Gymnasium seed. Pairs 0-1 feed wind (x, y, z), pairs 2-5 the
sidewall states (lateral, vertical) of rotors 0-3.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Normal pairs reserved per physics substep (wind 2 pairs, sidewall 4 pairs).
PAIRS_PER_SUBSTEP = 8

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_ONE = np.uint64(1)
_TWO = np.uint64(2)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True)
def splitmix64(z: np.uint64) -> np.uint64:
    """SplitMix64 finaliser (Steele, Lea, Flood 2014): a bijective 64-bit mixer."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True)
def uniform(key: np.uint64, counter: np.uint64) -> float:
    """Uniform in (0, 1] from (key, counter); never 0 so log() is finite."""
    z = splitmix64(key + counter * _GOLDEN)
    return float((z >> _S11) + _ONE) * _INV53


@njit(cache=True)
def normal_pair(key: np.uint64, counter: np.uint64) -> tuple[float, float]:
    """Two independent standard normals (Box-Muller) from pair index ``counter``."""
    u1 = uniform(key, counter * _TWO)
    u2 = uniform(key, counter * _TWO + _ONE)
    r = math.sqrt(-2.0 * math.log(u1))
    a = 2.0 * math.pi * u2
    return r * math.cos(a), r * math.sin(a)


@njit(cache=True)
def pair_counter(step: int, substep: int, n_substeps: int, pair: int) -> np.uint64:
    """Counter of normal pair ``pair`` at (control step, substep)."""
    return np.uint64((step * n_substeps + substep) * PAIRS_PER_SUBSTEP + pair)


@njit(cache=True)
def ou_coeffs(dt_s: float, tau_s: float, std: float) -> tuple[float, float]:
    """Exact OU discretisation x' = a x + b n, stationary std ``std``: (a, b)."""
    a = math.exp(-dt_s / tau_s)
    return a, std * math.sqrt(1.0 - a * a)


def normals_reference(key: int, counters: np.ndarray) -> np.ndarray:
    """Plain-numpy reference of :func:`normal_pair` (for tests): (len(counters), 2)."""
    key = np.uint64(key)
    out = np.empty((len(counters), 2))
    with np.errstate(over="ignore"):
        for i, c in enumerate(np.asarray(counters, dtype=np.uint64)):
            us = []
            for j in (np.uint64(2) * c, np.uint64(2) * c + np.uint64(1)):
                z = key + j * _GOLDEN
                z = (z ^ (z >> _S30)) * _M1
                z = (z ^ (z >> _S27)) * _M2
                z = z ^ (z >> _S31)
                us.append(float((z >> _S11) + _ONE) * _INV53)
            r = np.sqrt(-2.0 * np.log(us[0]))
            out[i] = r * np.cos(2 * np.pi * us[1]), r * np.sin(2 * np.pi * us[1])
    return out
