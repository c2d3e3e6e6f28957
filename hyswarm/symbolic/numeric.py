"""A deliberately plain numpy implementation of the printed laws, used to re-check the audit.

Everything here is written straight from the paper's equations, independently of the sympy
models, so that a counterexample found symbolically is confirmed by different code:
law (16) with the avoidance terms of (21), estimator (17), the functions (15), (18) and the
time derivative of :math:`\\Psi` by complex-step differentiation along the vector field
(exact to rounding for these polynomial functions).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "claimed_bound",
    "closed_loop",
    "dphi",
    "phi",
    "psi",
    "psi_dot_complex_step",
    "psi_dot_formula",
]

Array = NDArray[Any]


def phi(p: ArrayLike) -> Array:
    """Moment generating function (2): ``(..., 2) -> (..., 5)``, order ``[x, y, x^2, xy, y^2]``."""
    p = np.asarray(p)
    x, y = p[..., 0], p[..., 1]
    return np.stack([x, y, x * x, x * y, y * y], axis=-1)


def dphi(p: ArrayLike) -> Array:
    """Jacobian of (2): ``(..., 2) -> (..., 5, 2)``."""
    p = np.asarray(p)
    x, y = p[..., 0], p[..., 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    rows = [
        np.stack([one, zero], -1),
        np.stack([zero, one], -1),
        np.stack([2 * x, zero], -1),
        np.stack([y, x], -1),
        np.stack([zero, 2 * y], -1),
    ]
    return np.stack(rows, axis=-2)


def _per_agent(a: ArrayLike | None, n: int, k: int) -> Array:
    if a is None:
        return np.zeros((n, k, k))
    arr = np.asarray(a)
    if arr.ndim == 0:
        return np.broadcast_to(arr * np.eye(k), (n, k, k))
    if arr.ndim == 2:
        return np.broadcast_to(arr, (n, k, k))
    return arr


def closed_loop(
    p: ArrayLike,
    v: ArrayLike,
    w: ArrayLike,
    L: ArrayLike,
    *,
    B: ArrayLike,
    Delta: ArrayLike,
    Gamma: ArrayLike,
    fstar: ArrayLike,
    gamma: float = 0.0,
    S: ArrayLike | None = None,
    D: ArrayLike | None = None,
) -> tuple[Array, Array, Array]:
    """Right-hand side of (16)+(17), with the avoidance terms ``(S - D) v`` of (21).

    Returns ``(p_dot, v_dot, w_dot)`` with shapes ``(n,2), (n,2), (n,5)``.
    ``S`` and ``D`` are per-agent ``(n, 2, 2)`` (zero rows for agents in mode N).
    """
    p, v, w = np.asarray(p), np.asarray(v), np.asarray(w)
    n = p.shape[0]
    Bm = _per_agent(B, n, 2)
    Dl = _per_agent(Delta, n, 5)
    G = np.asarray(Gamma)
    J = dphi(p)  # (n,5,2)
    x = w + phi(p)
    y = np.einsum("nij,nj->ni", J, v)
    acc = (
        -np.einsum("nij,nj->ni", Bm, v)
        - np.einsum("nki,nk->ni", J, np.einsum("nkl,nl->nk", Dl, y))
        - np.einsum("nki,nk->ni", J, (x - np.asarray(fstar)) @ G.T)
    )
    acc = acc + np.einsum("nij,nj->ni", _per_agent(S, n, 2) - _per_agent(D, n, 2), v)
    w_dot = -gamma * w - np.asarray(L) @ x
    return v, acc, w_dot


def psi(
    p: ArrayLike, v: ArrayLike, w: ArrayLike, *, Gamma: ArrayLike, nu: float, fstar: ArrayLike
) -> Any:
    """:math:`\\Psi = V + (1+\\nu)U` of (18) with :math:`\\Xi` of (15); no ``abs`` (complex-step safe)."""
    p, v, w = np.asarray(p), np.asarray(v), np.asarray(w)
    n = p.shape[0]
    f = phi(p).mean(axis=0)
    d = f - np.asarray(fstar)
    xi = d @ np.asarray(Gamma) @ d
    e = w + phi(p) - f
    return np.sum(v * v) + n * xi + (1.0 + nu) * np.sum(e * e)


def psi_dot_complex_step(
    p: ArrayLike,
    v: ArrayLike,
    w: ArrayLike,
    L: ArrayLike,
    *,
    B: ArrayLike,
    Delta: ArrayLike,
    Gamma: ArrayLike,
    nu: float,
    fstar: ArrayLike,
    fstar_dot: ArrayLike | None = None,
    gamma: float = 0.0,
    S: ArrayLike | None = None,
    D: ArrayLike | None = None,
    h: float = 1e-30,
) -> float:
    """:math:`\\dot\\Psi` along (16)+(17)(+(21)) by a complex step of size ``h`` along the flow."""
    p, v, w = (np.asarray(a, dtype=float) for a in (p, v, w))
    fstar = np.asarray(fstar, dtype=float)
    fsd = np.zeros(5) if fstar_dot is None else np.asarray(fstar_dot, dtype=float)
    pd, vd, wd = closed_loop(
        p, v, w, L, B=B, Delta=Delta, Gamma=Gamma, fstar=fstar, gamma=gamma, S=S, D=D
    )
    val = psi(
        p + 1j * h * pd,
        v + 1j * h * vd,
        w + 1j * h * wd,
        Gamma=Gamma,
        nu=nu,
        fstar=fstar + 1j * h * fsd,
    )
    return float(np.imag(val) / h)


def psi_dot_formula(
    p: ArrayLike,
    v: ArrayLike,
    w: ArrayLike,
    L: ArrayLike,
    *,
    B: ArrayLike,
    Delta: ArrayLike,
    Gamma: ArrayLike,
    nu: float,
    fstar: ArrayLike,
    fstar_dot: ArrayLike | None = None,
    gamma: float = 0.0,
    D: ArrayLike | None = None,
) -> float:
    """The derived expression of :math:`\\dot\\Psi` (obligation ``eq19.psidot``), term by term.

    .. math::

        \\dot\\Psi = \\sum_i\\big[-v_i^T(B_i+B_i^T)v_i - 2y_i^T\\Delta_i y_i + 2e_i^T M y_i
            - 2(1+\\nu)e_i^T (Le)_i - 2\\gamma(1+\\nu)e_i^T w_i - 2 v_i^T D_i v_i\\big]
            - 2n(f-f^*)^T\\Gamma\\dot f^* - 2(1+\\nu)\\Big(\\sum_i e_i\\Big)^T\\dot f

    with :math:`y_i = D\\phi(p_i)v_i`, :math:`M = (1+\\nu)I-\\Gamma`; ``S`` does not appear.
    """
    p, v, w = (np.asarray(a, dtype=float) for a in (p, v, w))
    n = p.shape[0]
    G = np.asarray(Gamma, dtype=float)
    Bm, Dl, Dm = _per_agent(B, n, 2), _per_agent(Delta, n, 5), _per_agent(D, n, 2)
    fsd = np.zeros(5) if fstar_dot is None else np.asarray(fstar_dot, dtype=float)
    f = phi(p).mean(axis=0)
    e = w + phi(p) - f
    y = np.einsum("nij,nj->ni", dphi(p), v)
    M = (1.0 + nu) * np.eye(5) - G
    Le = np.asarray(L) @ e
    fdot = y.mean(axis=0)
    total = (
        -np.einsum("ni,nij,nj->", v, Bm + np.swapaxes(Bm, 1, 2), v)
        - 2 * np.einsum("ni,nij,nj->", y, Dl, y)
        + 2 * np.einsum("ni,ij,nj->", e, M, y)
        - 2 * (1 + nu) * np.sum(e * Le)
        - 2 * gamma * (1 + nu) * np.sum(e * w)
        - 2 * np.einsum("ni,nij,nj->", v, Dm, v)
        - 2 * n * (f - np.asarray(fstar)) @ G @ fsd
        - 2 * (1 + nu) * e.sum(axis=0) @ fdot
    )
    return float(total)


def claimed_bound(v: ArrayLike, e: ArrayLike, *, B: ArrayLike, nu: float, eps: float) -> float:
    """Right-hand side of (19): :math:`-\\sum_i[v_i^T(B_i+B_i^T)v_i + \\nu\\epsilon|e_i|^2]`."""
    v, e = np.asarray(v, dtype=float), np.asarray(e, dtype=float)
    Bm = _per_agent(B, v.shape[0], 2)
    return float(
        -np.einsum("ni,nij,nj->", v, Bm + np.swapaxes(Bm, 1, 2), v) - nu * eps * np.sum(e * e)
    )
