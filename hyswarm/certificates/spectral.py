r"""Certificates on Laplacian spectra: :math:`\lambda_2(L) \ge t` and :math:`\lambda_{max}(L) \le t`.

Three ways to certify a lower bound on the algebraic connectivity of an undirected
graph (section 4 of the paper: consensus converges at rate :math:`\lambda_2`):

1. **Direct SDP** (:func:`lambda2_sdp_direct`): maximise :math:`t` subject to
   :math:`L - t(I - \mathbf 1\mathbf 1^T/n) \succeq 0`.  The constraint matrix has
   :math:`\mathbf 1` in its kernel for *every* :math:`t`, so the problem has no strictly
   feasible point (Slater fails) and the numpy re-check margin — the smallest
   eigenvalue of the returned matrix — is :math:`0` up to round-off.  By the rules of
   :mod:`._sdp` such a certificate can only ever be *inconclusive*; the benchmark
   measures how Clarabel copes (status, iterations, accuracy of :math:`t`).
2. **Disagreement-subspace SDP** (:func:`lambda2_sdp_subspace`): with :math:`Q` an
   orthonormal basis of :math:`\mathbf 1^\perp` (the last :math:`n-1` columns of the
   Householder reflector sending :math:`e_1` to :math:`\mathbf 1/\sqrt n`), maximise
   :math:`t` subject to :math:`Q^T L Q - tI \succeq 0`.  Strictly feasible for every
   :math:`t < \lambda_2`; its size still grows with :math:`n`.
3. **Structured path** (:func:`certify_lambda2`): an inertia count that needs no SDP.

Structured path: the mathematics
--------------------------------
Let :math:`L \succeq 0` with :math:`L\mathbf 1 = 0` and eigenvalues
:math:`0 = \lambda_1 \le \lambda_2 \le \dots`.  For a shift :math:`\tau > 0` the
eigenvalues of :math:`A_\tau = L - \tau I` are :math:`-\tau < 0` and
:math:`\lambda_k - \tau`.  Hence

.. math:: \lambda_2(L) > \tau \iff A_\tau \text{ has exactly one negative and no zero eigenvalue.}

No rank-one term :math:`\mathbf 1\mathbf 1^T` is needed, so :math:`A_\tau` keeps the
sparsity of :math:`L`.  Its inertia is read off a sparse symmetric factorisation
:math:`P^T A_\tau P \approx \hat L \hat D \hat L^T` (SuperLU in symmetric mode, diagonal
pivots only, fill-reducing ordering on :math:`A + A^T`; we verify that the row and
column permutations coincide).  By Sylvester's law of inertia
:math:`S = \hat L \hat D \hat L^T` (a real matrix, whatever rounding produced
:math:`\hat L, \hat D`) has the inertia of :math:`\hat D`.  Rounding is accounted
for a posteriori, not assumed away: with :math:`F = S - P^TA_\tau P`,

.. math:: \|F\|_2 \le \|\hat F\|_F + \gamma_{k+2}\,(\||\hat L||\hat D||\hat L^T|\|_F + \|A_\tau\|_F)
   =: r,\qquad \gamma_m = \frac{mu}{1-mu},

where :math:`\hat F` is the computed residual, :math:`k` the largest row count of
:math:`\hat L` and :math:`u` the unit round-off.  Weyl's inequality gives
:math:`|\lambda_j(A_\tau) - \lambda_j(S)| \le r`.  Therefore, to certify
:math:`\lambda_2 > t` we factor at :math:`\tau = t + s` with a rounding margin
:math:`s`: if :math:`\hat D` has exactly one negative entry, none zero, and
:math:`r \le s`, then :math:`\lambda_2(A_\tau) \ge \lambda_2(S) - r > -s`, i.e.
:math:`\lambda_2(L) > \tau - s = t`.  Conversely, to *refute*
:math:`\lambda_2 \ge t` we factor at :math:`\tau = t - s`: two or more negative
pivots with :math:`r \le s` give :math:`\lambda_2(A_\tau) \le \lambda_2(S) + r < s`,
i.e. :math:`\lambda_2(L) < t`.  When :math:`t` lies within :math:`s` of the true
:math:`\lambda_2` neither test succeeds and the answer is *inconclusive*.

Diagonal pivoting without interchanges can suffer element growth (the star graph
shifted next to its leaf degree 1 = :math:`\lambda_2` gives a pivot :math:`1-\tau \approx 10^{-6}`);
the residual bound then exceeds :math:`s` and the count is *not* trusted.  Two
remedies, both still sound: a larger margin :math:`s` (tried up to half the gap
between :math:`t` and the estimate — any :math:`s` works as long as the inertia test
succeeds), and, for :math:`n \le` ``DENSE_LDL_MAX``, a dense Bunch–Kaufman
factorisation (stable symmetric pivoting; same residual bound).

The cost is one sparse factorisation plus one sparse product, :math:`O(\mathrm{nnz}(\hat L))`
memory — a 10,000-agent radius graph factors in a fraction of a second.

The upper bound :math:`\lambda_{max}(L) < t` (step-size and gain bounds) is the
same argument on :math:`tI - L` shifted by :math:`-s`: *all* pivots positive.
A combinatorial bound that needs no arithmetic at all is
:func:`lambda_max_degree_bound` (Anderson–Morley:
:math:`\lambda_{max} \le \max_{(i,j)\in E} (d_i + d_j)`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from ..verdict import Check, Status
from ._sdp import SolveInfo, classify, make_check, solve

__all__ = [
    "Inertia",
    "Lambda2SDP",
    "SpectralCertificate",
    "certify_lambda2",
    "certify_lambda_max",
    "lambda2_check",
    "lambda2_sdp_direct",
    "lambda2_sdp_subspace",
    "lambda_max_check",
    "lambda_max_degree_bound",
    "ldl_inertia",
    "orthonormal_complement",
]

Array = NDArray[np.float64]
UNIT_ROUNDOFF = np.finfo(float).eps / 2
RETRY_LOWER = 8
"""``lambda2_check(t=None)``: lower bounds tried (each 16x smaller) when the estimate is refuted."""
DEFAULT_REL_MARGIN = 1e-6
"""Default gap between the estimated eigenvalue and the bound certified: t = lam2 * (1 - 1e-6)."""
LARGE_REL_MARGIN = 1e-3
"""The gap used above ``DENSE_LDL_MAX`` nodes (t = lam2 * (1 - 1e-3)): one sparse factorisation."""


def _as_sparse(L: Any) -> sp.csc_array:
    if sp.issparse(L):
        return sp.csc_array(L, dtype=float)
    a = np.asarray(L, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"L: expected a square matrix, got shape {a.shape}")
    return sp.csc_array(a)


def _dense(L: Any) -> Array:
    return L.toarray() if sp.issparse(L) else np.asarray(L, dtype=float)


def orthonormal_complement(n: int) -> Array:
    r"""Orthonormal basis :math:`Q` (n, n-1) of :math:`\mathbf 1^\perp`.

    The last ``n - 1`` columns of the Householder reflector
    :math:`H = I - 2ww^T/w^Tw`, :math:`w = e_1 - \mathbf 1/\sqrt n`, which maps
    :math:`e_1` to :math:`\mathbf 1/\sqrt n`; so :math:`Q^TQ = I`, :math:`Q^T\mathbf 1 = 0`.
    """
    if n < 2:
        raise ValueError(f"n: need at least 2 nodes, got {n}")
    w = -np.full(n, 1.0 / np.sqrt(n))
    w[0] += 1.0
    h = np.eye(n) - 2.0 * np.outer(w, w) / (w @ w)
    return h[:, 1:]


# --------------------------------------------------------------------------- SDP forms


@dataclass(frozen=True)
class Lambda2SDP:
    """Result of an SDP for :math:`\\lambda_2`: solver value, status and numpy re-check.

    ``margin`` is the smallest eigenvalue of the returned constraint matrix
    (``L - t(I - 11^T/n)`` for the direct form, ``Q^T L Q - tI`` for the subspace
    form) recomputed by numpy; ``error`` is ``|t - lambda2|`` against dense ``eigvalsh``.
    """

    form: str
    t: float | None
    info: SolveInfo
    margin: float | None
    error: float | None


def _lambda2_dense(L: Any) -> float:
    return float(np.linalg.eigvalsh(_dense(L))[1])


def lambda2_sdp_direct(L: Any, **solver_options: Any) -> Lambda2SDP:
    r"""Maximise :math:`t` s.t. :math:`L - t(I - \mathbf 1\mathbf 1^T/n) \succeq 0` (no Slater point)."""
    a = _dense(L)
    n = a.shape[0]
    t = cp.Variable()
    proj = np.eye(n) - np.ones((n, n)) / n
    m = a - t * proj
    prob = cp.Problem(cp.Maximize(t), [0.5 * (m + m.T) >> 0])
    info = solve(prob, **solver_options)
    if t.value is None:
        return Lambda2SDP("direct", None, info, None, None)
    tv = float(t.value)
    margin = float(np.linalg.eigvalsh(a - tv * proj)[0])
    return Lambda2SDP("direct", tv, info, margin, abs(tv - _lambda2_dense(a)))


def lambda2_sdp_subspace(L: Any, **solver_options: Any) -> Lambda2SDP:
    r"""Maximise :math:`t` s.t. :math:`Q^TLQ - tI \succeq 0` on the disagreement subspace."""
    a = _dense(L)
    n = a.shape[0]
    q = orthonormal_complement(n)
    lq = q.T @ a @ q
    lq = 0.5 * (lq + lq.T)
    t = cp.Variable()
    prob = cp.Problem(cp.Maximize(t), [lq - t * np.eye(n - 1) >> 0])
    info = solve(prob, **solver_options)
    if t.value is None:
        return Lambda2SDP("subspace", None, info, None, None)
    tv = float(t.value)
    margin = float(np.linalg.eigvalsh(lq)[0] - tv)
    return Lambda2SDP("subspace", tv, info, margin, abs(tv - _lambda2_dense(a)))


# --------------------------------------------------------------------------- inertia


@dataclass(frozen=True)
class Inertia:
    """Inertia of a sparse symmetric matrix from a verified LDL^T factorisation.

    ``residual_bound`` is the rigorous-in-spirit bound ``r`` on the spectral norm of
    ``L D L^T - P^T A P`` described in the module docstring; ``valid`` is False when
    the permutation was not symmetric (a diagonal pivot was rejected).
    """

    n_neg: int
    n_zero: int
    n_pos: int
    residual_bound: float
    valid: bool
    seconds: float
    fill: int


def _gamma(m: int) -> float:
    return m * UNIT_ROUNDOFF / (1.0 - m * UNIT_ROUNDOFF)


NORM_SAFETY = 1e-8
"""Relative inflation covering the round-off of the bound's own evaluation: the Frobenius norms
(sums of at most ``N = nnz`` squares, error <= gamma_N) and the final additions; sound while
``N * u < 1e-9``, i.e. ``nnz < 4.5e6`` (checked)."""


def rigorous_residual_bound(
    resid_f: float, abs_prod_f: float, k: int, diag_max: float, nnz: int
) -> float:
    r"""Rigorous upper bound on :math:`\|\hat L\hat D\hat L^T - A\|_2` from floating-point figures.

    With :math:`\hat S = fl(\hat L\hat D\hat L^T)` (inner products of at most ``k`` terms:
    :math:`|\hat S - \hat L\hat D\hat L^T| \le \gamma_{k+1}|\hat L||\hat D||\hat L^T|`), the
    computed residual :math:`\hat R = fl(\hat S - B)` (:math:`|\hat R - (\hat S - B)| \le
    u|\hat R|/(1-u)`) and the computed :math:`\hat P = fl(|\hat L||\hat D||\hat L^T|) \ge
    (1-\gamma_{k+1})|\hat L||\hat D||\hat L^T|` (non-negative terms):

    .. math:: \|F\|_2 \le \|F\|_F \le (1+2u)\|\hat R\|_F
              + rac{\gamma_{k+1}}{1-\gamma_{k+1}}\|\hat P\|_F + 2u\max_i|a_{ii}|,

    the last term for the rounding of the shifted diagonal :math:`fl(l_{ii} - 	au)`.  The
    norms are evaluated in floating point and inflated by ``1 + NORM_SAFETY``.
    """
    if nnz * UNIT_ROUNDOFF >= 1e-9:
        return float("inf")
    g = _gamma(k + 1)
    r = (1 + 2 * UNIT_ROUNDOFF) * resid_f + g / (1 - g) * abs_prod_f
    r += 2 * UNIT_ROUNDOFF * diag_max
    return r * (1.0 + NORM_SAFETY)


def _ldl_factors(a: sp.csc_array) -> tuple[sp.csc_array, Array, sp.csc_array, bool] | None:
    """SuperLU in symmetric mode: ``(L, d, B = P^T A P, valid)``, or None if a pivot is 0."""
    n = a.shape[0]
    try:
        lu = spla.splu(
            a,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
    except RuntimeError:
        return None
    valid = bool(np.array_equal(lu.perm_r, lu.perm_c))
    d = np.asarray(lu.U.diagonal(), dtype=float)
    lf = sp.csc_array(lu.L)
    valid = valid and bool(np.all(lf.diagonal() == 1.0)) and sp.triu(lf, k=1).nnz == 0
    pr = sp.csc_array((np.ones(n), (lu.perm_r, np.arange(n))), shape=(n, n))
    pc = sp.csc_array((np.ones(n), (np.arange(n), lu.perm_c)), shape=(n, n))
    return lf, d, sp.csc_array(pr @ a @ pc), valid


def ldl_inertia(A: Any) -> Inertia:
    r"""Inertia of the symmetric sparse matrix ``A`` via SuperLU with diagonal pivoting.

    The count is that of :math:`S = \hat L\hat D\hat L^T` exactly (Sylvester: ``L`` is
    checked to be unit lower triangular, the row and column permutations equal), and
    ``residual_bound`` is a rigorous bound on :math:`\|S - A\|_2`
    (:func:`rigorous_residual_bound`), so by Weyl every eigenvalue of ``A`` lies within it
    of the corresponding one of :math:`S`.  ``valid`` is False when a check fails.
    """
    t0 = time.perf_counter()
    a = _as_sparse(A)
    n = a.shape[0]
    got = _ldl_factors(a)
    if got is None:  # exactly singular pivot
        return Inertia(0, 1, 0, float("inf"), False, time.perf_counter() - t0, 0)
    lf, d, b, valid = got
    s = lf @ sp.diags_array(d) @ lf.T
    resid = float(spla.norm(s - b))
    abs_prod = abs(lf) @ sp.diags_array(np.abs(d)) @ abs(lf).T
    k = int(np.max(np.diff(sp.csr_array(lf).indptr)))
    nnz = int(max(abs_prod.nnz, b.nnz))
    bound = rigorous_residual_bound(
        resid, float(spla.norm(abs_prod)), k, float(np.max(np.abs(a.diagonal()))), nnz
    )
    n_neg = int(np.sum(d < 0))
    n_zero = int(np.sum(d == 0))
    return Inertia(
        n_neg, n_zero, n - n_neg - n_zero, bound, valid, time.perf_counter() - t0, int(lf.nnz)
    )


DENSE_LDL_MAX = 2000
"""Up to this size a failed sparse verification is retried with dense Bunch-Kaufman LDL^T."""


def ldl_inertia_dense(A: Any) -> Inertia:
    r"""Inertia via dense Bunch–Kaufman :math:`PAP^T = LDL^T` (``scipy.linalg.ldl``), same residual bound.

    ``D`` is block diagonal with 1x1 and 2x2 blocks, hence tridiagonal: its inertia is
    counted from ``eigvalsh_tridiagonal``.  Used as the fallback when diagonal pivoting
    suffers element growth (e.g. the star graph shifted near its leaf degree).
    """
    import scipy.linalg as sla

    t0 = time.perf_counter()
    a = _dense(A)
    a = 0.5 * (a + a.T)
    n = a.shape[0]
    lu, d, _ = sla.ldl(a, lower=True)
    resid = float(np.linalg.norm(lu @ d @ lu.T - a))
    abs_prod = np.abs(lu) @ np.abs(d) @ np.abs(lu).T
    # (L D) L^T: inner products of at most n terms of products of three factors
    bound = rigorous_residual_bound(
        resid, float(np.linalg.norm(abs_prod)), n + 1, float(np.max(np.abs(np.diag(a)))), n * n
    )
    n_neg, n_zero = _block_inertia(d)
    return Inertia(n_neg, n_zero, n - n_neg - n_zero, bound, True, time.perf_counter() - t0, n * n)


def _block_inertia(d: Array) -> tuple[int, int]:
    """Negative and zero counts of a 1x1/2x2 block-diagonal ``D``, exactly (rational signs)."""
    from fractions import Fraction

    n = d.shape[0]
    neg = zero = 0
    i = 0
    while i < n:
        if i + 1 < n and d[i + 1, i] != 0.0:
            a, b, c = (Fraction(float(x)) for x in (d[i, i], d[i + 1, i], d[i + 1, i + 1]))
            det = a * c - b * b
            if det < 0:
                neg += 1
            elif det == 0:
                zero += 1
                neg += int(a + c < 0)
                zero += int(a + c == 0)
            else:
                neg += 2 * int(a + c < 0)
            i += 2
        else:
            neg += int(d[i, i] < 0)
            zero += int(d[i, i] == 0)
            i += 1
    return neg, zero


def _verified(inert: Inertia, s: float, shift: float = 0.0) -> bool:
    """The count is trusted: valid factorisation, no zero pivot, and the rigorous residual
    bound plus the rounding of the shift itself (``fl(t +- s)``, at most ``u |shift|``,
    doubled) within the margin ``s``."""
    r = inert.residual_bound + 2.0 * UNIT_ROUNDOFF * abs(shift)
    return bool(inert.valid and inert.n_zero == 0 and r <= s)


def _attempt(
    a: sp.csc_array,
    sign: float,
    shift_of: Any,
    accept: Any,
    s0: float,
    room: float,
) -> tuple[Inertia, float] | None:
    """Factor ``sign * (a - shift_of(s) I)`` with growing margins ``s``; sparse first, then dense.

    Returns ``(inertia, s)`` for the first *verified* factorisation whose inertia
    satisfies ``accept``; ``None`` if a verified factorisation shows the opposite
    outcome or no factorisation could be verified within the room.
    """
    n = a.shape[0]
    eye = sp.eye_array(n, format="csc")
    s_first = min(s0, 0.25 * room) if room > 0 else s0
    for dense in (False, True) if n <= DENSE_LDL_MAX else (False,):
        s_try: float | None = s_first
        while s_try is not None:
            m = sign * (a - shift_of(s_try) * eye)
            inert = ldl_inertia_dense(m) if dense else ldl_inertia(m)
            if _verified(inert, s_try, shift_of(s_try)):
                return (inert, s_try) if accept(inert) else None
            s_try = _next_margin(s_try, inert, room)
    return None


def _next_margin(s_try: float, inert: Inertia, room: float) -> float | None:
    """Next rounding margin after an unverified factorisation, or None when out of room.

    Grows to twice the observed residual bound (at least 10x), and must stay below half
    the gap ``room`` between the bound asked about and the estimate (a larger shift
    would move past the eigenvalue and the inertia test could no longer succeed).
    """
    nxt = max(10.0 * s_try, 2.0 * inert.residual_bound)
    if not np.isfinite(nxt) or nxt >= 0.5 * room:
        return None
    return nxt


# --------------------------------------------------------------------------- structured path


@dataclass(frozen=True)
class SpectralCertificate:
    """Outcome of a structured eigenvalue certificate.

    ``status``: ``pass`` (bound certified), ``fail`` (bound refuted) or
    ``inconclusive``; ``t`` the bound asked about; ``estimate`` the iterative
    eigenvalue estimate; ``shift`` and ``inertia`` the factorisation(s) behind the verdict.
    """

    status: Status
    t: float
    estimate: float | None
    shift: float
    rounding_margin: float
    inertia: Inertia
    seconds: float

    @property
    def margin(self) -> float:
        """Relative gap between the estimate and the bound (positive = room)."""
        if self.estimate is None:
            return float("nan")
        return (self.estimate - self.t) / max(abs(self.estimate), 1e-300)


def _rounding_margin(a: sp.csc_array) -> float:
    # Starting rounding margin: ~5e4 x the unit round-off times the matrix scale; raised
    # adaptively (:func:`_next_margin`) when the observed residual bound is larger.
    scale = float(abs(a).sum(axis=1).max()) if a.nnz else 1.0
    return 1e-11 * max(scale, 1.0)


def certify_lambda2(
    L: Any,
    t: float | None = None,
    *,
    rel_margin: float = DEFAULT_REL_MARGIN,
    rounding_margin: float | None = None,
) -> SpectralCertificate:
    r"""Certify (or refute) :math:`\lambda_2(L) \ge t` without an SDP (structured path).

    Parameters
    ----------
    L : sparse or array (n, n)
        Graph Laplacian (symmetric, rows summing to zero, non-negative weights).
    t : float, optional
        Bound to certify.  Default: the iterative estimate
        :func:`hyswarm.graphs.lambda2` times ``1 - rel_margin``.
    rel_margin : float, keyword-only
        Relative gap left below the estimate when ``t`` is not given.
    rounding_margin : float, keyword-only
        Starting shift ``s`` of the module docstring (default ``1e-11 * max(1, ||L||_inf)``,
        raised to twice the observed residual bound while it stays below half the gap
        to the estimate); the residual bound of the factorisation must not exceed it.

    Returns
    -------
    SpectralCertificate
        ``pass``: :math:`\lambda_2 > t` certified; ``fail``: :math:`\lambda_2 < t`
        certified; ``inconclusive`` otherwise (t within the rounding margin of
        :math:`\lambda_2`, or a factorisation that could not be verified).
    """
    t0 = time.perf_counter()
    a = _as_sparse(L)
    n = a.shape[0]
    estimate = _lambda2_estimate(a)
    if t is None:
        t = estimate * (1.0 - rel_margin)
    s = _rounding_margin(a) if rounding_margin is None else float(rounding_margin)
    if t <= 0:
        # lambda_2 >= 0 >= t for every Laplacian: symmetric, non-positive off-diagonal,
        # zero row sums => diagonally dominant with non-negative diagonal => PSD.  The
        # structure is checked exactly (up to round-off in the row sums); no factorisation.
        coo = sp.coo_array(a)
        off = coo.row != coo.col
        sym_ok = abs(a - a.T).max() == 0 if a.nnz else True
        rows = np.abs(np.asarray(a.sum(axis=1)).ravel())
        scale = float(abs(a).sum(axis=1).max()) if a.nnz else 1.0
        lap_ok = bool(sym_ok and np.all(coo.data[off] <= 0) and np.all(rows <= 1e-12 * scale))
        inert = Inertia(0, 0, n, 0.0, lap_ok, 0.0, 0)
        status: Status = "pass" if lap_ok else "inconclusive"
        return SpectralCertificate(
            status, float(t), estimate, 0.0, 0.0, inert, time.perf_counter() - t0
        )
    room = estimate - t if np.isfinite(estimate) else 0.0
    got = _attempt(a, 1.0, lambda m: t + m, lambda i: i.n_neg == 1, s, room)
    if got is not None:
        return SpectralCertificate(
            "pass", float(t), estimate, t + got[1], got[1], got[0], time.perf_counter() - t0
        )
    got = _attempt(a, 1.0, lambda m: t - m, lambda i: i.n_neg >= 2, s, -room)
    if got is not None:
        return SpectralCertificate(
            "fail", float(t), estimate, t - got[1], got[1], got[0], time.perf_counter() - t0
        )
    last = ldl_inertia(a - (t + s) * sp.eye_array(n, format="csc"))
    return SpectralCertificate(
        "inconclusive", float(t), estimate, t + s, s, last, time.perf_counter() - t0
    )


def _lambda2_estimate(a: sp.csc_array) -> float:
    """:func:`hyswarm.graphs.lambda2` for a Laplacian; for a symmetric matrix with a positive
    off-diagonal (not a Laplacian: graphs.lambda2 refuses it) its dense second eigenvalue, which
    the certificate then bounds (or, for ``t <= 0``, calls inconclusive)."""
    from ..graphs import lambda2 as _graphs_lambda2

    coo = sp.coo_array(a)
    if np.any(coo.data[coo.row != coo.col] > 0):
        return _lambda2_dense(a) if a.shape[0] <= 500 else float("nan")
    return float(_graphs_lambda2(sp.csr_array(a)))


def _lambda_max_estimate(a: sp.csc_array) -> float:
    from ..graphs import lambda_max as _graphs_lambda_max

    return float(_graphs_lambda_max(sp.csr_array(a)))


def lambda_max_degree_bound(L: Any) -> float:
    r"""Anderson–Morley bound :math:`\lambda_{max}(L) \le \max_{(i,j)\in E}(d_i + d_j)` (unit weights).

    For weighted Laplacians the weighted degrees are used (the bound still holds:
    :math:`\lambda_{max} \le \max_{i \sim j} (d_i + d_j)` for non-negative weights).
    Returns ``0`` for an edgeless graph.
    """
    a = sp.coo_array(_as_sparse(L))
    deg = a.diagonal()
    off = a.row != a.col
    if not np.any(off):
        return 0.0
    return float(np.max(deg[a.row[off]] + deg[a.col[off]]))


def certify_lambda_max(
    L: Any,
    t: float | None = None,
    *,
    rel_margin: float = DEFAULT_REL_MARGIN,
    rounding_margin: float | None = None,
) -> SpectralCertificate:
    r"""Certify (or refute) :math:`\lambda_{max}(L) \le t` by the inertia of :math:`tI - L`.

    ``pass`` if every pivot of :math:`(t - s)I - L` is positive with residual bound
    :math:`\le s` (then :math:`\lambda_{max} < t`); ``fail`` if :math:`(t+s)I - L` has a
    negative pivot (then :math:`\lambda_{max} > t`).  Default ``t``: the iterative
    estimate times ``1 + rel_margin``.
    """
    t0 = time.perf_counter()
    a = _as_sparse(L)
    estimate = _lambda_max_estimate(a)
    if t is None:
        t = estimate * (1.0 + rel_margin)
    s = _rounding_margin(a) if rounding_margin is None else float(rounding_margin)
    room = t - estimate if np.isfinite(estimate) else 0.0
    got = _attempt(a, -1.0, lambda m: t - m, lambda i: i.n_neg == 0, s, room)
    if got is not None:
        return SpectralCertificate(
            "pass", float(t), estimate, t - got[1], got[1], got[0], time.perf_counter() - t0
        )
    got = _attempt(a, -1.0, lambda m: t + m, lambda i: i.n_neg >= 1, s, -room)
    if got is not None:
        return SpectralCertificate(
            "fail", float(t), estimate, t + got[1], got[1], got[0], time.perf_counter() - t0
        )
    n = a.shape[0]
    last = ldl_inertia((t - s) * sp.eye_array(n, format="csc") - a)
    return SpectralCertificate(
        "inconclusive", float(t), estimate, t - s, s, last, time.perf_counter() - t0
    )


# --------------------------------------------------------------------------- exact inertia

EXACT_INERTIA_MAX = 60
"""Up to this many nodes an integer-weighted Laplacian's bound is re-proved in exact rationals."""


def integer_laplacian(L: Any) -> list[list[int]] | None:
    """``L`` as a dense list of Python ints when every entry is an integer, else ``None``."""
    a = _dense(L)
    if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)) or np.max(np.abs(a)) > 2**52:
        return None
    return [[int(x) for x in row] for row in a]


def exact_lambda2_bound(L: Any, t: float) -> tuple[Any, bool] | None:
    r"""Prove :math:`\lambda_2(L) > \tau` exactly for a rational :math:`\tau \le t`.

    ``tau`` is a simple rational at most ``t`` (denominator <= 10^6); the proof is the exact
    inertia of :math:`L - \tau I`: one negative eigenvalue and no zero one (module
    docstring).  Returns ``(tau, proved)``, or ``None`` when ``L`` is not integer-valued or
    too large for exact arithmetic (``EXACT_INERTIA_MAX``).
    """
    from ..rigorous.exact import inertia, inertia_integer_scaled, rational_below

    n = _dense(L).shape[0] if not sp.issparse(L) else L.shape[0]
    if n > EXACT_INERTIA_MAX or t <= 0:
        return None
    li = integer_laplacian(L)
    if li is None:
        return None
    tau = rational_below(t)
    if tau <= 0:
        return None
    fast = inertia_integer_scaled(li, tau.numerator, tau.denominator)
    if fast is None:  # a zero leading minor: elimination with pivoting in rationals
        a = [[li[i][j] - (tau if i == j else 0) for j in range(n)] for i in range(n)]
        fast = inertia(a)
    neg, zero, _ = fast
    return tau, bool(neg == 1 and zero == 0)


def _laplacian_certificate(kind: str, L: Any, tau: Any) -> dict[str, Any]:
    li = integer_laplacian(L)
    assert li is not None
    claim = {"lambda2": "lambda2(L) > tau: L - tau I has inertia (1, 0, n-1)",
             "lambda_max": "lambda_max(L) < tau: tau I - L is positive definite"}[kind]  # fmt: skip
    return {"kind": kind, "claim": claim,
            "data": {"L": [[str(x) for x in r] for r in li], "tau": str(tau)}}  # fmt: skip


def exact_lambda_max_bound(L: Any, t: float) -> tuple[Any, bool] | None:
    r"""Prove :math:`\lambda_{max}(L) < \tau` exactly for a rational :math:`\tau \ge t`
    (small integer Laplacians): :math:`\tau I - L \succ 0` by exact :math:`LDL^T`."""
    from fractions import Fraction

    from ..rigorous.exact import inertia_integer_scaled, ldl_psd

    n = L.shape[0]
    if n > EXACT_INERTIA_MAX or t <= 0:
        return None
    li = integer_laplacian(L)
    if li is None:
        return None
    tau = -rational_below_neg(t)
    # tau I - L > 0  <=>  inertia of (-L) - (-tau) I is (0, 0, n)
    neg_l = [[-x for x in row] for row in li]
    fast = inertia_integer_scaled(neg_l, -tau.numerator, tau.denominator)
    if fast is not None:
        return tau, fast == (0, 0, n)
    a = [[(tau if i == j else Fraction(0)) - li[i][j] for j in range(n)] for i in range(n)]
    return tau, ldl_psd(a).definite


def rational_below_neg(t: float) -> Any:
    from ..rigorous.exact import rational_below

    return rational_below(-t)


def _float_above(q: Any) -> float:
    import math

    f = float(q)
    return f if f >= q else math.nextafter(f, math.inf)


def _float_below(q: Any) -> float:
    import math

    f = float(q)
    return f if f <= q else math.nextafter(f, -math.inf)


# --------------------------------------------------------------------------- checks


def lambda2_check(
    L: Any,
    t: float | None = None,
    *,
    method: str = "structured",
    id: str = "spectral.lambda2",
    rel_margin: float = DEFAULT_REL_MARGIN,
) -> Check:
    r"""A :class:`~hyswarm.verdict.Check` that :math:`\lambda_2(L) \ge t` (connectivity, section 4).

    ``method``: ``"structured"`` (inertia count, any n), ``"subspace"`` or ``"direct"`` (SDPs).
    With ``t=None`` the check certifies the largest bound it can (the estimate less
    ``rel_margin``), and the margin is that bound (so ``pass`` means connected with
    :math:`\lambda_2 >` margin).  With ``t`` given the margin is ``lambda2_estimate - t``.
    """
    if method == "structured":
        n = L.shape[0]
        if n > DENSE_LDL_MAX and rel_margin < LARGE_REL_MARGIN:
            # no dense fallback: pivots grow like 1/(lambda2 - tau) next to the eigenvalue, so
            # leave room for the rounding margin at the first try (one factorisation ~ 1 s)
            rel_margin = LARGE_REL_MARGIN
        c = certify_lambda2(L, t, rel_margin=rel_margin)
        if t is None:
            # the bound asked about comes from an iterative estimate; if that estimate is
            # too high the refutation says nothing about connectivity: retry lower bounds
            for _ in range(RETRY_LOWER):
                if c.status == "pass" or c.t <= 0:
                    break
                c = certify_lambda2(L, c.t / 16.0)
            if c.status == "fail" and c.t > 0:
                c = replace(c, status="inconclusive")
        # a verified count is rigorous: exact inertia of L^ D^ L^T plus a proved residual bound
        evidence = "interval" if c.status in ("pass", "fail") else "floating-point"
        exact_note = ""
        cert = None
        if c.status == "pass" and c.t > 0:
            ex = exact_lambda2_bound(L, c.t)
            if ex is not None and ex[1]:
                c = replace(c, t=_float_below(ex[0]))
                evidence = "exact"
                cert = _laplacian_certificate("lambda2", L, ex[0])
                exact_note = f"; proved exactly: inertia of L - ({ex[0]}) I is (1, 0, n-1)"
        comb = 0.0
        if t is None and c.status != "pass":
            from ..graphs import lambda2_lower_bound

            comb = lambda2_lower_bound(sp.csr_array(_as_sparse(L)))
        if comb > 0:
            # connected (decided on the edge set) but lambda2 is below what floating point
            # resolves: the combinatorial bound w_min * 2(1 - cos(pi/n)) is still a proof
            c = replace(c, status="pass", t=comb)
            evidence = "interval"
            exact_note = (
                f"; below floating-point resolution: connected (edge set) and lambda2 >= "
                f"{comb:.3e} = w_min * 2(1 - cos(pi/n)) (Fiedler; ball arithmetic)"
            )
        margin = c.t if t is None else (c.estimate or 0.0) - c.t
        status = c.status
        if comb > 0:
            detail = f"lambda2 >= {c.t:.6g} proved{exact_note}"
        elif t is None and c.t <= 0:
            status = "fail"  # the graph is disconnected: nothing positive to certify
            detail = "graph is disconnected (lambda2 = 0)"
        else:
            word = {"pass": "certified", "fail": "refuted", "inconclusive": "not certified"}
            detail = (
                f"lambda2 >= {c.t:.6g} {word[c.status]} by LDL^T inertia of L - {c.shift:.6g} I "
                f"(residual bound {c.inertia.residual_bound:.2e} <= margin {c.rounding_margin:.1e}: "
                f"{c.inertia.residual_bound <= c.rounding_margin}); estimate {c.estimate:.6g}"
                f"{exact_note}"
            )
        if status == "fail":
            evidence = "exact"  # disconnected: decided combinatorially on the edge set
        chk = make_check(
            id,
            "algebraic connectivity lambda2(L) >= t (structured path)",
            status,
            margin,
            detail,
            t=c.t,
            estimate=c.estimate,
            shift=c.shift,
            n_negative_pivots=c.inertia.n_neg,
            residual_bound=c.inertia.residual_bound,
            seconds=c.seconds,
        )
        if cert is not None:
            chk.data["certificate"] = cert
        return replace(chk, evidence=evidence)  # type: ignore[arg-type]
    if method not in ("subspace", "direct"):
        raise ValueError(f"method: expected 'structured', 'subspace' or 'direct', got {method!r}")
    res = lambda2_sdp_subspace(L) if method == "subspace" else lambda2_sdp_direct(L)
    if res.t is None or res.margin is None:
        return make_check(
            id,
            f"lambda2(L) >= t ({method} SDP)",
            "inconclusive",
            None,
            f"solver status {res.info.status}",
            solver=res.info,
        )
    target = res.t * (1.0 - rel_margin) if t is None else float(t)
    # re-check: smallest eigenvalue of the constraint matrix at the *requested* bound
    a = _dense(L)
    n = a.shape[0]
    if method == "subspace":
        q = orthonormal_complement(n)
        recheck = float(np.linalg.eigvalsh(q.T @ a @ q)[0] - target)
    else:
        recheck = float(np.linalg.eigvalsh(a - target * (np.eye(n) - 1.0 / n))[0])
    status = classify(res.info, recheck)
    if t is not None and res.info.ok and res.t < t and recheck < -1e-6 * max(1.0, abs(t)):
        status = "fail"
    return make_check(
        id,
        f"lambda2(L) >= t ({method} SDP)",
        status,
        recheck,
        f"solver {res.info.status}, t_sdp={res.t:.6g}, numpy re-check margin {recheck:.3e}",
        solver=res.info,
        t_sdp=res.t,
    )


def lambda_max_check(L: Any, t: float, *, id: str = "spectral.lambda_max") -> Check:
    r"""Check :math:`\lambda_{max}(L) \le t` (structured inertia path); margin ``t - estimate``."""
    c = certify_lambda_max(L, t)
    evidence = "interval" if c.status in ("pass", "fail") else "floating-point"
    cert = None
    if c.status == "pass":
        ex = exact_lambda_max_bound(_as_sparse(L), c.t)
        if ex is not None and ex[1]:
            c = replace(c, t=_float_above(ex[0]))
            evidence = "exact"
            cert = _laplacian_certificate("lambda_max", L, ex[0])
    chk = make_check(
        id,
        "largest Laplacian eigenvalue lambda_max(L) <= t",
        c.status,
        c.t - (c.estimate or 0.0),
        f"lambda_max <= {c.t:.6g}: {c.status} by LDL^T inertia of {c.shift:.6g} I - L; "
        f"estimate {c.estimate:.6g}, Anderson-Morley bound {lambda_max_degree_bound(L):.6g}",
        estimate=c.estimate,
        residual_bound=c.inertia.residual_bound,
    )
    if cert is not None:
        chk.data["certificate"] = cert
    return replace(chk, evidence=evidence)  # type: ignore[arg-type]
