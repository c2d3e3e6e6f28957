"""``atan2`` and ``asin`` from the C library as numpy ufuncs (numba ``vectorize``, ``cache=True``).

numpy's own ``arctan2``/``arcsin`` (SIMD, SVML on AVX-512 machines) differ from libm's in the
last bit for about 8% of arguments; the compiled kernels (:mod:`hyswarm._numba_loop`) call
libm.  The shell guards (:mod:`hyswarm.avoidance`) use these two ufuncs so that the reference
path and the compiled loop compute every guard the same way, bit for bit: a guard decision is
then never a matter of which implementation evaluated it (``tests/test_loop.py``).  ``cos``,
``sin``, ``hypot`` and ``%`` already agree (tested there too).
"""

from __future__ import annotations

import math

from numba import vectorize


@vectorize(["float64(float64, float64)"], cache=True)
def atan2(y, x):  # pragma: no cover - compiled
    return math.atan2(y, x)


@vectorize(["float64(float64)"], cache=True)
def asin(x):  # pragma: no cover - compiled
    return math.asin(x)
