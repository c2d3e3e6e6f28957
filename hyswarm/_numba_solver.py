r"""The arithmetic of :mod:`hyswarm.solver`, written once and compiled (numba, ``cache=True``).

Each method of the solver exists here once, as a small compiled function; the numpy API of
:mod:`hyswarm.solver` calls it over rows, and the compiled loops (:mod:`hyswarm._numba_loop`,
:mod:`hyswarm._numba_graph`) call it inside their kernels, so the reference path
(``loop="python"``) and the compiled path do the same floating-point operations because
they run the same code:

* the RK4 stage update (:func:`rk4_stage`): the stage states ``y + (h/2) k1``,
  ``y + (h/2) k2``, ``y + h k3`` and the step ``y + (h/6)(k1 + 2 k2 + 2 k3 + k4)``, the sum
  accumulated left to right;
* the cubic Hermite weights (:func:`hermite_weights`) and their use on rows
  (:func:`hermite_rows`);
* one Illinois iteration on one bracket: the trial point (:func:`illinois_trial`) and the
  bracket update (:func:`illinois_update`), and both over rows of brackets
  (:func:`illinois_trials`, :func:`illinois_updates`).

``error_model="numpy"``: a division by zero gives IEEE inf/nan, as numpy does.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import overload

# ------------------------------------------------------------------------------- RK4


def _flat(a):  # pragma: no cover - compiled code uses the overload below
    """``(True, the flat view)`` of a C-contiguous array, else ``(False, empty)`` (what the
    overload gives compiled code; this body runs with ``NUMBA_DISABLE_JIT``)."""
    if a.flags.c_contiguous:
        return True, a.reshape(-1)
    return False, np.empty(0, a.dtype)


@overload(_flat)
def _flat_overload(a):  # pragma: no cover - typing
    """``(True, a.reshape(-1))`` for an array numba knows to be C-contiguous, else
    ``(False, empty)``: decided when the caller is compiled (``reshape`` needs the layout)."""
    if isinstance(a, types.Array) and a.layout == "C":
        return lambda a: (True, a.reshape(-1))
    return lambda a: (False, np.empty(0, a.dtype))


@njit(cache=True, error_model="numpy")
def rk4_stage(q, y, h, k, acc, out):  # pragma: no cover
    """Stage ``q`` (0..3) of the classical RK4 step from ``y`` (m, w), row ``i`` by ``h[i]``,
    given the stage derivative ``k = k_{q+1}``:

    * ``q = 0``: ``acc = k1`` and ``out = y + (h/2) k1`` (the state of stage 2);
    * ``q = 1``: ``acc += 2 k2`` and ``out = y + (h/2) k2``;
    * ``q = 2``: ``acc += 2 k3`` and ``out = y + h k3``;
    * ``q = 3``: ``out = y + (h/6)(acc + k4)``, the step.

    ``acc`` may be ``k`` itself at ``q = 0`` (a kernel that evaluated ``k1`` into it); ``out``
    must not alias ``y``, ``k`` or ``acc``.  When every row has the same non-zero step and the
    arrays are C-contiguous the same operations run over the flat arrays (one loop the compiler
    vectorises; every element gets the same arithmetic as in the per-row loops)."""
    m, w = y.shape
    h0 = h[0] if m > 0 else 0.0
    uniform = h0 != 0.0  # a non-zero step equal to h0 has h0's bits (no signed-zero question)
    if uniform:
        for i in range(m):
            if h[i] != h0:
                uniform = False
                break
    if uniform:
        f1, yf = _flat(y)
        f2, kf = _flat(k)
        f3, af = _flat(acc)
        f4, of = _flat(out)
        if f1 and f2 and f3 and f4:
            _rk4_stage_flat(q, yf, h0, kf, af, of)
            return
    if q == 0:
        for i in range(m):
            hh = 0.5 * h[i]
            for c in range(w):
                acc[i, c] = k[i, c]
                out[i, c] = y[i, c] + hh * k[i, c]
    elif q == 3:
        for i in range(m):
            h6 = h[i] / 6.0
            for c in range(w):
                out[i, c] = y[i, c] + h6 * (acc[i, c] + k[i, c])
    else:
        for i in range(m):
            hh = 0.5 * h[i] if q == 1 else h[i]
            for c in range(w):
                acc[i, c] = acc[i, c] + 2.0 * k[i, c]
                out[i, c] = y[i, c] + hh * k[i, c]


@njit(cache=True, error_model="numpy")
def _rk4_stage_flat(q, y, h, k, acc, out):  # pragma: no cover
    """:func:`rk4_stage` over flat arrays with one step ``h`` (the same operations)."""
    if q == 0:
        hh = 0.5 * h
        for e in range(y.shape[0]):
            acc[e] = k[e]
            out[e] = y[e] + hh * k[e]
    elif q == 3:
        h6 = h / 6.0
        for e in range(y.shape[0]):
            out[e] = y[e] + h6 * (acc[e] + k[e])
    else:
        hh = 0.5 * h if q == 1 else h
        for e in range(y.shape[0]):
            acc[e] = acc[e] + 2.0 * k[e]
            out[e] = y[e] + hh * k[e]


# ------------------------------------------------------------------------------- Hermite


@njit(cache=True, error_model="numpy", inline="always")
def hermite_weights(s):  # pragma: no cover
    """Cubic Hermite basis at the fraction ``s`` of a step: ``(h00, h10, h01, h11)``, so that
    ``y(s) = h00 y0 + (h10 h) d0 + h01 y1 + (h11 h) d1``."""
    u = 1.0 - s
    return (1.0 + 2.0 * s) * u * u, s * u * u, s * s * (3.0 - 2.0 * s), s * s * (s - 1.0)


@njit(cache=True, error_model="numpy")
def hermite_rows(y0, d0, y1, d1, h, s, out):  # pragma: no cover
    """``out[i] = hermite(y0[i], d0[i], y1[i], d1[i], h[i], s[i])`` for every row (m, w)."""
    for i in range(y0.shape[0]):
        h00, h10, h01, h11 = hermite_weights(s[i])
        a = h10 * h[i]
        b = h11 * h[i]
        for c in range(y0.shape[1]):
            out[i, c] = h00 * y0[i, c] + a * d0[i, c] + h01 * y1[i, c] + b * d1[i, c]


# ------------------------------------------------------------------------------- Illinois


@njit(cache=True, error_model="numpy")
def illinois_trial(a, b, fa, fb, tol, it, bisect_after):  # pragma: no cover
    """The trial point of iteration ``it`` on one bracket ``[a, b]``, ``fa > 0 >= fb``: the
    secant point; the midpoint for non-finite or equal end values or after ``bisect_after``
    iterations; kept ``tol/2`` inside the bracket."""
    c = b - fb * (b - a) / (fb - fa)
    if not (np.isfinite(c) and np.isfinite(fa) and np.isfinite(fb)) or fa == fb or it > bisect_after:
        c = 0.5 * (a + b)
    return min(max(c, a + 0.5 * tol), b - 0.5 * tol)


@njit(cache=True, error_model="numpy")
def illinois_update(a, b, fa, fb, side, c, fc):  # pragma: no cover
    """The bracket after ``f(c) = fc``, with the Illinois halving of the end kept twice in a
    row: returns ``(a, b, fa, fb, side, left)`` (``left``: ``c`` is the new right end, the
    first point past the root, whose payload the caller keeps)."""
    right = fc > 0.0
    if right:
        if side == 1:
            fb = 0.5 * fb
        return c, b, fc, fb, 1, False
    if side == -1:
        fa = 0.5 * fa
    return a, c, fa, fc, -1, True


@njit(cache=True, error_model="numpy")
def illinois_trials(a, b, fa, fb, active, tol, it, bisect_after, c):  # pragma: no cover
    """:func:`illinois_trial` of every active bracket into ``c``; ``c = b`` for the others."""
    for q in range(a.shape[0]):
        if active[q]:
            c[q] = illinois_trial(a[q], b[q], fa[q], fb[q], tol, it, bisect_after)
        else:
            c[q] = b[q]


@njit(cache=True, error_model="numpy")
def illinois_updates(a, b, fa, fb, side, active, c, fc, left):  # pragma: no cover
    """:func:`illinois_update` of every active bracket, in place; ``left[q]`` as it returns
    (False for the brackets that are not active)."""
    for q in range(a.shape[0]):
        if active[q]:
            a[q], b[q], fa[q], fb[q], side[q], left[q] = illinois_update(
                a[q], b[q], fa[q], fb[q], side[q], c[q], fc[q])
        else:
            left[q] = False
