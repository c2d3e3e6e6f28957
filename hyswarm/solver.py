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
    ``i`` of ``y`` advances by ``h[rows[i]]``.
    """
    hh = _rows(h if rows is None else np.asarray(h)[rows], y)
    th = t + 0.5 * h
    t1 = t + h
    if stages is None:
        a1 = f(t, y) if k1 is None else k1
        a2 = f(th, y + (0.5 * hh) * a1)
        a3 = f(th, y + (0.5 * hh) * a2)
        a4 = f(t1, y + hh * a3)
    else:
        a1 = f(t, y, stages[0]) if k1 is None else k1
        a2 = f(th, y + (0.5 * hh) * a1, stages[1])
        a3 = f(th, y + (0.5 * hh) * a2, stages[2])
        a4 = f(t1, y + hh * a3, stages[3])
    return y + (hh / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)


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
    """Cubic Hermite interpolant between ``(y0, d0)`` and ``(y1, d1)`` at fractions ``s``."""
    s = _rows(s, y0)
    hh = _rows(h, y0)
    u = 1.0 - s
    h00 = (1.0 + 2.0 * s) * u * u
    h10 = s * u * u
    h01 = s * s * (3.0 - 2.0 * s)
    h11 = s * s * (s - 1.0)
    return np.asarray(h00 * y0 + (h10 * hh) * d0 + h01 * y1 + (h11 * hh) * d1)


def illinois(
    f: Callable[[Array], tuple[Array, tuple[NDArray[Any], ...]]],
    a: Array,
    b: Array,
    fa: Array,
    fb: Array,
    tol: float,
    payload: tuple[NDArray[Any], ...] = (),
    *,
    max_iter: int = 200,
    bisect_after: int = 60,
) -> tuple[Array, Array, Array, tuple[NDArray[Any], ...]]:
    """Narrow ``k`` brackets ``[a, b]`` with ``fa > 0 >= fb`` to width ``tol`` (module docstring).

    A trial point within ``tol/2`` of an end steps over by ``tol/2`` (closes the
    bracket once the secant estimate has converged); non-finite values, equal
    end values, or more than ``bisect_after`` iterations fall back to bisection.
    ``payload`` holds the arrays belonging to the right ends on entry.
    """
    a = np.array(a, dtype=float)
    b = np.array(b, dtype=float)
    fa = np.array(fa, dtype=float)
    fb = np.array(fb, dtype=float)
    pay = tuple(np.array(p) for p in payload)
    side = np.zeros(a.shape, dtype=np.int8)
    it = 0
    active = b - a > tol
    while active.any() and it < max_iter:
        it += 1
        with np.errstate(all="ignore"):
            c = b - fb * (b - a) / (fb - fa)
        mid = 0.5 * (a + b)
        bad = ~(np.isfinite(c) & np.isfinite(fa) & np.isfinite(fb)) | (fa == fb)
        c = np.where(bad | (it > bisect_after), mid, c)
        c = np.minimum(np.maximum(c, a + 0.5 * tol), b - 0.5 * tol)
        c = np.where(active, c, b)
        fc, pc = f(c)
        right = (fc > 0.0) & active
        left = active & ~right
        fb = np.where(right & (side == 1), 0.5 * fb, fb)
        fa = np.where(left & (side == -1), 0.5 * fa, fa)
        a = np.where(right, c, a)
        fa = np.where(right, fc, fa)
        b = np.where(left, c, b)
        fb = np.where(left, fc, fb)
        side = np.where(right, 1, np.where(left, -1, side)).astype(np.int8)
        if pay:
            pay = tuple(np.where(_rows(left, old), new, old) for old, new in zip(pay, pc, strict=True))
        active = b - a > tol
    return a, b, fb, pay

