r"""Compiled λ2 of a connected sparse Laplacian (numba, ``cache=True``), for
:func:`hyswarm.graphs._lambda2_sparse`.

The method is that of :func:`~hyswarm.graphs._lambda2_sparse` (Lanczos on the pseudo-inverse
``L^+`` restricted to ``1^perp``, applied exactly through the grounded Laplacian, then one
Rayleigh quotient with ``L``), with the same stopping rule as ARPACK's (a Ritz value ``θ`` is
accepted once its residual bound ``|β_j s_j| <= tol |θ|``), compiled in one call:

* the grounded Laplacian (``L`` without the row and column of node ``k``, symmetric positive
  definite for a connected graph), in an order of small bandwidth ``b`` (the caller's reverse
  Cuthill-McKee order), is factored by a banded Cholesky (O(n b²)), and each application of
  ``L^+`` is two banded triangular solves (O(n b));
* the Lanczos basis is fully re-orthogonalised (classical Gram-Schmidt, twice), so the
  Ritz values are those of an exact Krylov projection: the largest one never exceeds
  ``1 / λ2`` and converges to it from below.

:func:`lambda2_banded` returns ``ok = False`` (the caller then takes scipy's SuperLU and ARPACK)
when the factorisation meets a non-positive pivot or the iteration does not converge.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["bandwidth", "lambda2_banded"]



@njit(cache=True, error_model="numpy", inline="always")
def _dot(a, ia, b, ib, cnt):  # pragma: no cover - compiled
    """``sum_q a[ia + q] b[ib + q]`` over ``q < cnt``, in four interleaved partial sums (the
    sum's latency chain, not the multiplications, bounds the banded loops)."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    q = 0
    while q + 4 <= cnt:
        s0 += a[ia + q] * b[ib + q]
        s1 += a[ia + q + 1] * b[ib + q + 1]
        s2 += a[ia + q + 2] * b[ib + q + 2]
        s3 += a[ia + q + 3] * b[ib + q + 3]
        q += 4
    while q < cnt:
        s0 += a[ia + q] * b[ib + q]
        q += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, error_model="numpy")
def bandwidth(indptr, indices, n, k, pos):  # pragma: no cover - compiled
    """Largest ``|pos[i] - pos[j]|`` over the entries ``(i, j)`` of the CSR matrix with
    neither ``i`` nor ``j`` equal to ``k`` (the grounded matrix in the order ``pos``)."""
    b = 0
    for i in range(n):
        if i == k:
            continue
        for q in range(indptr[i], indptr[i + 1]):
            j = indices[q]
            if j == k:
                continue
            d = abs(pos[i] - pos[j])
            if d > b:
                b = d
    return b


@njit(cache=True, error_model="numpy")
def _factor(indptr, indices, data, n, k, order, pos, b):  # pragma: no cover - compiled
    """Banded Cholesky ``A = R Rᵀ`` of the grounded matrix in the order ``order``: returns
    ``(ok, R)``, ``R[r, p - r + b] = R_{r, p}`` (``r - b <= p <= r``, the diagonal at column
    ``b``); ``ok`` False at a pivot that is not positive."""
    m = n - 1
    R = np.zeros((m, b + 1))
    for r in range(m):
        i = order[r]
        for q in range(indptr[i], indptr[i + 1]):
            j = indices[q]
            if j == k:
                continue
            c = pos[j]
            if c <= r:
                R[r, c - r + b] += data[q]
    for r in range(m):
        lo = max(0, r - b)
        Rr = R[r]
        for c in range(lo, r):  # columns p in lo .. c-1 (p >= r - b >= c - b: both bands)
            s = Rr[c - r + b] - _dot(Rr, lo - r + b, R[c], lo - c + b, c - lo)
            Rr[c - r + b] = s / R[c, b]
        s = Rr[b] - _dot(Rr, lo - r + b, Rr, lo - r + b, r - lo)
        if not s > 0.0:
            return False, R
        R[r, b] = math.sqrt(s)
    return True, R


@njit(cache=True, error_model="numpy")
def _apply_pinv(R, b, n, k, order, u, z, out):  # pragma: no cover - compiled
    """``out = L^+ u`` for ``u`` (n,): mean-free ``u``, the grounded solve (``out[k] = 0``), the
    mean-free part of the solution (as :func:`hyswarm.graphs._lambda2_sparse`'s ``matvec``)."""
    m = n - 1
    mu = 0.0
    for i in range(n):
        mu += u[i]
    mu /= n
    for r in range(m):  # forward: R z = u (grounded rows in order)
        lo = max(0, r - b)
        s = (u[order[r]] - mu) - _dot(R[r], lo - r + b, z, lo, r - lo)
        z[r] = s / R[r, b]
    for r in range(m - 1, -1, -1):  # backward: Rᵀ x = z, by columns (rows of R)
        z[r] = z[r] / R[r, b]
        xr = z[r]
        for p in range(max(0, r - b), r):
            z[p] -= R[r, p - r + b] * xr
    out[k] = 0.0
    for r in range(m):
        out[order[r]] = z[r]
    mu = 0.0
    for i in range(n):
        mu += out[i]
    mu /= n
    for i in range(n):
        out[i] -= mu


@njit(cache=True, error_model="numpy")
def lambda2_banded(indptr, indices, data, n, k, order, pos, b, v0, tol, maxit):  # pragma: no cover
    """``(ok, theta, rq)``: the largest Ritz value ``theta`` of ``L^+`` (about ``1 / λ2``) and the
    Rayleigh quotient ``rq`` with ``L`` of its (mean-free) Ritz vector (module docstring);
    ``ok`` False when the factorisation or the iteration fails (nothing else is then valid)."""
    ok, R = _factor(indptr, indices, data, n, k, order, pos, b)
    if not ok:
        return False, 0.0, 0.0
    m = min(maxit, n - 1)
    V = np.zeros((m + 1, n))
    nrm = 0.0
    for i in range(n):
        nrm += v0[i] * v0[i]
    nrm = math.sqrt(nrm)
    if not nrm > 0.0:
        return False, 0.0, 0.0
    for i in range(n):
        V[0, i] = v0[i] / nrm
    al = np.zeros(m)
    be = np.zeros(m)
    w = np.empty(n)
    z = np.empty(n)
    theta = 0.0
    s_vec = np.zeros(1)
    done = False
    steps = 0
    for j in range(m):
        _apply_pinv(R, b, n, k, order, V[j], z, w)
        a = 0.0
        for i in range(n):
            a += w[i] * V[j, i]
        al[j] = a
        for i in range(n):
            w[i] -= a * V[j, i]
            if j > 0:
                w[i] -= be[j - 1] * V[j - 1, i]
        for _ in range(2):  # full re-orthogonalisation, twice
            for q in range(j + 1):
                c = 0.0
                for i in range(n):
                    c += w[i] * V[q, i]
                for i in range(n):
                    w[i] -= c * V[q, i]
        bj = 0.0
        for i in range(n):
            bj += w[i] * w[i]
        bj = math.sqrt(bj)
        be[j] = bj
        steps = j + 1
        T = np.zeros((steps, steps))
        for q in range(steps):
            T[q, q] = al[q]
            if q + 1 < steps:
                T[q, q + 1] = be[q]
                T[q + 1, q] = be[q]
        ev, S = np.linalg.eigh(T)
        theta = ev[steps - 1]
        s_vec = S[:, steps - 1].copy()
        if not theta > 0.0:
            return False, 0.0, 0.0
        # ARPACK's acceptance: the Ritz value's residual bound within tol of its size
        if abs(bj * s_vec[steps - 1]) <= tol * abs(theta) or bj == 0.0:
            done = True
            break
        if j + 1 < m + 1:
            for i in range(n):
                V[j + 1, i] = w[i] / bj
    if not done:
        return False, 0.0, 0.0
    x = np.zeros(n)
    for q in range(steps):
        c = s_vec[q]
        for i in range(n):
            x[i] += c * V[q, i]
    mu = 0.0
    for i in range(n):
        mu += x[i]
    mu /= n
    for i in range(n):
        x[i] -= mu
    num = 0.0
    den = 0.0
    for i in range(n):
        lx = 0.0
        for q in range(indptr[i], indptr[i + 1]):
            lx += data[q] * x[indices[q]]
        num += x[i] * lx
        den += x[i] * x[i]
    return True, theta, num / den
