r"""The one integrator of hyswarm: an RK4 step, its dense output, and a vectorised root-finder.

Everything that integrates in the package calls these three functions
(:mod:`hyswarm.simulate`, :func:`hyswarm.consensus.run_estimator`, the numeric
evidence in :mod:`hyswarm.symbolic`, campaigns and benchmarks).  They know
nothing of swarms: a right-hand side is any callable ``f(t, y) -> dy/dt`` (or
``f(t, y, arg)`` with a per-stage argument, see :func:`rk4_step`).

API
---
``rk4_step(f, t, y, h, *, k1=None, stages=None) -> y1``
    One classical fourth-order Runge-Kutta step.  ``t`` and ``h`` may be
    scalars or arrays that broadcast against ``y`` row-wise (``t``/``h`` of
    shape ``(m,)`` with ``y`` of shape ``(m, ...)``): then every row advances
    by its own step, which is how :func:`hyswarm.simulate.simulate_batch`
    integrates K runs of different event times as one state.  ``k1`` reuses a
    derivative already evaluated at ``(t, y)``.  ``stages`` is a 4-tuple of
    extra arguments handed to ``f`` at the four stages (``f(t, y, stages[i])``),
    used to blend a mode switch into the quadrature (:mod:`hyswarm.events`).
``rk4_integrate(f, y0, t_end, dt) -> y(t_end)``
    Fixed steps of :func:`rk4_step` from ``t = 0`` (``round(t_end/dt)`` steps).
``hermite(y0, d0, y1, d1, h, s) -> y(s)``
    Cubic Hermite interpolant of a step (values and derivatives at both ends)
    at fractions ``s`` of the step; ``s`` scalar or one fraction per leading row.
    Its error is :math:`O(h^4)`, matching RK4's local error.
``illinois(f, a, b, fa, fb, tol, payload=...) -> (a, b, fb, payload)``
    Simultaneous Illinois (regula falsi with the Illinois halving) on ``k``
    independent brackets, ``fa > 0 >= fb``; every bracket is narrowed until it
    is at most ``tol`` wide.  ``f(c) -> (fc, payload)`` evaluates all brackets
    at once; ``payload`` is a tuple of arrays with leading axis ``k`` kept at
    the right ends (the first point past the root).  A scalar problem is the
    case ``k = 1``.

Stability of the explicit step (:func:`rk4_stable_step`): on the negative real
axis RK4 is stable for :math:`h|\lambda| \le 2.785`; :data:`RK4_REAL_STABILITY`.  Its
region contains the closed left half-disk of radius 2.6156 (:data:`RK4_DISK_STABILITY`),
the step :mod:`hyswarm.stiffness` takes for modes that may be complex.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ILLINOIS_BISECT_AFTER",
    "ILLINOIS_MAX_ITER",
    "RK4_DISK_STABILITY",
    "RK4_REAL_STABILITY",
    "hermite",
    "illinois",
    "rk4_integrate",
    "rk4_stable_step",
    "rk4_step",
]

Array = NDArray[np.float64]

RK4_REAL_STABILITY = 2.785293563405282
"""Largest ``h|λ|`` for which RK4 is stable on a real negative eigenvalue ``λ``
(the real root of ``1 + z + z²/2 + z³/6 + z⁴/24 = ±1`` with ``z = -2.785...``)."""

RK4_DISK_STABILITY = 2.6155876
"""Radius of the largest closed left half-disk inside RK4's stability region
``|1 + z + z²/2 + z³/6 + z⁴/24| <= 1``: the boundary's nearest point in ``Re z <= 0`` is at
``|z| = 2.61558769`` (argument 2.1423 rad), rounded down (``tests/test_stiffness.py``)."""


ILLINOIS_MAX_ITER = 200
"""Iterations :func:`illinois` takes at most (the compiled locators use the same rule)."""
ILLINOIS_BISECT_AFTER = 60
"""Iterations after which :func:`illinois` bisects."""


def _rows(a: Any, y: Array) -> Any:
    """``a`` (scalar or per-row array) shaped to broadcast against ``y`` row-wise."""
    if np.ndim(a) == 0:
        return a
    a = np.asarray(a)
    return a.reshape(a.shape + (1,) * (y.ndim - a.ndim))


def rk4_step(
    f: Callable[..., Array],
    t: Any,
    y: Array,
    h: Any,
    *,
    k1: Array | None = None,
    stages: Sequence[Any] | None = None,
    rows: NDArray[np.int64] | None = None,
) -> Array:
    """One classical RK4 step from ``(t, y)`` with step ``h`` (see the module docstring).

    With ``rows``, ``t`` and ``h`` are per group (e.g. per run, ``(K,)``) and row
    ``i`` of ``y`` advances by ``h[rows[i]]``.  The stage arithmetic is
    :func:`hyswarm._numba_solver.rk4_stage`, the one the compiled loop runs.
    """
    nb = _compiled()
    y = np.asarray(y, dtype=float)
    hr = np.asarray(h if rows is None else np.asarray(h)[rows], dtype=float)
    lead = y.shape[: hr.ndim]
    m = int(np.prod(lead))
    Y = np.ascontiguousarray(y).reshape(m, y.size // m if m else 0)
    H = np.ascontiguousarray(np.broadcast_to(hr, lead)).reshape(m)
    times = (t, t + 0.5 * h, t + 0.5 * h, t + h)
    acc = np.empty_like(Y)

    def stage(q: int, k: Any) -> Array:
        out = np.empty_like(Y)
        nb.rk4_stage(q, Y, H, np.ascontiguousarray(k, dtype=float).reshape(Y.shape), acc, out)
        return out.reshape(y.shape)

    if k1 is not None:
        a = k1
    else:
        a = f(t, y) if stages is None else f(t, y, stages[0])
    for q in range(3):
        ys = stage(q, a)
        a = f(times[q + 1], ys) if stages is None else f(times[q + 1], ys, stages[q + 1])
    return stage(3, a)


def rk4_integrate(f: Callable[[float, Array], Array], y0: Any, t_end: float, dt: float) -> Array:
    """``y(t_end)`` by ``round(t_end / dt)`` fixed RK4 steps from ``y(0) = y0``."""
    y = np.array(y0, dtype=float)
    for k in range(round(t_end / dt)):
        y = rk4_step(f, k * dt, y, dt)
    return y


def rk4_stable_step(rate: float) -> float:
    """Largest stable RK4 step for a real mode of decay rate ``rate`` (``inf`` for ``rate <= 0``)."""
    return RK4_REAL_STABILITY / rate if rate > 0 else float("inf")


def hermite(y0: Array, d0: Array, y1: Array, d1: Array, h: Any, s: Any) -> Array:
    """Cubic Hermite interpolant between ``(y0, d0)`` and ``(y1, d1)`` at fractions ``s``
    (:func:`hyswarm._numba_solver.hermite_rows`, the formula the compiled loop uses)."""
    nb = _compiled()
    y0, d0, y1, d1 = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(y0, d0, y1, d1))
    s = np.asarray(s, dtype=float)
    hh = np.asarray(h, dtype=float)
    lead = y0.shape[: max(s.ndim, hh.ndim)]
    m = int(np.prod(lead))
    rows = [np.ascontiguousarray(a).reshape(m, -1) for a in (y0, d0, y1, d1)]
    out = np.empty_like(rows[0])
    nb.hermite_rows(*rows, np.ascontiguousarray(np.broadcast_to(hh, lead)).reshape(m),
                    np.ascontiguousarray(np.broadcast_to(s, lead)).reshape(m), out)
    return out.reshape(y0.shape)


def illinois(
    f: Callable[[Array], tuple[Array, tuple[NDArray[Any], ...]]],
    a: Array,
    b: Array,
    fa: Array,
    fb: Array,
    tol: float,
    payload: tuple[NDArray[Any], ...] = (),
    *,
    max_iter: int = ILLINOIS_MAX_ITER,
    bisect_after: int = ILLINOIS_BISECT_AFTER,
) -> tuple[Array, Array, Array, tuple[NDArray[Any], ...]]:
    """Narrow ``k`` brackets ``[a, b]`` with ``fa > 0 >= fb`` to width ``tol`` (module docstring).

    A trial point within ``tol/2`` of an end steps over by ``tol/2`` (closes the
    bracket once the secant estimate has converged); non-finite values, equal
    end values, or more than ``bisect_after`` iterations fall back to bisection.
    ``payload`` holds the arrays belonging to the right ends on entry.
    """
    nb = _compiled()
    a = np.array(a, dtype=float)
    shape = a.shape
    a = a.reshape(-1)
    b = np.array(b, dtype=float).reshape(-1)
    fa = np.array(fa, dtype=float).reshape(-1)
    fb = np.array(fb, dtype=float).reshape(-1)
    pay = tuple(np.array(p) for p in payload)
    side = np.zeros(a.shape, dtype=np.int8)
    left = np.zeros(a.shape, dtype=np.bool_)
    tol = float(tol)
    it = 0
    active = b - a > tol
    while active.any() and it < max_iter:
        it += 1
        c = np.empty_like(a)
        nb.illinois_trials(a, b, fa, fb, active, tol, it, bisect_after, c)
        fc, pc = f(c.reshape(shape))
        fc = np.ascontiguousarray(fc, dtype=float).reshape(-1)
        nb.illinois_updates(a, b, fa, fb, side, active, c, fc, left)
        if pay:
            lk = left.reshape(shape)
            pay = tuple(np.where(_rows(lk, old), new, old) for old, new in zip(pay, pc, strict=True))
        active = b - a > tol
    return a.reshape(shape), b.reshape(shape), fb.reshape(shape), pay


def _compiled() -> Any:
    """:mod:`hyswarm._numba_solver`, imported on first use (numba is not loaded by importing
    this module)."""
    global _NB
    if _NB is None:
        from . import _numba_solver

        _NB = _numba_solver
    return _NB


_NB: Any = None
