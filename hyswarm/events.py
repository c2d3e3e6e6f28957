"""Event location for the hybrid simulator (used by :mod:`hyswarm.simulate`).

Two ways to locate the mode switches found at the end of an RK4 step:

``exact`` (:func:`locate_exact`)
    The earliest crossing among the agents whose mode changed is found by
    Illinois on re-integrations of the step from its start with shorter steps,
    to ``event_tol``; the run advances to it and switches there.  Every switch
    is then exact for the numerical trajectory, at the cost of a few full-swarm
    re-integrations per event: the right choice while switches are rare
    (small swarms; the default for ``n <= 200``).
``batch`` (:func:`locate_batch`)
    For large swarms, where many agents switch within every step, each
    changed agent's crossing time is located simultaneously (vectorised
    Illinois, to ``event_tol``) on the step's cubic Hermite dense output,
    with its candidate obstacle agents interpolated at the same instant; the
    step is then re-integrated once with each agent's avoidance force blended
    between its old and new modes at the RK4 nodes so that the quadrature
    integrates the switch exactly (:func:`rk4_scheduled`).  Cost O(n) per step
    whatever the number of switches; the price is accuracy: across its switch
    an agent's step has local error O(h^2 |ΔF|) instead of O(h^5), and
    agents do not see a neighbour's switch until the next step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq
from scipy.spatial import cKDTree

from .avoidance import Selection, Shell, candidates, consistency, select

Array = NDArray[np.float64]


def rk4(model: Any, t: float, y: Array, h: float, k1: Array) -> Array:
    k2 = model.rhs(t + 0.5 * h, y + 0.5 * h * k1)
    k3 = model.rhs(t + 0.5 * h, y + 0.5 * h * k2)
    k4 = model.rhs(t + h, y + h * k3)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@dataclass
class ShellEval:
    """Shell evaluation for the whole swarm (k-d tree over the agents)."""

    model: Any
    params: Shell

    def full(self, y: Array, held: NDArray[np.int8] | None = None) -> Selection:
        m = self.model
        p, v, _ = m.split(y)
        av = m.av
        assert av is not None
        hm = m.mode if held is None else held
        sp = self.params
        c = candidates(p, v, radius=sp.r_out, alpha=sp.alpha_s, obstacles=m.obstacles,
                       agents_as_obstacles=av.agents_as_obstacles, alpha_held=sp.alpha_out,
                       held_target=m.target)  # fmt: skip
        return select(c, m.n, sp, hm, m.target)

    def pairs_for(
        self, y0: Array, y1: Array, agents: NDArray[np.int64], h: float
    ) -> NDArray[np.int64]:
        """Directed (agent, other) pairs that can come within ``r_s`` during the step."""
        m = self.model
        av = m.av
        assert av is not None
        if not av.agents_as_obstacles:
            return np.zeros((0, 2), dtype=np.int64)
        p0, v0, _ = m.split(y0)
        p1, v1, _ = m.split(y1)
        disp = np.hypot(*(p1 - p0).T) + h * np.hypot(*(v1 - v0).T)
        margin = 2.0 * float(np.max(disp)) + 1e-9
        tree = cKDTree(p1)
        lists = tree.query_ball_point(p1[agents], self.params.r_out + margin)
        src = np.repeat(agents, [len(x) for x in lists])
        dst = np.fromiter((j for x in lists for j in x), dtype=np.int64, count=src.size)
        keep = dst != src
        return np.stack([src[keep], dst[keep]], axis=1)

    def subset(self, y: Array, agents: NDArray[np.int64], pairs: NDArray[np.int64]) -> Selection:
        m = self.model
        p, v, _ = m.split(y)
        av = m.av
        assert av is not None
        sp = self.params
        c = candidates(p, v, radius=sp.r_out, alpha=sp.alpha_s, obstacles=m.obstacles,
                       agents_as_obstacles=av.agents_as_obstacles, agents=agents, pairs=pairs,
                       alpha_held=sp.alpha_out, held_target=m.target)  # fmt: skip
        return select(c, m.n, self.params, m.mode, m.target)


def _illinois(
    f: Any, a: float, fa: float, b: float, fb: float, tol: float, yb: Any
) -> tuple[float, float, float, Any]:
    """Illinois (regula falsi with halving) on ``f(s) -> (value, payload)``; ``fa > 0 >= fb``.

    Returns ``(a, b, fb, payload_b)`` with ``b - a <= tol``.  A point within
    ``tol/2`` of an end steps over by ``tol/2`` (closes the bracket once the
    secant estimate has converged); bisection after 60 iterations.
    """
    side = 0
    it = 0
    while b - a > tol and it < 200:
        it += 1
        if it > 60 or not (math.isfinite(fa) and math.isfinite(fb)) or fa == fb:
            c = 0.5 * (a + b)
        else:
            c = b - fb * (b - a) / (fb - fa)
            c = min(max(c, a + 0.5 * tol), b - 0.5 * tol)
        fc, yc = f(c)
        if fc > 0.0:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
        else:
            b, fb, yb = c, fc, yc
            if side == -1:
                fa *= 0.5
            side = -1
    return a, b, fb, yb


def locate_exact(
    model: Any, shell: ShellEval, t: float, y: Array, h: float, k1: Array, y1: Array,
    changed: NDArray[np.int64], tol: float,
) -> tuple[float, Array]:  # fmt: skip
    """Earliest ``s`` in ``(0, h]`` at which a changed agent's held mode stops matching the state.

    The function is ``phi(s) = min_i margin_i(rk4(y, s))`` over the changed
    agents.  Its root is first estimated on the step's cubic Hermite dense
    output (cheap), then bracketed and refined by Illinois on true
    re-integrations of the step (:func:`rk4` from the step start with step
    ``s``) to ``tol``; the whole step is the fallback bracket.  Returns the
    right end of the final bracket (``phi <= 0`` there) and the state at it.
    """
    pairs = shell.pairs_for(y, y1, changed, h)
    tiny = 1e-300

    def phi(yy: Array) -> float:
        sel = shell.subset(yy, changed, pairs)
        ok, marg = consistency(sel, model.mode, shell.params)
        ok, marg = ok[changed], marg[changed]
        val = np.where(ok, np.maximum(marg, tiny), np.minimum(marg, -tiny))
        return float(np.min(val))

    fa = phi(y)
    fb = phi(y1)
    if fa <= 0.0:  # inconsistent at the start (a dwell hold expired): switch now
        return 0.0, y
    if fb > 0.0:  # the candidate list missed the change (should not happen): take the step end
        return h, y1

    def real(s: float) -> tuple[float, Array]:
        ys = rk4(model, t, y, s, k1)
        return phi(ys), ys

    f1 = model.rhs(t + h, y1)

    def dense(s: float) -> tuple[float, None]:
        return phi(_hermite(y, k1, y1, f1, h, np.asarray(s / h))), None

    r = float(brentq(lambda s: dense(s)[0], 0.0, h, xtol=tol, rtol=4 * np.finfo(float).eps))
    # bracket the true root around the dense estimate, widening geometrically
    a, b, yb = 0.0, h, y1
    delta = max(4.0 * tol, 1e-8 * h)
    for _ in range(4):
        lo, hi = max(r - delta, a), min(r + delta, b)
        if lo > a:
            f_lo, y_lo = real(lo)
            if f_lo > 0.0:
                a, fa = lo, f_lo
            else:
                b, fb, yb = lo, f_lo, y_lo
        if hi < b:
            f_hi, y_hi = real(hi)
            if f_hi <= 0.0:
                b, fb, yb = hi, f_hi, y_hi
            else:
                a, fa = hi, f_hi
        if a >= r - delta and b <= r + delta:
            break
        delta *= 16.0
    _, b, _, yb = _illinois(real, a, fa, b, fb, tol, yb)
    return b, yb


def _hermite(y0: Array, d0: Array, y1: Array, d1: Array, h: float, s: Array) -> Array:
    """Cubic Hermite interpolant between ``(y0, d0)`` and ``(y1, d1)`` at fractions ``s`` (per row)."""
    s = s.reshape(s.shape + (1,) * (y0.ndim - 1))
    h00 = (1 + 2 * s) * (1 - s) ** 2
    h10 = s * (1 - s) ** 2
    h01 = s * s * (3 - 2 * s)
    h11 = s * s * (s - 1)
    return h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1


@dataclass
class BatchResult:
    """Switches located by :func:`locate_batch`: agents, times (offsets in the step), new modes/targets."""

    agents: NDArray[np.int64]
    tau: Array
    mode: NDArray[np.int8]
    target: NDArray[np.int64]


def locate_batch(
    model: Any, shell: ShellEval, t: float, y: Array, h: float, k1: Array, y1: Array,
    changed: NDArray[np.int64], tol: float,
) -> BatchResult:  # fmt: skip
    """Crossing time of every changed agent on the step's dense output (see the module docstring)."""
    n = model.n
    f1 = model.rhs(t + h, y1)
    p0, v0, _ = model.split(y)
    p1, v1, _ = model.split(y1)
    _, a0, _ = model.split(k1)
    _, a1, _ = model.split(f1)
    pairs = shell.pairs_for(y, y1, changed, h)
    k = changed.size
    m = pairs.shape[0]
    pos = np.full(n, -1, dtype=np.int64)
    pos[changed] = np.arange(k)
    src_v = pos[pairs[:, 0]] if m else np.zeros(0, np.int64)
    vpairs = np.stack([src_v, k + np.arange(m)], axis=1) if m else np.zeros((0, 2), np.int64)
    nv = k + m
    # held modes / targets in virtual indices
    hm = np.zeros(nv, dtype=np.int8)
    hm[:k] = model.mode[changed]
    ht = np.full(nv, -1, dtype=np.int64)
    held = model.target[changed]
    obst = held >= n
    ht[:k] = np.where(obst, nv + (held - n), -1)
    if m:
        is_held = pairs[:, 1] == model.target[pairs[:, 0]]
        ht[src_v[is_held]] = k + np.flatnonzero(is_held)
    sp = shell.params
    av = model.av

    def evaluate(s: Array) -> tuple[Array, Selection]:
        frac = s / h
        P = np.empty((nv, 2))
        V = np.zeros((nv, 2))
        P[:k] = _hermite(p0[changed], v0[changed], p1[changed], v1[changed], h, frac)
        V[:k] = _hermite(v0[changed], a0[changed], v1[changed], a1[changed], h, frac)
        if m:
            j = pairs[:, 1]
            P[k:] = _hermite(p0[j], v0[j], p1[j], v1[j], h, frac[src_v])
        c = candidates(P, V, radius=sp.r_out, alpha=sp.alpha_s, obstacles=model.obstacles,
                       agents_as_obstacles=av.agents_as_obstacles, agents=np.arange(k),
                       pairs=vpairs, alpha_held=sp.alpha_out, held_target=ht)  # fmt: skip
        sel = select(c, nv, sp, hm, ht)
        ok, marg = consistency(sel, hm, sp)
        val = np.where(ok[:k], np.maximum(marg[:k], 1e-300), np.minimum(marg[:k], -1e-300))
        return val, sel

    a = np.zeros(k)
    b = np.full(k, h)
    fa, _ = evaluate(a)
    fb, sel_b = evaluate(b)
    fa = np.where(fa > 0, fa, 1e-300)  # consistent at the step start by construction
    side = np.zeros(k, dtype=np.int8)
    mode_b = sel_b.mode[:k].copy()
    tgt_b = sel_b.target[:k].copy()
    it = 0
    while np.any(b - a > tol) and it < 100:
        it += 1
        c = b - fb * (b - a) / (fb - fa)
        c = np.where(np.isfinite(c), c, 0.5 * (a + b))
        if it > 60:
            c = 0.5 * (a + b)
        c = np.minimum(np.maximum(c, a + 0.5 * tol), b - 0.5 * tol)
        active = b - a > tol
        c = np.where(active, c, b)
        fc, sel_c = evaluate(c)
        right = (fc > 0) & active
        left = (~right) & active
        a = np.where(right, c, a)
        fa = np.where(right, fc, fa)
        fb = np.where(right & (side == 1), 0.5 * fb, fb)
        b = np.where(left, c, b)
        fb = np.where(left, fc, fb)
        fa = np.where(left & (side == -1), 0.5 * fa, fa)
        side = np.where(right, 1, np.where(left, -1, side)).astype(np.int8)
        mode_b = np.where(left, sel_c.mode[:k], mode_b).astype(np.int8)
        tgt_b = np.where(left, sel_c.target[:k], tgt_b)
    # virtual target ids back to real ones
    real = np.full(k, -1, dtype=np.int64)
    is_agent = (tgt_b >= k) & (tgt_b < nv)
    real[is_agent] = pairs[tgt_b[is_agent] - k, 1]
    is_obst = tgt_b >= nv
    real[is_obst] = n + (tgt_b[is_obst] - nv)
    return BatchResult(changed, b, mode_b, real)


def rk4_scheduled(model: Any, t: float, y: Array, h: float, k1: Array, br: BatchResult) -> Array:
    """One RK4 step in which each agent of ``br`` switches to its new mode at its own time.

    The switching agents' avoidance accelerations are blended between the old
    and new modes with weights ``theta`` chosen per RK4 node so that the
    quadrature integrates the switch indicator exactly: nodes 0, 1/2, 1 carry
    the cells [0, 1/6], [1/6, 5/6], [5/6, 1] (weights 1/6, 4/6, 1/6), and
    ``theta`` is the part of each cell after the switch.  The velocity
    increment across the switch is then second-order accurate.  ``k1`` is
    reused unless some switch falls in the first cell.
    """
    u = br.tau / h
    th0 = np.clip((1 / 6 - u) * 6, 0.0, 1.0)
    thm = np.clip((5 / 6 - u) * 1.5, 0.0, 1.0)
    th1 = np.clip((1 - u) * 6, 0.0, 1.0)
    try:
        if np.any(th0 > 0):
            model.blend = (br.agents, th0, br.mode, br.target)
            k1 = model.rhs(t, y)
        model.blend = (br.agents, thm, br.mode, br.target)
        k2 = model.rhs(t + 0.5 * h, y + 0.5 * h * k1)
        k3 = model.rhs(t + 0.5 * h, y + 0.5 * h * k2)
        model.blend = (br.agents, th1, br.mode, br.target)
        k4 = model.rhs(t + h, y + h * k3)
    finally:
        model.blend = None
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
