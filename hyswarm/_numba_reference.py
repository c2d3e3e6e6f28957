r"""The reference :math:`f^*(t)`, written once and compiled (numba, ``cache=True``).

:class:`hyswarm.config.Reference` is piecewise linear in the shape variables
``[mu_x, mu_y, a1, a2, theta]`` between its waypoints (held outside them), and
:math:`f^* = f(\mu, \theta, a_1, a_2)` by eq. (9).  The interpolation (:func:`shape_at`,
numpy's ``np.interp`` operation for operation) and eq. (9) (:func:`shape_moments`) exist
only here: :meth:`~hyswarm.config.Reference.f_star` and
:meth:`~hyswarm.config.Reference.shape_at` call them over times, and the compiled loop
(:mod:`hyswarm._numba_loop`) at its stage times (:func:`fstar_at`), so f* is the same
numbers on the reference and the compiled path (``cos``/``sin`` are libm's on both).
(:func:`hyswarm.moments.moments_from_shape`, eq. (9) for the waypoints while a config is
read, stays numpy: routed through here it would load numba for every ``hyswarm check``,
0.4 s CPU; ``tests/test_loop.py`` checks the two agree.)

A reference in the kernels' layout (:func:`pack`, one row ``k`` per run): waypoint times
``wt (K, P)``, shapes ``ws (K, P, 5)`` and counts ``nw (K,)``; the intervals on which f* is
constant ``ci (K, Q, 2)`` with f* there ``cv (K, Q, 5)`` and counts ``nq (K,)``
(:meth:`~hyswarm.config.Reference.constant_intervals`: f* there is returned without
evaluating ``cos``/``sin``; the value is the one the interpolation gives).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["f_star", "fstar_at", "fstar_times", "pack", "shape_at", "shape_moments", "shape_times", "shapes"]


@njit(cache=True, error_model="numpy")
def shape_moments(mx, my, a1, a2, th, out):  # pragma: no cover
    """Eq. (9): ``out = [mu_x, mu_y, M2x, Mxy, M2y]`` of the shape ``(mu, theta, a1, a2)``."""
    c2 = np.cos(2.0 * th)
    d = a1 - a2
    out[0] = mx
    out[1] = my
    out[2] = 0.5 * (2.0 * mx * mx + a1 + a2 + d * c2)
    out[3] = mx * my + d * np.sin(th) * np.cos(th)
    out[4] = 0.5 * (2.0 * my * my + a1 + a2 - d * c2)


@njit(cache=True, error_model="numpy")
def shape_at(t, k, wt, ws, nw, out):  # pragma: no cover
    """The shape variables of run ``k`` at time ``t`` into ``out`` (5,): ``np.interp`` of each
    column (linear between waypoints, held outside), the same operations."""
    m = nw[k]
    j = 0
    while j + 1 < m and wt[k, j + 1] <= t:
        j += 1
    for c in range(5):
        if m == 1 or t < wt[k, 0]:
            out[c] = ws[k, 0, c]
        elif j == m - 1:
            out[c] = ws[k, m - 1, c]
        elif wt[k, j] == t:
            out[c] = ws[k, j, c]
        else:
            slope = (ws[k, j + 1, c] - ws[k, j, c]) / (wt[k, j + 1] - wt[k, j])
            r = slope * (t - wt[k, j]) + ws[k, j, c]
            if np.isnan(r):
                r = slope * (t - wt[k, j + 1]) + ws[k, j + 1, c]
                if np.isnan(r) and ws[k, j, c] == ws[k, j + 1, c]:
                    r = ws[k, j, c]
            out[c] = r


@njit(cache=True, error_model="numpy")
def fstar_at(t, k, wt, ws, nw, ci, cv, nq, out):  # pragma: no cover
    """f*(t) of run ``k`` into ``out`` (5,): :func:`shape_at`, then eq. (9)
    (:func:`shape_moments`); inside a constant interval its stored value."""
    for q in range(nq[k]):
        if ci[k, q, 0] <= t <= ci[k, q, 1]:
            for c in range(5):
                out[c] = cv[k, q, c]
            return
    s = np.empty(5)
    shape_at(t, k, wt, ws, nw, s)
    shape_moments(s[0], s[1], s[2], s[3], s[4], out)


@njit(cache=True, error_model="numpy")
def fstar_times(ts, k, wt, ws, nw, ci, cv, nq, out):  # pragma: no cover
    """:func:`fstar_at` at every time of ``ts`` (m,) into ``out`` (m, 5)."""
    for i in range(ts.shape[0]):
        fstar_at(ts[i], k, wt, ws, nw, ci, cv, nq, out[i])


@njit(cache=True, error_model="numpy")
def shape_times(ts, k, wt, ws, nw, out):  # pragma: no cover
    """:func:`shape_at` at every time of ``ts`` (m,) into ``out`` (m, 5)."""
    for i in range(ts.shape[0]):
        shape_at(ts[i], k, wt, ws, nw, out[i])


def pack(refs: Any) -> tuple[Array, Array, IntArray, Array, Array, IntArray]:
    """References (one per run) in the kernels' layout (module docstring)."""
    K = len(refs)
    P = max(len(r._t) for r in refs)
    cons = [r.constant_intervals() for r in refs]
    Q = max(1, max(len(c) for c in cons))
    wt = np.zeros((K, P))
    ws = np.zeros((K, P, 5))
    nw = np.zeros(K, np.int64)
    ci = np.zeros((K, Q, 2))
    cv = np.zeros((K, Q, 5))
    nq = np.zeros(K, np.int64)
    for k, r in enumerate(refs):
        m = len(r._t)
        wt[k, :m] = r._t
        ws[k, :m] = r._shape
        nw[k] = m
        for q, (a, b) in enumerate(cons[k]):
            ci[k, q] = (a, b)
            fstar_at(float(a), k, wt, ws, nw, ci, cv, nq, cv[k, q])  # nq[k] = 0 yet: interpolated
        nq[k] = len(cons[k])
    return wt, ws, nw, ci, cv, nq


def _times(t: Any) -> tuple[Array, tuple[int, ...]]:
    tt = np.asarray(t, dtype=float)
    return np.ascontiguousarray(tt).reshape(-1), tt.shape


def f_star(tables: Any, t: Any) -> Array:
    """f* of the packed reference ``tables`` (one run) at times ``t``, ``t.shape + (5,)``."""
    ts, shape = _times(t)
    out = np.empty((ts.size, 5))
    kernel: Any = fstar_times
    kernel(ts, 0, *tables, out)
    return out.reshape(shape + (5,))


def shapes(tables: Any, t: Any) -> Array:
    """The shape variables of the packed reference at times ``t``, ``t.shape + (5,)``."""
    ts, shape = _times(t)
    out = np.empty((ts.size, 5))
    kernel: Any = shape_times
    kernel(ts, 0, *tables[:3], out)
    return out.reshape(shape + (5,))
