"""tan and sin for the certificate's rollouts: polynomials on the small angles the tilts
take, libm beyond them.

The rollouts call tan (the tilt's acceleration) and sin (the angle law's error) at every
step of every backup, and libm's are most of a step's cost. Tilts stay within the tilt
limit (0.31 rad at the default config) and their errors within twice it, so an odd
polynomial suffices there: x + x z P(z), z = x^2, with P the Chebyshev interpolant of
(f(x) - x) / x^3 on z in [0, X^2] (10 nodes for tan, X = 0.5; 6 for sin, X = 0.8; sin(x) / x is then 1 + z P(z)),
computed at 40 digits and rounded to double. Over |x| <= X tan and sin are within one
unit in the last place of the correctly rounded value and sin(x) / x within two of
libm's quotient (tests/test_trig.py checks them against libm on a dense grid); outside,
libm is called.
"""

from __future__ import annotations

import math

from numba import njit

from tunnel_env.fastmath import KERNEL_FASTMATH as _FM

TAN_MAX_RAD, SIN_MAX_RAD = 0.5, 0.8
_T0, _T1, _T2, _T3, _T4 = (0.3333333333333332, 0.13333333333343012, 0.053968253955513294,
                           0.021869489185321982, 0.008863218780409755)
_T5, _T6, _T7, _T8, _T9 = (0.0035923753029336305, 0.0014536250123806105, 0.0006021266198609584,
                           0.00019985107063476715, 0.00016416205844199593)
_S0, _S1, _S2, _S3, _S4, _S5 = (-0.16666666666666663, 0.008333333333330467, -0.00019841269836043575,
                                2.7557315738586845e-06, -2.5051057394492127e-08, 1.5912864224903485e-10)


@njit(cache=True, fastmath=_FM, inline="always")
def tan_small(x):
    """tan(x) (x in rad): the polynomial for |x| <= TAN_MAX_RAD, libm beyond."""
    if abs(x) > TAN_MAX_RAD:
        return math.tan(x)
    z = x * x
    p = _T9
    p = p * z + _T8
    p = p * z + _T7
    p = p * z + _T6
    p = p * z + _T5
    p = p * z + _T4
    p = p * z + _T3
    p = p * z + _T2
    p = p * z + _T1
    p = p * z + _T0
    return x + x * z * p


@njit(cache=True, fastmath=_FM, inline="always")
def _sin_poly(z):
    """P(z) of sin(x) = x + x z P(z), z = x^2 <= SIN_MAX_RAD^2."""
    p = _S5
    p = p * z + _S4
    p = p * z + _S3
    p = p * z + _S2
    p = p * z + _S1
    return p * z + _S0


@njit(cache=True, fastmath=_FM, inline="always")
def sin_small(x):
    """sin(x) (x in rad): the polynomial for |x| <= SIN_MAX_RAD, libm beyond."""
    if abs(x) > SIN_MAX_RAD:
        return math.sin(x)
    z = x * x
    return x + x * z * _sin_poly(z)


@njit(cache=True, fastmath=_FM, inline="always")
def sinc_of_square(z):
    """sin(a) / a for a = sqrt(z) (z >= 0, rad^2; 1 at 0), without the square root where
    a <= SIN_MAX_RAD: sin(a) / a = 1 + z P(z), the same P as sin_small."""
    if z > SIN_MAX_RAD * SIN_MAX_RAD:
        a = math.sqrt(z)
        return math.sin(a) / a
    return 1.0 + z * _sin_poly(z)
