r"""numba kernels of the closed loop (see :mod:`hyswarm._kernels`; compiled with ``cache=True``).

``law(y, fs, B, G, Delta, kind, x, a)``
    Estimates ``x`` (N, 5) and the law-(16) acceleration ``a`` (N, 2) of every agent row of
    ``y`` (N, 4 + w); ``fs`` (nF, 5) f* (shared, ``nF = 1``, or each agent's); ``B`` (nB, 2, 2), ``G`` (nG, 5, 5),
    ``Delta`` (nD, 5, 5) with ``n* = 1`` (shared) or ``N`` (per agent; ``nD = 0``: no Δ term).
``estimator(y, x, a, seen, indptr, indices, data, gamma, alpha, kind, out)``
    Columns ``4:`` of ``dy/dt``: (17) ``ẇ = -γw - Lx``; (13) ``ẋ = -Lx + Dφ v``; (14) ``ẋ``
    and the right-hand side ``b = -L(2αẋ + α²x) + Dφ a + H(v)`` (the caller solves
    ``(I + L) ẍ = b``).  ``seen`` (N, w) are the neighbours' values as received (the
    deployment stage's delayed messages); pass ``x`` (or the state) itself for the ideal loop:
    the Laplacian product is ``L_ii u_i + sum_{j != i} L_ij seen_j``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

PI, DYNAMIC, RAMP = 0, 1, 2


@njit(cache=True, fastmath=False)
def law(y, fs, B, G, Delta, kind, x, a):  # pragma: no cover - compiled
    N = y.shape[0]
    nB = B.shape[0]
    nG = G.shape[0]
    nD = Delta.shape[0]
    nF = fs.shape[0]
    J = np.zeros((5, 2))
    J[0, 0] = 1.0
    J[1, 1] = 1.0
    ge = np.empty(5)
    jv = np.empty(5)
    dj = np.empty(5)
    for i in range(N):
        px = y[i, 0]
        py = y[i, 1]
        vx = y[i, 2]
        vy = y[i, 3]
        if kind == PI:
            x[i, 0] = y[i, 4] + px
            x[i, 1] = y[i, 5] + py
            x[i, 2] = y[i, 6] + px * px
            x[i, 3] = y[i, 7] + px * py
            x[i, 4] = y[i, 8] + py * py
        else:
            for k in range(5):
                x[i, k] = y[i, 4 + k]
        J[2, 0] = 2.0 * px
        J[3, 0] = py
        J[3, 1] = px
        J[4, 1] = 2.0 * py
        gi = 0 if nG == 1 else i
        fi = 0 if nF == 1 else i
        for k in range(5):
            s = 0.0
            for m in range(5):
                s += G[gi, k, m] * (x[i, m] - fs[fi, m])
            ge[k] = s
        bi = 0 if nB == 1 else i
        ax = -(B[bi, 0, 0] * vx + B[bi, 0, 1] * vy)
        ay = -(B[bi, 1, 0] * vx + B[bi, 1, 1] * vy)
        for k in range(5):
            ax -= J[k, 0] * ge[k]
            ay -= J[k, 1] * ge[k]
        if nD > 0:
            di = 0 if nD == 1 else i
            for k in range(5):
                jv[k] = J[k, 0] * vx + J[k, 1] * vy
            for k in range(5):
                s = 0.0
                for m in range(5):
                    s += Delta[di, k, m] * jv[m]
                dj[k] = s
            for k in range(5):
                ax -= J[k, 0] * dj[k]
                ay -= J[k, 1] * dj[k]
        a[i, 0] = ax
        a[i, 1] = ay


@njit(cache=True, fastmath=False)
def estimator(y, x, a, seen, indptr, indices, data, gamma, alpha, kind, out):  # pragma: no cover
    N = y.shape[0]
    for i in range(N):
        px = y[i, 0]
        py = y[i, 1]
        vx = y[i, 2]
        vy = y[i, 3]
        if kind == RAMP:
            al = alpha[i, 0]
            for k in range(5):
                # L (2 alpha xdot + alpha^2 x), neighbours from ``seen``
                s = 0.0
                for q in range(indptr[i], indptr[i + 1]):
                    j = indices[q]
                    if j == i:
                        u = 2.0 * al * y[i, 9 + k] + al * al * y[i, 4 + k]
                    else:
                        u = 2.0 * al * seen[j, 5 + k] + al * al * seen[j, k]
                    s += data[q] * u
                out[i, 4 + k] = y[i, 9 + k]
                out[i, 9 + k] = -s
            axi = a[i, 0]
            ayi = a[i, 1]
            out[i, 9] += axi
            out[i, 10] += ayi
            out[i, 11] += 2.0 * px * axi + 2.0 * vx * vx
            out[i, 12] += py * axi + px * ayi + 2.0 * vx * vy
            out[i, 13] += 2.0 * py * ayi + 2.0 * vy * vy
            continue
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        s4 = 0.0
        for q in range(indptr[i], indptr[i + 1]):
            j = indices[q]
            w = data[q]
            u = x if j == i else seen
            s0 += w * u[j, 0]
            s1 += w * u[j, 1]
            s2 += w * u[j, 2]
            s3 += w * u[j, 3]
            s4 += w * u[j, 4]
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


@njit(cache=True)
def min_pair_distance(P, out):  # pragma: no cover - compiled
    """``out[s] = min_{i<j} |P[s, i] - P[s, j]|`` over samples ``s`` of ``P`` (S, n, 2)."""
    S, n = P.shape[0], P.shape[1]
    for s in range(S):
        best = np.inf
        for i in range(n):
            xi = P[s, i, 0]
            yi = P[s, i, 1]
            for j in range(i + 1, n):
                dx = P[s, j, 0] - xi
                dy = P[s, j, 1] - yi
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best = d2
        out[s] = np.sqrt(best)
