"""The fast-math flags of the compiled hot path, in one place.

FMA contraction and reciprocal multiplication only, so that sums keep their written
order. Adding "reassoc" was measured 7 % faster but made freshly compiled and
cache-loaded code disagree in the last bits (tests/test_compile_cache.py); there are no
NaN/inf flags because the loss-of-control test relies on ``isfinite``.
"""

KERNEL_FASTMATH = {"contract", "arcp"}  # a set: numba refuses a frozenset
