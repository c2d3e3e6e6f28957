r"""The swarm control law (16) and the Lyapunov functions (15), (18), (19).

All functions are vectorised over agents: positions and velocities are
``(n, 2)``, estimates ``(n, 5)``, per-agent gains ``B`` ``(n, 2, 2)`` and
``Delta`` ``(n, 5, 5)``, ``Gamma`` ``(5, 5)``.

Law (16), the normal-mode acceleration of agent ``i``:

.. math::
    \ddot p_i = -B_i \dot p_i - D\phi(p_i)^T \Delta_i D\phi(p_i) \dot p_i
                - D\phi(p_i)^T \Gamma (x_i - f^*).

The avoidance terms of (21) are added by :mod:`hyswarm.avoidance`.

Potential (15) :math:`\Xi = (f - f^*)^T\Gamma(f - f^*)`; Lyapunov functions (18)
:math:`V = \sum_i|v_i|^2 + n\Xi`, :math:`U = \sum_i |e_i|^2` with
:math:`e_i = x_i - f(p)`, :math:`\Psi = V + (1+\nu)U`; the printed bound (19)
:math:`\dot\Psi \le -\sum_i [v_i^T(B_i + B_i^T)v_i + \nu\epsilon|e_i|^2]`.
The bound is a *claim* of the paper: :func:`psi_dot` gives the exact
derivative along a trajectory so that traces and tests can compare the two.

Ξ, V, U and U_P are evaluated by compiled passes over the samples
(:mod:`hyswarm._numba_series`, a sample at a time, no ``(T, n, 5)`` temporaries); the trace's
series and every other caller use these functions, so there is one Ψ.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import moments

__all__ = [
    "U_function",
    "V_function",
    "bound19_rhs",
    "control_law",
    "psi",
    "psi_dot",
    "psi_terms",
    "xi",
]

Array = NDArray[np.float64]


def control_law(
    p: ArrayLike,
    v: ArrayLike,
    x: ArrayLike,
    f_star: ArrayLike,
    B: ArrayLike,
    Gamma: ArrayLike,
    Delta: ArrayLike | None = None,
    *,
    jac: Array | None = None,
) -> Array:
    r"""Acceleration of law (16) for every agent, ``(n, 2)``.

    Parameters
    ----------
    p, v : array_like, shape (n, 2)
        Positions and velocities.
    x : array_like, shape (n, 5)
        Each agent's estimate of the swarm moments ``f(p)``.
    f_star : array_like, shape (5,)
        Reference moments.
    B : array_like, shape (n, 2, 2)
        Per-agent damping (need not be symmetric).
    Gamma : array_like, shape (5, 5) or (n, 5, 5)
        One Γ for all agents, or each agent's (a batch of runs with their own gains).
    Delta : array_like, shape (n, 5, 5), optional
        Per-agent second damping; ``None`` (or all zeros) drops the term, as the
        paper does in its simulations.
    jac : ndarray, shape (n, 5, 2), keyword-only, optional
        Precomputed :math:`D\phi(p)` (saves recomputing it in a right-hand side).
    """
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    J = moments.dphi(p) if jac is None else jac
    err = np.asarray(x, dtype=float) - np.asarray(f_star, dtype=float)
    a = -np.einsum("nij,nj->ni", np.asarray(B, dtype=float), v)
    G = np.asarray(Gamma, dtype=float)
    ge = err @ G.T if G.ndim == 2 else np.einsum("nkl,nl->nk", G, err)
    a -= np.einsum("nki,nk->ni", J, ge)
    if Delta is not None:
        Jv = np.einsum("nkj,nj->nk", J, v)
        a -= np.einsum("nki,nk->ni", J, np.einsum("nkl,nl->nk", np.asarray(Delta), Jv))
    return a


def _series() -> Any:
    """The compiled series kernels (:mod:`hyswarm._numba_series`; numba imported on first use)."""
    from . import _numba_series

    return _numba_series


def _rows(a: Array, lead: tuple[int, ...], tail: tuple[int, ...], name: str) -> Array:
    """``a`` broadcast to ``lead + tail`` as a C-contiguous ``(prod(lead), *tail)`` array."""
    if a.shape[max(a.ndim - len(tail), 0):] != tail:
        raise ValueError(f"{name}: expected trailing shape {tail}, got {a.shape}")
    if a.shape != lead + tail:  # a broadcast copy (writable, so one compiled signature)
        a = np.array(np.broadcast_to(a, lead + tail), dtype=float, order="C")
    return np.ascontiguousarray(a).reshape((-1, *tail))


def _gain(G: ArrayLike, name: str) -> Array:
    G = np.ascontiguousarray(G, dtype=float)
    if G.shape != (5, 5):
        raise ValueError(f"{name}: expected a (5, 5) matrix, got shape {G.shape}")
    return G


def xi(f: ArrayLike, f_star: ArrayLike, Gamma: ArrayLike) -> Array:
    r"""Potential (15) :math:`\Xi = (f - f^*)^T \Gamma (f - f^*)`, over leading axes."""
    f = np.asarray(f, dtype=float)
    fs = np.asarray(f_star, dtype=float)
    lead = np.broadcast_shapes(f.shape[:-1], fs.shape[:-1])
    out = np.empty(int(np.prod(lead, dtype=np.int64)))
    _series().xi_rows(_rows(f, lead, (5,), "f"), _rows(fs, lead, (5,), "f_star"),
                      _gain(Gamma, "Gamma"), out)  # fmt: skip
    return out.reshape(lead)


def V_function(v: ArrayLike, f: ArrayLike, f_star: ArrayLike, Gamma: ArrayLike) -> Array:
    r"""(18) :math:`V = \sum_i |v_i|^2 + n\Xi`; ``v`` is ``(..., n, 2)``, ``f`` ``(..., 5)``."""
    v = np.asarray(v, dtype=float)
    f = np.asarray(f, dtype=float)
    fs = np.asarray(f_star, dtype=float)
    n = v.shape[-2]
    lead = np.broadcast_shapes(v.shape[:-2], f.shape[:-1], fs.shape[:-1])
    out = np.empty(int(np.prod(lead, dtype=np.int64)))
    _series().v_rows(_rows(v, lead, (n, 2), "v"), _rows(f, lead, (5,), "f"),
                     _rows(fs, lead, (5,), "f_star"), _gain(Gamma, "Gamma"), out)  # fmt: skip
    return out.reshape(lead)


_NO_WEIGHT = np.zeros((0, 0))


def _u(x: ArrayLike, f: ArrayLike, P: Array) -> Array:
    x = np.asarray(x, dtype=float)
    f = np.asarray(f, dtype=float)
    n = x.shape[-2]
    lead = np.broadcast_shapes(x.shape[:-2], f.shape[:-1])
    out = np.empty(int(np.prod(lead, dtype=np.int64)))
    _series().u_rows(_rows(x, lead, (n, 5), "x"), _rows(f, lead, (5,), "f"), P, out)
    return out.reshape(lead)


def U_function(x: ArrayLike, f: ArrayLike) -> Array:
    r"""(18) :math:`U = \mathrm{Tr}(EE^T) = \sum_i |x_i - f|^2`; ``x`` ``(..., n, 5)``."""
    return _u(x, f, _NO_WEIGHT)


def estimator_term(x: ArrayLike, f: ArrayLike, nu: float, P: ArrayLike | None = None,
                   *, U: ArrayLike | None = None) -> Array:  # fmt: skip
    r"""The estimator-error part of Ψ: :math:`(1+\nu)U` (18) when ``P`` is ``None`` (bit for bit
    the paper's; ``U`` if already evaluated), else :math:`U_P = \sum_i e_i^TPe_i` (``gains.P``,
    :attr:`Gains.psi_weight`)."""
    if P is None:
        return np.asarray((1.0 + nu) * (U_function(x, f) if U is None else np.asarray(U)))
    return _u(x, f, _gain(P, "P"))


def gains_weight(gains: Any) -> Array | None:
    """``None`` for the paper's (1+ν)I (so the default path stays bit for bit), else P."""
    if gains.P is None and not gains.P_is_gamma:
        return None
    return np.asarray(gains.psi_weight, dtype=float)


def psi(
    v: ArrayLike,
    x: ArrayLike,
    f: ArrayLike,
    f_star: ArrayLike,
    Gamma: ArrayLike,
    nu: float,
    P: ArrayLike | None = None,
) -> Array:
    r"""(18) :math:`\Psi = V + (1 + \nu) U`, or :math:`\Psi_P = V + \sum_i e_i^TPe_i` with ``P``."""
    return np.asarray(V_function(v, f, f_star, Gamma) + estimator_term(x, f, nu, P))


def psi_terms(v: ArrayLike, x: ArrayLike, f: ArrayLike, f_star: ArrayLike, Gamma: ArrayLike,
              nu: float, P: ArrayLike | None = None) -> tuple[Array, Array, Array, Array]:  # fmt: skip
    r"""``(Xi, V, U, Psi)`` of (15), (18): :func:`psi` with its parts (the same numbers, bit for
    bit; ``U`` evaluated once), for the traces."""
    V = V_function(v, f, f_star, Gamma)
    U = U_function(x, f)
    return xi(f, f_star, Gamma), V, U, np.asarray(V + estimator_term(x, f, nu, P, U=U))


def bound19_rhs(
    v: ArrayLike, x: ArrayLike, f: ArrayLike, B: ArrayLike, nu: float, epsilon: float
) -> Array:
    r"""Right-hand side of the claimed bound (19).

    :math:`-\sum_i [v_i^T (B_i + B_i^T) v_i + \nu\epsilon |e_i|^2]`.  MODEL.md's
    reconstruction takes :math:`\epsilon = 2\lambda_2`; it is a parameter here.
    ``v`` ``(..., n, 2)``, ``x`` ``(..., n, 5)``, ``f`` ``(..., 5)``.
    """
    v = np.asarray(v, dtype=float)
    B = np.asarray(B, dtype=float)
    sym = B + np.swapaxes(B, -1, -2)
    damp = np.einsum("...ni,nij,...nj->...", v, sym, v)
    return np.asarray(-(damp + nu * epsilon * U_function(x, f)))


def psi_dot(
    p: ArrayLike,
    v: ArrayLike,
    a: ArrayLike,
    x: ArrayLike,
    x_dot: ArrayLike,
    f_star: ArrayLike,
    f_star_dot: ArrayLike,
    Gamma: ArrayLike,
    nu: float,
) -> float:
    r"""Exact :math:`\dot\Psi` along a trajectory (one time instant).

    With :math:`\dot f = \frac1n\sum_i D\phi(p_i) v_i`:

    .. math::
        \dot\Psi = 2\sum_i v_i^T a_i + 2n (f - f^*)^T\Gamma(\dot f - \dot f^*)
                   + 2(1+\nu)\sum_i e_i^T (\dot x_i - \dot f).

    Parameters
    ----------
    p, v, a : (n, 2) positions, velocities, accelerations (all modes' forces included).
    x, x_dot : (n, 5) estimates and their time derivatives.
    f_star, f_star_dot : (5,) reference and its time derivative.
    """
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    n = p.shape[0]
    f = moments.swarm_moments(p)
    f_dot = np.einsum("nkj,nj->k", moments.dphi(p), v) / n
    G = np.asarray(Gamma, dtype=float)
    ef = f - np.asarray(f_star, dtype=float)
    e = np.asarray(x, dtype=float) - f
    term_v = 2.0 * float(np.sum(v * np.asarray(a, dtype=float)))
    term_xi = 2.0 * n * float(ef @ G @ (f_dot - np.asarray(f_star_dot, dtype=float)))
    term_u = 2.0 * (1.0 + nu) * float(np.sum(e * (np.asarray(x_dot, dtype=float) - f_dot)))
    return term_v + term_xi + term_u
