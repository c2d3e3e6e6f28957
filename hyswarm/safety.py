r"""Safety between samples: distances over each step's cubic Hermite interpolant.

A trace records positions ``p`` and velocities ``v`` at every step end and
event time.  Between two samples ``t_k < t_{k+1}`` (``h = t_{k+1} - t_k``) the
motion of agent ``i`` is the cubic Hermite interpolant in ``(p, v)``, written in
the fraction ``s = (t - t_k)/h`` of the step,

.. math::
    p(s) = c_0 + c_1 s + c_2 s^2 + c_3 s^3, \quad
    c_0 = p_0,\; c_1 = h v_0,\; c_2 = 3(p_1 - p_0) - h(2v_0 + v_1),\;
    c_3 = 2(p_0 - p_1) + h(v_0 + v_1),

the dense output of the integrator (third-order accurate, local error
:math:`O(h^4)`; it interpolates ``p`` and ``v`` exactly at the samples).
Its Bézier control points ``p_0, p_0 + h v_0/3, p_1 - h v_1/3, p_1`` contain the
curve in their convex hull, so the ball around their box centre through the
farthest control point holds the whole step (the *swept ball*).

Minimum pair distance (:func:`pair_minimum`)
    Candidate (pair, step) couples come from one k-d tree over the swept-ball
    centres of a block of steps, stacked in a third coordinate so that
    different steps never pair; a couple is kept only if its lower bound
    ``|c_i - c_j| - R_i - R_j`` is below the threshold (the smallest sampled
    distance, or the safety radius if larger).  For each kept couple
    :math:`g(s) = |p_i(s) - p_j(s)|^2` is a sextic; its minimum on ``[0, 1]`` is
    attained at ``s = 0``, ``s = 1`` or a real root of the quintic ``g'`` (batched
    companion-matrix eigenvalues, :func:`unit_minimum`), and ``g`` is evaluated
    exactly there.  Every evaluated value is a true value of the interpolant, so
    the minimum reported is never below the interpolant's minimum; it equals it
    up to the root-finder's round-off.
Obstacle clearance (:func:`obstacle_minimum`)
    The signed distance to a convex obstacle is 1-Lipschitz, so
    ``sd(c_i) - R_i`` bounds a step from below.  Circles: the sextic of the
    distance to the centre, minus the radius.  Convex polygons: the signed
    distance along the curve is piecewise smooth (distance to a vertex, to an
    edge's line, or, inside, the largest of the edge-line distances); its
    minimum lies at a step end, a critical point of a piece or a breakpoint,
    all of which are roots of polynomials of degree <= 5 in ``s``; the exact
    signed distance (:meth:`hyswarm.avoidance.ObstacleSet.nearest`) is
    evaluated at all of them.
Detection-shell guards (:func:`shell_misses`)
    An agent in mode N at both ends of a step whose interpolated state enters
    the nominal detection shell of an obstacle (or, with
    ``agents_as_obstacles``, of another agent) inside the step, and that has no
    logged switch in the step, is a missed switch.  Steps are screened by the
    swept balls (distance below ``r_s``), then the guard
    (:func:`hyswarm.avoidance.shell_guard`) is evaluated on the interpolant at
    :data:`SHELL_SAMPLES` interior points and at the closest approach.  This is
    a sampled search: it finds entries that last at least ``h / SHELL_SAMPLES``.

All functions are pure: arrays in (``t (T,)``, ``p, v (T, n, 2)``), numbers out.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .avoidance import ObstacleSet, approach_angle, candidates, shell_guard
from .verdict import Check

__all__ = [
    "COEF_RTOL",
    "ROUNDOFF",
    "SHELL_SAMPLES",
    "SWEEP_RATIO",
    "Approach",
    "assess",
    "assess_trace",
    "safety_checks",
    "ShellMiss",
    "hermite_coefficients",
    "obstacle_minimum",
    "pair_minimum",
    "shell_misses",
    "swept_balls",
    "sweep_notes",
    "unit_minimum",
]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

COEF_RTOL = 1e-13
"""Polynomial coefficients below ``COEF_RTOL * max|coefficient|`` (their scale) are dropped
when finding roots on ``[0, 1]``: on the unit interval they change the polynomial by less
than that relative amount."""

SWEEP_RATIO = 0.25
"""The step is called coarse when max speed × h exceeds this fraction of the safety radius,
``r_s`` or the smallest obstacle size (then a step can skip over a feature of that size)."""

SHELL_SAMPLES = 32
"""Interior points per screened step at which the detection-shell guard is evaluated."""

ROUNDOFF = 64 * np.finfo(float).eps
"""A distance below ``ROUNDOFF`` times the scale of the terms it is computed from (the sum of
the interpolant's coefficient norms, m) is not resolved by the arithmetic; it is reported
as unevaluated, never as a contact or a clearance."""

_BLOCK = 200_000
"""Swept balls per k-d tree (blocks of steps)."""
PAIR_BRUTE_MAX_N = 64
"""Up to this many agents the pair screen tests every pair of every step (compiled); above
it, stacked k-d trees."""
_SHELL_BLOCK = 20_000
"""Screened (agent, step, target) couples per block of the shell-guard search (memory bound)."""


@dataclass(frozen=True)
class Approach:
    """The closest approach over a run, between samples included.

    ``distance`` (m) is the minimum over every step's interpolant, ``t`` (s) when it
    occurs, ``who`` the pair ``(i, j)`` or ``(agent, obstacle)``, ``step`` the
    sample interval ``(t_k, t_k+1)`` containing it; ``sampled`` is the minimum
    over the samples alone.  ``contacts`` counts the (pair, step) couples whose
    interpolant comes within ``threshold``, the first at ``first_contact_t``.
    """

    distance: float
    t: float | None
    who: tuple[int, int] | None
    step: tuple[float, float] | None
    sampled: float
    threshold: float
    contacts: int = 0
    first_contact_t: float | None = None
    refined: int = 0
    """Number of (pair, step) couples minimised exactly."""
    unevaluated: int = 0
    """Couples whose interpolant overflowed (non-finite coefficients: a run that blew up)."""

    @property
    def between_samples(self) -> bool:
        """The minimum lies strictly inside a step (below every sampled value)."""
        return self.distance < self.sampled

    def to_dict(self) -> dict[str, Any]:
        return {
            "distance": self.distance,
            "t": self.t,
            "who": list(self.who) if self.who is not None else None,
            "step": list(self.step) if self.step is not None else None,
            "sampled": self.sampled,
            "threshold": self.threshold,
            "contacts": self.contacts,
            "first_contact_t": self.first_contact_t,
            "refined": self.refined,
            "unevaluated": self.unevaluated,
        }


@dataclass(frozen=True)
class ShellMiss:
    """Agents that entered and left a detection shell inside one step, unseen by the run."""

    count: int
    first: list[dict[str, Any]] = field(default_factory=list)
    """Up to ten: ``{"agent", "target" ("agent j" | "obstacle k"), "t", "step"}``."""
    screened: int = 0


# --------------------------------------------------------------------------- polynomials
def hermite_coefficients(p0: Array, v0: Array, p1: Array, v1: Array, h: Array) -> Array:
    """Monomial coefficients ``(..., 4, 2)`` in ``s ∈ [0, 1]`` of the cubic Hermite interpolant.

    ``p0, v0, p1, v1`` are ``(..., 2)``, ``h`` is ``(...)`` (the step length).
    """
    hh = np.asarray(h, dtype=float)[..., None]
    c2 = 3.0 * (p1 - p0) - hh * (2.0 * v0 + v1)
    c3 = 2.0 * (p0 - p1) + hh * (v0 + v1)
    return np.stack([p0, hh * v0, c2, c3], axis=-2)


def _eval(c: Array, s: Array) -> Array:
    """Evaluate polynomials ``c (m, d+1)`` (ascending) at ``s (m, q)`` (Horner)."""
    out = np.zeros(s.shape)
    for k in range(c.shape[1] - 1, -1, -1):
        out = out * s + c[:, k : k + 1]
    return out


def _curve(P: Array, s: Array) -> Array:
    """Points ``(m, q, 2)`` of cubic curves ``P (m, 4, 2)`` at fractions ``s (m, q)``."""
    return np.stack([_eval(P[:, :, 0], s), _eval(P[:, :, 1], s)], axis=-1)


def _curve_velocity(P: Array, s: Array, h: Array) -> Array:
    """Velocities ``dp/dt`` ``(m, q, 2)`` of cubic curves at ``s`` (``h (m,)`` the step)."""
    d = P[:, 1:, :] * np.array([1.0, 2.0, 3.0])[None, :, None]
    return np.stack([_eval(d[:, :, 0], s), _eval(d[:, :, 1], s)], axis=-1) / h[:, None, None]


def _squared_norm(P: Array) -> Array:
    """Coefficients ``(m, 7)`` of ``|d(s)|^2`` for cubic curves ``P (m, 4, 2)``."""
    g = np.zeros((P.shape[0], 7))
    for i in range(4):
        for j in range(4):
            g[:, i + j] += np.einsum("mk,mk->m", P[:, i], P[:, j])
    return g


def unit_roots(c: Array) -> Array:
    """Real parts of the roots of polynomials ``c (m, d+1)`` (ascending), clipped to ``[0, 1]``.

    Shape ``(m, d)``; ``nan`` where a polynomial has fewer roots (lower effective degree:
    coefficients below :data:`COEF_RTOL` times the row's largest are dropped).  Clipped
    complex roots are extra points, harmless to a minimisation that evaluates the
    function itself at every point returned.
    """
    m, d1 = c.shape
    d = d1 - 1
    out = np.full((m, max(d, 1)), np.nan)
    if m == 0 or d < 1:
        return out
    c = np.where(np.all(np.isfinite(c), axis=1)[:, None], c, 0.0)  # overflowed rows: no roots
    scale = np.max(np.abs(c), axis=1)
    cn = c / np.where(scale > 0, scale, 1.0)[:, None]
    big = np.abs(cn) > COEF_RTOL
    deg = np.where(big.any(axis=1), d - np.argmax(big[:, ::-1], axis=1), 0)
    for k in range(1, d + 1):
        rows = np.flatnonzero(deg == k)
        if rows.size == 0:
            continue
        a = cn[rows, : k + 1]
        comp = np.zeros((rows.size, k, k))
        if k > 1:
            comp[:, np.arange(1, k), np.arange(k - 1)] = 1.0
        comp[:, :, -1] = -a[:, :k] / a[:, k : k + 1]
        r = np.linalg.eigvals(comp)
        out[rows, :k] = np.clip(r.real, 0.0, 1.0)
    return out


def unit_minimum(g: Array) -> tuple[Array, Array]:
    """Minimum over ``s ∈ [0, 1]`` of polynomials ``g (m, d+1)`` and where: ``(gmin, smin)``.

    Candidates are ``0``, ``1`` and the real roots of ``g'`` (:func:`unit_roots`); ``g``
    is evaluated exactly at each, so ``gmin`` is a value ``g`` takes.
    """
    m, d1 = g.shape
    if m == 0:
        return np.zeros(0), np.zeros(0)
    bad = ~np.all(np.isfinite(g), axis=1)
    if bad.any():  # overflowed coefficients (a run that blew up): no value, reported as nan
        g = np.where(bad[:, None], 0.0, g)
    dg = g[:, 1:] * np.arange(1, d1)[None, :]
    s = np.concatenate([np.zeros((m, 1)), np.ones((m, 1)), unit_roots(dg)], axis=1)
    s = np.where(np.isnan(s), 0.0, s)
    val = _eval(g, s)
    k = np.argmin(val, axis=1)
    rows = np.arange(m)
    return np.where(bad, np.nan, val[rows, k]), s[rows, k]


# --------------------------------------------------------------------------- swept balls
def _steps(t: Array) -> IntArray:
    return np.flatnonzero(np.diff(np.asarray(t, dtype=float)) > 0)


def swept_balls(t: Array, p: Array, v: Array) -> tuple[IntArray, Array, Array, Array]:
    """Steps with positive length and, per step and agent, a ball holding the interpolant.

    Returns ``steps (K,)`` (sample index of each step's start), ``h (K,)``, centres
    ``(K, n, 2)`` and radii ``(K, n)`` (convex hull of the Bézier control points
    ``p0, p0 + h v0/3, p1 - h v1/3, p1``: the centre of their bounding box and the distance
    to the farthest; one compiled loop, :func:`hyswarm._numba_safety.swept_balls`).
    """
    from . import _numba_safety

    t = np.ascontiguousarray(t, dtype=float)
    k = _steps(t)
    h = t[k + 1] - t[k]
    n = p.shape[1]
    centre = np.empty((k.size, n, 2))
    radius = np.empty((k.size, n))
    _numba_safety.swept_balls(t, np.ascontiguousarray(p, dtype=float),
                              np.ascontiguousarray(v, dtype=float), k, centre, radius)  # fmt: skip
    return k, h, centre, radius


@dataclass
class _Balls:
    """The swept balls of one run, computed once for all of :func:`assess`'s screens, and
    each obstacle's lower bound ``sd(c) - R`` on them (memoised)."""

    steps: IntArray
    h: Array
    centre: Array
    radius: Array
    ok: NDArray[np.bool_]
    _ob: dict[tuple[int, int], Array] = field(default_factory=dict)

    @classmethod
    def of(cls, t: Array, p: Array, v: Array) -> _Balls:
        steps, h, centre, radius = swept_balls(t, p, v)
        return cls(steps, h, centre, radius, _judgeable(centre, radius).ravel())

    def obstacle_lb(self, obstacles: ObstacleSet, ob_k: int) -> Array:
        key = (id(obstacles.obstacles[ob_k]), ob_k)
        if key not in self._ob:
            cf = self.centre.reshape(-1, 2)
            with np.errstate(all="ignore"):
                self._ob[key] = (obstacles.nearest(np.where(self.ok[:, None], cf, 0.0), ob_k)[1]
                                 - self.radius.ravel())  # fmt: skip
        return self._ob[key]


def _sampled_pair_min(p: Array) -> Array:
    """Nearest-neighbour distance at each sample ``(T,)``."""
    out = np.empty(p.shape[0])
    for k in range(p.shape[0]):
        d, _ = cKDTree(p[k]).query(p[k], k=2)
        out[k] = float(np.min(d[:, 1]))
    return out


HUGE = 1e100
"""Swept balls with a centre or radius beyond this (m; a run that blew up) are not screened;
they are counted as unevaluated."""


def _judgeable(centre: Array, radius: Array) -> NDArray[np.bool_]:
    with np.errstate(all="ignore"):
        return np.asarray(
            np.isfinite(radius) & (radius < HUGE) & np.all(np.abs(centre) < HUGE, axis=-1)
        )


def _close_pairs(
    centre: Array, radius: Array, thr: float
) -> tuple[IntArray, IntArray, IntArray]:
    """(step, i, j) with ``|c_i - c_j| - R_i - R_j < thr``, from stacked k-d trees.

    Balls that are not :func:`_judgeable` are left out (the caller counts them).
    """
    K, n = radius.shape
    if n <= PAIR_BRUTE_MAX_N and thr >= 0:  # every pair of every step, compiled: the same bound, sorted
        from . import _numba_safety

        return tuple(_numba_safety.close_pairs(np.ascontiguousarray(centre),
                                               np.ascontiguousarray(radius), float(thr)))  # type: ignore[return-value]
    ok = _judgeable(centre, radius)
    out_k: list[IntArray] = []
    out_i: list[IntArray] = []
    out_j: list[IntArray] = []
    per = max(1, _BLOCK // max(n, 1))
    for a in range(0, K, per):
        okb = ok[a : a + per].ravel()
        ids = np.flatnonzero(okb)  # flat (step-in-block, agent) indices kept
        if ids.size < 2:
            continue
        cf = centre[a : a + per].reshape(-1, 2)[ids]
        rf = radius[a : a + per].ravel()[ids]
        rq = thr + 2.0 * float(rf.max())
        gap = 2.0 * rq + 1.0
        pts = np.column_stack([cf, (ids // n) * gap])
        pr = cKDTree(pts).query_pairs(rq, output_type="ndarray")
        if pr.size == 0:
            continue
        u, w = pr[:, 0], pr[:, 1]
        lb = np.linalg.norm(cf[u] - cf[w], axis=1) - rf[u] - rf[w]
        keep = lb < thr
        gu, gw = ids[u[keep]], ids[w[keep]]
        out_k.append(a + gu // n)
        i, j = gu % n, gw % n
        out_i.append(np.minimum(i, j))
        out_j.append(np.maximum(i, j))
    if not out_k:
        z0 = np.zeros(0, dtype=np.int64)
        return z0, z0, z0
    return (np.concatenate(out_k).astype(np.int64), np.concatenate(out_i).astype(np.int64),
            np.concatenate(out_j).astype(np.int64))  # fmt: skip


def pair_minimum(
    t: Array, p: Array, v: Array, *, threshold: float = 0.0, sampled: Array | None = None,
    balls: _Balls | None = None,
) -> Approach:
    """Minimum pair distance over every step's interpolant (see the module docstring).

    Parameters
    ----------
    t : (T,) sample times; p, v : (T, n, 2) positions and velocities.
    threshold : float, keyword-only
        Contact distance (the safety radius): couples coming within it are counted.
    sampled : (T,) array, optional
        The nearest-neighbour distance at each sample (computed if not given).
    balls : the run's swept balls (:class:`_Balls`), optional (computed if not given).
    """
    t = np.asarray(t, dtype=float)
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    smp = _sampled_pair_min(p) if sampled is None else np.asarray(sampled, dtype=float)
    k0 = int(np.argmin(smp))
    best = float(smp[k0])
    base = Approach(best, float(t[k0]), None, None, best, threshold)
    if t.size < 2 or p.shape[1] < 2:
        return base
    b = _Balls.of(t, p, v) if balls is None else balls
    steps, h = b.steps, b.h
    thr = max(best, threshold) * (1.0 + 1e-9) + 1e-300
    kk, i, j = _close_pairs(b.centre, b.radius, thr)
    lost = int(np.sum(~b.ok))
    if kk.size == 0:
        return dataclasses.replace(base, unevaluated=lost)
    s0 = steps[kk]
    P = hermite_coefficients(p[s0, i] - p[s0, j], v[s0, i] - v[s0, j],
                             p[s0 + 1, i] - p[s0 + 1, j], v[s0 + 1, i] - v[s0 + 1, j], h[kk])  # fmt: skip
    with np.errstate(all="ignore"):
        gmin, smin = unit_minimum(_squared_norm(P))
        d, err = _resolved_norm(P, smin, gmin)
    out = _finish(d, err, t[s0] + smin * h[kk], i, j, t[s0], t[s0 + 1], best, float(t[k0]),
                  threshold)  # fmt: skip
    return dataclasses.replace(out, unevaluated=out.unevaluated + lost)


def _resolved_norm(
    P: Array, smin: Array, gmin: Array, offset: Array | None = None
) -> tuple[Array, Array]:
    """``|P(smin) - offset|`` evaluated as a vector (not from the squared polynomial) and its
    round-off, ``ROUNDOFF * (sum_k |P_k| + |offset|)`` (``inf`` where not finite)."""
    q = _curve(P, smin[:, None])[:, 0]
    if offset is not None:
        q = q - offset
    d = np.hypot(q[:, 0], q[:, 1])
    scale = np.sum(np.linalg.norm(P, axis=2), axis=1)
    if offset is not None:
        scale = scale + float(np.linalg.norm(offset))
    err = ROUNDOFF * scale
    ok = np.isfinite(gmin) & np.isfinite(d) & np.isfinite(err)
    return np.where(ok, d, np.nan), np.where(ok, err, np.inf)


def _finish(d: Array, err: Array, tmin: Array, a: IntArray, b: IntArray, t0: Array, t1: Array,
            best: float, t_best: float, threshold: float) -> Approach:  # fmt: skip
    """The :class:`Approach` from per-couple minima ``d`` with round-off ``err``.

    A contact needs ``d + err <= threshold``; a couple with ``d - err <= threshold < d + err``
    (or non-finite) is unevaluated: round-off would decide it.
    """
    bad = ~np.isfinite(d) | ((d - err <= threshold) & (d + err > threshold))
    dd = np.where(np.isfinite(d), d, np.inf)
    m = int(np.argmin(dd))
    contact = (dd + err) <= threshold
    first = float(np.min(tmin[contact])) if contact.any() else None
    common = (int(contact.sum()), first, int(d.size), int(bad.sum()))
    if dd[m] < best:
        return Approach(float(dd[m]), float(tmin[m]), (int(a[m]), int(b[m])),
                        (float(t0[m]), float(t1[m])), best, threshold, *common)  # fmt: skip
    return Approach(best, t_best, None, None, best, threshold, *common)


# --------------------------------------------------------------------------- obstacles
def _polygon_candidates(P: Array, verts: Array) -> Array:
    """Fractions ``s (m, q)`` where the signed distance to a convex polygon can be least."""
    m = P.shape[0]
    e = np.roll(verts, -1, axis=0) - verts
    nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
    cols: list[Array] = [np.zeros((m, 1)), np.ones((m, 1))]
    hs = []
    for q, nq in zip(verts, nrm, strict=True):
        rel = P.copy()
        rel[:, 0] -= q
        g = _squared_norm(rel)  # distance to the vertex
        cols.append(unit_roots(g[:, 1:] * np.arange(1, 7)[None, :]))
        hk = np.einsum("mck,k->mc", rel, nq)  # signed distance to the edge's line (cubic)
        hs.append(hk)
        cols.append(unit_roots(hk))
        cols.append(unit_roots(hk[:, 1:] * np.arange(1, 4)[None, :]))
    for a in range(len(hs)):
        for b in range(a + 1, len(hs)):
            cols.append(unit_roots(hs[a] - hs[b]))  # inside: the largest edge distance changes
    s = np.concatenate(cols, axis=1)
    return np.where(np.isnan(s), 0.0, s)


def _sampled_clearance(p: Array, obstacles: ObstacleSet) -> Array:
    T, n, _ = p.shape
    return obstacles.clearance(p.reshape(-1, 2)).reshape(T, n)


def obstacle_minimum(
    t: Array, p: Array, v: Array, obstacles: ObstacleSet, *, threshold: float = 0.0,
    balls: _Balls | None = None,
) -> Approach:
    """Minimum signed obstacle clearance over every step's interpolant (module docstring).

    ``who`` is ``(agent, obstacle index)``.  Without obstacles ``distance`` is ``inf``.
    """
    with np.errstate(all="ignore"):  # a run that blew up: overflowed steps are reported
        return _obstacle_minimum(t, p, v, obstacles, threshold, balls)


def _obstacle_minimum(
    t: Array, p: Array, v: Array, obstacles: ObstacleSet, threshold: float,
    balls: _Balls | None,
) -> Approach:
    t = np.asarray(t, dtype=float)
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    if obstacles.k == 0:
        return Approach(math.inf, None, None, None, math.inf, threshold)
    T, n, _ = p.shape
    smp = _sampled_clearance(p, obstacles)
    k0, a0 = np.unravel_index(int(np.argmin(smp)), smp.shape)
    best = float(smp[k0, a0])
    out_d: list[Array] = []
    out_e: list[Array] = []
    out_t: list[Array] = []
    out_w: list[tuple[IntArray, IntArray, IntArray]] = []
    lost = 0
    if T >= 2:
        b = _Balls.of(t, p, v) if balls is None else balls
        steps, h, okb = b.steps, b.h, b.ok
        thr = max(best, threshold) + 1e-9 * max(abs(best), abs(threshold), 1e-300)
        lost = int(np.sum(~okb)) * obstacles.k
        for ob_k in range(obstacles.k):
            lb = b.obstacle_lb(obstacles, ob_k)
            idx = np.flatnonzero((lb < thr) & okb)
            if idx.size == 0:
                continue
            kk, ag = idx // n, idx % n
            s0 = steps[kk]
            P = hermite_coefficients(p[s0, ag], v[s0, ag], p[s0 + 1, ag], v[s0 + 1, ag], h[kk])
            ob = obstacles.obstacles[ob_k]
            if ob.kind == "circle":
                rel = P.copy()
                ctr = np.asarray(ob.center, dtype=float)
                rel[:, 0] -= ctr
                gmin, smin = unit_minimum(_squared_norm(rel))
                d, err = _resolved_norm(P, smin, gmin, ctr)
                d = d - ob.radius
            else:
                s = _polygon_candidates(P, np.asarray(ob.vertices, dtype=float))
                pts = _curve(P, s)
                sd = obstacles.nearest(pts.reshape(-1, 2), ob_k)[1].reshape(s.shape)
                j = np.argmin(sd, axis=1)
                rows = np.arange(s.shape[0])
                d, smin = sd[rows, j], s[rows, j]
                err = ROUNDOFF * (np.sum(np.linalg.norm(P, axis=2), axis=1)
                                  + float(np.abs(ob.vertices).max()))  # fmt: skip
                fin = np.isfinite(err) & np.isfinite(d)
                d, err = np.where(fin, d, np.nan), np.where(fin, err, np.inf)
            out_d.append(d)
            out_e.append(err)
            out_t.append(t[s0] + smin * h[kk])
            out_w.append((s0, ag, np.full(idx.size, ob_k, dtype=np.int64)))
    if not out_d:
        return Approach(best, float(t[k0]), None, None, best, threshold, unevaluated=lost)
    d = np.concatenate(out_d)
    tm = np.concatenate(out_t)
    s0 = np.concatenate([w[0] for w in out_w])
    ag = np.concatenate([w[1] for w in out_w])
    obk = np.concatenate([w[2] for w in out_w])
    out = _finish(d, np.concatenate(out_e), tm, ag, obk, t[s0], t[s0 + 1], best, float(t[k0]),
                  threshold)  # fmt: skip
    return dataclasses.replace(out, unevaluated=out.unevaluated + lost)


# --------------------------------------------------------------------------- shell guards
def _inside_shell(p: Array, v: Array, s0: IntArray, hh: Array, ag: IntArray, tg: IntArray,
                  frac: Array, obstacles: ObstacleSet, r_s: float, alpha_s: float) -> NDArray[np.bool_]:  # fmt: skip
    """Whether agent ``ag`` is in the nominal shell of target ``tg`` at fractions ``frac`` of each step."""
    n = p.shape[1]
    m = s0.size
    s = np.broadcast_to(frac[None, :], (m, frac.size))
    P = hermite_coefficients(p[s0, ag], v[s0, ag], p[s0 + 1, ag], v[s0 + 1, ag], hh)
    pts = _curve(P, s).reshape(-1, 2)
    vel = _curve_velocity(P, s, hh).reshape(-1, 2)
    rep = np.repeat(np.arange(m), frac.size)
    g = np.full(m * frac.size, np.inf)
    is_ob = tg[rep] >= n
    if is_ob.any():
        for ob_k in range(obstacles.k):
            sel = np.flatnonzero(tg[rep] == n + ob_k)
            if sel.size == 0:
                continue
            one = ObstacleSet((obstacles.obstacles[ob_k],))
            c = candidates(pts[sel], vel[sel], radius=r_s, alpha=alpha_s, obstacles=one,
                           agents_as_obstacles=False)  # fmt: skip
            g[sel[c.src]] = shell_guard(c.d, c.gap, c.speed, r_s, alpha_s)
    if (~is_ob).any():
        sel = np.flatnonzero(~is_ob)
        r = rep[sel]
        Q = hermite_coefficients(p[s0[r], tg[r]], v[s0[r], tg[r]], p[s0[r] + 1, tg[r]],
                                 v[s0[r] + 1, tg[r]], hh[r])  # fmt: skip
        q = _curve(Q, s.reshape(-1)[sel][:, None])[:, 0]
        rel = q - pts[sel]
        beta = approach_angle(vel[sel], rel)
        speed = np.hypot(vel[sel, 0], vel[sel, 1])
        g[sel] = shell_guard(np.hypot(rel[:, 0], rel[:, 1]), np.abs(beta), speed, r_s, alpha_s)
    return (g < 0).reshape(m, frac.size)


def shell_misses(
    t: Array,
    p: Array,
    v: Array,
    target: IntArray,
    obstacles: ObstacleSet,
    *,
    r_s: float,
    alpha_s: float,
    agents_as_obstacles: bool,
    switch_times: dict[int, Array] | None = None,
    balls: _Balls | None = None,
) -> ShellMiss:
    """Detection-shell entries inside a step that the run did not see (module docstring).

    ``target (T, n)`` is the recorded held target (``-1``: mode N).  ``switch_times``
    maps an agent to the times of its logged mode switches (a switch located inside a
    step by the batch event locator is not a miss).
    """
    t = np.asarray(t, dtype=float)
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    T, n, _ = p.shape
    if T < 2:
        return ShellMiss(0)
    bl = _Balls.of(t, p, v) if balls is None else balls
    steps, h, centre, radius = bl.steps, bl.h, bl.centre, bl.radius
    free = (target[steps] < 0) & (target[steps + 1] < 0)  # (K, n): N at both ends
    # screened couples (step, agent, target id): n + k for obstacle k, j < n for agent j
    ks: list[IntArray] = []
    ags: list[IntArray] = []
    tgs: list[IntArray] = []
    for ob_k in range(obstacles.k):
        lb = bl.obstacle_lb(obstacles, ob_k)
        idx = np.flatnonzero((lb < r_s) & free.ravel() & bl.ok)
        ks.append(idx // n)
        ags.append(idx % n)
        tgs.append(np.full(idx.size, n + ob_k, dtype=np.int64))
    if agents_as_obstacles and n >= 2:
        kk, i, j = _close_pairs(centre, radius, r_s)
        for a, b in ((i, j), (j, i)):
            ok = free[kk, a]
            ks.append(kk[ok])
            ags.append(a[ok])
            tgs.append(b[ok])
    if not ks:
        return ShellMiss(0)
    kk = np.concatenate(ks)
    ag = np.concatenate(ags)
    tg = np.concatenate(tgs)
    if kk.size == 0:
        return ShellMiss(0)
    s0 = steps[kk]
    hh = h[kk]
    frac = np.arange(1, SHELL_SAMPLES + 1) / (SHELL_SAMPLES + 1)
    inside = np.concatenate([
        _inside_shell(p, v, s0[c:c + _SHELL_BLOCK], hh[c:c + _SHELL_BLOCK], ag[c:c + _SHELL_BLOCK],
                      tg[c:c + _SHELL_BLOCK], frac, obstacles, r_s, alpha_s)
        for c in range(0, kk.size, _SHELL_BLOCK)])  # fmt: skip
    m = kk.size
    hit = np.flatnonzero(inside.any(axis=1))
    if switch_times and hit.size:
        seen = np.zeros(hit.size, dtype=bool)
        for q_, c_ in enumerate(hit):
            st = switch_times.get(int(ag[c_]))
            if st is not None and st.size:
                seen[q_] = bool(np.any((st > t[s0[c_]]) & (st <= t[s0[c_] + 1])))
        hit = hit[~seen]
    # one report per (agent, step, target)
    first: list[dict[str, Any]] = []
    for c_ in hit[np.argsort(t[s0[hit]], kind="stable")][:10]:
        jq = int(np.argmax(inside[c_]))
        who = f"obstacle {int(tg[c_]) - n}" if tg[c_] >= n else f"agent {int(tg[c_])}"
        first.append({"agent": int(ag[c_]), "target": who,
                      "t": float(t[s0[c_]] + frac[jq] * hh[c_]),
                      "step": [float(t[s0[c_]]), float(t[s0[c_] + 1])]})  # fmt: skip
    return ShellMiss(int(hit.size), first, int(m))


# --------------------------------------------------------------------------- step size notes
def sweep_notes(
    t: Array, v: Array, *, safety_radius: float, r_s: float | None, obstacles: ObstacleSet
) -> tuple[float, list[str]]:
    """Largest distance an agent covers in one step (max speed × h, m) and what it is coarse for.

    A note for each of the safety radius, ``r_s`` and the smallest obstacle size (circle
    diameter; polygon: smallest width over its edge normals) that the sweep exceeds
    :data:`SWEEP_RATIO` times.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return 0.0, []
    k = _steps(t)
    if k.size == 0:
        return 0.0, []
    speed = np.linalg.norm(np.asarray(v, dtype=float), axis=-1).max(axis=1)  # (T,)
    sweep = float(np.max(np.maximum(speed[k], speed[k + 1]) * (t[k + 1] - t[k])))
    scales: list[tuple[str, float]] = []
    if safety_radius > 0:
        scales.append(("the safety radius", safety_radius))
    if r_s is not None:
        scales.append(("the shell radius r_s", r_s))
    for idx, ob in enumerate(obstacles.obstacles):
        if ob.kind == "circle":
            size = 2.0 * ob.radius
        else:
            vt = np.asarray(ob.vertices, dtype=float)
            e = np.roll(vt, -1, axis=0) - vt
            nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
            proj = vt @ nrm.T
            size = float(np.min(proj.max(axis=0) - proj.min(axis=0)))
        scales.append((f"obstacle {idx}'s size", size))
    notes = [f"max speed × h = {sweep:.3g} m is {sweep / s:.2g}× {name} ({s:.3g} m)"
             for name, s in scales if sweep > SWEEP_RATIO * s]  # fmt: skip
    return sweep, notes


# --------------------------------------------------------------------------- one run
def assess(
    t: Array,
    p: Array,
    v: Array,
    *,
    avoidance: Any,
    max_step: float,
    target: IntArray | None = None,
    switch_times: dict[int, Array] | None = None,
    sampled: Array | None = None,
) -> dict[str, Any]:
    """Safety of one run between samples, as JSON-ready data (the trace checks' input).

    ``avoidance`` is the config's ``[avoidance]`` (``None``: no obstacles, safety radius
    0, no shell); ``max_step`` the integrator's step, to tell whether every step was
    recorded (otherwise the interpolant between samples is not the integrator's and
    ``every_step`` is false).  Keys: ``pair``, ``obstacle`` (:meth:`Approach.to_dict`),
    ``shell`` (count, first, screened; ``None`` without a shell), ``sweep_m``,
    ``notes``, ``every_step``, ``samples``.
    """
    t = np.asarray(t, dtype=float)
    safety_r = float(avoidance.safety_radius) if avoidance is not None else 0.0
    obstacles = ObstacleSet(avoidance.obstacles if avoidance is not None else ())
    dt = np.diff(t)
    every = bool(dt.size == 0 or float(dt.max()) <= max_step * (1.0 + 1e-9))
    balls = _Balls.of(t, np.asarray(p, dtype=float), np.asarray(v, dtype=float)) if t.size >= 2 else None
    pair = pair_minimum(t, p, v, threshold=safety_r, sampled=sampled, balls=balls)
    obst = obstacle_minimum(t, p, v, obstacles, threshold=safety_r, balls=balls)
    shell: dict[str, Any] | None = None
    if avoidance is not None and target is not None:
        sm = shell_misses(t, p, v, np.asarray(target), obstacles, r_s=avoidance.r_s,
                          alpha_s=avoidance.alpha_s,
                          agents_as_obstacles=avoidance.agents_as_obstacles,
                          switch_times=switch_times, balls=balls)  # fmt: skip
        shell = {"count": sm.count, "first": sm.first, "screened": sm.screened}
    sweep, notes = sweep_notes(t, v, safety_radius=safety_r,
                               r_s=avoidance.r_s if avoidance is not None else None,
                               obstacles=obstacles)  # fmt: skip
    return {"pair": pair.to_dict(), "obstacle": obst.to_dict(), "shell": shell,
            "sweep_m": sweep, "notes": notes, "every_step": every, "samples": int(t.size),
            "safety_radius": safety_r}  # fmt: skip


def _where(a: dict[str, Any], label: str) -> str:
    if a["step"] is None:
        return f"at t = {a['t']:.6g} s (a sample)" if a["t"] is not None else ""
    i, j = a["who"]
    return (f"at t = {a['t']:.6g} s ({label.format(i=i, j=j)}), inside the step "
            f"[{a['step'][0]:.6g}, {a['step'][1]:.6g}] s; sampled minimum {a['sampled']:.6g} m")


def safety_checks(data: dict[str, Any]) -> list[Check]:
    """``sim.collision``, ``sim.clearance`` and ``sim.shell-guards`` from :func:`assess` data.

    Collision and clearance fail when the interpolant comes within the safety radius
    (``<=``); a pass needs every step recorded (else inconclusive: between sparse
    samples the interpolant is not the integrator's).  A detection-shell entry the run
    did not switch for makes ``sim.shell-guards`` inconclusive (the run is not a faithful
    simulation of the automaton).  Evidence ``simulation`` (``sampled`` for the guards).
    """
    out: list[Check] = []
    r = data["safety_radius"]
    notes = data["notes"]
    tail = ("; coarse step: " + "; ".join(notes)) if notes else ""
    sparse = ("; the trace is not recorded at every step, so the interpolant between "
              "samples is not the integrator's: re-run with every step recorded")  # fmt: skip
    extra = {"sweep_m": data["sweep_m"], "notes": notes, "every_step": data["every_step"]}

    def judged(cid: str, title: str, a: dict[str, Any], what: str, label: str) -> Check:
        d = a["distance"]
        where = _where(a, label)
        det = f"min {what} {d:.6g} m {where} vs safety radius {r:g} m"
        if a["contacts"]:
            det += (f"; {a['contacts']} step(s) within the safety radius, the first at "
                    f"t = {a['first_contact_t']:.6g} s")  # fmt: skip
        if a["contacts"] or a["sampled"] <= r:
            st = "fail"
        elif a.get("unevaluated") or d <= r:
            st = "inconclusive"
            det += (f"; {a['unevaluated']} step(s) overflowed (the run blew up) and could not "
                    "be judged")  # fmt: skip
        elif not data["every_step"]:
            st, det = "inconclusive", det + sparse
        else:
            st = "pass"
        return Check(cid, title, st, d - r, det + tail, {**a, **extra}, "simulation")  # type: ignore[arg-type]

    out.append(judged("sim.collision", "no inter-agent collision (between samples included)",
                      data["pair"], "pairwise distance", "agents {i} and {j}"))  # fmt: skip
    if math.isinf(data["obstacle"]["distance"]):
        out.append(Check("sim.clearance", "no obstacle collision (between samples included)",
                         "pass", None, "no obstacles", {}, "simulation"))  # fmt: skip
    else:
        out.append(judged("sim.clearance", "no obstacle collision (between samples included)",
                          data["obstacle"], "obstacle clearance", "agent {i}, obstacle {j}"))  # fmt: skip
    sh = data["shell"]
    if sh is not None:
        title = "every detection-shell entry seen by the run"
        if sh["count"]:
            f0 = sh["first"][0]
            out.append(Check("sim.shell-guards", title, "inconclusive", None,
                             f"{sh['count']} detection-shell entr(y/ies) inside one step with no "
                             f"switch (first: agent {f0['agent']} in the shell of {f0['target']} "
                             f"at t = {f0['t']:.6g} s, step [{f0['step'][0]:.6g}, "
                             f"{f0['step'][1]:.6g}] s, in mode N at both ends): the run does not "
                             "simulate the automaton faithfully; reduce sim.max_step" + tail,
                             {**sh, **extra}, "sampled"))  # fmt: skip
        else:
            out.append(Check("sim.shell-guards", title, "pass", None,
                             f"no agent enters and leaves a shell within one step (guard "
                             f"evaluated at {SHELL_SAMPLES} points in each of the {sh['screened']} "
                             "agent-steps that come within r_s in mode N)" + tail,
                             {**sh, **extra}, "sampled"))  # fmt: skip
    return out


def assess_trace(trace: Any, config: Any) -> dict[str, Any]:
    """:func:`assess` of a :class:`hyswarm.trace.Trace` under its config (arrays taken from it)."""
    from .hybrid import mode_events

    ev = mode_events(trace.events)
    switch: dict[int, list[float]] = {}
    for e in ev:
        switch.setdefault(int(e.agent), []).append(float(e.t))
    h = trace.meta.get("max_step") or config.sim.max_step
    return assess(trace.t, trace.p, trace.v, avoidance=config.avoidance, max_step=float(h),
                  target=trace.target, sampled=trace.min_distance,
                  switch_times={a: np.array(ts) for a, ts in switch.items()})  # fmt: skip
