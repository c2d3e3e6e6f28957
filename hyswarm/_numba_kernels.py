r"""numba kernels of the closed loop (see :mod:`hyswarm._kernels`; compiled with ``cache=True``).

``law(y, fs, B, G, Delta, kind, x, a)``
    Estimates ``x`` (N, 5) and the law-(16) acceleration ``a`` (N, 2) of every agent row of
    ``y`` (N, 4 + w); ``fs`` (nF, 5) f* (shared, ``nF = 1``, or each agent's); ``B`` (nB, 2, 2), ``G`` (nG, 5, 5),
    ``Delta`` (nD, 5, 5) with ``n* = 1`` (shared) or ``N`` (per agent; ``nD = 0``: no Δ term).
``estimator(y, x, a, seen, indptr, indices, data, gamma, alpha, kind, out)``
    Columns ``4:`` of ``dy/dt``: (17) ``ẇ = -γw - Lx``; (13) ``ẋ = -Lx + Dφ v``; (14) ``ẋ``
    and the right-hand side ``b = -L(2αẋ + α²x) + Dφ a + H(v)`` (the caller solves
    ``(I + L) ẍ = b``).  ``seen`` (N, w) are the neighbours' values as received (the
    deployment stage's delayed messages): the Laplacian product is
    ``L_ii u_i + sum_{j != i} L_ij seen_j``.
``estimator_ideal(y, x, a, indptr, indices, data, gamma, alpha, kind, out)``
    The same for the ideal loop (``seen`` is ``x``, or the state for (14)): ``estimator``
    itself with ``seen = None``, one neighbour loop compiled without its per-neighbour branch.
"""

from __future__ import annotations

import numpy as np
from numba import njit

PI, DYNAMIC, RAMP = 0, 1, 2


@njit(cache=True, fastmath=False, inline="always")
def _mv5(m, v0, v1, v2, v3, v4):  # pragma: no cover - compiled
    """``m @ v`` of a 5x5 ``m``, every term written out (0 * inf is nan: none is skipped)."""
    r0 = 0.0 + m[0, 0] * v0 + m[0, 1] * v1 + m[0, 2] * v2 + m[0, 3] * v3 + m[0, 4] * v4
    r1 = 0.0 + m[1, 0] * v0 + m[1, 1] * v1 + m[1, 2] * v2 + m[1, 3] * v3 + m[1, 4] * v4
    r2 = 0.0 + m[2, 0] * v0 + m[2, 1] * v1 + m[2, 2] * v2 + m[2, 3] * v3 + m[2, 4] * v4
    r3 = 0.0 + m[3, 0] * v0 + m[3, 1] * v1 + m[3, 2] * v2 + m[3, 3] * v3 + m[3, 4] * v4
    r4 = 0.0 + m[4, 0] * v0 + m[4, 1] * v1 + m[4, 2] * v2 + m[4, 3] * v3 + m[4, 4] * v4
    return r0, r1, r2, r3, r4


@njit(cache=True, fastmath=False, inline="always")
def _sub_jt(ax, ay, j20, j30, j31, j41, u0, u1, u2, u3, u4):  # pragma: no cover - compiled
    """``(ax, ay) - Dφᵀ u``, every term written out, in the order of the rows of Dφ."""
    ax -= 1.0 * u0
    ax -= 0.0 * u1
    ax -= j20 * u2
    ax -= j30 * u3
    ax -= 0.0 * u4
    ay -= 0.0 * u0
    ay -= 1.0 * u1
    ay -= 0.0 * u2
    ay -= j31 * u3
    ay -= j41 * u4
    return ax, ay


@njit(cache=True, fastmath=False, inline="always")
def law(y, fs, B, G, Delta, kind, x, a):  # pragma: no cover - compiled
    # Dphi(p) = J = [[1, 0], [0, 1], [2 px, 0], [py, px], [0, 2 py]]; every product with J is
    # written out, the zero entries included (0 * inf is nan: no term is skipped)
    N = y.shape[0]
    nB = B.shape[0]
    nG = G.shape[0]
    nD = Delta.shape[0]
    nF = fs.shape[0]
    G0 = G[0]  # a shared Gamma / f* row: read once, not viewed per agent
    F0 = fs[0]
    for i in range(N):
        px = y[i, 0]
        py = y[i, 1]
        vx = y[i, 2]
        vy = y[i, 3]
        if kind == PI:
            x0 = y[i, 4] + px
            x1 = y[i, 5] + py
            x2 = y[i, 6] + px * px
            x3 = y[i, 7] + px * py
            x4 = y[i, 8] + py * py
        else:
            x0 = y[i, 4]
            x1 = y[i, 5]
            x2 = y[i, 6]
            x3 = y[i, 7]
            x4 = y[i, 8]
        x[i, 0] = x0
        x[i, 1] = x1
        x[i, 2] = x2
        x[i, 3] = x3
        x[i, 4] = x4
        j20 = 2.0 * px
        j30 = py
        j31 = px
        j41 = 2.0 * py
        f = F0 if nF == 1 else fs[i]
        e0 = x0 - f[0]
        e1 = x1 - f[1]
        e2 = x2 - f[2]
        e3 = x3 - f[3]
        e4 = x4 - f[4]
        ge0, ge1, ge2, ge3, ge4 = _mv5(G0 if nG == 1 else G[i], e0, e1, e2, e3, e4)
        bi = 0 if nB == 1 else i
        ax = -(B[bi, 0, 0] * vx + B[bi, 0, 1] * vy)
        ay = -(B[bi, 1, 0] * vx + B[bi, 1, 1] * vy)
        ax, ay = _sub_jt(ax, ay, j20, j30, j31, j41, ge0, ge1, ge2, ge3, ge4)
        if nD > 0:
            di = 0 if nD == 1 else i
            jv0 = 1.0 * vx + 0.0 * vy
            jv1 = 0.0 * vx + 1.0 * vy
            jv2 = j20 * vx + 0.0 * vy
            jv3 = j30 * vx + j31 * vy
            jv4 = 0.0 * vx + j41 * vy
            d0, d1, d2, d3, d4 = _mv5(Delta[di], jv0, jv1, jv2, jv3, jv4)
            ax, ay = _sub_jt(ax, ay, j20, j30, j31, j41, d0, d1, d2, d3, d4)
        a[i, 0] = ax
        a[i, 1] = ay


@njit(cache=True, fastmath=False, inline="always")
def _ramp_local(y, a, i, out):  # pragma: no cover - compiled
    """(14)'s own-agent terms of row ``i``: + d²φ(p_i)/dt² (shared by both estimator kernels)."""
    px = y[i, 0]
    py = y[i, 1]
    vx = y[i, 2]
    vy = y[i, 3]
    axi = a[i, 0]
    ayi = a[i, 1]
    out[i, 9] += axi
    out[i, 10] += ayi
    out[i, 11] += 2.0 * px * axi + 2.0 * vx * vx
    out[i, 12] += py * axi + px * ayi + 2.0 * vx * vy
    out[i, 13] += 2.0 * py * ayi + 2.0 * vy * vy


@njit(cache=True, fastmath=False, inline="always")
def _consensus_local(y, gamma, kind, i, s0, s1, s2, s3, s4, out):  # pragma: no cover - compiled
    """Row ``i`` of (17) or (13) from its Laplacian sums ``s``: -s, then -γ w_i (17) or
    + Dφ(p_i) v_i (13) (shared by both estimator kernels)."""
    px = y[i, 0]
    py = y[i, 1]
    vx = y[i, 2]
    vy = y[i, 3]
    out[i, 4] = -s0
    out[i, 5] = -s1
    out[i, 6] = -s2
    out[i, 7] = -s3
    out[i, 8] = -s4
    if kind == PI:
        g = gamma[i, 0]
        for k in range(5):
            out[i, 4 + k] -= g * y[i, 4 + k]
    else:  # (13): + Dphi(p) v
        out[i, 4] += vx
        out[i, 5] += vy
        out[i, 6] += 2.0 * px * vx
        out[i, 7] += py * vx + px * vy
        out[i, 8] += 2.0 * py * vy


@njit(cache=True, fastmath=False, inline="always")
def _received(x, seen, i, j):  # pragma: no cover - compiled
    """Row ``i``'s value of entry ``j``: its own ``x[i]``, a neighbour's ``x[j]`` in the ideal
    loop (``seen is None``) or as received ``seen[j]``."""
    if seen is not None:
        if j != i:  # a neighbour's value as received
            return seen[j, 0], seen[j, 1], seen[j, 2], seen[j, 3], seen[j, 4]
    return x[j, 0], x[j, 1], x[j, 2], x[j, 3], x[j, 4]


@njit(cache=True, fastmath=False)
def estimator(y, x, a, seen, indptr, indices, data, gamma, alpha, kind, out):  # pragma: no cover
    # ``seen is None`` (the ideal loop, :func:`estimator_ideal`) is decided when numba compiles
    # the specialisation (dead-branch pruning on a None argument): one neighbour loop, and the
    # ideal one carries no per-neighbour branch.  (A helper returning either array, or an array
    # variable reassigned in the loop, costs 5-30x here: reference counting.)
    N = y.shape[0]
    for i in range(N):
        if kind == RAMP:
            al = alpha[i, 0]
            for k in range(5):
                s = 0.0  # L (2 alpha xdot + alpha^2 x): own values y[:, 4:], else as received
                for q in range(indptr[i], indptr[i + 1]):
                    j = indices[q]
                    if seen is None:
                        u = 2.0 * al * y[j, 9 + k] + al * al * y[j, 4 + k]
                    elif j == i:
                        u = 2.0 * al * y[j, 9 + k] + al * al * y[j, 4 + k]
                    else:
                        u = 2.0 * al * seen[j, 5 + k] + al * al * seen[j, k]
                    s += data[q] * u
                out[i, 4 + k] = y[i, 9 + k]
                out[i, 9 + k] = -s
            _ramp_local(y, a, i, out)
            continue
        if i % 2 == 1:  # done with row i - 1 (rows are taken in pairs)
            continue
        # rows i and i + 1 at once: each row's sum over its entries in their order, the two
        # rows' terms interleaved (two independent chains of additions instead of one)
        i2 = min(i + 1, N - 1)
        qa = indptr[i]
        qb = indptr[i + 1]
        qe = indptr[i2 + 1] if i2 > i else qb
        both = min(qb - qa, qe - qb)
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        s4 = 0.0
        t0 = 0.0
        t1 = 0.0
        t2 = 0.0
        t3 = 0.0
        t4 = 0.0
        for r in range(both):
            w = data[qa + r]
            u0, u1, u2, u3, u4 = _received(x, seen, i, indices[qa + r])
            v = data[qb + r]
            z0, z1, z2, z3, z4 = _received(x, seen, i2, indices[qb + r])
            s0 += w * u0
            t0 += v * z0
            s1 += w * u1
            t1 += v * z1
            s2 += w * u2
            t2 += v * z2
            s3 += w * u3
            t3 += v * z3
            s4 += w * u4
            t4 += v * z4
        for q in range(qa + both, qb):
            w = data[q]
            u0, u1, u2, u3, u4 = _received(x, seen, i, indices[q])
            s0 += w * u0
            s1 += w * u1
            s2 += w * u2
            s3 += w * u3
            s4 += w * u4
        for q in range(qb + both, qe):
            v = data[q]
            z0, z1, z2, z3, z4 = _received(x, seen, i2, indices[q])
            t0 += v * z0
            t1 += v * z1
            t2 += v * z2
            t3 += v * z3
            t4 += v * z4
        _consensus_local(y, gamma, kind, i, s0, s1, s2, s3, s4, out)
        if i2 > i:
            _consensus_local(y, gamma, kind, i2, t0, t1, t2, t3, t4, out)


@njit(cache=True, fastmath=False, inline="always")
def estimator_ideal(y, x, a, indptr, indices, data, gamma, alpha, kind, out):  # pragma: no cover
    """:func:`estimator` with ``seen`` the loop's own values (``x``; the state for (14)):
    the same loop, compiled for ``seen = None`` (no per-neighbour branch)."""
    estimator(y, x, a, None, indptr, indices, data, gamma, alpha, kind, out)


@njit(cache=True)
def min_pair_distance(P, out):  # pragma: no cover - compiled
    """``out[s] = min_{i<j} |P[s, i] - P[s, j]|`` over samples ``s`` of ``P`` (S, n, 2).  The
    partners ``j`` are taken two at a time into two running minima (a min is exact: the
    order does not change it; two chains instead of one dependent compare per pair)."""
    S, n = P.shape[0], P.shape[1]
    for s in range(S):
        b0 = np.inf
        b1 = np.inf
        for i in range(n):
            xi = P[s, i, 0]
            yi = P[s, i, 1]
            j = i + 1
            while j + 1 < n:
                dx = P[s, j, 0] - xi
                dy = P[s, j, 1] - yi
                d0 = dx * dx + dy * dy
                ex = P[s, j + 1, 0] - xi
                ey = P[s, j + 1, 1] - yi
                d1 = ex * ex + ey * ey
                if d0 < b0:
                    b0 = d0
                if d1 < b1:
                    b1 = d1
                j += 2
            if j < n:
                dx = P[s, j, 0] - xi
                dy = P[s, j, 1] - yi
                d0 = dx * dx + dy * dy
                if d0 < b0:
                    b0 = d0
        out[s] = np.sqrt(b1 if b1 < b0 else b0)
