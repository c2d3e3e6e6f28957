r"""The compiled loop of the simulator (numba, ``cache=True``; see :mod:`hyswarm.simulate`).

:func:`advance` integrates many RK4 steps of the closed loop (the radius graph is
maintained) and locates the mode switches itself: when an agent of a run would switch
during a step, :func:`locate_run` finds the crossing (the method of
:func:`hyswarm.events.locate_exact`), the run advances to it, switches, and waits for the
next chunk (its later steps start from the located time).  Each run of a batch is handled
on its own.  A run whose step needs the reference path (a non-finite state, a switch in
``batch`` event location, the event budget) waits at that step while the others go on;
only a Verlet rebuild beyond the skin or a full buffer stops the whole batch.
:mod:`hyswarm.simulate` then does those steps on its reference path and calls
:func:`advance` again.  The solver's numerics (the RK4 stage update, the Hermite rows, the
Illinois trial and update) are those of :mod:`hyswarm._numba_solver`, which
:mod:`hyswarm.solver` calls too; everything else here is the compiled twin of a numpy
reference and is tested against it:

* one RK4 step (:func:`rk4_closed_loop`) is :func:`hyswarm.solver.rk4_step` applied to
  :meth:`hyswarm.model.ClosedLoop.rhs`: the same stage update
  (:func:`hyswarm._numba_solver.rk4_stage`) on the compiled right-hand side (law (16) and
  estimators (13)/(17): :func:`hyswarm._numba_kernels.law` / ``estimator_ideal``; avoidance
  (21): :func:`hyswarm.avoidance.avoidance_acceleration`, the same operations in the same
  order), so the states agree bit for bit;
* the guard (:func:`select_agent`) is :func:`hyswarm.events.full_selection` (shell test
  with hysteresis, circles, convex polygons, agents as obstacles: :func:`hyswarm.avoidance.
  candidates` and :func:`~hyswarm.avoidance.select`), with ``atan2``/``asin`` from libm on
  both sides (:mod:`hyswarm._libm`), so every guard value and decision is numpy's bit for
  bit, on a threshold too;
* the event location (:func:`locate_run`) is :func:`hyswarm.events.locate_exact` for one
  run: the same Illinois iteration (:func:`~hyswarm._numba_solver.illinois_trial`,
  :func:`~hyswarm._numba_solver.illinois_update`, which :func:`hyswarm.solver.illinois`
  runs over rows) on the same Hermite estimate and re-integrations, with
  f* from :func:`~hyswarm._numba_reference.fstar_at`, the function
  :meth:`hyswarm.config.Reference.f_star` calls;
* the radius-graph links are :class:`hyswarm.simulate._RadiusTracker`'s (``hypot <= r``
  on the Verlet candidates), and the Laplacian is rebuilt in CSR exactly as
  :meth:`hyswarm.model.Graph.build` builds it (same entries in the same order).

Return codes of :func:`advance` (``counters[CODE]``): see the ``STOP_*`` constants in
:mod:`hyswarm._loop`.  ``error_model="numpy"``: a division by zero gives IEEE inf/nan as the
numpy reference does (never an exception inside the kernel).  First run on a machine: about
15 s CPU to compile everything (cached in ``__pycache__`` afterwards).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._loop import (
    CHANGES,
    CODE,
    EVENTS,
    LOCATED,
    NFEV,
    REASON,
    RECORDS,
    STEPS,
    STOP_CHUNK,
    STOP_LAMBDA2,
    STOP_PAUSED,
    STOP_PYTHON,
    STOP_RECORDS,
    WHY_BUFFER,
    WHY_NONFINITE,
    WHY_REBUILD,
    WHY_SWITCH,
)
from ._numba_cells import bounds, cell_list, forward_cell, grid_shape
from ._numba_kernels import estimator_ideal, law
from ._numba_reference import fstar_at
from ._numba_solver import hermite_rows, illinois_trial, illinois_update, rk4_stage
from .solver import ILLINOIS_BISECT_AFTER, ILLINOIS_MAX_ITER

N_MODE, TLB, TRB = 0, 1, 2
MIN_DISTANCE = 1e-9
"""As :data:`hyswarm.avoidance.MIN_DISTANCE`."""
DIVERGED = 1e100
"""As :data:`hyswarm.simulate.DIVERGED`."""
FAR_SLACK = 1e-9
"""The guard's shortcut for an agent far from everything (no candidate within ``r_out``)
is taken only beyond ``r_out + FAR_SLACK r_s`` (the shortcut gives what the full test gives)."""
TINY = 1e-300
"""As :data:`hyswarm.events._TINY`."""
ROUND = 8.0 * 2.220446049250313e-16
"""As :data:`hyswarm.events._ROUND`."""

# ------------------------------------------------------------------------------- obstacles


@njit(cache=True, error_model="numpy", inline="always")
def centre_distance(px, py, k, ob_circ):  # pragma: no cover
    """Distance of ``(px, py)`` from the centre of circle ``k`` (:func:`nearest`'s, inlined)."""
    return np.hypot(px - ob_circ[k, 0], py - ob_circ[k, 1])


@njit(cache=True, error_model="numpy", inline="always")
def _edge(ob_verts, o, nv, e):  # pragma: no cover
    """Edge ``e`` of the polygon ``ob_verts[o:o + nv]`` (counter-clockwise): its start and its
    vector to the next vertex, ``(v0x, v0y, ex, ey)``."""
    v0x = ob_verts[o + e, 0]
    v0y = ob_verts[o + e, 1]
    e1 = o + (e + 1) % nv
    return v0x, v0y, ob_verts[e1, 0] - v0x, ob_verts[e1, 1] - v0y


@njit(cache=True, error_model="numpy")
def nearest(px, py, k, ob_kind, ob_circ, ob_verts, ob_voff):  # pragma: no cover
    """Nearest boundary point ``(qx, qy)`` of obstacle ``k`` and the signed distance
    (:meth:`hyswarm.avoidance.ObstacleSet.nearest`)."""
    if ob_kind[k] == 0:
        cx = ob_circ[k, 0]
        cy = ob_circ[k, 1]
        r = ob_circ[k, 2]
        rx = px - cx
        ry = py - cy
        dist = centre_distance(px, py, k, ob_circ)
        if dist > 0:
            ux = rx / dist
            uy = ry / dist
        else:
            ux = 1.0
            uy = 0.0
        return cx + r * ux, cy + r * uy, dist - r
    o = ob_voff[k]
    nv = ob_voff[k + 1] - o
    best = np.inf
    qx = np.nan
    qy = np.nan
    inside = True
    first = True
    for e in range(nv):
        v0x, v0y, ex, ey = _edge(ob_verts, o, nv, e)
        relx = px - v0x
        rely = py - v0y
        tt = (relx * ex + rely * ey) / (ex * ex + ey * ey)
        if tt < 0.0:
            tt = 0.0
        elif tt > 1.0:
            tt = 1.0
        prx = v0x + tt * ex
        pry = v0y + tt * ey
        dx = px - prx
        dy = py - pry
        dd = math.sqrt(dx * dx + dy * dy)
        if first or dd < best:
            best = dd
            qx = prx
            qy = pry
            first = False
        cross = ex * rely - ey * relx
        if not cross >= 0.0:
            inside = False
    return qx, qy, (-best if inside else best)


@njit(cache=True, error_model="numpy")
def clearance(P, ob_kind, ob_circ, ob_verts, ob_voff, out):  # pragma: no cover
    """``out[i]`` = signed distance of point ``P[i]`` to the nearest obstacle
    (:meth:`hyswarm.avoidance.ObstacleSet.clearance`, finite points of moderate size)."""
    for i in range(P.shape[0]):
        best = np.inf
        for k in range(ob_kind.shape[0]):
            if ob_kind[k] == 0:  # nearest()'s signed distance of a circle, without the call
                d = centre_distance(P[i, 0], P[i, 1], k, ob_circ) - ob_circ[k, 2]
            else:
                d = nearest(P[i, 0], P[i, 1], k, ob_kind, ob_circ, ob_verts, ob_voff)[2]
            if d < best:
                best = d
        out[i] = best


@njit(cache=True, error_model="numpy")
def _angle(vx, vy, rx, ry):  # pragma: no cover
    """:func:`hyswarm.avoidance.approach_angle`."""
    return np.arctan2(vx * ry - vy * rx, vx * rx + vy * ry)


@njit(cache=True, error_model="numpy")
def _wrap(a):  # pragma: no cover
    return (a + np.pi) % (2 * np.pi) - np.pi


@njit(cache=True, error_model="numpy")
def _interval_gap(lo, hi):  # pragma: no cover
    out = np.inf
    for q in range(3):
        sh = (q - 1) * 2 * np.pi
        a = lo + sh
        b = hi + sh
        g = a if a > 0 else (-b if b < 0 else 0.0)
        if g < out:
            out = g
    return out


@njit(cache=True, error_model="numpy")
def _ray_entry(px, py, ux, uy, k, ob_kind, ob_circ, ob_verts, ob_voff):  # pragma: no cover
    """:meth:`hyswarm.avoidance.ObstacleSet.ray_entry` for one ray."""
    if ob_kind[k] == 0:
        wx = ob_circ[k, 0] - px
        wy = ob_circ[k, 1] - py
        r = ob_circ[k, 2]
        b = ux * wx + uy * wy
        disc = b * b - ((wx * wx + wy * wy) - r * r)
        if not disc >= 0:
            return np.inf
        sq = math.sqrt(max(disc, 0.0))
        s1 = b - sq
        s2 = b + sq
        return s1 if s1 >= 0 else (0.0 if s2 >= 0 else np.inf)
    o = ob_voff[k]
    nv = ob_voff[k + 1] - o
    lower = -np.inf
    upper = np.inf
    par_out = False
    for e in range(nv):
        v0x, v0y, ex, ey = _edge(ob_verts, o, nv, e)
        mx = -ey
        my = ex
        num = mx * (px - v0x) + my * (py - v0y)
        den = ux * mx + uy * my
        if den > 0:
            s = -num / den
            if s > lower:
                lower = s
        elif den < 0:
            s = -num / den
            if s < upper:
                upper = s
        elif num < 0:
            par_out = True
    lo = max(lower, 0.0)
    return lo if (lo <= upper and not par_out) else np.inf


@njit(cache=True, error_model="numpy")
def obstacle_candidate(px, py, vx, vy, alpha, k, ob_kind, ob_circ, ob_verts,
                       ob_voff):  # pragma: no cover
    """``(d, beta, gap)`` of obstacle ``k`` for one agent
    (:func:`hyswarm.avoidance._obstacle_candidates`)."""
    qx, qy, d_obj = nearest(px, py, k, ob_kind, ob_circ, ob_verts, ob_voff)
    beta = _angle(vx, vy, qx - px, qy - py)
    if ob_kind[k] == 0:
        wx = ob_circ[k, 0] - px
        wy = ob_circ[k, 1] - py
        dc = np.hypot(wx, wy)
        bc = _angle(vx, vy, wx, wy)
        half = np.arcsin(min(ob_circ[k, 2] / max(dc, 1e-300), 1.0))
        lo = bc - half
        hi = bc + half
    else:
        o = ob_voff[k]
        nv = ob_voff[k + 1] - o
        dmin = np.inf
        dmax = -np.inf
        for e in range(nv):
            psi = _angle(vx, vy, ob_verts[o + e, 0] - px, ob_verts[o + e, 1] - py)
            dl = _wrap(psi - beta)
            dmin = min(dmin, dl)
            dmax = max(dmax, dl)
        lo = beta + dmin
        hi = beta + dmax
    gap = _interval_gap(lo, hi)
    inside = d_obj <= 0
    if inside:
        gap = 0.0
    d = d_obj
    speed = np.hypot(vx, vy)
    if (not inside) and abs(beta) >= alpha and gap < alpha and speed > 0:
        ux = vx / speed
        uy = vy / speed
        c = np.cos(alpha)
        s = np.sin(alpha)
        sl = _ray_entry(px, py, c * ux - s * uy, s * ux + c * uy, k, ob_kind, ob_circ, ob_verts,
                        ob_voff)
        c = np.cos(-alpha)
        s = np.sin(-alpha)
        sr = _ray_entry(px, py, c * ux - s * uy, s * ux + c * uy, k, ob_kind, ob_circ, ob_verts,
                        ob_voff)
        d = min(sl, sr)
        if not np.isfinite(d):
            d = d_obj
    return d, beta, gap


# ------------------------------------------------------------------------------- the guard


@njit(cache=True, error_model="numpy", inline="always")
def far_agent(i, y, n, k, reach, agents_obs, ob_kind, ob_circ, ob_verts,
              ob_voff):  # pragma: no cover
    """Agent ``i`` (of run ``k``) is farther than ``reach`` from every obstacle and (with agents
    as obstacles) every other agent of its run: :func:`guard_agent`'s shortcut for an agent in
    mode N without a target (every candidate's guard is positive, so it selects N and none).
    Inlined, so that the step-end guard of :func:`advance` takes the shortcut without a call."""
    px = y[i, 0]
    py = y[i, 1]
    for c in range(ob_kind.shape[0]):
        if ob_kind[c] == 0:  # nearest()'s signed distance of a circle, without the call
            d = centre_distance(px, py, c, ob_circ) - ob_circ[c, 2]
        else:
            d = nearest(px, py, c, ob_kind, ob_circ, ob_verts, ob_voff)[2]
        if d <= reach:
            return False
    if agents_obs:
        for j in range(k * n, (k + 1) * n):
            if j != i and np.hypot(y[j, 0] - px, y[j, 1] - py) <= reach:
                return False
    return True


@njit(cache=True, error_model="numpy")
def guard_agent(i, y, mode, target, run, n, N, r_s, alpha_s, band_r, band_alpha, agents_obs,
                ob_kind, ob_circ, ob_verts, ob_voff, partners, npart):  # pragma: no cover
    """``(mode, target, G, beta)`` of agent ``i`` as :func:`hyswarm.events.full_selection`
    decides it at state ``y`` with the held ``mode``/``target`` (module docstring), with the
    shell guard ``G`` (min over the candidates, ``inf`` without) and the approach angle of the
    selected candidate (``nan`` without): the two numbers :func:`hyswarm.avoidance.consistency`
    reads.  ``npart < 0``: the other agents of the run are the candidates within ``r_out`` (and an
    agent far from everything returns at once, ``G = inf``); ``npart >= 0``: they are
    ``partners[:npart]`` whatever their distance (the fixed candidate list of an event location,
    :func:`hyswarm.events.locate_exact`)."""
    px = y[i, 0]
    py = y[i, 1]
    vx = y[i, 2]
    vy = y[i, 3]
    hm = mode[i]
    ht = target[i]
    r_out = r_s * (1.0 + band_r)
    a_held = alpha_s + band_alpha
    speed = np.hypot(vx, vy)
    slack = FAR_SLACK * r_s
    shrink = 1.0 - min(band_r, 0.99)
    best = np.inf
    bt = -1
    bbeta = np.nan
    G = np.inf
    nob = ob_kind.shape[0]
    kk = run[i]
    jlo = kk * n
    if npart < 0 and hm == N_MODE and ht < 0 and far_agent(i, y, n, kk, r_out + slack, agents_obs,
                                                           ob_kind, ob_circ, ob_verts, ob_voff):
        return N_MODE, -1, G, bbeta  # far from everything: no guard near 0 (g >= d - r_out)
    nag = (n - 1 if npart < 0 else npart) if agents_obs else 0
    for c in range(nob + nag):
        if c < nob:
            tg = N + c
            al = a_held if ht == tg else alpha_s
            d, beta, gap = obstacle_candidate(px, py, vx, vy, al, c, ob_kind, ob_circ, ob_verts,
                                              ob_voff)
        else:
            q = c - nob
            if npart < 0:
                # directed pairs (i, j) in the order of hyswarm._kernels.near_pairs: j > i, then j < i
                j = i + 1 + q if i + 1 + q < jlo + n else jlo + (q - (jlo + n - i - 1))
            else:
                j = partners[q]
            rx = y[j, 0] - px
            ry = y[j, 1] - py
            d = np.hypot(rx, ry)
            if npart < 0 and not d <= r_out:
                continue
            tg = j
            beta = _angle(vx, vy, rx, ry)
            gap = abs(beta)
        held = hm != N_MODE and tg == ht
        r_eff = r_out if held else r_s
        a_eff = a_held if held else alpha_s
        b = gap if speed > 0 else np.pi
        g = max(d - r_eff, r_eff * (b - a_eff))
        if g < G:
            G = g
        if g < 0:
            rank = d * shrink if (held and band_r > 0) else d
            if rank < best or (rank == best and tg < bt):  # a tie: the lower id (select)
                best = rank
                bt = tg
                bbeta = beta
    if bt < 0:
        return N_MODE, -1, G, np.nan
    if hm == TLB:
        thr = band_alpha
    elif hm == TRB:
        thr = -band_alpha
    else:
        thr = 0.0
    return (TRB if bbeta > thr else TLB), bt, G, bbeta


_NO_PARTNERS = np.zeros(0, np.int64)


@njit(cache=True, error_model="numpy")
def select_agent(i, y, mode, target, run, n, N, r_s, alpha_s, band_r, band_alpha, agents_obs,
                 ob_kind, ob_circ, ob_verts, ob_voff):  # pragma: no cover
    """``(mode, target)`` of agent ``i`` (:func:`guard_agent`, candidates within ``r_out``)."""
    m, t, _, _ = guard_agent(i, y, mode, target, run, n, N, r_s, alpha_s, band_r, band_alpha,
                                agents_obs, ob_kind, ob_circ, ob_verts, ob_voff, _NO_PARTNERS, -1)
    return m, t


@njit(cache=True, error_model="numpy")
def signed_margin(md, held, G, beta, band_alpha):  # pragma: no cover
    """:func:`hyswarm.events._signed` of :func:`hyswarm.avoidance.consistency` for one agent: positive
    while the held mode is valid, ``<= -1e-300`` once it is not."""
    b = 0.0 if np.isnan(beta) else beta
    if held == N_MODE:
        marg = G if np.isfinite(G) else 1.0
    else:
        negG = -G if np.isfinite(G) else -1.0
        marg = min(negG, band_alpha - b if held == TLB else b + band_alpha)
    if md == held:
        return max(marg, TINY)
    return min(marg, -TINY)


@njit(cache=True, error_model="numpy")
def select_all(y, mode, target, run, n, r_s, alpha_s, band_r, band_alpha, agents_obs, ob_kind,
               ob_circ, ob_verts, ob_voff, sel_mode, sel_target, sel_G):  # pragma: no cover
    """:func:`guard_agent` for every agent (into ``sel_*``; ``sel_G`` the shell guard)."""
    N = y.shape[0]
    for i in range(N):
        m, t, g, _ = guard_agent(i, y, mode, target, run, n, N, r_s, alpha_s, band_r, band_alpha,
                                 agents_obs, ob_kind, ob_circ, ob_verts, ob_voff, _NO_PARTNERS, -1)
        sel_mode[i] = m
        sel_target[i] = t
        sel_G[i] = g


# ------------------------------------------------------------------------------- dynamics


@njit(cache=True, error_model="numpy", inline="always")
def closed_loop_rhs(ys, fs, B, G, D, kind, gamma, alpha, indptr, indices, data, mode, target,
                    act, k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, x, a,
                    out):  # pragma: no cover
    """:meth:`hyswarm.model.ClosedLoop.rhs` for estimators (17)/(13), ideal messages."""
    N = ys.shape[0]
    law(ys, fs, B, G, D, kind, x, a)
    for q in range(act.shape[0]):
        i = act[q]
        tg = target[i]
        if tg < N:
            d = np.hypot(ys[tg, 0] - ys[i, 0], ys[tg, 1] - ys[i, 1])
        else:
            d = nearest(ys[i, 0], ys[i, 1], tg - N, ob_kind, ob_circ, ob_verts, ob_voff)[2]
        if d < MIN_DISTANCE:
            d = MIN_DISTANCE
        sigma = -1.0 if mode[i] == TRB else 1.0
        vx = ys[i, 2]
        vy = ys[i, 3]
        c1 = sigma * k_gyro / d
        c2 = k_brake / d
        a[i, 0] += c1 * -vy - c2 * vx
        a[i, 1] += c1 * vx - c2 * vy
    for i in range(N):
        out[i, 0] = ys[i, 2]
        out[i, 1] = ys[i, 3]
        out[i, 2] = a[i, 0]
        out[i, 3] = a[i, 1]
    estimator_ideal(ys, x, a, indptr, indices, data, gamma, alpha, kind, out)


@njit(cache=True, error_model="numpy")
def _fs_rows(fs_tab, m, s, run, fsN):  # pragma: no cover
    """f* of every agent at stage ``s`` of step ``m``: for one run its row ``(1, 5)`` (the law
    reads the same numbers from a shared row, as the reference path's does), else each agent's
    run's value into ``fsN`` (N, 5)."""
    if fs_tab.shape[2] == 1:
        return fs_tab[m, s]
    for i in range(fsN.shape[0]):
        for c in range(5):
            fsN[i, c] = fs_tab[m, s, run[i], c]
    return fsN


@njit(cache=True, error_model="numpy")
def rk4_closed_loop(y, hrow, fs_tab, m, run, B, G, D, kind, gamma, alpha, indptr, indices, data,
                    mode, target, act, k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, y1,
                    k1, k2, k3, k4, ys, x, a, fsN):  # pragma: no cover
    """One RK4 step of :func:`hyswarm.solver.rk4_step` (row ``i`` by ``hrow[i]``) into ``y1``:
    the solver's stage update (:func:`hyswarm._numba_solver.rk4_stage`) on
    :func:`closed_loop_rhs` (the sum accumulated in ``k1``, ``k2`` holds each new stage;
    ``k3``, ``k4`` unused).
    """
    # one call site of the right-hand side (inlined once): ys holds each stage's state (y itself
    # at the first, copied: the same bits), k2 each stage's derivative, k1 the sum
    N, W = y.shape
    for i in range(N):
        for c in range(W):
            ys[i, c] = y[i, c]
    for st in range(4):
        # f* of the stage: a single run's shared row (a view), else every agent's, in fsN
        fs = _fs_rows(fs_tab, m, 0 if st == 0 else (1 if st < 3 else 2), run, fsN)
        closed_loop_rhs(ys, fs, B, G, D, kind, gamma, alpha, indptr, indices, data, mode, target,
                        act, k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, x, a, k2)
        if st < 3:
            rk4_stage(st, y, hrow, k2, k1, ys)
        else:
            rk4_stage(3, y, hrow, k2, k1, y1)


@njit(cache=True, error_model="numpy")
def build_csr(cand, on, N, indptr, indices, data):  # pragma: no cover
    """The Laplacian of the links ``cand[on]`` in CSR, as :meth:`hyswarm.model.Graph.build`
    builds it: rows of sorted columns with the diagonal (the degree) in place, off-diagonal
    entries ``-1``.  ``cand`` is sorted (``i < j``, rows lexicographic), so one pass fills
    both halves in order: row ``j``'s columns ``i < j`` arrive in ascending ``i``, row
    ``i``'s columns ``j > i`` in ascending ``j``."""
    low = np.zeros(N, np.int64)
    deg = np.zeros(N, np.int64)
    for c in range(cand.shape[0]):
        if on[c]:
            deg[cand[c, 0]] += 1
            deg[cand[c, 1]] += 1
            low[cand[c, 1]] += 1
    indptr[0] = 0
    for i in range(N):
        indptr[i + 1] = indptr[i] + deg[i] + 1
    up = np.empty(N, np.int64)  # next slot of row i's upper part (low reused for the lower)
    for i in range(N):
        d = indptr[i] + low[i]
        indices[d] = i
        data[d] = float(deg[i])
        up[i] = d + 1
        low[i] = indptr[i]
    for c in range(cand.shape[0]):
        if on[c]:
            i = cand[c, 0]
            j = cand[c, 1]
            q = low[j]
            indices[q] = i
            data[q] = -1.0
            low[j] = q + 1
            q = up[i]
            indices[q] = j
            data[q] = -1.0
            up[i] = q + 1


INCREMENTAL_CSR = 8
""":func:`update_csr` rewrites only the rows a step's link changes touch while there are fewer
than ``N / INCREMENTAL_CSR`` changes; above that :func:`build_csr` rebuilds the whole matrix."""


@njit(cache=True, error_model="numpy", inline="always")
def _copy_rows(indptr, indices, data, r0, r1, shift, indptr2, indices2, data2):  # pragma: no cover
    """Rows ``r0 .. r1-1`` of the old Laplacian, unchanged, as one block ``shift`` entries on."""
    a0 = indptr[r0]
    a1 = indptr[r1]
    indices2[a0 + shift:a1 + shift] = indices[a0:a1]
    data2[a0 + shift:a1 + shift] = data[a0:a1]
    for r in range(r0, r1):
        indptr2[r + 1] = indptr[r + 1] + shift


@njit(cache=True, error_model="numpy")
def update_csr(indptr, indices, data, N, cand, changed, newon, nch, indptr2, indices2,
               data2):  # pragma: no cover
    """The Laplacian after the link changes ``cand[changed[:nch]]`` (now ``newon[:nch]``), from
    the current one ``(indptr, indices, data)``: exactly what :func:`build_csr` builds for the
    new links (rows of sorted columns, the diagonal the degree, off-diagonal entries ``-1``),
    written to ``indices2``, ``data2`` and ``indptr2``.  Rows no change touches are copied as
    blocks, each touched row is merged with its (sorted) changes; O(nnz) copying and
    O(nch log nch) sorting instead of :func:`build_csr`'s passes over every candidate."""
    key = np.empty(2 * nch, np.int64)  # row * N + column of every changed entry
    for r in range(nch):
        c = changed[r]
        i = cand[c, 0]
        j = cand[c, 1]
        key[2 * r] = i * N + j
        key[2 * r + 1] = j * N + i
    order = np.argsort(key)
    M = 2 * nch
    shift = 0  # new row starts minus old ones
    prev = 0  # first row not yet written
    q = 0
    indptr2[0] = 0
    while q < M:
        t = key[order[q]] // N
        _copy_rows(indptr, indices, data, prev, t, shift, indptr2, indices2, data2)  # unchanged
        # row t: its old columns merged with its changes (ascending columns)
        q1 = q
        while q1 < M and key[order[q1]] // N == t:
            q1 += 1
        w = indptr[t] + shift
        dst0 = w
        for b in range(indptr[t], indptr[t + 1]):
            col = indices[b]
            while q < q1 and key[order[q]] % N < col:  # an added link before col
                indices2[w] = key[order[q]] % N
                data2[w] = -1.0
                w += 1
                q += 1
            if q < q1 and key[order[q]] % N == col:  # col's link removed (an added one is new)
                q += 1
                continue
            indices2[w] = col
            data2[w] = data[b]
            w += 1
        while q < q1:  # added links after the last column
            indices2[w] = key[order[q]] % N
            data2[w] = -1.0
            w += 1
            q += 1
        deg = w - dst0 - 1
        for b in range(dst0, w):
            if indices2[b] == t:
                data2[b] = float(deg)
        shift = w - indptr[t + 1]
        indptr2[t + 1] = w
        prev = t + 1
    _copy_rows(indptr, indices, data, prev, N, shift, indptr2, indices2, data2)


@njit(cache=True, error_model="numpy", inline="always")
def _linked(dx, dy, r, r_in2, r_out2):  # pragma: no cover
    """``hypot(dx, dy) <= r``; ``hypot`` (within an ulp of the distance) only when the square
    is within a relative 1e-12 of ``r²`` (outside that band the square decides the same).
    The square's decision is taken without a branch (the band is rare; nan is unlinked)."""
    d2 = dx * dx + dy * dy
    nw = d2 < r_in2
    if d2 >= r_in2 and d2 <= r_out2:
        nw = np.hypot(dx, dy) <= r
    return nw


@njit(cache=True, error_model="numpy")
def verlet_pairs(p, n, K, rc):  # pragma: no cover
    """Pairs ``i < j`` of each run with ``hypot(p_j - p_i) <= rc``, rows sorted (the order of
    :func:`hyswarm._kernels.radius_pairs`), from a cell list of cell size ``rc``.  Returns
    ``(ok, pairs)``; ``ok`` is False when a run is so spread out that its cell grid would
    exceed ``4 n + 64`` cells (the caller then uses the k-d tree).

    Each pair is tested once (a cell against itself and its four forward neighbours, the
    agents' coordinates gathered cell by cell: :func:`hyswarm._numba_cells.cell_list`, the one
    cell list), then the pairs are ordered by a counting sort
    on ``i`` and an insertion sort of each (short) row.  The distance test is
    :func:`_linked`'s (the square decides outside a relative 1e-12 band around ``rc²``,
    ``hypot`` inside it), so the pairs are ``hypot``'s."""
    N = p.shape[0]
    r_in2 = (rc * (1.0 - 1e-12)) ** 2
    r_out2 = (rc * (1.0 + 1e-12)) ** 2
    cap = max(64, 4 * N)
    pa = np.empty(cap, np.int64)
    pb = np.empty(cap, np.int64)
    w = 0
    for k in range(K):
        lo = k * n
        xmin, ymin, xmax, ymax = bounds(p, lo, n)
        # cells a relative 1e-9 wider than rc: two agents within rc are then never two cells
        # apart (with cells of exactly rc, a pair within an ulp of rc could round to cells
        # k - 1e-16 and k + 1 and be missed; each cell index's own round-off is ~u * cells)
        cs = rc * (1.0 + 1e-9)
        ok, ncx, ncy = grid_shape(xmin, ymin, xmax, ymax, cs, n)
        if not ok:
            return False, np.empty((0, 2), np.int64)
        start, items, xs, ys = cell_list(p, lo, n, xmin, ymin, cs, ncx, ncy)
        for cy in range(ncy):
            for cx in range(ncx):
                c = cx + ncx * cy
                a0 = start[c]
                a1 = start[c + 1]
                if a0 == a1:
                    continue
                room = 0  # at most this many pairs from this cell
                for nb in range(5):
                    g = forward_cell(cx, cy, nb, ncx, ncy)
                    if g >= 0:
                        room += start[g + 1] - start[g]
                room *= a1 - a0
                if w + room > cap:
                    cap = max(2 * cap, w + room)
                    na = np.empty(cap, np.int64)
                    nb_ = np.empty(cap, np.int64)
                    na[:w] = pa[:w]
                    nb_[:w] = pb[:w]
                    pa = na
                    pb = nb_
                for a in range(a0, a1):
                    i = lo + items[a]
                    xi = xs[a]
                    yi = ys[a]
                    for nb in range(5):
                        g = forward_cell(cx, cy, nb, ncx, ncy)
                        if g < 0:
                            continue
                        b0 = a + 1 if nb == 0 else start[g]
                        for b in range(b0, start[g + 1]):
                            j = lo + items[b]
                            dx = xs[b] - xi
                            dy = ys[b] - yi
                            d2 = dx * dx + dy * dy
                            if d2 > r_out2:
                                continue
                            if d2 >= r_in2:  # the band: hypot of p_j - p_i decides
                                lo_, hi_ = (i, j) if i < j else (j, i)
                                ex = p[hi_, 0] - p[lo_, 0]
                                ey = p[hi_, 1] - p[lo_, 1]
                                if not np.hypot(ex, ey) <= rc:
                                    continue
                            if i < j:
                                pa[w] = i
                                pb[w] = j
                            else:
                                pa[w] = j
                                pb[w] = i
                            w += 1
    # rows in order of i (counting sort), each row's partners ascending (insertion sort)
    off = np.zeros(N + 1, np.int64)
    for q in range(w):
        off[pa[q] + 1] += 1
    for i in range(N):
        off[i + 1] += off[i]
    fill = off[:-1].copy()
    out = np.empty((w, 2), np.int64)
    for q in range(w):
        i = pa[q]
        out[fill[i], 0] = i
        out[fill[i], 1] = pb[q]
        fill[i] += 1
    for i in range(N):
        for a in range(off[i] + 1, off[i + 1]):
            v = out[a, 1]
            b = a - 1
            while b >= off[i] and out[b, 1] > v:
                out[b + 1, 1] = out[b, 1]
                b -= 1
            out[b + 1, 1] = v
    return True, out


# ------------------------------------------------------------------------------- event location


@njit(cache=True, error_model="numpy")
def _rows_of(A, lo, hi):  # pragma: no cover
    """``A`` itself when shared by every agent (one row), else a copy of rows ``lo:hi``."""
    if A.shape[0] <= 1:
        return A
    return A[lo:hi].copy()


@njit(cache=True, error_model="numpy")
def _phi(Y, changed, nchg, partners, npart, mode, target, run, n, r_s, alpha_s, band_r,
         band_alpha, agents_obs, ob_kind, ob_circ, ob_verts, ob_voff):  # pragma: no cover
    """``min`` over the changed agents of their signed consistency margin at state ``Y`` (one run,
    local indices): the function ``phi`` of :func:`hyswarm.events.locate_exact`."""
    out = np.inf
    for q in range(nchg):
        i = changed[q]
        md, _, G, beta = guard_agent(i, Y, mode, target, run, n, n, r_s, alpha_s, band_r,
                                        band_alpha, agents_obs, ob_kind, ob_circ, ob_verts,
                                        ob_voff, partners[q], npart[q])
        v = signed_margin(md, mode[i], G, beta, band_alpha)
        if v < out:
            out = v
    return out


@njit(cache=True, error_model="numpy")
def displacement_bound(y0, y1, q, h):  # pragma: no cover
    """:func:`hyswarm.events.displacement_bound` of row ``q`` (the same operations)."""
    dx = y1[q, 0] - y0[q, 0]
    dy = y1[q, 1] - y0[q, 1]
    hh = 0.5 * h
    rx = dx - hh * (y0[q, 2] + y1[q, 2])
    ry = dy - hh * (y0[q, 3] + y1[q, 3])
    size = (np.hypot(y0[q, 0], y0[q, 1]) + np.hypot(y1[q, 0], y1[q, 1])
            + h * (np.hypot(y0[q, 2], y0[q, 3]) + np.hypot(y1[q, 2], y1[q, 3])))
    return (np.hypot(dx, dy) + h * np.hypot(y1[q, 2] - y0[q, 2], y1[q, 3] - y0[q, 3])
            + np.hypot(rx, ry) + ROUND * size)


@njit(cache=True, error_model="numpy")
def locate_run(k, n, t, h, tol, y, y1, fs0, fs1, fsd, B, G, D, kind, gamma, alpha, indptr,
               indices, data, mode, target, changed, nchg, shell, agents_obs, k_gyro, k_brake,
               ob_kind, ob_circ, ob_verts, ob_voff):  # pragma: no cover
    """Earliest crossing in ``[0, h]`` of the changed agents of run ``k`` (global indices
    ``changed[:nchg]``): :func:`hyswarm.events.locate_exact` for one run, the same method.

    ``phi(s)`` (:func:`_phi`) on the step's cubic Hermite dense output gives a first root,
    Illinois (:func:`~hyswarm._numba_solver.illinois_trial`/``illinois_update`` with the
    stopping rule of :func:`hyswarm.solver.illinois`) to ``tol``; a bracket of true re-integrations of the step
    from its start with step ``s`` is grown around it geometrically, then narrowed by
    Illinois to ``tol``.  The re-integrations take f* at the stage times from
    :func:`fstar_at` (``fs0`` at the step start is the step's).  Returns ``(s, Y)``: the
    right end of the final bracket (``phi <= 0`` there) and the run's state there (``n`` rows).
    ``fs0``, ``fs1`` (5,) f* at ``t`` and ``t + h``; ``fsd = (wt, ws, nw, ci, cv, nq)``.
    """
    N, W = y.shape
    r_s, alpha_s, band_r, band_alpha = shell
    wt, ws, nw, ci, cv, nq = fsd
    lo = k * n
    hi = lo + n
    y0l = y[lo:hi].copy()
    y1l = y1[lo:hi].copy()
    ml = mode[lo:hi].copy()
    tl = np.empty(n, np.int64)
    for q in range(n):
        tg = target[lo + q]
        tl[q] = tg - lo if (0 <= tg < N) else (tg - N + n if tg >= N else -1)
    nact = 0
    for q in range(n):
        if tl[q] >= 0:
            nact += 1
    act = np.empty(nact, np.int64)
    nact = 0
    for q in range(n):
        if tl[q] >= 0:
            act[nact] = q
            nact += 1
    Bl = _rows_of(B, lo, hi)
    Gl = _rows_of(G, lo, hi)
    Dl = _rows_of(D, lo, hi)
    gl = _rows_of(gamma, lo, hi)
    al = _rows_of(alpha, lo, hi)
    p0 = indptr[lo]
    ip = indptr[lo:hi + 1] - p0
    ix = indices[p0:indptr[hi]] - lo
    dt = data[p0:indptr[hi]].copy()
    runl = np.zeros(n, np.int64)
    chl = np.empty(nchg, np.int64)
    for q in range(nchg):
        chl[q] = changed[q] - lo
    # candidate agents of each changed agent: within r_out + twice the run's largest
    # displacement bound at the step end (hyswarm.events._pairs_for)
    disp = 0.0
    for q in range(n):
        disp = max(disp, displacement_bound(y0l, y1l, q, h))
    reach = r_s * (1.0 + band_r) + (2.0 * disp + 1e-9)
    partners = np.empty((nchg, max(n - 1, 1)), np.int64)
    npart = np.zeros(nchg, np.int64)
    if agents_obs:
        for q in range(nchg):
            i = chl[q]
            for j in range(n):
                if j != i and np.hypot(y1l[j, 0] - y1l[i, 0], y1l[j, 1] - y1l[i, 1]) <= reach:
                    partners[q, npart[q]] = j
                    npart[q] += 1
    # scratch of the re-integrations
    x = np.empty((n, 5))
    a = np.empty((n, 2))
    fsN = np.empty((n, 5))
    s1 = np.empty((n, W))
    s2 = np.empty((n, W))
    s3 = np.empty((0, W))
    ys = np.empty((n, W))
    hrow = np.empty(n)
    fs_tab = np.empty((1, 3, 1, 5))
    for c in range(5):
        fs_tab[0, 0, 0, c] = fs0[c]
    fsr = np.empty(5)

    def_args = (ml, tl, runl, n, r_s, alpha_s, band_r, band_alpha, agents_obs, ob_kind, ob_circ,
                ob_verts, ob_voff)
    fa = _phi(y0l, chl, nchg, partners, npart, *def_args)
    fb = _phi(y1l, chl, nchg, partners, npart, *def_args)
    if fa <= 0.0:  # inconsistent at the start (a dwell hold expired): switch now
        return 0.0, y0l
    if fb > 0.0:
        return h, y1l
    # the dense estimate: Hermite between (y, k1) and (y1, f(t + h, y1))
    k1 = np.empty((n, W))
    f1 = np.empty((n, W))
    closed_loop_rhs(y0l, fs0.reshape(1, 5), Bl, Gl, Dl, kind, gl, al, ip, ix, dt, ml, tl, act,
                    k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, x, a, k1)
    closed_loop_rhs(y1l, fs1.reshape(1, 5), Bl, Gl, Dl, kind, gl, al, ip, ix, dt, ml, tl, act,
                    k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, x, a, f1)
    Yd = np.empty((n, W))
    h_rows = np.full(n, h)
    s_rows = np.empty(n)
    fa0 = max(fa, TINY)
    A = 0.0
    Bk = h
    FA = fa0
    FB = fb
    side = 0
    it = 0
    while Bk - A > tol and it < ILLINOIS_MAX_ITER:
        it += 1
        c = illinois_trial(A, Bk, FA, FB, tol, it, ILLINOIS_BISECT_AFTER)
        s_rows[:] = c / h if h > 0 else c
        hermite_rows(y0l, k1, y1l, f1, h_rows, s_rows, Yd)
        fc = _phi(Yd, chl, nchg, partners, npart, *def_args)
        A, Bk, FA, FB, side, _ = illinois_update(A, Bk, FA, FB, side, c, fc)
    r = Bk

    # true re-integrations of the step with step s
    def real(s):
        for q in range(n):
            hrow[q] = s
        fstar_at(t + 0.5 * s, k, wt, ws, nw, ci, cv, nq, fsr)
        for c in range(5):
            fs_tab[0, 1, 0, c] = fsr[c]
        fstar_at(t + s, k, wt, ws, nw, ci, cv, nq, fsr)
        for c in range(5):
            fs_tab[0, 2, 0, c] = fsr[c]
        out = np.empty((n, W))
        rk4_closed_loop(y0l, hrow, fs_tab, 0, runl, Bl, Gl, Dl, kind, gl, al, ip, ix, dt, ml, tl,
                        act, k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, out, s1, s2,
                        s3, s3, ys, x, a, fsN)
        return _phi(out, chl, nchg, partners, npart, *def_args), out

    A = 0.0
    Bk = h
    ya = fa0
    yb = fb
    Yb = y1l
    delta = max(4.0 * tol, 1e-8 * h)
    for _ in range(4):
        lo_ = max(r - delta, A)
        hi_ = min(r + delta, Bk)
        if lo_ > A:
            f_lo, y_lo = real(lo_)
            if f_lo > 0.0:
                A = lo_
                ya = f_lo
            else:
                Bk = lo_
                yb = f_lo
                Yb = y_lo
        if hi_ < Bk:
            f_hi, y_hi = real(hi_)
            if f_hi <= 0.0:
                Bk = hi_
                yb = f_hi
                Yb = y_hi
            else:
                A = hi_
                ya = f_hi
        if A >= r - delta and Bk <= r + delta:
            break
        delta = delta * 16.0
    side = 0
    it = 0
    while Bk - A > tol and it < ILLINOIS_MAX_ITER:
        it += 1
        c = illinois_trial(A, Bk, ya, yb, tol, it, ILLINOIS_BISECT_AFTER)
        fc, yc = real(c)
        A, Bk, ya, yb, side, left = illinois_update(A, Bk, ya, yb, side, c, fc)
        if left:
            Yb = yc
    return Bk, Yb


# ------------------------------------------------------------------------------- the stretch


@njit(cache=True, error_model="numpy")
def active_agents(target):  # pragma: no cover
    """Agents with an avoidance target, ascending (:attr:`hyswarm.model.Hybrid.active`)."""
    nact = 0
    for i in range(target.shape[0]):
        if target[i] >= 0:
            nact += 1
    act = np.empty(nact, np.int64)
    q = 0
    for i in range(target.shape[0]):
        if target[i] >= 0:
            act[q] = i
            q += 1
    return act


@njit(cache=True, error_model="numpy")
def _hold(k, m, n, y, y1, ts, hs, th, t1, live, ended, to_python):  # pragma: no cover
    """Run ``k`` takes no step in row ``m`` (its state stays ``y``) and waits for the reference
    path (``to_python[k]``): no step in the later rows either."""
    to_python[k] = True
    live[m, k] = False
    ended[m, k] = False
    th[m, k] = ts[m, k]
    t1[m, k] = ts[m, k]
    hs[m, k] = 0.0
    for i in range(k * n, (k + 1) * n):
        for c in range(y.shape[1]):
            y1[i, c] = y[i, c]


@njit(cache=True, error_model="numpy")
def advance(y, run, n, t, h, t_end, finish, done, steps, ts, hs, th, t1, live, ended, nsteps,
            B, G, D, kind, gamma, alpha, indptr, indices, data,
            mode, target, hold_until,
            shell_on, r_s, alpha_s, band_r, band_alpha, agents_obs, k_gyro, k_brake,
            ob_kind, ob_circ, ob_verts, ob_voff,
            radius_on, cand, on, p_build, radius, r_cand, half_skin,
            ch_step, ch_i, ch_j, ch_on, ch_y, dirty,
            rec_every, last_rec, l2, rec_t, rec_y, rec_mode, rec_target, rec_mask,
            locate, tol, fsd, max_events, n_mode, z_ring, z_pos, z_window, z_dwell, z_first,
            ev_step, ev_agent, ev_from, ev_to, ev_t, to_python, pause_stop,
            counters):  # pragma: no cover
    """Advance ``y`` (in place) by up to ``nsteps`` rows of steps (module docstring).

    Row ``m`` takes one step of every live run, each from its own time ``t[k]`` with
    ``h_k = min(h[k], t_end[k] - t[k])`` (f* at the stage times from :func:`fstar_at`); a run
    is done once ``t >= finish``.  ``t``, ``done`` and ``steps`` (per run) are updated in
    place, and the rows' times ``ts, hs, th, t1`` and masks ``live``/``ended`` ``(M, K)`` are
    written out.

    ``counters`` (int64): ``[STEPS]`` rows of the schedule committed, ``[RECORDS]`` rows written
    to the ``rec_*`` buffers, ``[CHANGES]`` link changes written to the ``ch_*`` buffers,
    ``[EVENTS]`` mode switches written to the ``ev_*`` buffers, ``[LOCATED]`` rows with a
    located switch, ``[NFEV]`` right-hand-side evaluations as the reference path counts them
    (4 per step of the batch, 1 per step with a located switch), ``[CODE]`` why it returned (``[REASON]`` why a step went to Python).
    ``mode`` and ``target`` are updated in place.

    Each run is handled on its own (nothing crosses runs of a batch): when an agent of run
    ``k`` would switch during step ``m`` and ``locate`` is set, the crossing is located
    (:func:`locate_run`), run ``k`` advances to it, every switch found there is applied and
    logged (the dwell regularisation ``z_*`` and the switch count ``n_mode`` are updated as
    :class:`hyswarm.simulate._Zeno` does), and the run's next step starts there.  A run
    whose step needs the reference path (a non-finite state, a switch without ``locate``, the event budget) waits at that step with ``to_python[k]`` set; the
    other runs go on.  The kernel returns once ``pause_stop`` runs wait (code
    :data:`~hyswarm._loop.STOP_PAUSED`) or no run has a step left.  Only a Verlet rebuild
    beyond the skin or a full buffer stops every run (:data:`~hyswarm._loop.STOP_PYTHON`).

    For a radius graph the Verlet list is maintained as :class:`hyswarm.simulate._RadiusTracker`
    does it (rebuilt at the step start, with :func:`verlet_pairs`, once an agent has moved more
    than half the skin since the last build); returns ``(cand, on, p_build, indices, data,
    rebuilds)``, the list and link mask, the Laplacian's CSR arrays (``indptr`` in place) and
    the number of rebuilds.  ``dirty[k]`` marks the runs whose graph changed.
    """
    N, W = y.shape
    K = ts.shape[1]
    y1 = np.empty_like(y)
    k1 = np.empty_like(y)
    k2 = np.empty_like(y)
    k3 = np.empty((0, W))  # unused by rk4_closed_loop (its sum accumulates in k1)
    k4 = np.empty((0, W))
    ys = np.empty_like(y)
    x = np.empty((N, 5))
    a = np.empty((N, 2))
    fsN = np.empty((N, 5))
    hrow = np.empty(N)
    sel_mode = np.empty(N, np.int8)
    sel_target = np.empty(N, np.int64)
    act = active_agents(target)
    m_c = cand.shape[0]
    changed = np.empty(m_c, np.int64)
    newon = np.empty(m_c, np.bool_)
    indptr2 = np.empty(N + 1, np.int64)  # update_csr writes here (then the buffers swap)
    indices2 = np.empty_like(indices)
    data2 = np.empty_like(data)
    rebuilds = 0
    r_in2 = (radius * (1.0 - 1e-12)) ** 2
    r_out2 = (radius * (1.0 + 1e-12)) ** 2
    rmask = np.empty(K, np.bool_)
    switch = np.zeros(K, np.bool_)
    located = np.zeros(K, np.bool_)
    s_loc = np.zeros(K)
    n_sw = np.zeros(K, np.int64)
    chg = np.empty(n, np.int64)
    shell = (r_s, alpha_s, band_r, band_alpha)
    R = rec_t.shape[0]
    C = ch_step.shape[0]
    E = ev_step.shape[0]
    Zc = z_ring.shape[1]
    counters[STEPS] = 0
    counters[RECORDS] = 0
    counters[CHANGES] = 0
    counters[EVENTS] = 0
    counters[LOCATED] = 0
    counters[NFEV] = 0
    waiting = 0
    f_wt, f_ws, f_nw, f_ci, f_cv, f_nq = fsd
    fs_row = np.zeros((1, 3, K, 5))
    for m in range(nsteps):
        # the row's steps, as hyswarm.simulate._integrate takes them: h_k = min(h, t_end - t)
        # for the live runs, a run ends once t >= finish; f* at the three stage times
        anylive = False
        for k in range(K):
            lv = not done[k] and not to_python[k]
            hk = min(h[k], t_end[k] - t[k]) if lv else 0.0
            ts[m, k] = t[k]
            hs[m, k] = hk
            th[m, k] = t[k] + 0.5 * hk
            t1[m, k] = t[k] + hk
            live[m, k] = lv
            ended[m, k] = lv and t1[m, k] >= finish[k]
            if lv:
                anylive = True
                fstar_at(ts[m, k], k, f_wt, f_ws, f_nw, f_ci, f_cv, f_nq, fs_row[0, 0, k])
                fstar_at(th[m, k], k, f_wt, f_ws, f_nw, f_ci, f_cv, f_nq, fs_row[0, 1, k])
                fstar_at(t1[m, k], k, f_wt, f_ws, f_nw, f_ci, f_cv, f_nq, fs_row[0, 2, k])
        if not anylive:
            counters[CODE] = STOP_PAUSED
            return (cand, on, p_build, indices, data, rebuilds)
        for i in range(N):
            hrow[i] = hs[m, run[i]]
        rk4_closed_loop(y, hrow, fs_row, 0, run, B, G, D, kind, gamma, alpha, indptr, indices,
                        data, mode, target, act, k_gyro, k_brake, ob_kind, ob_circ, ob_verts,
                        ob_voff, y1, k1, k2, k3, k4, ys, x, a, fsN)
        # a non-finite (or diverged) state: that run's step goes to Python
        for i in range(N):
            k = run[i]
            if not live[m, k]:
                continue
            for c in range(W):
                if not abs(y1[i, c]) <= DIVERGED:
                    _hold(k, m, n, y, y1, ts, hs, th, t1, live, ended, to_python)
                    counters[REASON] = WHY_NONFINITE
                    waiting += 1
                    break
        # the guard at the step end, with the modes/targets held during the step
        if shell_on:
            for k in range(K):
                switch[k] = False
                located[k] = False
            for i in range(N):
                k = run[i]
                sel_mode[i] = mode[i]
                sel_target[i] = target[i]
                if not live[m, k] or hold_until[i] > ts[m, k]:
                    continue
                if mode[i] == N_MODE and target[i] < 0 and far_agent(
                        i, y1, n, k, r_s * (1.0 + band_r) + FAR_SLACK * r_s, agents_obs, ob_kind,
                        ob_circ, ob_verts, ob_voff):
                    continue  # select_agent's shortcut, without the call: N and no target
                md, tg = select_agent(i, y1, mode, target, run, n, N, r_s, alpha_s, band_r,
                                           band_alpha, agents_obs, ob_kind, ob_circ, ob_verts,
                                           ob_voff)
                sel_mode[i] = md
                sel_target[i] = tg
                if md != mode[i]:
                    switch[k] = True
            for k in range(K):
                if not live[m, k] or not switch[k]:
                    continue
                if not locate:
                    _hold(k, m, n, y, y1, ts, hs, th, t1, live, ended, to_python)
                    counters[REASON] = WHY_SWITCH
                    waiting += 1
                    continue
                nchg = 0
                for i in range(k * n, (k + 1) * n):
                    if sel_mode[i] != mode[i]:
                        chg[nchg] = i
                        nchg += 1
                s, Yk = locate_run(k, n, ts[m, k], hs[m, k], tol, y, y1, fs_row[0, 0, k],
                                   fs_row[0, 2, k], fsd, B, G, D, kind, gamma, alpha,
                                   indptr, indices, data, mode, target, chg, nchg, shell,
                                   agents_obs, k_gyro, k_brake, ob_kind, ob_circ, ob_verts,
                                   ob_voff)
                lo = k * n
                for q in range(n):
                    for c in range(W):
                        y1[lo + q, c] = Yk[q, c]
                # every switch found at the located state (held agents keep their modes)
                nsw = 0
                for i in range(lo, lo + n):
                    if hold_until[i] > ts[m, k]:
                        continue
                    md, tg = select_agent(i, y1, mode, target, run, n, N, r_s, alpha_s, band_r,
                                             band_alpha, agents_obs, ob_kind, ob_circ, ob_verts,
                                             ob_voff)
                    sel_mode[i] = md
                    sel_target[i] = tg
                    if md != mode[i]:
                        nsw += 1
                if (n_mode[k] + nsw > max_events  # the budget's last step: the reference path
                        or (ts[m, k] + s <= ts[m, k] and nsw == 0)):  # at the start, no switch
                    # (the locator and the guard disagree: a zero-length step would repeat
                    # forever; the reference path steps on, hyswarm.simulate._integrate)
                    _hold(k, m, n, y, y1, ts, hs, th, t1, live, ended, to_python)
                    counters[REASON] = WHY_SWITCH
                    waiting += 1
                    continue
                located[k] = True
                s_loc[k] = s
                n_sw[k] = nsw
            nev = 0
            for k in range(K):
                if located[k]:
                    nev += n_sw[k]
            if counters[EVENTS] + nev > E:  # the caller empties the buffer and calls again
                counters[CODE] = STOP_RECORDS if counters[EVENTS] else STOP_PYTHON
                counters[REASON] = WHY_BUFFER
                return (cand, on, p_build, indices, data, rebuilds)
        # the radius graph at the step end
        nch = 0
        rebuilt = False
        cand_n = cand
        on_n = on
        if radius_on:
            worst = 0.0
            for i in range(N):
                dx = y1[i, 0] - p_build[i, 0]
                dy = y1[i, 1] - p_build[i, 1]
                worst = max(worst, dx * dx + dy * dy)
            if math.sqrt(worst) > half_skin:  # rebuild at the step start (_RadiusTracker.step)
                ok, cand_n = verlet_pairs(y, n, K, r_cand)
                worst = 0.0
                for i in range(N):
                    dx = y1[i, 0] - y[i, 0]
                    dy = y1[i, 1] - y[i, 1]
                    worst = max(worst, dx * dx + dy * dy)
                if not ok or math.sqrt(worst) > half_skin:  # one step beyond the skin: Python
                    counters[CODE] = STOP_PYTHON
                    counters[REASON] = WHY_REBUILD
                    return (cand, on, p_build, indices, data, rebuilds)
                on_n = np.empty(cand_n.shape[0], np.bool_)
                for c in range(cand_n.shape[0]):
                    i = cand_n[c, 0]
                    j = cand_n[c, 1]
                    on_n[c] = np.hypot(y[j, 0] - y[i, 0], y[j, 1] - y[i, 1]) <= radius
                if cand_n.shape[0] > changed.shape[0]:
                    changed = np.empty(cand_n.shape[0], np.int64)
                    newon = np.empty(cand_n.shape[0], np.bool_)
                rebuilt = True
            all_live = True
            for k in range(K):
                if not live[m, k]:
                    all_live = False
            for c in range(cand_n.shape[0]):  # a run that took no step keeps its links
                i = cand_n[c, 0]
                j = cand_n[c, 1]
                nw = _linked(y1[j, 0] - y1[i, 0], y1[j, 1] - y1[i, 1], radius, r_in2, r_out2)
                if nw != on_n[c] and (all_live or live[m, run[i]]):
                    changed[nch] = c
                    newon[nch] = nw
                    nch += 1
            if counters[CHANGES] + nch > C:
                counters[CODE] = STOP_PYTHON
                counters[REASON] = WHY_BUFFER
                return (cand, on, p_build, indices, data, rebuilds)
        # commit
        if shell_on:
            anyloc = False
            for k in range(K):
                if not located[k]:
                    continue
                anyloc = True
                te = ts[m, k] + s_loc[k]
                for i in range(k * n, (k + 1) * n):
                    if sel_mode[i] == mode[i]:
                        continue
                    w = counters[EVENTS]
                    ev_step[w] = m
                    ev_agent[w] = i
                    ev_from[w] = mode[i]
                    ev_to[w] = sel_mode[i]
                    ev_t[w] = te
                    counters[EVENTS] = w + 1
                    # hyswarm.simulate._Zeno.switched
                    oldest = z_ring[i, z_pos[i]]
                    z_ring[i, z_pos[i]] = te
                    z_pos[i] = (z_pos[i] + 1) % Zc
                    if te - oldest < z_window:
                        hold_until[i] = te + z_dwell
                        if np.isnan(z_first[i]):
                            z_first[i] = te
                n_mode[k] += n_sw[k]
                hs[m, k] = s_loc[k]
                t1[m, k] = te
                ended[m, k] = te >= finish[k]
            if anyloc:
                counters[LOCATED] += 1
                counters[NFEV] += 1
            retarget = False
            for i in range(N):
                if not live[m, run[i]]:
                    continue
                if sel_mode[i] != mode[i] or sel_target[i] != target[i]:
                    mode[i] = sel_mode[i]
                    target[i] = sel_target[i]
                    retarget = True
            if retarget:
                act = active_agents(target)
        if rebuilt:
            cand = cand_n
            on = on_n
            p_build = np.ascontiguousarray(y[:, 0:2])
            rebuilds += 1
            if N + 2 * cand.shape[0] > indices.shape[0]:
                indices = np.empty(N + 2 * cand.shape[0], np.int64)
                data = np.empty(N + 2 * cand.shape[0])
                indices2 = np.empty(N + 2 * cand.shape[0], np.int64)
                data2 = np.empty(N + 2 * cand.shape[0])
                build_csr(cand, on, N, indptr, indices, data)
        if nch:
            base = counters[CHANGES]
            for r in range(nch):
                c = changed[r]
                on[c] = newon[r]
                w = base + r
                ch_step[w] = m
                ch_i[w] = cand[c, 0]
                ch_j[w] = cand[c, 1]
                ch_on[w] = newon[r]
                for s in range(2):
                    ag = cand[c, s]
                    dirty[run[ag]] = True
                    for col in range(4):
                        ch_y[w, s, 0, col] = y[ag, col]
                        ch_y[w, s, 1, col] = y1[ag, col]
            counters[CHANGES] = base + nch
            if nch * INCREMENTAL_CSR < N:  # only the touched rows (the same matrix)
                update_csr(indptr, indices, data, N, cand, changed, newon, nch, indptr2,
                           indices2, data2)
                indptr[:] = indptr2
                indices, indices2 = indices2, indices
                data, data2 = data2, data
            else:
                build_csr(cand, on, N, indptr, indices, data)
        for k in range(K):
            if live[m, k]:
                counters[NFEV] += 4  # a step of some run was committed (the reference's count)
                break
        for i in range(N):
            if live[m, run[i]]:
                for c in range(W):
                    y[i, c] = y1[i, c]
        counters[STEPS] = m + 1
        for k in range(K):
            if live[m, k]:
                t[k] = t1[m, k]
                steps[k] += 1
                if ended[m, k]:
                    done[k] = True
        # recording
        anyrec = False
        for k in range(K):
            rm = live[m, k] and (rec_every < 0 or t1[m, k] - last_rec[k] >= rec_every - 1e-12
                                 or ended[m, k] or (shell_on and located[k]))
            rmask[k] = rm
            if rm:
                anyrec = True
        if anyrec:
            r = counters[RECORDS]
            need_l2 = False
            for k in range(K):
                rec_t[r, k] = t1[m, k]
                rec_mask[r, k] = rmask[k]
                if rmask[k]:
                    last_rec[k] = t1[m, k]
                if dirty[k]:
                    need_l2 = True
            for i in range(N):
                rec_mode[r, i] = mode[i]
                rec_target[r, i] = target[i]
                for c in range(W):
                    rec_y[r, i, c] = y[i, c]
            counters[RECORDS] = r + 1
            if need_l2:
                counters[CODE] = STOP_LAMBDA2
                return (cand, on, p_build, indices, data, rebuilds)
            if r + 1 >= R:
                counters[CODE] = STOP_RECORDS
                return (cand, on, p_build, indices, data, rebuilds)
        if waiting:
            more = False
            for k in range(K):
                if not done[k] and not to_python[k]:
                    more = True
                    break
            if waiting >= pause_stop or not more:
                counters[CODE] = STOP_PAUSED
                return (cand, on, p_build, indices, data, rebuilds)
    counters[CODE] = STOP_CHUNK
    return (cand, on, p_build, indices, data, rebuilds)
