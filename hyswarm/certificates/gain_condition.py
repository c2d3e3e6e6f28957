r"""The Ψ-decrease gain condition behind claim (19), decided by LMI, with the smallest Δ.

Derivation (re-derived here and, symbolically, in ``hyswarm prove`` obligation
``eq19.condition``; the numeric block is :func:`hyswarm.symbolic.conditions.psi_condition_matrix`).
Law (16), estimator (17) with :math:`\gamma = 0`, constant :math:`f^*`, :math:`\sum_i e_i = 0`,
:math:`y_i = D\phi(p_i)v_i`, :math:`M = (1+\nu)I - \Gamma` (symmetric):

.. math:: \dot\Psi = -\sum_i v_i^T(B_i+B_i^T)v_i - 2\sum_i y_i^T\Delta_iy_i
          - 2(1+\nu)E^T(L\otimes I)E + 2\sum_i e_i^TMy_i,

from :math:`\tfrac{d}{dt}\sum|v_i|^2 + n\dot\Xi = \dots - 2\sum_i y_i^T\Gamma e_i` and
:math:`\dot U = -2E^T(L\otimes I)E + 2\sum_i e_i^Ty_i` (using :math:`L\mathbf 1 = 0`,
:math:`\sum e_i = 0`).  With :math:`E^T(L\otimes I)E \ge \lambda_2|E|^2`, (19) holds with
:math:`\epsilon > 0` whenever, for every agent,

.. math:: Q_i(\nu,\epsilon) = \begin{bmatrix}2\Delta_i & -M\\ -M & (2(1+\nu)\lambda_2 - \nu\epsilon)I\end{bmatrix} \succeq 0.

:math:`Q_i` is affine in :math:`(\nu, \eta)` with :math:`\eta = \nu\epsilon`, so the search over
:math:`\nu` and :math:`\epsilon` is one LMI.  The condition is sufficient, not necessary
(:math:`y_i` only ranges over the column space of :math:`D\phi(p_i)`), so its failure alone is
*inconclusive*; a ``fail`` needs a state at which (19) is violated, which
:func:`psi_counterexample` constructs: :math:`E = u\otimes m` along the Fiedler vector
:math:`u` (so :math:`E^T(L\otimes I)E = \lambda_2|m|^2` exactly) and velocities maximising the
cross term, checked by a finite-difference derivative of :math:`\Psi` along an independent
implementation of the vector field.  Note :math:`\Gamma = (1+\nu)I` makes :math:`M = 0`, and
then :math:`\Delta = 0` (the paper's simulations) satisfies the condition.

Smallest Δ: for fixed :math:`\nu,\epsilon` with :math:`c = 2(1+\nu)\lambda_2 - \nu\epsilon > 0`,
the set :math:`\{\Delta: Q \succeq 0\} = \{\Delta \succeq M^TM/(2c)\}` has a least element in the
Loewner order, :math:`\Delta_{min} = M^TM/(2c)`, which therefore minimises trace, :math:`\lambda_{max}`
and every other monotone norm at once; the smallest scalar :math:`\Delta = \delta I` is
:math:`\delta = \lambda_{max}(M^TM)/(2c)`.  With :math:`\nu` free the trace-minimal Δ is an SDP
(:func:`minimal_delta`).  As :math:`\epsilon \to 0`, :math:`c \to 2(1+\nu)\lambda_2` (an infimum).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import cvxpy as cp
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..controller import psi
from ..moments import dphi as _dphi
from ..moments import phi as _phi
from ..verdict import Check, Status
from ._sdp import EPS, RECHECK_TOL, SolveInfo, make_check, solve, sym

__all__ = [
    "GainResult",
    "gain_condition",
    "gain_condition_check",
    "gain_condition_weighted",
    "minimal_delta",
    "psi_block",
    "psi_block_expr",
    "psi_counterexample",
    "psi_dot_fd",
]

Array = NDArray[np.float64]
NU_MAX = 1e3
"""Upper bound on ν in the search (keeps the SDP bounded)."""


def psi_block(Delta: ArrayLike, Gamma: ArrayLike, nu: float, lam2: float, eps: float) -> Array:
    """:math:`Q_i` (..., 10, 10); the symbolic helper's ``psi_condition_matrix`` when available."""
    try:
        from ..symbolic.conditions import psi_condition_matrix
    except ImportError:  # pragma: no cover - sibling module missing
        return _own_block(Delta, Gamma, nu, lam2, eps)
    return np.asarray(psi_condition_matrix(Delta, Gamma, nu, lam2, eps), dtype=float)


def psi_block_expr(Delta: Any, Gamma: Any, nu: Any, lam2: Any, eta: Any) -> Any:
    """:math:`Q_i` as a cvxpy expression, for synthesis (``hyswarm tune``): any of ``Delta``,
    ``Gamma``, ``nu`` and ``eta`` :math:`= \\nu\\epsilon` may be a cvxpy variable; Q is affine in
    all of them jointly.  Same block layout as :func:`psi_block` (tested against it)."""
    m = (1 + nu) * np.eye(5) - Gamma
    c = 2 * (1 + nu) * lam2 - eta
    return cp.bmat([[2 * Delta, -m.T], [-m, c * np.eye(5)]])


def _own_block(Delta: ArrayLike, Gamma: ArrayLike, nu: float, lam2: float, eps: float) -> Array:
    d = np.asarray(Delta, dtype=float)
    m = (1.0 + nu) * np.eye(5) - np.asarray(Gamma, dtype=float)
    q = np.zeros((*d.shape[:-2], 10, 10))
    q[..., :5, :5] = 2.0 * d
    q[..., :5, 5:] = -m.T
    q[..., 5:, :5] = -m
    q[..., 5:, 5:] = (2.0 * (1.0 + nu) * lam2 - nu * eps) * np.eye(5)
    return q


def _unique_deltas(Delta: ArrayLike) -> Array:
    d = np.asarray(Delta, dtype=float)
    if d.shape == (5, 5):
        return d[None]
    flat = np.unique(d.reshape(-1, 25), axis=0)
    return flat.reshape(-1, 5, 5)


@dataclass(frozen=True)
class GainResult:
    """LMI decision on :math:`Q_i(\\nu,\\epsilon) \\succeq 0` for all agents.

    ``nu``, ``eps``: the values found (or given); ``margin``: numpy re-check, the
    smallest eigenvalue of :math:`Q_i` over agents at those values; ``status``:
    ``pass`` or ``inconclusive`` (a ``fail`` needs :func:`psi_counterexample`).
    """

    status: Status
    nu: float | None
    eps: float | None
    margin: float | None
    t_sdp: float | None
    info: SolveInfo


def _live_basis(deltas: Array, m: Array, *, rtol: float = 1e-12) -> Array:
    """Orthonormal basis (5, r) of the complement of the common kernel of all Δ_i and M.

    Along a direction ``y`` with ``Δ_i y = 0`` for all i and ``M y = 0`` the quadratic form
    of :math:`Q_i` is identically zero whatever ``e`` is, so such directions cannot affect
    the sign; removing them keeps exact structural zeros (``Δ = 0`` with
    ``Γ = (1+ν)I``) from being misread as a zero margin.  The relative cut ``rtol`` can also
    drop a *tiny but real* ``M`` (Γ = 2.0000000000001 I, ν = 1: issue 12.5), so this only
    shapes the floating-point proposal of ε; the verdict is the exact re-check
    (:func:`.rigorous_checks.psi_exact`) of the full, unreduced :math:`Q_i`.
    """
    stack = np.concatenate([*deltas, m], axis=0)
    u, sv, vt = np.linalg.svd(stack)
    tol = rtol * max(1.0, float(sv[0]) if sv.size else 0.0)
    r = int(np.sum(sv > tol))
    return vt[:r].T


def _reduced_margin(deltas: Array, m: Array, c: float, basis: Array) -> float:
    r = basis.shape[1]
    out = float("inf")
    for d in deltas:
        q = np.zeros((r + 5, r + 5))
        q[:r, :r] = 2.0 * basis.T @ sym(d) @ basis
        q[:r, r:] = -(m @ basis).T
        q[r:, :r] = -(m @ basis)
        q[r:, r:] = c * np.eye(5)
        out = min(out, float(np.linalg.eigvalsh(sym(q))[0]))
    return out


def gain_condition(
    Delta: ArrayLike,
    Gamma: ArrayLike,
    lam2: float,
    *,
    nu: float | None = None,
    eps: float | None = None,
    eps_min: float = EPS,
    nu_min: float = EPS,
) -> GainResult:
    r"""Maximise :math:`t` s.t. :math:`Q_i(\nu,\epsilon) \succeq tI` for every distinct :math:`\Delta_i`.

    ``nu`` / ``eps`` ``None`` means free (searched; :math:`\nu \in [\nu_{min}, 10^3]`,
    :math:`\epsilon \ge \epsilon_{min}`).  ``lam2`` should be a *certified lower bound* on
    :math:`\lambda_2` (the condition is monotone in it, so that is sound).  With ``nu``
    fixed, directions in the common kernel of the Δ_i and M are removed first
    (:func:`_live_basis`); the margin is the smallest eigenvalue of the reduced
    :math:`Q_i`, recomputed in numpy (and equals that of the full :math:`Q_i` when
    nothing is removed, which the symbolic helper's ``psi_condition_matrix`` confirms).
    """
    # only sym(Delta_i) enters y^T Delta_i y; the kernel reduction must use it too (a
    # non-symmetric Delta with Delta y = 0 can still have sym(Delta) y != 0)
    deltas = sym(_unique_deltas(Delta))
    g = sym(Gamma)
    basis = _live_basis(deltas, (1.0 + nu) * np.eye(5) - g) if nu is not None else np.eye(5)
    r = basis.shape[1]
    nu_v = cp.Variable() if nu is None else None
    nu_e: Any = nu_v if nu_v is not None else float(nu)  # type: ignore[arg-type]
    if eps is None:
        eta = cp.Variable()  # eta = nu * eps
        eta_cons = [eta >= eps_min * nu_e]
    else:
        eta = nu_e * float(eps)
        eta_cons = []
    t = cp.Variable()
    m = ((1 + nu_e) * np.eye(5) - g) @ basis  # (5, r)
    c = 2 * (1 + nu_e) * lam2 - eta
    cons: list[Any] = list(eta_cons)
    if nu_v is not None:
        cons += [nu_v >= nu_min, nu_v <= NU_MAX]
    for d in deltas:
        if r:
            q = cp.bmat([[2 * (basis.T @ sym(d) @ basis), -m.T], [-m, c * np.eye(5)]])
        else:
            q = c * np.eye(5)
        cons.append(0.5 * (q + q.T) - t * np.eye(r + 5) >> 0)
    cons.append(t <= 1e3)  # bounded when both blocks may grow with nu
    info = solve(cp.Problem(cp.Maximize(t), cons))
    if t.value is None:
        return GainResult("inconclusive", nu, eps, None, None, info)
    nu_f = float(nu_v.value) if nu_v is not None else float(nu)  # type: ignore[arg-type]
    if eps is None:
        eta_f = float(eta.value)  # type: ignore[union-attr,arg-type]
        eps_f = eta_f / nu_f if nu_f > 0 else float("nan")
    else:
        eps_f = float(eps)
    if not np.isfinite(eps_f) or eps_f <= 0 or nu_f <= 0:
        return GainResult("inconclusive", nu_f, eps_f, None, float(t.value), info)
    m_f = (1.0 + nu_f) * np.eye(5) - g
    c_f = 2.0 * (1.0 + nu_f) * lam2 - nu_f * eps_f
    if r == 5:
        blocks = psi_block(deltas, g, nu_f, lam2, eps_f)
        margin = float(np.min(np.linalg.eigvalsh(sym(blocks))))
    else:
        margin = _reduced_margin(deltas, m_f, c_f, basis)
    status: Status = "pass" if info.ok and margin > RECHECK_TOL else "inconclusive"
    return GainResult(status, nu_f, eps_f, margin, float(t.value), info)


def gain_condition_weighted(
    Delta: ArrayLike, Gamma: ArrayLike, P: ArrayLike, lam2: float, *, eta_min: float = EPS
) -> GainResult:
    r"""Maximise :math:`t` s.t. :math:`Q_i(P,\eta) \succeq tI` (lemma ``psi_P.decrease``) for every
    distinct Δ_i, :math:`\eta \ge \eta_{min}` searched; the result's ``eps`` is η (``nu`` None).

    :math:`Q_i(P,\eta) = [[2\Delta_i, -(P-\Gamma)], [-(P-\Gamma), 2\lambda_2P - \eta I]]`.
    Directions in the common kernel of the Δ_i and :math:`P - \Gamma` are removed first
    (:func:`_live_basis`; P = Γ with Δ = 0 removes all of y), as for the paper's Ψ."""
    deltas = sym(_unique_deltas(Delta))
    g, pm = sym(Gamma), sym(P)
    m_full = pm - g
    basis = _live_basis(deltas, m_full)
    r = basis.shape[1]
    eta = cp.Variable()
    t = cp.Variable()
    m = m_full @ basis
    cons: list[Any] = [eta >= eta_min, t <= 1e3]
    for d in deltas:
        low = 2 * lam2 * pm - eta * np.eye(5)
        q = cp.bmat([[2 * (basis.T @ d @ basis), -m.T], [-m, low]]) if r else low
        cons.append(0.5 * (q + q.T) - t * np.eye(r + 5) >> 0)
    info = solve(cp.Problem(cp.Maximize(t), cons))
    if t.value is None or eta.value is None:
        return GainResult("inconclusive", None, None, None, None, info)
    eta_f = float(eta.value)
    margin = float("inf")
    for d in deltas:
        qn = np.zeros((r + 5, r + 5))
        qn[:r, :r] = 2.0 * basis.T @ d @ basis
        qn[:r, r:] = -m.T
        qn[r:, :r] = -m
        qn[r:, r:] = 2.0 * lam2 * pm - eta_f * np.eye(5)
        margin = min(margin, float(np.linalg.eigvalsh(sym(qn))[0]))
    status: Status = "pass" if info.ok and eta_f > 0 and margin > RECHECK_TOL else "inconclusive"
    return GainResult(status, None, eta_f, margin, float(t.value), info)


def minimal_delta(
    Gamma: ArrayLike,
    lam2: float,
    *,
    nu: float | None,
    eps: float,
    structure: str = "full",
) -> tuple[Array | None, float | None, SolveInfo]:
    r"""Smallest Δ (trace for ``structure="full"``, :math:`\delta` for ``"scalar"`` Δ = δI)
    making :math:`Q(\nu,\epsilon) \succeq 0`; returns ``(Delta, nu, info)``.

    For fixed ``nu`` the closed form is :math:`M^TM/(2c)` (see module docstring); the
    SDP is used so that ``nu=None`` (free) is covered too.
    """
    g = sym(Gamma)
    nu_v = cp.Variable() if nu is None else None
    nu_e: Any = nu_v if nu_v is not None else float(nu)  # type: ignore[arg-type]
    m = (1 + nu_e) * np.eye(5) - g
    c = 2 * (1 + nu_e) * lam2 - nu_e * eps
    if structure == "full":
        dv: Any = cp.Variable((5, 5), symmetric=True)
        obj = cp.trace(dv)
    elif structure == "scalar":
        delta = cp.Variable()
        dv = delta * np.eye(5)
        obj = delta
    else:
        raise ValueError(f"structure: expected 'full' or 'scalar', got {structure!r}")
    q = cp.bmat([[2 * dv, -m], [-m, c * np.eye(5)]])
    cons: list[Any] = [0.5 * (q + q.T) >> 0]
    if nu_v is not None:
        cons += [nu_v >= EPS, nu_v <= NU_MAX, c >= EPS]
    info = solve(cp.Problem(cp.Minimize(obj), cons))
    if info.ok and (dv.value if structure == "full" else delta.value) is not None:
        d_out = sym(dv.value) if structure == "full" else float(delta.value) * np.eye(5)  # type: ignore[arg-type]
        return d_out, (float(nu_v.value) if nu_v is not None else nu), info  # type: ignore[arg-type]
    return None, None, info


# --------------------------------------------------------------------------- counterexample


def _psi(
    p: Array, v: Array, w: Array, f_star: Array, gamma_m: Array, nu: float, P: Array | None = None
) -> float:
    """Ψ (18), or Ψ_P = V + Σ e_iᵀPe_i when ``P`` is given (``None``: the paper's (1+ν)I), of the
    state ``(p, v, w)`` (:func:`hyswarm.controller.psi`)."""
    ph = _phi(p)
    return float(psi(v, w + ph, ph.mean(axis=0), f_star, gamma_m, nu, P))


def _field(
    p: Array, v: Array, w: Array, f_star: Array, gamma_m: Array, B: Array, Delta: Array, L: Array
) -> tuple[Array, Array, Array]:
    """Law (16) + estimator (17) with gamma = 0 — an implementation independent of the derivation."""
    dp = _dphi(p)
    x = w + _phi(p)
    y = np.einsum("nij,nj->ni", dp, v)
    acc = (
        -np.einsum("nij,nj->ni", B, v)
        - np.einsum("nji,njk,nk->ni", dp, Delta, y)
        - np.einsum("nji,jk,nk->ni", dp, gamma_m, x - f_star)
    )
    return v, acc, -(L @ x)


def psi_dot_fd(
    p: Array,
    v: Array,
    w: Array,
    *,
    f_star: Array,
    Gamma: Array,
    B: Array,
    Delta: Array,
    L: Array,
    nu: float,
    h: float = 1e-6,
    P: Array | None = None,
) -> float:
    """Central finite difference of Ψ (or Ψ_P, ``P`` given) along the closed-loop vector field
    (order h^2)."""
    dp, dv, dw = _field(p, v, w, f_star, Gamma, B, Delta, L)
    plus = _psi(p + h * dp, v + h * dv, w + h * dw, f_star, Gamma, nu, P)
    minus = _psi(p - h * dp, v - h * dv, w - h * dw, f_star, Gamma, nu, P)
    return (plus - minus) / (2 * h)


def _fiedler(lap: Any) -> tuple[float, Array]:
    """(lambda2, unit Fiedler vector): dense ``eigh`` up to 2000 nodes, else shift-invert Lanczos."""
    n = lap.shape[0]
    if n <= 2000:
        dense = lap.toarray() if hasattr(lap, "toarray") else np.asarray(lap)
        w_l, u_l = np.linalg.eigh(dense)
        return float(w_l[1]), u_l[:, 1]
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    a = sp.csc_array(lap, dtype=float)
    scale = float(abs(a).sum(axis=1).max())
    w_l, u_l = spla.eigsh(a, k=2, sigma=-1e-6 * scale, which="LM")
    k = int(np.argsort(w_l)[1])
    v = u_l[:, k] - u_l[:, k].mean()
    return float(w_l[k]), v / np.linalg.norm(v)


def psi_counterexample(
    p: ArrayLike,
    L: ArrayLike,
    *,
    B: ArrayLike,
    Delta: ArrayLike,
    Gamma: ArrayLike,
    nu: float,
    f_star: ArrayLike | None = None,
    P: ArrayLike | None = None,
) -> dict[str, Any] | None:
    r"""A state at which :math:`\dot\Psi + \sum_i v_i^T(B_i+B_i^T)v_i > 0`, refuting (19) for every
    :math:`\epsilon > 0`; ``None`` if the construction finds none.

    ``p`` (n, 2) positions, ``L`` (n, n) the Laplacian at ``p``; ``B`` (n, 2, 2), ``Delta``
    (n, 5, 5).  The returned dict holds the state (``p``, ``v``, ``w``), the predicted
    excess from the derivation and the excess recomputed by :func:`psi_dot_fd`; it is
    only returned when both agree in sign and the recomputed excess is positive.
    """
    p = np.asarray(p, dtype=float)
    n = p.shape[0]
    lap: Any = L if hasattr(L, "toarray") else np.asarray(L, dtype=float)
    b = np.broadcast_to(np.asarray(B, dtype=float), (n, 2, 2))
    dl = np.broadcast_to(np.asarray(Delta, dtype=float), (n, 5, 5))
    g = sym(Gamma)
    pw = (1.0 + nu) * np.eye(5) if P is None else sym(P)
    m = pw - g
    lam2, u = _fiedler(lap)
    dp = _dphi(p)
    h = np.einsum("nji,njk,nkl->nil", dp, dl, dp)  # (n,2,2) Dphi^T Delta Dphi
    scale = max(1.0, float(np.max(np.abs(h))))
    hinv = np.linalg.inv(h + 1e-9 * scale * np.eye(2))
    # W = 1/2 sum_i u_i^2 M Dphi_i H_i^-1 Dphi_i^T M
    wmat = 0.5 * np.einsum("n,ij,njk,nkl,nml,mp->ip", u**2, m, dp, hinv, dp, m, optimize=True)
    if P is None:
        wv, wvec = np.linalg.eigh(sym(wmat))
    else:  # maximise m^T W m / m^T P m: the generalised eigenvector (the e-term is lambda2 m^T P m)
        import scipy.linalg as sla

        wv, wvec = sla.eigh(sym(wmat), pw)
    mvec = wvec[:, -1]
    gi = u[:, None] * np.einsum("nji,jk,k->ni", dp, m, mvec)  # u_i Dphi_i^T M m
    v0 = 0.5 * np.einsum("nij,nj->ni", hinv, gi)
    quad = float(np.einsum("ni,nij,nj->", v0, h, v0))
    lin = float(np.sum(gi * v0))
    if lin <= 0:
        return None
    cfac = lin / (2 * quad) if quad > 1e-300 else 1.0 / max(lin, 1e-300) * 1e3
    v = cfac * v0
    terms = (
        -2 * float(np.einsum("ni,nij,nj->", v, h, v)),
        2 * float(np.sum(gi * v)),
        -2 * (1 + nu) * lam2 * float(mvec @ mvec) if P is None
        else -2 * lam2 * float(mvec @ pw @ mvec),
    )
    pred = sum(terms)
    if pred <= 1e-9 * sum(abs(x) for x in terms):  # within round-off of zero: no refutation
        return None
    ph = _phi(p)
    f = ph.mean(axis=0)
    fs = f.copy() if f_star is None else np.asarray(f_star, dtype=float)
    x = f[None, :] + u[:, None] * mvec[None, :]
    w = x - ph
    psidot = psi_dot_fd(
        p,
        v,
        w,
        f_star=fs,
        Gamma=g,
        B=np.asarray(b),
        Delta=np.asarray(dl),
        L=lap,
        nu=nu,
        h=1e-6 * max(1.0, float(np.max(np.abs(v)))) ** -1,
        P=None if P is None else pw,
    )
    excess = psidot + float(np.einsum("ni,nij,nj->", v, b + np.swapaxes(b, -1, -2), v))
    if pred > 0 and excess > 0 and np.isclose(excess, pred, rtol=1e-3, atol=1e-8):
        return {
            "p": p,
            "v": v,
            "w": w,
            "f_star": fs,
            "predicted_excess": pred,
            "recomputed_excess": excess,
            "lam2": lam2,
        }
    return None


def _matrix_text(m: Any, digits: int = 4) -> str:
    a = np.asarray(m, dtype=float)
    return "[" + "; ".join(" ".join(f"{x:.{digits}g}" for x in row) for row in a) + "]"


def gain_condition_check(
    Delta: ArrayLike,
    Gamma: ArrayLike,
    lam2_lower: float,
    *,
    nu: float,
    p: ArrayLike | None = None,
    L: ArrayLike | None = None,
    B: ArrayLike | None = None,
    gamma: float = 0.0,
    note: str = "",
    id: str = "gains.psi_decrease",
    lam2_evidence: str = "floating-point",
    P: ArrayLike | None = None,
    psi_name: str = "Psi with P = gains.P",
) -> Check:
    r"""Check that (19) holds for the configured gains with some :math:`\epsilon > 0`.

    ``pass``: :math:`Q_i(\nu,\epsilon) \succeq 0` at the configured :math:`\nu` for some
    ε > 0, **decided by exact rational LDL^T** (:func:`.rigorous_checks.psi_exact`) on the
    configuration's numbers; the floating-point LMI only proposes ε.  Evidence: ``exact``
    when ``lam2_lower`` is itself a proved bound (``lam2_evidence``), else that of the bound.
    A floating-point pass that the exact re-check contradicts is ``inconclusive``.
    ``fail``: :func:`psi_counterexample` found a violating state (needs ``p``, ``L``, ``B``);
    ``inconclusive`` otherwise, or when :math:`\gamma \ne 0` (the derivation needs
    :math:`\gamma = 0`).  ``data`` carries the free-:math:`\nu` search, the exact threshold
    :math:`M^TM/(4(1+\nu)\lambda_2)` and the smallest Δ at ε = 2λ2, as matrices.
    """
    from ..symbolic.conditions import delta_threshold
    from .rigorous_checks import psi_certificate, psi_exact, weakest

    title = "Psi-decrease (19): cross terms of dPsi/dt dominated (LMI in nu, eps)"
    if lam2_lower <= 0:
        return make_check(
            id,
            title,
            "inconclusive",
            None,
            "no positive lambda2 bound: the estimator error is not damped",
        )
    if P is not None:
        return _weighted_check(Delta, Gamma, lam2_lower, P=P, psi_name=psi_name, nu=nu, p=p,
                               L=L, B=B, gamma=gamma, note=note, id=id,
                               lam2_evidence=lam2_evidence)  # fmt: skip
    res = gain_condition(Delta, Gamma, lam2_lower, nu=nu)
    free = gain_condition(Delta, Gamma, lam2_lower, nu=None)
    thr = delta_threshold(sym(Gamma), nu, lam2_lower)  # the one threshold (eps -> 0)
    # closed form at eps = 2 lambda2: M^TM / (2c), c = 2(1+nu)lambda2 - 2 nu lambda2 = 2 lambda2
    dmin = np.asarray(thr * (1.0 + nu), dtype=float)
    dmin_free, nu_best, _ = minimal_delta(Gamma, lam2_lower, nu=None, eps=EPS)
    ex = psi_exact(Delta, Gamma, nu, lam2_lower, eps_candidates=[res.eps])
    data: dict[str, Any] = {
        "lam2_lower": lam2_lower,
        "lam2_evidence": lam2_evidence,
        "nu": nu,
        "eps_found": res.eps,
        "solver": res.info,
        "float_margin": res.margin,
        "exact": {
            "status": ex.status,
            "eps": None if ex.eps is None else str(ex.eps),
            "lam2": str(ex.lam2),
            "distinct_deltas": len(ex.deltas),
        },
        "free_nu": {"status": free.status, "nu": free.nu, "eps": free.eps, "margin": free.margin},
        "delta_threshold": thr,
        "delta_threshold_note": "Delta_i >= M^TM/(4(1+nu)lambda2): the eps -> 0 (weakest) form",
        "min_delta_at_eps_2lam2": dmin,
        "min_delta_lambda_max": float(np.linalg.eigvalsh(dmin)[-1]),
        "min_delta_trace": float(np.trace(dmin)),
        "min_delta_free_nu_trace": None if dmin_free is None else float(np.trace(dmin_free)),
        "nu_for_min_delta": nu_best,
    }
    if note:
        data["note"] = note
    thr_txt = f"exact threshold Delta_i >= M^TM/(4(1+nu)lambda2) = {_matrix_text(thr)}"
    if gamma != 0.0:
        return make_check(
            id,
            title,
            "inconclusive",
            res.margin,
            f"estimator gamma={gamma} != 0: the derivation of (19) needs gamma = 0",
            **data,
        )
    if ex.status == "psd":
        assert ex.eps is not None
        ev = weakest(["exact", lam2_evidence])
        data["certificate"] = psi_certificate(ex)
        data["certificate"]["lam2_source"] = note or (
            "spectral.lambda2 (the fixed graph's certified bound; see its own certificate)"
        )
        margin = res.margin if res.margin is not None and res.margin > 0 else 0.0
        return replace(
            make_check(
                id,
                title,
                "pass",
                margin,
                f"Q_i >= 0 proved by exact rational LDL^T at nu={nu:g}, eps={float(ex.eps):.3g} "
                f"(lambda2 >= {lam2_lower:.4g}, {lam2_evidence}); floating-point margin "
                f"{res.margin if res.margin is None else f'{res.margin:.3g}'}",
                **data,
            ),
            evidence=ev,  # type: ignore[arg-type]
        )
    why_exact = {
        "eps0": "the exact re-check finds Q_i >= 0 only at eps = 0 (dPsi/dt <= 0, not (19))",
        "not_psd": "the exact re-check finds Q_i not PSD even at eps = 0",
        "not_symmetric": "Gamma is not exactly symmetric, the derivation does not apply",
    }[ex.status]
    if ex.witness is not None:
        data["exact"]["witness"] = [str(x) for x in ex.witness]
    cex = None
    if p is not None and L is not None and B is not None:
        cex = psi_counterexample(p, L, B=B, Delta=Delta, Gamma=Gamma, nu=nu)
    if cex is not None:
        data["counterexample"] = cex
        return make_check(
            id,
            title,
            "fail",
            -cex["recomputed_excess"],
            f"(19) violated for every eps > 0: at a constructed state dPsi/dt + sum v^T(B+B^T)v = "
            f"{cex['recomputed_excess']:.3g} > 0 (finite-difference recomputation); "
            f"{thr_txt}; smallest Delta at eps = 2 lambda2 (the paper's form): "
            f"{_matrix_text(dmin)}",
            **data,
        )
    float_word = (
        f"floating-point re-check margin {res.margin:.3g} is round-off, not a proof; "
        if res.status == "pass"
        else f"LMI not satisfied at nu={nu:g} (best margin {res.margin}); "
    )
    return make_check(
        id,
        title,
        "inconclusive",
        res.margin,
        f"{why_exact}; {float_word}sufficient condition only, no violating state found; "
        f"{thr_txt}; free-nu search: {free.status}",
        **data,
    )


def _weighted_check(
    Delta: ArrayLike,
    Gamma: ArrayLike,
    lam2_lower: float,
    *,
    P: ArrayLike,
    psi_name: str,
    nu: float,
    p: ArrayLike | None,
    L: ArrayLike | None,
    B: ArrayLike | None,
    gamma: float,
    note: str,
    id: str,
    lam2_evidence: str,
) -> Check:
    r"""``gains.psi_decrease`` for :math:`\Psi_P = V + \sum_i e_i^TPe_i` (``gains.P`` written).

    ``pass``: :math:`Q_i(P,\eta) \succeq 0` for some η > 0, proved by exact rational
    :math:`LDL^T` on the config's decimals (the LMI only proposes η), giving
    :math:`\dot\Psi_P \le -\sum_i[v_i^T(B_i+B_i^T)v_i + \eta|e_i|^2]` (lemma ``psi_P.decrease``).
    ``fail``: a constructed state violates :math:`\dot\Psi_P \le -\sum v^T(B+B^T)v`;
    ``inconclusive`` otherwise (sufficient condition only), or with γ ≠ 0.
    """
    from .rigorous_checks import psi_certificate, psi_exact, weakest

    title = f"Psi-decrease: cross terms of dPsi/dt dominated ({psi_name}; LMI in eta)"
    pm = sym(P)
    res = gain_condition_weighted(Delta, Gamma, pm, lam2_lower)
    ex = psi_exact(Delta, Gamma, nu, lam2_lower, eps_candidates=[res.eps], P=P)
    kmat = pm - sym(Gamma)
    data: dict[str, Any] = {
        "lyapunov": psi_name,
        "P": pm,
        "lam2_lower": lam2_lower,
        "lam2_evidence": lam2_evidence,
        "eta_found": res.eps,
        "solver": res.info,
        "float_margin": res.margin,
        "exact": {
            "status": ex.status,
            "eta": None if ex.eps is None else str(ex.eps),
            "lam2": str(ex.lam2),
            "distinct_deltas": len(ex.deltas),
        },
        "cross_matrix_P_minus_Gamma_norm": float(np.linalg.norm(kmat, 2)),
    }
    if note:
        data["note"] = note
    cond = "Q_i(P, eta) = [[2 Delta_i, -(P-Gamma)], [-(P-Gamma), 2 lambda2 P - eta I]]"
    if gamma != 0.0:
        return make_check(id, title, "inconclusive", res.margin,
                          f"{psi_name}: estimator gamma={gamma} != 0: the derivation needs gamma = 0",
                          **data)  # fmt: skip
    if ex.status == "psd":
        assert ex.eps is not None
        data["certificate"] = psi_certificate(ex)
        data["certificate"]["lam2_source"] = note or (
            "spectral.lambda2 (the fixed graph's certified bound; see its own certificate)"
        )
        margin = res.margin if res.margin is not None and res.margin > 0 else 0.0
        return replace(
            make_check(id, title, "pass", margin,
                       f"{psi_name}: {cond} >= 0 proved by exact rational LDL^T at eta = "
                       f"{float(ex.eps):.3g} (lambda2 >= {lam2_lower:.4g}, {lam2_evidence}), so "
                       "dPsi_P/dt <= -sum[v^T(B+B^T)v + eta|e|^2] (lemma psi_P.decrease); "
                       f"floating-point margin {res.margin if res.margin is None else f'{res.margin:.3g}'}",
                       **data),
            evidence=weakest(["exact", lam2_evidence]),  # type: ignore[arg-type]
        )  # fmt: skip
    why = {
        "eps0": "the exact re-check finds Q_i(P, eta) >= 0 only at eta = 0 (dPsi_P/dt <= 0 only)",
        "not_psd": "the exact re-check finds Q_i(P, eta) not PSD even at eta = 0",
        "not_symmetric": "Gamma or P is not exactly symmetric, the derivation does not apply",
    }[ex.status]
    if ex.witness is not None:
        data["exact"]["witness"] = [str(x) for x in ex.witness]
    cex = None
    if p is not None and L is not None and B is not None:
        cex = psi_counterexample(p, L, B=B, Delta=Delta, Gamma=Gamma, nu=nu, P=pm)
    if cex is not None:
        data["counterexample"] = cex
        return make_check(id, title, "fail", -cex["recomputed_excess"],
                          f"{psi_name}: decrease violated for every eta > 0: at a constructed state "
                          f"dPsi_P/dt + sum v^T(B+B^T)v = {cex['recomputed_excess']:.3g} > 0 "
                          "(finite-difference recomputation); P = Gamma removes the cross term",
                          **data)  # fmt: skip
    return make_check(id, title, "inconclusive", res.margin,
                      f"{psi_name}: {why}; floating-point LMI {res.status} (margin {res.margin}); "
                      "sufficient condition only, no violating state found", **data)  # fmt: skip
