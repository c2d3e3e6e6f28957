r"""Compiled per-sample block norms of :func:`hyswarm.stiffness.rate_bound` (numba, ``cache=True``).

One loop over the samples, nothing of size (m, 5, 5) materialised: the gains are read from
tables through an index per sample (one Γ for a whole run is one row).  The arithmetic is
:func:`hyswarm.stiffness.rate_bound`'s, written out per sample (module docstring there):
:math:`D\varphi = [[1,0],[0,1],[2x,0],[y,x],[0,2y]]`, its derivatives ``E_x``, ``E_y``, and
the 2-norm of a ``(r, 2)`` matrix as the square root of the largest eigenvalue of its 2x2
Gram matrix in closed form.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# columns of the per-group maxima written by :func:`block_norms`
K_, C_, S_, Q_, GAM_, R30, R31, R32, R33 = range(9)
NCOL = 9


@njit(cache=True, inline="always")
def _gram(a, b, c):  # pragma: no cover - compiled
    """``sqrt(λmax)`` of the PSD 2x2 ``[[a, b], [b, c]]``."""
    lam = 0.5 * (a + c) + math.sqrt(0.25 * (a - c) ** 2 + b * b)
    return math.sqrt(max(lam, 0.0))


@njit(cache=True, inline="always")
def _norm_s(S, u0, u1):  # pragma: no cover - compiled
    """2-norm of ``S @ [u0 u1]`` (``S`` 5x5, ``u0``, ``u1`` the two columns, 5-vectors)."""
    a = 0.0
    b = 0.0
    c = 0.0
    for r in range(5):
        x0 = 0.0
        x1 = 0.0
        for q in range(5):
            x0 += S[r, q] * u0[q]
            x1 += S[r, q] * u1[q]
        a += x0 * x0
        b += x0 * x1
        c += x1 * x1
    return _gram(a, b, c)


@njit(cache=True)
def _put(out, g, col, x):  # pragma: no cover - compiled
    if not x == x:  # nan: unbounded
        x = np.inf
    if x > out[g, col]:
        out[g, col] = x


@njit(cache=True)
def block_norms(P, V, E, B, bi, G, gi, S, si, D, di, has_d, brake, gam, alpha, ramp, pi,
                grp, out):  # pragma: no cover - compiled
    """Per-group maxima (``out`` (n_groups, NCOL), zero-initialised) of the blocks' norms.

    Sample ``m``: position ``P[m]``, velocity ``V[m]``, error ``E[m]`` (x - f*), gains
    ``B[bi[m]]`` (2x2), ``G[gi[m]]`` (Γ), ``S[si[m]]`` (Γ^(1/2)), ``D[di[m]]`` (Δ, when
    ``has_d``), ``brake[m]``, ``gam[m]`` ((17)'s γ), ``alpha[m]`` ((14)'s α), group ``grp[m]``.
    """
    J = np.zeros((5, 2))
    J[0, 0] = 1.0
    J[1, 1] = 1.0
    Jv = np.empty(5)
    DJv = np.empty(5)
    ex = np.zeros(5)  # E_x v
    ey = np.zeros(5)  # E_y v
    Dex = np.empty(5)
    Dey = np.empty(5)
    ge = np.empty(5)
    ax = np.zeros(5)  # E_x acc
    ay = np.zeros(5)  # E_y acc
    DJ = np.empty((5, 2))
    for m in range(P.shape[0]):
        px = P[m, 0]
        py = P[m, 1]
        vx = V[m, 0]
        vy = V[m, 1]
        J[2, 0] = 2.0 * px
        J[3, 0] = py
        J[3, 1] = px
        J[4, 1] = 2.0 * py
        for r in range(5):
            Jv[r] = J[r, 0] * vx + J[r, 1] * vy
        ex[2] = 2.0 * vx
        ex[3] = vy
        ey[3] = vx
        ey[4] = 2.0 * vy
        b = B[bi[m]]
        c00 = b[0, 0]
        c01 = b[0, 1]
        c10 = b[1, 0]
        c11 = b[1, 1]
        k00 = 0.0
        k01 = 0.0
        k10 = 0.0
        k11 = 0.0
        if has_d:
            d = D[di[m]]
            for r in range(5):
                s0 = 0.0
                s1 = 0.0
                sv = 0.0
                sx = 0.0
                sy = 0.0
                for q in range(5):
                    s0 += d[r, q] * J[q, 0]
                    s1 += d[r, q] * J[q, 1]
                    sv += d[r, q] * Jv[q]
                    sx += d[r, q] * ex[q]
                    sy += d[r, q] * ey[q]
                DJ[r, 0] = s0
                DJ[r, 1] = s1
                DJv[r] = sv
                Dex[r] = sx
                Dey[r] = sy
            for r in range(5):  # C += Dphi^T Delta Dphi
                c00 += J[r, 0] * DJ[r, 0]
                c01 += J[r, 0] * DJ[r, 1]
                c10 += J[r, 1] * DJ[r, 0]
                c11 += J[r, 1] * DJ[r, 1]
            # d/dp_j of Dphi^T Delta Dphi v: E_j^T (Delta Jv) + Dphi^T Delta (E_j v)
            k00 += 2.0 * DJv[2]
            k10 += DJv[3]
            k01 += DJv[3]
            k11 += 2.0 * DJv[4]
            for r in range(5):
                k00 += J[r, 0] * Dex[r]
                k10 += J[r, 1] * Dex[r]
                k01 += J[r, 0] * Dey[r]
                k11 += J[r, 1] * Dey[r]
        g = G[gi[m]]
        for r in range(5):
            s = 0.0
            for q in range(5):
                s += g[r, q] * E[m, q]
            ge[r] = s
        k00 += 2.0 * ge[2]  # sum_k ge_k Hess(phi_k)
        k01 += ge[3]
        k10 += ge[3]
        k11 += 2.0 * ge[4]
        c = _gram(c00 * c00 + c10 * c10, c00 * c01 + c10 * c11, c01 * c01 + c11 * c11) + brake[m]
        k = _gram(k00 * k00 + k10 * k10, k00 * k01 + k10 * k11, k01 * k01 + k11 * k11)
        Sm = S[si[m]]
        sn = _norm_s(Sm, J[:, 0], J[:, 1])  # |Gamma^(1/2) Dphi| = g = b
        sdjv = _norm_s(Sm, ex, ey)
        grp_m = grp[m]
        _put(out, grp_m, K_, k)
        _put(out, grp_m, C_, c)
        _put(out, grp_m, S_, sn)
        if ramp:
            al = alpha[m]
            a0 = -(c00 * vx + c01 * vy)
            a1 = -(c10 * vx + c11 * vy)
            for r in range(5):
                a0 -= J[r, 0] * ge[r]
                a1 -= J[r, 1] * ge[r]
            ax[2] = 2.0 * a0
            ax[3] = a1
            ay[3] = a0
            ay[4] = 2.0 * a1
            _put(out, grp_m, R30, sn * k + _norm_s(Sm, ax, ay))
            _put(out, grp_m, R31, sn * c + 2.0 * sdjv)  # dH(v)/dv = 2 [E_x v, E_y v]
            _put(out, grp_m, R32, al * al + sn * sn)
            _put(out, grp_m, R33, 2.0 * al)
        else:
            _put(out, grp_m, Q_, gam[m] * sn + sdjv if pi else sdjv)
            _put(out, grp_m, GAM_, gam[m])
