r"""The one bound on the fastest linear rate of the closed loop, and the RK4 step it allows.

Every caller that picks or judges an integration step uses :func:`rate_bound`: the engine
(:meth:`hyswarm.model.ClosedLoop.fastest_linear_rate`, hence ``sim.step`` and
``stiffness=refuse``), ``hyswarm tune``'s stable step and the report's advice.

The bound
---------
Linearise the closed loop (law (16), the estimator, avoidance off) at a state.  In the
coordinates ``(p, v, x)`` (``x`` the estimates; for (17) ``x = w + φ(p)``, so
:math:`\dot x = -\gamma(x - \varphi) - Lx + D\varphi\,v`; for (13)
:math:`\dot x = -Lx + D\varphi\,v`) the Jacobian is a block matrix ``A`` with, per agent,

* :math:`\partial\dot v/\partial v = -(B_i + D\varphi_i^T\Delta_i D\varphi_i)` (norm ``c``;
  an avoiding agent's braking and turning :math:`(k_b + k_g)/d` add to it, ``brake``),
* :math:`\partial\dot v/\partial x = -D\varphi_i^T\Gamma` (norm ``g``: the Γ coupling),
* :math:`\partial\dot v/\partial p`: the Hessian term :math:`-\sum_k [\Gamma(x_i - f^*)]_k
  \nabla^2\varphi_k` and the derivative of the Δ term in ``p`` (it carries ``v``) (norm ``k``),
* :math:`\partial\dot x/\partial v = D\varphi_i` (norm ``b``),
  :math:`\partial\dot x/\partial p` (``γ Dφ`` for (17), ``∂(Dφ v)/∂p`` for (13); norm ``q``),
  :math:`\partial\dot x/\partial x = -(\gamma I + L)` (norm ``e \le \gamma + \lambda_{max}(L)``).

The spectral radius of a block matrix is at most the spectral radius of the (nonnegative)
matrix of its blocks' norms (Ostrowski; Feingold and Varga), and the norm of a
block-diagonal-over-agents block is the largest agent's.  So

.. math::
    \rho(A) \le \rho\begin{pmatrix} 0 & 1 & 0 \\ k & c & g \\ q & b & e \end{pmatrix},

a 3x3 Perron root (4x4 for (14): ``(p, v, x, ẋ)`` with
:math:`(I+L)\ddot x = -L(2\alpha\dot x + \alpha^2 x) + \ddot z`,
:math:`\ddot z = D\varphi\,a + H(v)`, every block multiplied by :math:`\|(I+L)^{-1}\| \le 1`,
:math:`\|(I+L)^{-1}L\| \le 1`).  Every 2-norm is exact (2x2 Gram matrices in closed form).
The bound holds at the states given: the caller names them (the engine: the start and the
spanning-rectangle corners (8) of every waypoint at rest on target; the advice: the formation
points and the trace's positions near them).  It is not a bound over states not given.

Step: RK4's stability region contains the closed left half-disk of radius
:data:`hyswarm.solver.RK4_DISK_STABILITY` (2.6156; on the real axis alone 2.785), so every
mode of modulus at most ``ρ`` in the closed left half-plane is stable for
``h ≤ RK4_DISK_STABILITY / ρ`` (:func:`stable_step`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import moments
from .solver import RK4_DISK_STABILITY

__all__ = ["formations", "rate_bound", "stable_step"]

Array = NDArray[np.float64]

# dDphi/dx and dDphi/dy (5x2): Dphi = [[1,0],[0,1],[2x,0],[y,x],[0,2y]]
_EX = np.array([[0.0, 0.0], [0.0, 0.0], [2.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
_EY = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])


def _gram_norm(G: Array) -> Array:
    """``sqrt(λmax)`` of symmetric PSD 2x2 matrices ``(..., 2, 2)`` in closed form."""
    a, b, c = G[..., 0, 0], 0.5 * (G[..., 0, 1] + G[..., 1, 0]), G[..., 1, 1]
    lam = 0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b * b)
    return np.asarray(np.sqrt(np.maximum(lam, 0.0)))


def _norm_cols2(M: Array) -> Array:
    """2-norm of ``(..., r, 2)`` matrices (Gram ``MᵀM`` is 2x2)."""
    return _gram_norm(np.einsum("...ki,...kj->...ij", M, M))


def _norm_rows2(M: Array) -> Array:
    """2-norm of ``(..., 2, r)`` matrices (Gram ``MMᵀ`` is 2x2)."""
    return _gram_norm(np.einsum("...ik,...jk->...ij", M, M))


def _per_sample(a: Any, m: int, shape: tuple[int, ...]) -> Array:
    arr = np.asarray(a, dtype=float)
    return np.asarray(np.broadcast_to(arr, (m, *shape)) if arr.ndim == len(shape) else arr)


def _group_max(x: Array, groups: NDArray[np.int64], n_groups: int) -> Array:
    out = np.zeros(n_groups)
    np.maximum.at(out, groups, np.nan_to_num(x, nan=np.inf))
    return out


def rate_bound(
    p: ArrayLike,
    B: ArrayLike,
    Gamma: ArrayLike,
    Delta: ArrayLike | None = None,
    *,
    v: ArrayLike | None = None,
    err: ArrayLike | None = None,
    kind: str = "pi",
    gamma: ArrayLike = 0.0,
    alpha: ArrayLike = 0.0,
    lam_max: ArrayLike = 0.0,
    brake: ArrayLike = 0.0,
    groups: ArrayLike | None = None,
    n_groups: int = 1,
) -> Array:
    r"""Bound on the spectral radius of the closed loop's Jacobian (1/s) (module docstring).

    Parameters
    ----------
    p : array_like (m, 2)
        Agent positions sampled [m] (agents of one state, or of several states).
    B : array_like (2, 2) or (m, 2, 2); Gamma (5, 5) or (m, 5, 5); Delta (5, 5), (m, 5, 5) or None
        The gains of the agent of each sample.
    v : array_like (m, 2), optional
        Velocities [m/s] (default at rest).
    err : array_like (m, 5), optional
        Estimate minus reference, ``x_i - f*`` (default on target).
    kind : {"pi", "dynamic", "ramp"}
        Estimator (17), (13) or (14).
    gamma, alpha : scalar or (m,)
        (17)'s forgetting factor, (14)'s gain.
    lam_max : scalar or (n_groups,)
        An upper bound on :math:`\lambda_{max}(L)` of each group's graph.
    brake : scalar or (m,)
        :math:`(k_b + k_g)/d_{min}` added to the damping (0 without avoidance).
    groups : array_like (m,) of int, optional
        Group (run) of each sample; the result has one bound per group.

    Returns
    -------
    ndarray (n_groups,)
    """
    P = np.asarray(p, dtype=float).reshape(-1, 2)
    m = P.shape[0]
    grp = np.zeros(m, np.int64) if groups is None else np.asarray(groups, dtype=np.int64)
    V = np.zeros((m, 2)) if v is None else np.asarray(v, dtype=float).reshape(m, 2)
    E = np.zeros((m, 5)) if err is None else np.asarray(err, dtype=float).reshape(m, 5)
    Bm = _per_sample(B, m, (2, 2))
    G = _per_sample(Gamma, m, (5, 5))
    J = moments.dphi(P)  # (m, 5, 2)
    Jv = np.einsum("mkj,mj->mk", J, V)
    C = Bm.copy()
    kp = np.zeros((m, 2, 2))
    if Delta is not None:
        D = _per_sample(Delta, m, (5, 5))
        DJ = np.einsum("mkl,mlj->mkj", D, J)
        C = C + np.einsum("mki,mkj->mij", J, DJ)
        DJv = np.einsum("mkl,ml->mk", D, Jv)
        for col, Ej in enumerate((_EX, _EY)):  # d/dp_j of Dphi^T Delta Dphi v
            Ejv = np.einsum("kj,mj->mk", Ej, V)
            kp[:, :, col] += np.einsum("ki,mk->mi", Ej, DJv)
            kp[:, :, col] += np.einsum("mki,mkl,ml->mi", J, D, Ejv)
    ge = np.einsum("mkl,ml->mk", G, E)  # Gamma (x - f*)
    kp[:, 0, 0] += 2.0 * ge[:, 2]  # sum_k ge_k Hess(phi_k)
    kp[:, 0, 1] += ge[:, 3]
    kp[:, 1, 0] += ge[:, 3]
    kp[:, 1, 1] += 2.0 * ge[:, 4]
    S = _sqrt_gamma(G)
    c = np.asarray(_norm_cols2(C) + np.broadcast_to(np.asarray(brake, dtype=float), (m,)))
    k = _norm_cols2(kp)
    s = _norm_cols2(np.einsum("mkl,mlj->mkj", S, J))  # |Gamma^(1/2) Dphi| = g = b
    gam = np.broadcast_to(np.asarray(gamma, dtype=float).reshape(-1), (m,))
    lmax = np.broadcast_to(np.asarray(lam_max, dtype=float).reshape(-1), (n_groups,))
    dJv = np.stack([np.einsum("kj,mj->mk", Ej, V) for Ej in (_EX, _EY)], axis=-1)  # (m, 5, 2)
    sdJv = _norm_cols2(np.einsum("mkl,mlj->mkj", S, dJv))

    def mx(x: Array) -> Array:
        return _group_max(x, grp, n_groups)

    if kind == "ramp":
        al = np.broadcast_to(np.asarray(alpha, dtype=float).reshape(-1), (m,))
        acc = -np.einsum("mij,mj->mi", C, V) - np.einsum("mki,mk->mi", J, ge)
        dJa = np.stack([np.einsum("kj,mj->mk", Ej, acc) for Ej in (_EX, _EY)], axis=-1)
        N = np.zeros((n_groups, 4, 4))
        N[:, 0, 1] = 1.0
        N[:, 1, 0], N[:, 1, 1], N[:, 1, 2] = mx(k), mx(c), mx(s)
        N[:, 2, 3] = 1.0
        N[:, 3, 0] = mx(s * k + _norm_cols2(np.einsum("mkl,mlj->mkj", S, dJa)))
        N[:, 3, 1] = mx(s * c + 2.0 * sdJv)  # dH(v)/dv = 2 [E_x v, E_y v]
        N[:, 3, 2] = mx(al * al + s * s)
        N[:, 3, 3] = mx(2.0 * al)
    else:
        N = np.zeros((n_groups, 3, 3))
        N[:, 0, 1] = 1.0
        N[:, 1, 0], N[:, 1, 1], N[:, 1, 2] = mx(k), mx(c), mx(s)
        q = gam * s + sdJv if kind == "pi" else sdJv
        N[:, 2, 0], N[:, 2, 1] = mx(q), mx(s)
        N[:, 2, 2] = (mx(gam) if kind == "pi" else 0.0) + lmax
    bad = ~np.all(np.isfinite(N), axis=(1, 2))
    N[bad] = 0.0
    out = np.max(np.abs(np.linalg.eigvals(N)), axis=-1)
    out[bad] = np.inf
    return np.asarray(out)


def _sqrt_gamma(G: Array) -> Array:
    """Γ^(1/2) of every sample (the x coordinates are scaled by it: Γ is one matrix per
    run, so it commutes with ``L ⊗ I``); the identity where Γ is not positive definite.
    One Γ for all samples (the usual case) is factored once."""
    m = G.shape[0]
    if m == 0 or np.all(G == G[0]):
        Gu, inv = G[:1].reshape(-1, 25), np.zeros(m, np.int64)
    else:
        Gu, inv = np.unique(G.reshape(m, 25), axis=0, return_inverse=True)
    Gs = Gu.reshape(-1, 5, 5)
    w, Q = np.linalg.eigh(0.5 * (Gs + Gs.transpose(0, 2, 1)))
    R = np.einsum("uij,uj,ukj->uik", Q, np.sqrt(np.maximum(w, 0.0)), Q)
    R[~np.all(w > 0, axis=1)] = np.eye(5)
    return np.asarray(R[np.asarray(inv).reshape(-1)])


def formations(p0: ArrayLike, f_star: ArrayLike) -> Array:
    r"""The formation ``p0`` (n, 2) moved onto each target ``f_star`` (W, 5), ``(W, n', 2)`` [m].

    :math:`p \mapsto \mu^* + \Sigma_*^{1/2}\Sigma_0^{-1/2}(p - \mu_0)` has exactly the
    target's moments (``n' = n``).  A degenerate start (``Σ0`` singular to 1e-12 of its
    trace, or one agent) gives the corners of the spanning rectangle (8) of each target
    instead (``n' = 4``), where any agent of such a formation lies.
    """
    P = np.asarray(p0, dtype=float).reshape(-1, 2)
    F = np.asarray(f_star, dtype=float).reshape(-1, 5)
    n = P.shape[0]
    mu = F[:, 0:2]
    wt, Qt = np.linalg.eigh(moments.covariance(F))
    wt = np.maximum(wt, 0.0)
    S0 = np.cov(P.T, bias=True).reshape(2, 2) if n > 1 else np.zeros((2, 2))
    w0, Q0 = np.linalg.eigh(S0)
    if w0[0] <= 1e-12 * max(float(w0.sum()), 1e-300):
        signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
        half = np.sqrt(n * wt)  # (W, 2) half-sides along the covariance's axes
        return np.asarray(mu[:, None, :] + np.einsum("wij,cj,wj->wci", Qt, signs, half))
    root_t = np.einsum("wij,wj,wkj->wik", Qt, np.sqrt(wt), Qt)
    A = root_t @ ((Q0 / np.sqrt(w0)) @ Q0.T)
    return np.asarray(mu[:, None, :] + np.einsum("wij,nj->wni", A, P - P.mean(axis=0)))


def stable_step(rate: ArrayLike) -> Array:
    """Largest RK4 step stable on every mode of modulus ``<= rate`` in the closed left
    half-plane, ``RK4_DISK_STABILITY / rate`` (``inf`` for ``rate <= 0``)."""
    r = np.asarray(rate, dtype=float)
    with np.errstate(divide="ignore"):
        return np.asarray(np.where(r > 0, RK4_DISK_STABILITY / np.where(r > 0, r, 1.0), np.inf))
