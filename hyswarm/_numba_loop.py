r"""The compiled quiet stretch of the simulator (numba, ``cache=True``; see :mod:`hyswarm.simulate`).

:func:`advance` integrates many RK4 steps of the closed loop with the hybrid state held
(modes, avoidance targets; the radius graph is maintained), and returns to Python when
something needs Python: a step after which some agent's mode would change, a non-finite
state, a Verlet rebuild of the radius graph, a λ2 to compute, a full buffer or the end of
the chunk.  The step that needs Python is *not* committed: :mod:`hyswarm.simulate` then
does that one step on its reference path (event location, blends, Zeno bookkeeping) and
calls :func:`advance` again.  Everything here is the compiled twin of a numpy reference
and is tested against it:

* one RK4 step (:func:`rk4_closed_loop`) is :func:`hyswarm.solver.rk4_step` applied to
  :meth:`hyswarm.model.ClosedLoop.rhs` (law (16) and estimators (13)/(17):
  :func:`hyswarm._numba_kernels.law` / ``estimator_ideal``; avoidance (21):
  :func:`hyswarm.avoidance.avoidance_acceleration`), with the same operations in the same
  order, so the states agree bit for bit;
* the guard (:func:`select_agent`) is :func:`hyswarm.events.full_selection` (shell test
  with hysteresis, circles, convex polygons, agents as obstacles: :func:`hyswarm.avoidance.
  candidates` and :func:`~hyswarm.avoidance.select`).  numpy's ``arctan2``/``arcsin`` may
  differ from libm's in the last bit, so the kernel also reports a decision as
  *ambiguous* when any quantity it rests on (a guard value, a side test, a ranking, the
  in-cone test of an obstacle) is within :data:`AMBIGUOUS` of its threshold; an ambiguous
  step goes to Python like a switching one, so the decisions are always numpy's;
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
    REASON,
    RECORDS,
    STEPS,
    STOP_CHUNK,
    STOP_LAMBDA2,
    STOP_PYTHON,
    STOP_RECORDS,
    WHY_AMBIGUOUS,
    WHY_BUFFER,
    WHY_NONFINITE,
    WHY_REBUILD,
    WHY_SWITCH,
)
from ._numba_kernels import estimator_ideal, law

N_MODE, TLB, TRB = 0, 1, 2
MIN_DISTANCE = 1e-9
"""As :data:`hyswarm.avoidance.MIN_DISTANCE`."""
DIVERGED = 1e100
"""As :data:`hyswarm.simulate.DIVERGED`."""
AMBIGUOUS = 1e-9
"""Relative margin (of ``r_s`` for lengths, of 1 rad for angles) within which a guard
decision is left to the numpy reference."""

@njit(cache=True, error_model="numpy")
def schedule(t, h, t_end, finish, done, ts, hs, th, t1, live, ended):  # pragma: no cover
    """The steps of the next chunk, exactly as :func:`hyswarm.simulate._integrate` takes them.

    ``hs = min(h, t_end - t)`` for live runs (0 otherwise), ``t <- t + hs``, a run ends once
    ``t >= finish``.  Fills rows of ``ts, hs, th = t + h/2, t1 = t + h`` (M, K) and the
    ``live``/``ended`` masks; returns the number of rows (fewer than M once every run ended).
    """
    M, K = ts.shape
    tt = t.copy()
    dn = done.copy()
    for m in range(M):
        alldone = True
        for k in range(K):
            lv = not dn[k]
            live[m, k] = lv
            hk = min(h[k], t_end[k] - tt[k]) if lv else 0.0
            ts[m, k] = tt[k]
            hs[m, k] = hk
            th[m, k] = tt[k] + 0.5 * hk
            t1[m, k] = tt[k] + hk
            tt[k] = tt[k] + hk
            en = lv and tt[k] >= finish[k]
            ended[m, k] = en
            if en:
                dn[k] = True
            if not dn[k]:
                alldone = False
        if alldone:
            return m + 1
    return M


# ------------------------------------------------------------------------------- obstacles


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
        dist = np.hypot(rx, ry)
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
        v0x = ob_verts[o + e, 0]
        v0y = ob_verts[o + e, 1]
        e1 = o + (e + 1) % nv
        ex = ob_verts[e1, 0] - v0x
        ey = ob_verts[e1, 1] - v0y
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
        v0x = ob_verts[o + e, 0]
        v0y = ob_verts[o + e, 1]
        e1 = o + (e + 1) % nv
        ex = ob_verts[e1, 0] - v0x
        ey = ob_verts[e1, 1] - v0y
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
def obstacle_candidate(px, py, vx, vy, alpha, k, ob_kind, ob_circ, ob_verts, ob_voff, eps_ang,
                       eps_len, r_out):  # pragma: no cover
    """``(d, beta, gap, ambiguous)`` of obstacle ``k`` for one agent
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
    amb = False
    if d_obj <= r_out + eps_len:  # only a candidate that can be in the shell can decide
        if abs(d_obj) <= eps_len or abs(abs(beta) - alpha) <= eps_ang or abs(gap - alpha) <= eps_ang:
            amb = True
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
    return d, beta, gap, amb


# ------------------------------------------------------------------------------- the guard


@njit(cache=True, error_model="numpy")
def select_agent(i, y, mode, target, run, n, N, r_s, alpha_s, band_r, band_alpha, agents_obs,
                 ob_kind, ob_circ, ob_verts, ob_voff):  # pragma: no cover
    """``(mode, target, ambiguous)`` of agent ``i`` as :func:`hyswarm.events.full_selection`
    decides it at state ``y`` with the held ``mode``/``target`` (module docstring)."""
    px = y[i, 0]
    py = y[i, 1]
    vx = y[i, 2]
    vy = y[i, 3]
    hm = mode[i]
    ht = target[i]
    r_out = r_s * (1.0 + band_r)
    a_held = alpha_s + band_alpha
    speed = np.hypot(vx, vy)
    eps_len = AMBIGUOUS * r_s
    eps_ang = AMBIGUOUS
    shrink = 1.0 - min(band_r, 0.99)
    amb = False
    best = np.inf
    second = np.inf
    bt = -1
    bbeta = 0.0
    nob = ob_kind.shape[0]
    kk = run[i]
    jlo = kk * n
    if hm == N_MODE and ht < 0:  # far from everything: no candidate's guard is near 0 (g >= d - r_out)
        far = True
        for c in range(nob):
            if nearest(px, py, c, ob_kind, ob_circ, ob_verts, ob_voff)[2] <= r_out + eps_len:
                far = False
                break
        if far and agents_obs:
            for j in range(jlo, jlo + n):
                if j != i and np.hypot(y[j, 0] - px, y[j, 1] - py) <= r_out + eps_len:
                    far = False
                    break
        if far:
            return N_MODE, -1, False
    for c in range(nob + n - 1):
        if c < nob:
            tg = N + c
            al = a_held if ht == tg else alpha_s
            d, beta, gap, a1 = obstacle_candidate(px, py, vx, vy, al, c, ob_kind, ob_circ,
                                                  ob_verts, ob_voff, eps_ang, eps_len, r_out)
            if a1:
                amb = True
        else:
            if not agents_obs:
                break
            # directed pairs (i, j) in the order of hyswarm._kernels.near_pairs: j > i, then j < i
            q = c - nob
            j = i + 1 + q if i + 1 + q < jlo + n else jlo + (q - (jlo + n - i - 1))
            rx = y[j, 0] - px
            ry = y[j, 1] - py
            d = np.hypot(rx, ry)
            if not d <= r_out:
                continue
            tg = j
            beta = _angle(vx, vy, rx, ry)
            gap = abs(beta)
        held = hm != N_MODE and tg == ht
        r_eff = r_out if held else r_s
        a_eff = a_held if held else alpha_s
        b = gap if speed > 0 else np.pi
        g = max(d - r_eff, r_eff * (b - a_eff))
        if abs(g) <= eps_len:
            amb = True
        if g < 0:
            rank = d * shrink if (held and band_r > 0) else d
            if rank < best:
                second = best
                best = rank
                bt = tg
                bbeta = beta
            elif rank < second:
                second = rank
    if bt < 0:
        return N_MODE, -1, amb
    if second - best <= AMBIGUOUS * max(abs(best), eps_len):
        amb = True
    if hm == TLB:
        thr = band_alpha
    elif hm == TRB:
        thr = -band_alpha
    else:
        thr = 0.0
    if abs(bbeta - thr) <= eps_ang:
        amb = True
    return (TRB if bbeta > thr else TLB), bt, amb


@njit(cache=True, error_model="numpy")
def select_all(y, mode, target, run, n, r_s, alpha_s, band_r, band_alpha, agents_obs, ob_kind,
               ob_circ, ob_verts, ob_voff, sel_mode, sel_target, sel_amb):  # pragma: no cover
    """:func:`select_agent` for every agent (into ``sel_*``)."""
    N = y.shape[0]
    for i in range(N):
        m, t, a = select_agent(i, y, mode, target, run, n, N, r_s, alpha_s, band_r, band_alpha,
                               agents_obs, ob_kind, ob_circ, ob_verts, ob_voff)
        sel_mode[i] = m
        sel_target[i] = t
        sel_amb[i] = a


# ------------------------------------------------------------------------------- dynamics


@njit(cache=True, error_model="numpy")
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
    """f* of every agent at stage ``s`` of step ``m`` into ``fsN`` (N, 5): each agent's run's
    value (for one run the law reads the same numbers from a shared row)."""
    for i in range(fsN.shape[0]):
        for c in range(5):
            fsN[i, c] = fs_tab[m, s, run[i], c]
    return fsN


@njit(cache=True, error_model="numpy")
def rk4_closed_loop(y, hrow, fs_tab, m, run, B, G, D, kind, gamma, alpha, indptr, indices, data,
                    mode, target, act, k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, y1,
                    k1, k2, k3, k4, ys, x, a, fsN):  # pragma: no cover
    """One RK4 step of :func:`hyswarm.solver.rk4_step` (row ``i`` by ``hrow[i]``) into ``y1``.

    Same arithmetic as the reference: stages ``y + (h/2) k1``, ``y + (h/2) k2``,
    ``y + h k3`` and ``y + (h/6)(k1 + 2 k2 + 2 k3 + k4)`` (the sum accumulated in ``k1`` in
    the reference's left-to-right order, ``k2`` holds each new stage; ``k3``, ``k4`` unused).
    """
    N, W = y.shape
    acc = k1  # k1 + 2 k2 + 2 k3 + k4, summed left to right as the reference does
    k = k2
    fs = _fs_rows(fs_tab, m, 0, run, fsN)
    closed_loop_rhs(y, fs, B, G, D, kind, gamma, alpha, indptr, indices, data, mode, target, act,
                    k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, x, a, acc)
    for i in range(N):
        hh = 0.5 * hrow[i]
        for c in range(W):
            ys[i, c] = y[i, c] + hh * acc[i, c]
    fs = _fs_rows(fs_tab, m, 1, run, fsN)
    closed_loop_rhs(ys, fs, B, G, D, kind, gamma, alpha, indptr, indices, data, mode, target, act,
                    k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, x, a, k)
    for i in range(N):
        hh = 0.5 * hrow[i]
        for c in range(W):
            acc[i, c] = acc[i, c] + 2.0 * k[i, c]
            ys[i, c] = y[i, c] + hh * k[i, c]
    closed_loop_rhs(ys, fs, B, G, D, kind, gamma, alpha, indptr, indices, data, mode, target, act,
                    k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, x, a, k)
    for i in range(N):
        hh = hrow[i]
        for c in range(W):
            acc[i, c] = acc[i, c] + 2.0 * k[i, c]
            ys[i, c] = y[i, c] + hh * k[i, c]
    fs = _fs_rows(fs_tab, m, 2, run, fsN)
    closed_loop_rhs(ys, fs, B, G, D, kind, gamma, alpha, indptr, indices, data, mode, target, act,
                    k_gyro, k_brake, ob_kind, ob_circ, ob_verts, ob_voff, x, a, k)
    for i in range(N):
        h6 = hrow[i] / 6.0
        for c in range(W):
            y1[i, c] = y[i, c] + h6 * (acc[i, c] + k[i, c])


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


@njit(cache=True, error_model="numpy")
def _linked(dx, dy, r, r_in2, r_out2):  # pragma: no cover
    """``hypot(dx, dy) <= r``; ``hypot`` (within an ulp of the distance) only when the square
    is within a relative 1e-12 of ``r²`` (outside that band the square decides the same)."""
    d2 = dx * dx + dy * dy
    if d2 < r_in2:
        return True
    if d2 > r_out2:
        return False
    return np.hypot(dx, dy) <= r


@njit(cache=True, error_model="numpy")
def verlet_pairs(p, n, K, rc):  # pragma: no cover
    """Pairs ``i < j`` of each run with ``hypot(p_j - p_i) <= rc``, rows sorted (the order of
    :func:`hyswarm._kernels.radius_pairs`), from a cell list of cell size ``rc``.  Returns
    ``(ok, pairs)``; ``ok`` is False when a run is so spread out that its cell grid would
    exceed ``4 n + 64`` cells (the caller then uses the k-d tree).

    Each pair is tested once (a cell against itself and its four forward neighbours, the
    agents' coordinates gathered cell by cell), then the pairs are ordered by a counting sort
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
        xmin = np.inf
        ymin = np.inf
        xmax = -np.inf
        ymax = -np.inf
        for i in range(lo, lo + n):
            xmin = min(xmin, p[i, 0])
            xmax = max(xmax, p[i, 0])
            ymin = min(ymin, p[i, 1])
            ymax = max(ymax, p[i, 1])
        fx = (xmax - xmin) / rc
        fy = (ymax - ymin) / rc
        if not (fx + 1.0) * (fy + 1.0) <= 4.0 * n + 64.0:
            return False, np.empty((0, 2), np.int64)
        ncx = int(fx) + 1
        ncy = int(fy) + 1
        cell = np.empty(n, np.int64)
        start = np.zeros(ncx * ncy + 1, np.int64)
        for q in range(n):
            i = lo + q
            cx = min(int((p[i, 0] - xmin) / rc), ncx - 1)
            cy = min(int((p[i, 1] - ymin) / rc), ncy - 1)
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
            items[d] = lo + q
            xs[d] = p[lo + q, 0]
            ys[d] = p[lo + q, 1]
            pos[cell[q]] += 1
        for cy in range(ncy):
            for cx in range(ncx):
                c = cx + ncx * cy
                a0 = start[c]
                a1 = start[c + 1]
                if a0 == a1:
                    continue
                room = 0  # at most this many pairs from this cell
                for nb in range(5):
                    gx = cx + (0, 1, -1, 0, 1)[nb]
                    gy = cy + (0, 0, 1, 1, 1)[nb]
                    if 0 <= gx < ncx and gy < ncy:
                        g = gx + ncx * gy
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
                    i = items[a]
                    xi = xs[a]
                    yi = ys[a]
                    for nb in range(5):
                        gx = cx + (0, 1, -1, 0, 1)[nb]
                        gy = cy + (0, 0, 1, 1, 1)[nb]
                        if not (0 <= gx < ncx and gy < ncy):
                            continue
                        g = gx + ncx * gy
                        b0 = a + 1 if nb == 0 else start[g]
                        for b in range(b0, start[g + 1]):
                            j = items[b]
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


# ------------------------------------------------------------------------------- the stretch


@njit(cache=True, error_model="numpy")
def advance(y, run, n, ts, hs, th, t1, live, ended, nsteps, fs_tab,
            B, G, D, kind, gamma, alpha, indptr, indices, data,
            mode, target, hold_until,
            shell_on, r_s, alpha_s, band_r, band_alpha, agents_obs, k_gyro, k_brake,
            ob_kind, ob_circ, ob_verts, ob_voff,
            radius_on, cand, on, p_build, radius, r_cand, half_skin,
            ch_step, ch_i, ch_j, ch_on, ch_y, dirty,
            rec_every, last_rec, l2, rec_t, rec_y, rec_mode, rec_target, rec_mask,
            counters):  # pragma: no cover
    """Advance ``y`` (in place) by up to ``nsteps`` steps of the schedule (module docstring).

    ``counters`` (int64): ``[STEPS]`` steps committed, ``[RECORDS]`` rows written to the
    ``rec_*`` buffers, ``[CHANGES]`` link changes written to the ``ch_*`` buffers, ``[CODE]``
    why it returned (``[REASON]`` why a step went to Python).  ``target`` is updated in place.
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
    nact = 0
    for i in range(N):
        if target[i] >= 0:
            nact += 1
    act = np.empty(nact, np.int64)
    q = 0
    for i in range(N):
        if target[i] >= 0:
            act[q] = i
            q += 1
    m_c = cand.shape[0]
    changed = np.empty(m_c, np.int64)
    newon = np.empty(m_c, np.bool_)
    rebuilds = 0
    r_in2 = (radius * (1.0 - 1e-12)) ** 2
    r_out2 = (radius * (1.0 + 1e-12)) ** 2
    rmask = np.empty(K, np.bool_)
    R = rec_t.shape[0]
    C = ch_step.shape[0]
    counters[STEPS] = 0
    counters[RECORDS] = 0
    counters[CHANGES] = 0
    for m in range(nsteps):
        for i in range(N):
            hrow[i] = hs[m, run[i]]
        rk4_closed_loop(y, hrow, fs_tab, m, run, B, G, D, kind, gamma, alpha, indptr, indices,
                        data, mode, target, act, k_gyro, k_brake, ob_kind, ob_circ, ob_verts,
                        ob_voff, y1, k1, k2, k3, k4, ys, x, a, fsN)
        # a non-finite (or diverged) state goes to Python
        for i in range(N):
            for c in range(W):
                if not abs(y1[i, c]) <= DIVERGED:
                    counters[CODE] = STOP_PYTHON
                    counters[REASON] = WHY_NONFINITE
                    return (cand, on, p_build, indices, data, rebuilds)
        # the guard at the step end, with the modes/targets held during the step
        if shell_on:
            for i in range(N):
                k = run[i]
                if not live[m, k] or hold_until[i] > ts[m, k]:
                    sel_mode[i] = mode[i]
                    sel_target[i] = target[i]
                    continue
                md, tg, amb = select_agent(i, y1, mode, target, run, n, N, r_s, alpha_s, band_r,
                                           band_alpha, agents_obs, ob_kind, ob_circ, ob_verts,
                                           ob_voff)
                if amb or md != mode[i]:
                    counters[CODE] = STOP_PYTHON
                    counters[REASON] = WHY_AMBIGUOUS if md == mode[i] else WHY_SWITCH
                    return (cand, on, p_build, indices, data, rebuilds)
                sel_mode[i] = md
                sel_target[i] = tg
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
            for c in range(cand_n.shape[0]):
                i = cand_n[c, 0]
                j = cand_n[c, 1]
                if not live[m, run[i]]:
                    continue
                nw = _linked(y1[j, 0] - y1[i, 0], y1[j, 1] - y1[i, 1], radius, r_in2, r_out2)
                if nw != on_n[c]:
                    changed[nch] = c
                    newon[nch] = nw
                    nch += 1
            if counters[CHANGES] + nch > C:
                counters[CODE] = STOP_PYTHON
                counters[REASON] = WHY_BUFFER
                return (cand, on, p_build, indices, data, rebuilds)
        # commit
        if shell_on:
            retarget = False
            for i in range(N):
                if sel_target[i] != target[i]:
                    target[i] = sel_target[i]
                    retarget = True
            if retarget:
                nact = 0
                for i in range(N):
                    if target[i] >= 0:
                        nact += 1
                act = np.empty(nact, np.int64)
                q = 0
                for i in range(N):
                    if target[i] >= 0:
                        act[q] = i
                        q += 1
        if rebuilt:
            cand = cand_n
            on = on_n
            p_build = np.ascontiguousarray(y[:, 0:2])
            rebuilds += 1
            if N + 2 * cand.shape[0] > indices.shape[0]:
                indices = np.empty(N + 2 * cand.shape[0], np.int64)
                data = np.empty(N + 2 * cand.shape[0])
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
            build_csr(cand, on, N, indptr, indices, data)
        for i in range(N):
            for c in range(W):
                y[i, c] = y1[i, c]
        counters[STEPS] = m + 1
        # recording
        anyrec = False
        for k in range(K):
            rm = live[m, k] and (rec_every < 0 or t1[m, k] - last_rec[k] >= rec_every - 1e-12
                                 or ended[m, k])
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
    counters[CODE] = STOP_CHUNK
    return (cand, on, p_build, indices, data, rebuilds)
