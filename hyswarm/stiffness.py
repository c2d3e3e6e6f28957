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

GAMMA_PSD_RTOL = 1e-12
"""A computed eigenvalue of Γ above ``-GAMMA_PSD_RTOL`` times Γ's 2-norm is round-off of a
PSD Γ (:func:`_sqrt_gamma`)."""

def _table(a: Any, m: int, shape: tuple[int, ...], index: ArrayLike | None) -> tuple[Array, NDArray[np.int64]]:
    """A gain as a table of matrices and the row of each sample: one matrix (``shape``),
    one per sample (``(m, *shape)``), or a table with ``index`` (m,) given."""
    arr = np.ascontiguousarray(np.asarray(a, dtype=float))
    if index is not None:
        return arr.reshape(-1, *shape), np.ascontiguousarray(np.asarray(index, dtype=np.int64))
    if arr.ndim == len(shape):
        return arr.reshape(1, *shape), np.zeros(m, np.int64)
    return arr, np.arange(m, dtype=np.int64)


def _per_sample(a: Any, m: int) -> Array:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float).reshape(-1), (m,)))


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
    b_index: ArrayLike | None = None,
    gamma_index: ArrayLike | None = None,
    delta_index: ArrayLike | None = None,
) -> Array:
    r"""Bound on the spectral radius of the closed loop's Jacobian (1/s) (module docstring).

    Parameters
    ----------
    p : array_like (m, 2)
        Agent positions sampled [m] (agents of one state, or of several states).
    B : array_like (2, 2) or (m, 2, 2); Gamma (5, 5) or (m, 5, 5); Delta (5, 5), (m, 5, 5) or None
        The gains of the agent of each sample; with ``b_index`` (``gamma_index``,
        ``delta_index``) of shape (m,) given, a table ``(u, 2, 2)`` (``(u, 5, 5)``) and the
        row of each sample (nothing of size (m, 5, 5) is built).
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

    The per-sample block norms are one compiled loop (:func:`hyswarm._numba_stiffness.block_norms`).
    """
    from . import _numba_stiffness as ns

    P = np.ascontiguousarray(np.asarray(p, dtype=float).reshape(-1, 2))
    m = P.shape[0]
    grp = np.zeros(m, np.int64) if groups is None else np.ascontiguousarray(np.asarray(groups, dtype=np.int64))
    V = np.zeros((m, 2)) if v is None else np.ascontiguousarray(np.asarray(v, dtype=float).reshape(m, 2))
    E = np.zeros((m, 5)) if err is None else np.ascontiguousarray(np.asarray(err, dtype=float).reshape(m, 5))
    Bt, bi = _table(B, m, (2, 2), b_index)
    Gt, gi = _table(Gamma, m, (5, 5), gamma_index)
    St, si = _sqrt_gamma(Gt)
    si = np.ascontiguousarray(si[gi])
    if Delta is not None:
        Dt, di = _table(Delta, m, (5, 5), delta_index)
    else:
        Dt, di = np.zeros((1, 5, 5)), np.zeros(m, np.int64)
    out = np.zeros((n_groups, ns.NCOL))
    ns.block_norms(P, V, E, Bt, bi, Gt, gi, St, si, Dt, di, Delta is not None,
                   _per_sample(brake, m), _per_sample(gamma, m), _per_sample(alpha, m),
                   kind == "ramp", kind == "pi", grp, out)  # fmt: skip
    lmax = np.broadcast_to(np.asarray(lam_max, dtype=float).reshape(-1), (n_groups,))
    k, c, s = out[:, ns.K_], out[:, ns.C_], out[:, ns.S_]
    if kind == "ramp":
        N = np.zeros((n_groups, 4, 4))
        N[:, 0, 1] = 1.0
        N[:, 1, 0], N[:, 1, 1], N[:, 1, 2] = k, c, s
        N[:, 2, 3] = 1.0
        N[:, 3, 0], N[:, 3, 1] = out[:, ns.R30], out[:, ns.R31]
        N[:, 3, 2], N[:, 3, 3] = out[:, ns.R32], out[:, ns.R33]
    else:
        N = np.zeros((n_groups, 3, 3))
        N[:, 0, 1] = 1.0
        N[:, 1, 0], N[:, 1, 1], N[:, 1, 2] = k, c, s
        N[:, 2, 0], N[:, 2, 1] = out[:, ns.Q_], s
        N[:, 2, 2] = (out[:, ns.GAM_] if kind == "pi" else 0.0) + lmax
    bad = ~np.all(np.isfinite(N), axis=(1, 2))
    N[bad] = 0.0
    res = np.max(np.abs(np.linalg.eigvals(N)), axis=-1)
    res[bad] = np.inf
    return np.asarray(res)


def _sqrt_gamma(G: Array) -> tuple[Array, NDArray[np.int64]]:
    r"""Γ^(1/2) of every row of the table ``G`` (u, 5, 5), as a table of the distinct ones and
    the row of each (the x coordinates are scaled by it: Γ is one matrix per run, so it
    commutes with ``L ⊗ I``).

    A singular PSD Γ (test scaffolding: first moments only) gets its PSD square root: the
    bound of the similarity :math:`T_\epsilon = \Gamma^{1/2} + \sqrt\epsilon P_{ker}`
    is valid for every ε > 0 and tends to it as ε -> 0.  A Γ with an eigenvalue below
    ``-GAMMA_PSD_RTOL`` times its 2-norm (round-off of a PSD one stays above) raises
    :class:`ValueError`: no such scaling exists, and the identity in its place (the old
    fallback) bounds the Γ coupling ``|DφᵀΓ|`` by ``|Dφ|``, too small for a large Γ."""
    m = G.shape[0]
    if m == 0 or np.all(G == G[0]):
        Gu, inv = G[:1].reshape(-1, 25), np.zeros(m, np.int64)
    else:
        Gu, inv = np.unique(G.reshape(m, 25), axis=0, return_inverse=True)
    Gs = Gu.reshape(-1, 5, 5)
    w, Q = np.linalg.eigh(0.5 * (Gs + Gs.transpose(0, 2, 1)))
    floor = -GAMMA_PSD_RTOL * np.max(np.abs(w), axis=1)
    bad = ~np.all(w >= floor[:, None], axis=1)
    if np.any(bad):
        raise ValueError(
            "gains.Gamma: the rate bound needs a positive-semidefinite Gamma, got smallest "
            f"eigenvalue {float(w[bad].min()):.6g}"
        )
    R = np.einsum("uij,uj,ukj->uik", Q, np.sqrt(np.maximum(w, 0.0)), Q)
    return np.ascontiguousarray(R), np.asarray(inv, dtype=np.int64).reshape(-1)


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
