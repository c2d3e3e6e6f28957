"""Event location for the hybrid simulator (used by :mod:`hyswarm.simulate`).

All functions are pure: they take the model (:class:`hyswarm.model.ClosedLoop`),
the held :class:`~hyswarm.model.Hybrid` state and the step, and return located
times and states; the integrator, dense output and root-finder are those of
:mod:`hyswarm.solver`.  Everything is vectorised over the runs of a batch.

Two ways to locate the mode switches found at the end of an RK4 step:

``exact`` (:func:`locate_exact`)
    In each run with a changed agent, the earliest crossing among its changed
    agents is found by Illinois on re-integrations of the step from its start
    with shorter steps (all such runs at once, each with its own step), to
    ``event_tol``; the run advances to it and switches there.  Every switch is
    then exact for the numerical trajectory, at the cost of a few
    re-integrations per event: the right choice while switches are rare (small
    swarms; the default for ``n <= 200``).
``batch`` (:func:`locate_batch`)
    For large swarms, where many agents switch within every step, each
    changed agent's crossing time is located simultaneously (vectorised
    Illinois, to ``event_tol``) on the step's cubic Hermite dense output,
    with its candidate obstacle agents interpolated at the same instant; the
    step is then re-integrated once with each agent's avoidance force blended
    between its old and new modes at the RK4 nodes so that the quadrature
    integrates the switch exactly (:func:`scheduled_step`).  Cost O(n) per step
    whatever the number of switches; the price is accuracy: across its switch
    an agent's step has local error O(h^2 |ΔF|) instead of O(h^5), and
    agents do not see a neighbour's switch until the next step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import _kernels
from .avoidance import Selection, candidates, consistency, select
from .model import Blend
from .solver import hermite, illinois, rk4_step

if TYPE_CHECKING:  # pragma: no cover
    from .model import ClosedLoop, Hybrid

__all__ = ["BatchResult", "displacement_bound", "full_selection", "locate_batch", "locate_exact", "scheduled_step"]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

_TINY = 1e-300
_ROUND = 8.0 * float(np.finfo(float).eps)
"""Round-off of the cubic Hermite interpolant relative to the sum of its terms' sizes."""


def _signed(ok: NDArray[np.bool_], marg: Array) -> Array:
    """Margin positive while the held mode is valid, ``<= -1e-300`` once it is not."""
    return np.where(ok, np.maximum(marg, _TINY), np.minimum(marg, -_TINY))


def full_selection(model: ClosedLoop, y: Array, hybrid: Hybrid) -> Selection:
    """Shell test of every agent (pairs within each run only).

    Only agents that can have a candidate in the (enlarged) shell are evaluated: those
    avoiding now, those within ``r_out`` of an obstacle (signed distance) and those with
    another agent within ``r_out``.  Every other agent has no candidate with a negative
    guard (``g >= d - r_out > 0``), so it is in N with no target, exactly what
    :func:`~hyswarm.avoidance.select` gives it.
    """
    shell = model.shell
    assert shell is not None
    p, v = y[:, 0:2], y[:, 2:4]
    av = model.avoidance
    N = model.N
    pairs = (
        _kernels.near_pairs(p, None, shell.r_out, model.n, model.K)
        if av.agents_as_obstacles
        else np.zeros((0, 2), np.int64)
    )
    near = (hybrid.mode != 0) | (hybrid.target >= 0)
    if model.obstacles.k:
        near |= model.obstacles.clearance(p) <= shell.r_out
    if pairs.size:
        near[pairs[:, 0]] = True
    idx = np.flatnonzero(near)
    if idx.size == 0:
        nan = np.full(N, np.nan)
        return Selection(np.zeros(N, np.int8), np.full(N, -1, np.int64), nan, nan.copy(),
                         np.full(N, np.inf))  # fmt: skip
    c = candidates(p, v, radius=shell.r_out, alpha=shell.alpha_s, obstacles=model.obstacles,
                   agents_as_obstacles=av.agents_as_obstacles, pairs=pairs,
                   agents=None if idx.size == N else idx,
                   alpha_held=shell.alpha_out, held_target=hybrid.target)  # fmt: skip
    return select(c, N, shell, hybrid.mode, hybrid.target)


def displacement_bound(y0: Array, y1: Array, h: Array) -> Array:
    r"""Per row, a bound on :math:`|p(\theta) - p_1|` over the step's cubic Hermite dense
    output (:func:`hyswarm.solver.hermite` of positions with the velocities as slopes), ``h``
    per row.

    With :math:`\Delta = p_1 - p_0`, :math:`\bar v = (v_0 + v_1)/2` and
    :math:`r = \Delta - h\bar v`, the interpolant satisfies
    :math:`p(\theta) - p_1 = -(1-\theta)\Delta + (h_{01}(\theta) - \theta)\,r
    + h\theta(1-\theta)(v_0 - v_1)/2` with :math:`|h_{01} - \theta| \le 0.097`, so
    :math:`|\Delta| + h|v_1 - v_0| + |r|` is a strict bound (the former
    :math:`|\Delta| + h|v_1 - v_0|` missed :math:`r`: an agent whose step starts and ends with
    the same velocity at the same place loops by up to :math:`0.096\,h|v|` in between).  The
    re-integrations of :func:`locate_exact` differ from the interpolant by its error,
    :math:`O(h^4)`.  Plus the interpolant's round-off, ``8 eps`` of the sum of its terms'
    sizes (:data:`_ROUND`).
    """
    p0, v0, p1, v1 = y0[:, 0:2], y0[:, 2:4], y1[:, 0:2], y1[:, 2:4]
    d = p1 - p0
    r = d - (0.5 * h)[:, None] * (v0 + v1)
    size = np.hypot(*p0.T) + np.hypot(*p1.T) + h * (np.hypot(*v0.T) + np.hypot(*v1.T))
    return np.asarray(np.hypot(*d.T) + h * np.hypot(*(v1 - v0).T) + np.hypot(*r.T) + _ROUND * size)


def _pairs_for(model: ClosedLoop, y0: Array, y1: Array, agents: IntArray, h: Array) -> IntArray:
    """Directed (agent, other) pairs that can come within the shell radius during the step.

    The search margin is twice the largest displacement bound (:func:`displacement_bound`)
    *of the agent's run* (``h`` per run), so a run's candidates do not depend on the other
    runs of a batch.
    """
    if not model.avoidance.agents_as_obstacles or agents.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    run = model.run_of
    p1 = y1[:, 0:2]
    disp = displacement_bound(y0, y1, h[run])
    per_run = np.zeros(model.K)
    np.maximum.at(per_run, run, disp)
    margin = 2.0 * per_run[run[agents]] + 1e-9
    assert model.shell is not None
    return _kernels.near_pairs(p1, agents, model.shell.r_out + margin, model.n, model.K)


def _subset(model: ClosedLoop, y: Array, hybrid: Hybrid, agents: IntArray,
            pairs: IntArray) -> Selection:  # fmt: skip
    shell = model.shell
    assert shell is not None
    c = candidates(y[:, 0:2], y[:, 2:4], radius=shell.r_out, alpha=shell.alpha_s,
                   obstacles=model.obstacles, agents_as_obstacles=model.avoidance.agents_as_obstacles,
                   agents=agents, pairs=pairs, alpha_held=shell.alpha_out,
                   held_target=hybrid.target)  # fmt: skip
    return select(c, model.N, shell, hybrid.mode, hybrid.target)


def locate_exact(
    model: ClosedLoop, hybrid: Hybrid, t: Array, y: Array, h: Array, k1: Array, y1: Array,
    changed: IntArray, tol: float, step: Callable[[Array, Array, Array, Hybrid], Array] | None = None,
) -> tuple[Array, Array]:  # fmt: skip
    """Earliest ``s_k`` in ``[0, h_k]`` at which a changed agent of run ``k`` stops matching its mode.

    For each run ``k`` with changed agents the function is
    ``phi_k(s) = min_i margin_i(rk4(y, s))`` over its changed agents.  Its root
    is first estimated on the step's cubic Hermite dense output (cheap), then
    bracketed and refined by Illinois on true re-integrations of the step from
    its start with step ``s`` to ``tol``; the whole step is the fallback
    bracket.  Returns ``s`` (K,) (``h`` for runs without a change) — the right
    end of the final bracket, ``phi <= 0`` there — and the state at ``t + s``.
    ``step(t, y, h, hybrid)``, if given, does the re-integration with the compiled right-hand
    side (:meth:`hyswarm._loop.CompiledLoop.rk4`: the same RK4 stage update as
    :func:`~hyswarm.solver.rk4_step`, on the compiled twin of :meth:`ClosedLoop.rhs`).
    """
    K, n = model.K, model.n
    run = model.run_of
    runs = np.unique(run[changed])
    R = runs.size
    pairs = _pairs_for(model, y, y1, changed, h)
    crun = run[changed]
    slot = np.full(K, -1, dtype=np.int64)
    slot[runs] = np.arange(R)
    cslot = slot[crun]

    def phi(yy: Array) -> Array:
        sel = _subset(model, yy, hybrid, changed, pairs)
        ok, marg = consistency(sel, hybrid.mode, model.shell)  # type: ignore[arg-type]
        val = _signed(ok[changed], marg[changed])
        out = np.full(R, np.inf)
        np.minimum.at(out, cslot, val)
        return out

    def steps_for(s: Array) -> Array:
        hh = h.copy()
        hh[runs] = s
        return hh

    rhs = model.stage_rhs

    def real(s: Array) -> tuple[Array, tuple[Array, ...]]:
        if step is not None:
            ys = step(t, y, steps_for(s), hybrid)
        else:
            ys = rk4_step(rhs, t, y, steps_for(s), k1=k1, stages=(hybrid,) * 4, rows=run)
        return phi(ys), (ys.reshape(K, n, -1)[runs],)

    hr = h[runs]
    fa = phi(y)
    fb = phi(y1)
    s_out = h.copy()
    y_out = y1.copy()
    start = fa <= 0.0  # inconsistent at the start (a dwell hold expired): switch now
    if start.any():
        s_out[runs[start]] = 0.0
        y_out.reshape(K, n, -1)[runs[start]] = y.reshape(K, n, -1)[runs[start]]
    todo = ~start & (fb <= 0.0)  # fb > 0: the candidate list missed it; take the step end
    if not todo.any():
        return s_out, y_out
    f1 = rhs(t + h, y1, hybrid)

    def dense(s: Array) -> tuple[Array, tuple[Array, ...]]:
        frac = np.ones(K)
        frac[runs] = s / np.where(hr > 0, hr, 1.0)
        return phi(hermite(y, k1, y1, f1, h[run], frac[run])), ()

    zero = np.zeros(R)
    fa0 = np.where(todo, np.maximum(fa, _TINY), 1.0)
    fb0 = np.where(todo, fb, -1.0)
    _, r, _, _ = illinois(dense, zero, np.where(todo, hr, 0.0), fa0, fb0, tol)
    # bracket the true root around the dense estimate, widening geometrically
    a, b = zero.copy(), np.where(todo, hr, 0.0)
    ya = fa0.copy()
    yb_f = fb0.copy()
    Yb = y1.reshape(K, n, -1)[runs].copy()
    delta = np.maximum(4.0 * tol, 1e-8 * hr)
    open_ = todo.copy()
    for _ in range(4):
        lo, hi = np.maximum(r - delta, a), np.minimum(r + delta, b)
        use_lo = open_ & (lo > a)
        if use_lo.any():
            f_lo, (y_lo,) = real(np.where(use_lo, lo, hr))
            pos = use_lo & (f_lo > 0.0)
            neg = use_lo & ~(f_lo > 0.0)
            a, ya = np.where(pos, lo, a), np.where(pos, f_lo, ya)
            b, yb_f = np.where(neg, lo, b), np.where(neg, f_lo, yb_f)
            Yb = np.where(neg[:, None, None], y_lo, Yb)
        use_hi = open_ & (hi < b)
        if use_hi.any():
            f_hi, (y_hi,) = real(np.where(use_hi, hi, hr))
            neg = use_hi & (f_hi <= 0.0)
            pos = use_hi & ~(f_hi <= 0.0)
            b, yb_f = np.where(neg, hi, b), np.where(neg, f_hi, yb_f)
            Yb = np.where(neg[:, None, None], y_hi, Yb)
            a, ya = np.where(pos, hi, a), np.where(pos, f_hi, ya)
        open_ &= ~((a >= r - delta) & (b <= r + delta))
        if not open_.any():
            break
        delta = delta * 16.0
    a = np.where(todo, a, b)  # closed brackets for the runs not located here
    _, b, _, (Yb,) = illinois(real, a, b, ya, yb_f, tol, (Yb,))
    s_out[runs[todo]] = b[todo]
    y_out.reshape(K, n, -1)[runs[todo]] = Yb[todo]
    return s_out, y_out


@dataclass(frozen=True)
class BatchResult:
    """Switches located by :func:`locate_batch`: agents, times (offsets in the step), new modes/targets."""

    agents: IntArray
    tau: Array
    mode: NDArray[np.int8]
    target: IntArray


def locate_batch(
    model: ClosedLoop, hybrid: Hybrid, t: Array, y: Array, h: Array, k1: Array, y1: Array,
    changed: IntArray, tol: float,
) -> BatchResult:  # fmt: skip
    """Crossing time of every changed agent on the step's dense output (see the module docstring)."""
    N = model.N
    run = model.run_of
    f1 = model.rhs(t + h, y1, hybrid)
    p0, v0, p1, v1 = y[:, 0:2], y[:, 2:4], y1[:, 0:2], y1[:, 2:4]
    a0, a1 = k1[:, 2:4], f1[:, 2:4]
    hs = h[run]
    pairs = _pairs_for(model, y, y1, changed, h)
    k = changed.size
    m = pairs.shape[0]
    pos = np.full(N, -1, dtype=np.int64)
    pos[changed] = np.arange(k)
    src_v = pos[pairs[:, 0]] if m else np.zeros(0, np.int64)
    vpairs = np.stack([src_v, k + np.arange(m)], axis=1) if m else np.zeros((0, 2), np.int64)
    nv = k + m
    # held modes / targets in virtual indices
    hm = np.zeros(nv, dtype=np.int8)
    hm[:k] = hybrid.mode[changed]
    ht = np.full(nv, -1, dtype=np.int64)
    held = hybrid.target[changed]
    obst = held >= N
    ht[:k] = np.where(obst, nv + (held - N), -1)
    if m:
        is_held = pairs[:, 1] == hybrid.target[pairs[:, 0]]
        ht[src_v[is_held]] = k + np.flatnonzero(is_held)
    sp = model.shell
    assert sp is not None
    av = model.avoidance
    hc = hs[changed]

    def evaluate(s: Array) -> tuple[Array, tuple[NDArray[Any], ...]]:
        frac = s / hc
        P = np.empty((nv, 2))
        V = np.zeros((nv, 2))
        P[:k] = hermite(p0[changed], v0[changed], p1[changed], v1[changed], hc, frac)
        V[:k] = hermite(v0[changed], a0[changed], v1[changed], a1[changed], hc, frac)
        if m:
            j = pairs[:, 1]
            P[k:] = hermite(p0[j], v0[j], p1[j], v1[j], hs[j], frac[src_v])
        c = candidates(P, V, radius=sp.r_out, alpha=sp.alpha_s, obstacles=model.obstacles,
                       agents_as_obstacles=av.agents_as_obstacles, agents=np.arange(k),
                       pairs=vpairs, alpha_held=sp.alpha_out, held_target=ht)  # fmt: skip
        sel = select(c, nv, sp, hm, ht)
        ok, marg = consistency(sel, hm, sp)
        return _signed(ok[:k], marg[:k]), (sel.mode[:k], sel.target[:k])

    fb, (mode_b, tgt_b) = evaluate(hc.copy())
    fa = np.maximum(evaluate(np.zeros(k))[0], _TINY)  # consistent at the step start by construction
    _, b, _, (mode_b, tgt_b) = illinois(evaluate, np.zeros(k), hc.copy(), fa, fb, tol,
                                        (mode_b, tgt_b), max_iter=100)  # fmt: skip
    # virtual target ids back to real ones
    real = np.full(k, -1, dtype=np.int64)
    is_agent = (tgt_b >= k) & (tgt_b < nv)
    real[is_agent] = pairs[tgt_b[is_agent] - k, 1]
    is_obst = tgt_b >= nv
    real[is_obst] = N + (tgt_b[is_obst] - nv)
    return BatchResult(changed, b, mode_b.astype(np.int8), real)


def scheduled_step(
    model: ClosedLoop, hybrid: Hybrid, t: Array, y: Array, h: Array, k1: Array, br: BatchResult
) -> Array:
    """One RK4 step in which each agent of ``br`` switches to its new mode at its own time.

    The switching agents' avoidance accelerations are blended between the old
    and new modes with weights ``theta`` chosen per RK4 node so that the
    quadrature integrates the switch indicator exactly: nodes 0, 1/2, 1 carry
    the cells [0, 1/6], [1/6, 5/6], [5/6, 1] (weights 1/6, 4/6, 1/6), and
    ``theta`` is the part of each cell after the switch.  The velocity
    increment across the switch is then second-order accurate.  ``k1`` is
    reused unless some switch falls in the first cell.
    """
    u = br.tau / h[model.run_of[br.agents]]
    th0 = np.clip((1 / 6 - u) * 6, 0.0, 1.0)
    thm = np.clip((5 / 6 - u) * 1.5, 0.0, 1.0)
    th1 = np.clip((1 - u) * 6, 0.0, 1.0)

    def with_theta(th: Array) -> Hybrid:
        return replace(hybrid, blend=Blend(br.agents, th, br.mode, br.target))

    hm = with_theta(thm)
    stages = (with_theta(th0), hm, hm, with_theta(th1))
    first = None if np.any(th0 > 0) else k1
    return rk4_step(model.stage_rhs, t, y, h, k1=first, stages=stages, rows=model.run_of)
