r"""Compiled screens of :mod:`hyswarm.safety` (numba, ``cache=True``).

The same floating-point operations as the numpy code they replace (so the screens keep
exactly the same couples): the swept balls of :func:`hyswarm.safety.swept_balls` and the
pair lower bound ``|c_i - c_j| - R_i - R_j`` of :func:`hyswarm.safety._close_pairs`
(``np.linalg.norm`` of a 2-vector is ``sqrt(x*x + y*y)``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._numba_cells import bounds, cell_list, forward_cell, grid_shape

HUGE = 1e100
"""As :data:`hyswarm.safety.HUGE`."""


@njit(cache=True, inline="always")
def _lo(a, b):  # pragma: no cover - compiled
    """``np.minimum``: nan if either is nan."""
    return a if (a <= b or a != a) else b


@njit(cache=True, inline="always")
def _hi(a, b):  # pragma: no cover - compiled
    """``np.maximum``: nan if either is nan."""
    return a if (a >= b or a != a) else b


@njit(cache=True, error_model="numpy")
def swept_balls(t, p, v, k, centre, radius):  # pragma: no cover - compiled
    """Centres ``(K, n, 2)`` and radii ``(K, n)`` of the steps starting at samples ``k``."""
    n = p.shape[1]
    for q in range(k.shape[0]):
        s = k[q]
        h3 = (t[s + 1] - t[s]) / 3.0
        for i in range(n):
            x0 = p[s, i, 0]
            y0 = p[s, i, 1]
            x3 = p[s + 1, i, 0]
            y3 = p[s + 1, i, 1]
            x1 = x0 + h3 * v[s, i, 0]
            y1 = y0 + h3 * v[s, i, 1]
            x2 = x3 - h3 * v[s + 1, i, 0]
            y2 = y3 - h3 * v[s + 1, i, 1]
            cx = 0.5 * (_lo(_lo(_lo(x0, x1), x2), x3) + _hi(_hi(_hi(x0, x1), x2), x3))
            cy = 0.5 * (_lo(_lo(_lo(y0, y1), y2), y3) + _hi(_hi(_hi(y0, y1), y2), y3))
            centre[q, i, 0] = cx
            centre[q, i, 1] = cy
            r2 = -np.inf
            for x, y in ((x0, y0), (x1, y1), (x2, y2), (x3, y3)):
                dx = x - cx
                dy = y - cy
                d = math.sqrt(dx * dx + dy * dy)
                if d > r2 or d != d:
                    r2 = d
            radius[q, i] = r2


@njit(cache=True)
def close_pairs(centre, radius, thr):  # pragma: no cover - compiled
    """``(step, i, j)``, ``i < j``, with ``|c_i - c_j| - R_i - R_j < thr`` over every pair of
    each step (sorted), judgeable balls only (finite, below :data:`HUGE`); ``thr >= 0``.

    A pair with ``d² > 1.0001 (thr + R_i + R_j)²`` is left out without the square root: its
    bound exceeds ``thr`` by 4e-5 of ``thr + R_i + R_j``, far above the round-off of the
    three operations; every other pair is decided by the bound as numpy computes it."""
    K, n = radius.shape
    cap = 1024
    ks = np.empty(cap, np.int64)
    is_ = np.empty(cap, np.int64)
    js = np.empty(cap, np.int64)
    w = 0
    xs = np.empty(n)
    ys = np.empty(n)
    rs = np.empty(n)
    for k in range(K):
        for i in range(n):
            r = radius[k, i]
            cx = centre[k, i, 0]
            cy = centre[k, i, 1]
            if r < HUGE and r > -np.inf and abs(cx) < HUGE and abs(cy) < HUGE:
                xs[i] = cx
                ys[i] = cy
                rs[i] = r
            else:  # not judgeable: no pair (nan fails every comparison below)
                xs[i] = np.nan
                ys[i] = np.nan
                rs[i] = np.nan
        for i in range(n):
            xi = xs[i]
            yi = ys[i]
            ri = rs[i]
            near = 0  # a branch-free pass first (most rows have no candidate)
            for j in range(i + 1, n):
                dx = xi - xs[j]
                dy = yi - ys[j]
                reach = thr + ri + rs[j]
                near += dx * dx + dy * dy <= 1.0001 * (reach * reach)
            if near == 0:
                continue
            for j in range(i + 1, n):
                dx = xi - xs[j]
                dy = yi - ys[j]
                d2 = dx * dx + dy * dy
                reach = thr + ri + rs[j]
                if not d2 <= 1.0001 * (reach * reach):
                    continue
                lb = math.sqrt(d2) - ri - rs[j]
                if lb < thr:
                    if w == cap:
                        cap *= 2
                        ks = _grow(ks, cap)
                        is_ = _grow(is_, cap)
                        js = _grow(js, cap)
                    ks[w] = k
                    is_[w] = i
                    js[w] = j
                    w += 1
    return ks[:w].copy(), is_[:w].copy(), js[:w].copy()


@njit(cache=True)
def _grow(a, cap):  # pragma: no cover - compiled
    out = np.empty(cap, a.dtype)
    out[: a.shape[0]] = a
    return out


@njit(cache=True, error_model="numpy")
def min_pair_distance_cells(P, out):  # pragma: no cover - compiled
    """``out[k] = min_{i<j} hypot(P[k, j] - P[k, i])`` for runs ``P (K, n, 2)`` of finite
    points, by a cell list of side ``s`` (:func:`hyswarm._numba_cells.cell_list`): every pair
    closer than ``s`` lies in neighbouring cells, so once some pair is found within ``s`` the
    smallest ``hypot`` among the pairs of neighbouring cells is the minimum; ``s`` starts at twice the mean spacing and doubles
    until a pair is found.  Returns False (``out[k]`` unset) when a run's cell grid would
    exceed ``4 n + 64`` cells (the caller uses the k-d tree)."""
    K, n = P.shape[0], P.shape[1]
    for k in range(K):
        Pk = P[k]
        xmin, ymin, xmax, ymax = bounds(Pk, 0, n)
        area = (xmax - xmin) * (ymax - ymin)
        span = max(xmax - xmin, ymax - ymin)
        s = 2.0 * math.sqrt(area / n) if area > 0 else 2.0 * span / n
        if not s > 0:  # every agent at one point
            out[k] = 0.0
            continue
        best = np.inf
        while True:
            ok, ncx, ncy = grid_shape(xmin, ymin, xmax, ymax, s, n)
            if not ok:
                return False
            start, items, _, _ = cell_list(Pk, 0, n, xmin, ymin, s, ncx, ncy)
            for cy in range(ncy):
                for cx in range(ncx):
                    c = cx + ncx * cy
                    for a in range(start[c], start[c + 1]):
                        i = items[a]
                        for nb in range(5):
                            g = forward_cell(cx, cy, nb, ncx, ncy)
                            if g < 0:
                                continue
                            b0 = a + 1 if nb == 0 else start[g]
                            for b in range(b0, start[g + 1]):
                                j = items[b]
                                lo_ = min(i, j)
                                hi_ = max(i, j)
                                d = np.hypot(Pk[hi_, 0] - Pk[lo_, 0], Pk[hi_, 1] - Pk[lo_, 1])
                                if d < best:
                                    best = d
            if best < s * (1.0 - 1e-12):  # a pair within s: no farther-cell pair is closer
                break
            s *= 2.0
        out[k] = best
    return True
