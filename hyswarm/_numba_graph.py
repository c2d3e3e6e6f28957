r"""Compiled location of radius-graph link changes (numba, ``cache=True``).

:func:`link_times` is :func:`hyswarm.simulate._link_times_rel`'s computation for every pair
in one loop: the root of ``|d(s)| - radius`` on the step's cubic Hermite interpolant of the
pair's relative position (:func:`hyswarm._numba_solver.hermite_weights`, the weights
:func:`hyswarm.solver.hermite` uses) by the Illinois iteration of :func:`hyswarm.solver.illinois`
(:func:`hyswarm._numba_solver.illinois_trial` / ``illinois_update``, its stopping rule and
its 200-iteration cap), one bracket at a time.  Element by element the vectorised numpy
iteration does exactly this (the iteration counter is shared, but every bracket is active
from the first iteration until it closes), so the times are the same to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._numba_solver import hermite_weights, illinois_trial, illinois_update
from .solver import ILLINOIS_BISECT_AFTER, ILLINOIS_MAX_ITER


@njit(cache=True, error_model="numpy", inline="always")
def _gap(d0x, d0y, w0x, w0y, d1x, d1y, w1x, w1y, hh, s, radius, sg):  # pragma: no cover
    """``sg (|hermite(d0, w0, d1, w1, hh, s)| - radius)``."""
    h00, h10, h01, h11 = hermite_weights(s)
    rx = h00 * d0x + (h10 * hh) * w0x + h01 * d1x + (h11 * hh) * w1x
    ry = h00 * d0y + (h10 * hh) * w0y + h01 * d1y + (h11 * hh) * w1y
    return sg * (np.hypot(rx, ry) - radius)


@njit(cache=True, error_model="numpy")
def link_times(d0, w0, d1, w1, hp, radius, tol, out):  # pragma: no cover - compiled
    """``out[q]``: the offset in its step where pair ``q``'s distance crosses ``radius``
    (the right end of the final bracket, as :func:`hyswarm.solver.illinois` returns it)."""
    for q in range(hp.shape[0]):
        h = hp[q]
        d0x = d0[q, 0]
        d0y = d0[q, 1]
        w0x = w0[q, 0]
        w0y = w0[q, 1]
        d1x = d1[q, 0]
        d1y = d1[q, 1]
        w1x = w1[q, 0]
        w1y = w1[q, 1]
        g0 = np.hypot(d0x, d0y) - radius
        sg = 1.0 if g0 > 0 else -1.0
        scale = h if h > 0 else 1.0
        fa = abs(g0)
        if fa < 1e-300:  # np.maximum(|g0|, 1e-300): nan stays nan
            fa = 1e-300
        fb = _gap(d0x, d0y, w0x, w0y, d1x, d1y, w1x, w1y, h, h / scale, radius, sg)
        if fb > -1e-300:  # np.minimum(fb, -1e-300): nan stays nan
            fb = -1e-300
        a = 0.0
        b = h
        side = 0
        it = 0
        while b - a > tol and it < ILLINOIS_MAX_ITER:
            it += 1
            c = illinois_trial(a, b, fa, fb, tol, it, ILLINOIS_BISECT_AFTER)
            fc = _gap(d0x, d0y, w0x, w0y, d1x, d1y, w1x, w1y, h, c / scale, radius, sg)
            a, b, fa, fb, side, _ = illinois_update(a, b, fa, fb, side, c, fc)
        out[q] = b
