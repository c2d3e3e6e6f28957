r"""The one compiled cell list (numba, ``cache=True``).

Used by the radius graph's Verlet list (:func:`hyswarm._numba_loop.verlet_pairs`) and by the
smallest-distance screen of the safety assessment (:func:`hyswarm._numba_safety.
min_pair_distance_cells`).  Points ``P[lo:lo + n]`` are binned into square cells of side ``cs``
from the corner ``(xmin, ymin)`` (cell ``cx + ncx cy``, ``cx = min(int((x - xmin) / cs),
ncx - 1)``), by a counting sort: the points of cell ``c`` are ``items[start[c]:start[c + 1]]``,
in ascending index.  Every pair of points closer than ``cs`` then lies in one cell or in two
cells that touch; :func:`forward_cell` names the four "forward" neighbours of a cell (and the
cell itself), so that each such pair of cells is visited once.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["bounds", "cell_list", "forward_cell", "grid_shape"]


@njit(cache=True, error_model="numpy")
def bounds(P, lo, n):  # pragma: no cover - compiled
    """``(xmin, ymin, xmax, ymax)`` of the points ``P[lo:lo + n]``."""
    xmin = np.inf
    ymin = np.inf
    xmax = -np.inf
    ymax = -np.inf
    for i in range(lo, lo + n):
        xmin = min(xmin, P[i, 0])
        xmax = max(xmax, P[i, 0])
        ymin = min(ymin, P[i, 1])
        ymax = max(ymax, P[i, 1])
    return xmin, ymin, xmax, ymax


@njit(cache=True, error_model="numpy")
def grid_shape(xmin, ymin, xmax, ymax, cs, n):  # pragma: no cover - compiled
    """``(ok, ncx, ncy)``: the cells of side ``cs`` covering the box; ``ok`` is False (and the
    shape unset) when there would be more than ``4 n + 64`` of them (a spread-out set of
    points: the callers then use a k-d tree)."""
    fx = (xmax - xmin) / cs
    fy = (ymax - ymin) / cs
    if not (fx + 1.0) * (fy + 1.0) <= 4.0 * n + 64.0:
        return False, 0, 0
    return True, int(fx) + 1, int(fy) + 1


@njit(cache=True, error_model="numpy")
def cell_list(P, lo, n, xmin, ymin, cs, ncx, ncy):  # pragma: no cover - compiled
    """``(start, items, xs, ys)``: the cell list of the points ``P[lo:lo + n]`` (module
    docstring); ``items`` are local indices ``q`` (the point ``P[lo + q]``), and ``xs``, ``ys``
    the points' coordinates in the same order (``xs[a] = P[lo + items[a], 0]``)."""
    cell = np.empty(n, np.int64)
    start = np.zeros(ncx * ncy + 1, np.int64)
    for q in range(n):
        cx = min(int((P[lo + q, 0] - xmin) / cs), ncx - 1)
        cy = min(int((P[lo + q, 1] - ymin) / cs), ncy - 1)
        cell[q] = cx + ncx * cy
        start[cell[q] + 1] += 1
    for c in range(ncx * ncy):
        start[c + 1] += start[c]
    items = np.empty(n, np.int64)
    xs = np.empty(n)
    ys = np.empty(n)
    pos = start[:-1].copy()
    for q in range(n):
        d = pos[cell[q]]
        items[d] = q
        xs[d] = P[lo + q, 0]
        ys[d] = P[lo + q, 1]
        pos[cell[q]] += 1
    return start, items, xs, ys


@njit(cache=True, inline="always")
def forward_cell(cx, cy, nb, ncx, ncy):  # pragma: no cover - compiled
    """Cell ``nb`` (0..4) of the stencil of cell ``(cx, cy)``: itself, then its neighbours
    ``(+1, 0)``, ``(-1, +1)``, ``(0, +1)``, ``(+1, +1)``; ``-1`` outside the grid.  Each pair
    of touching cells is one cell and a forward neighbour of it exactly once."""
    gx = cx + (0, 1, -1, 0, 1)[nb]
    gy = cy + (0, 0, 1, 1, 1)[nb]
    if 0 <= gx < ncx and gy < ncy:
        return gx + ncx * gy
    return -1
