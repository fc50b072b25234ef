"""Seeded in-step noise: a counter-based generator and Ornstein-Uhlenbeck updates.

Why counter-based: the single env and the vector env must draw the very same numbers
for the same seed, and the vector env must not call a Python ``Generator`` per env per
step. So every in-step random number is a pure function of (episode key, counter):

    counter = (control_step * n_substeps + substep) * CHANNELS_PER_SUBSTEP + channel
    u       = ((SplitMix64(key + counter * golden_gamma) >> 11) + 1) * 2**-53   in (0, 1]
    xi      = sqrt(3) * (2 u - 1)       mean 0, variance 1 (standardised uniform)

Channels 0-2 drive the wind (x, y, z), channels 3 + 2 i and 4 + 2 i the sidewall
(lateral, vertical) state of rotor i. The 64-bit episode key is drawn from the env's
``np_random`` at reset, so the whole episode flows from the Gymnasium seed.

Why uniform innovations and not Box-Muller normals: each OU state is a geometric sum of
many innovations (about (1 + a^2) / (1 - a^2) effective terms, a = exp(-dt / tau): ~200 for
the wind, ~10 for the sidewall), so it is Gaussian by the central limit theorem to within
an excess kurtosis of -1.2 (1 - a^2) / (1 + a^2) (-0.006 wind, -0.12 sidewall), while a
uniform costs one hash instead of two hashes, a log, a sqrt, a sin and a cos (measured
~2 ns per innovation vs 30-50 ns per Box-Muller pair). ``normal_pair`` (Box-Muller) is kept for users who want exact
normals from the same stream.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Random channels reserved per physics substep (wind 3, sidewall 8, spare 5).
CHANNELS_PER_SUBSTEP = 16
_SQRT3 = 1.7320508075688772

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
def innovation(key: np.uint64, counter: np.uint64) -> float:
    """Standardised uniform (mean 0, variance 1, support +-sqrt(3)) from (key, counter)."""
    return _SQRT3 * (2.0 * uniform(key, counter) - 1.0)


@njit(cache=True)
def channel_counter(step: int, substep: int, n_substeps: int, channel: int) -> np.uint64:
    """Counter of random channel ``channel`` at (control step, substep)."""
    return np.uint64((step * n_substeps + substep) * CHANNELS_PER_SUBSTEP + channel)


@njit(cache=True)
def ou_coeffs(dt_s: float, tau_s: float, std: float) -> tuple[float, float]:
    """Exact OU discretisation x' = a x + b n, stationary std ``std``: (a, b)."""
    a = math.exp(-dt_s / tau_s)
    return a, std * math.sqrt(1.0 - a * a)


def uniforms_reference(key: int, counters) -> np.ndarray:
    """Plain-numpy reference of :func:`uniform` (for tests), vectorised over counters."""
    c = np.asarray(counters, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = np.uint64(key) + c * _GOLDEN
        z = (z ^ (z >> _S30)) * _M1
        z = (z ^ (z >> _S27)) * _M2
        z = z ^ (z >> _S31)
    return ((z >> _S11) + _ONE).astype(np.float64) * _INV53
