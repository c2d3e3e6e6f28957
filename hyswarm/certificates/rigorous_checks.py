r"""Exact re-checks of certificate matrices (rational arithmetic, :mod:`hyswarm.rigorous.exact`).

Every function here rebuilds a certificate matrix **from the configuration's numbers**
(floats converted exactly to rationals) and the solver's answer (rounded to rationals), and
decides its sign by exact :math:`LDL^T`.  A pass from here is a proof about those numbers
(evidence ``exact``), or, where a matrix had to be computed in floating point first, about
every matrix within a stated allowance of the computed one (evidence ``interval``).

Evidence order: ``exact`` > ``interval`` > ``floating-point`` > ``sampled`` > ``simulation``;
a chain of arguments has the evidence of its weakest link (:func:`weakest`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from ..rigorous.exact import LDL, decimal_fraction, fraction, ldl_psd, matrix  # noqa: F401

__all__ = [
    "ALLOWANCE_REL",
    "EVIDENCE_ORDER",
    "covariance_exact",
    "lyapunov_exact",
    "psi_certificate",
    "PsiExact",
    "psi_matrix_exact",
    "psi_exact",
    "weakest",
]

EVIDENCE_ORDER = ("exact", "interval", "floating-point", "sampled", "simulation")


def weakest(evidence: Iterable[str]) -> str:
    """The weakest evidence of a chain (``exact`` for an empty chain)."""
    ev = list(evidence)
    return max(ev, key=EVIDENCE_ORDER.index) if ev else "exact"


def _distinct_rational(stack: Any) -> list[list[list[Fraction]]]:
    a = np.asarray(stack, dtype=float)
    if a.ndim == 2:
        a = a[None]
    flat = np.unique(a.reshape(a.shape[0], -1), axis=0).reshape(-1, *a.shape[1:])
    return [matrix(m, decimal=True) for m in flat]


def psi_matrix_exact(
    Delta: Sequence[Sequence[Fraction]],
    Gamma: Sequence[Sequence[Fraction]],
    nu: Fraction,
    lam2: Fraction,
    eps: Fraction,
) -> list[list[Fraction]]:
    """:math:`Q_i` in exact rationals: :func:`hyswarm.rigorous.certificate.psi_matrix`."""
    from ..rigorous.certificate import psi_matrix

    return psi_matrix([list(r) for r in Delta], [list(r) for r in Gamma], nu, lam2, eps)


@dataclass(frozen=True)
class PsiExact:
    """Outcome of the exact re-check of :math:`Q_i(\\nu, \\epsilon) \\succeq 0`.

    ``status``: ``"psd"`` (every distinct :math:`Q_i` PSD at ``eps``, a proof),
    ``"eps0"`` (PSD only at :math:`\\epsilon = 0`: :math:`\\dot\\Psi \\le 0` but not (19)),
    ``"not_psd"`` (some :math:`Q_i` is not PSD even at :math:`\\epsilon = 0`: the LMI is
    refuted exactly; (19) itself may still hold, the LMI being only sufficient),
    ``"not_symmetric"`` (Γ not exactly symmetric: the derivation does not apply as stated).
    ``factors``: the exact factorisations (one per distinct Δ_i) behind ``"psd"``;
    ``witness``: for ``"not_psd"``, a rational vector with :math:`x^TQx < 0`.
    """

    status: str
    eps: Fraction | None
    lam2: Fraction
    nu: Fraction
    deltas: list[list[list[Fraction]]]
    gamma: list[list[Fraction]]
    factors: list[LDL] = field(default_factory=list)
    witness: list[Fraction] | None = None
    agent_block: int | None = None
    P: list[list[Fraction]] | None = None
    """The weight of Ψ_P when given (then ``eps`` is η of Q_i(P, η)); ``None``: the paper's Ψ."""

    @property
    def proved(self) -> bool:
        return self.status == "psd"


def _positive_fractions(values: Any) -> list[Fraction]:
    """The positive ones of ``values`` (None and unreadable skipped) as fractions, each
    rounded to a denominator of at most 1e12 (the exact value where that rounds to 0)."""
    out: list[Fraction] = []
    for e in values:
        if e is None:
            continue
        try:
            eq = fraction(e)
        except ValueError:
            continue
        if eq > 0:
            out.append(eq.limit_denominator(10**12) or eq)
    return out


def psi_exact(
    Delta: Any,
    Gamma: Any,
    nu: float,
    lam2: float | Fraction,
    *,
    eps_candidates: Sequence[float | Fraction | None] = (),
    P: Any = None,
) -> PsiExact:
    r"""Decide :math:`Q_i(\nu,\epsilon) \succeq 0` exactly for the distinct Δ_i of the config.

    Δ, Γ and ν are read as the decimals the configuration wrote
    (:func:`~hyswarm.rigorous.exact.decimal_fraction`: ``Gamma = 1.1, nu = 0.1`` gives
    :math:`M = 0` exactly); ``lam2`` (a computed bound) is taken at its exact binary value.

    ``lam2`` must be a certified lower bound on :math:`\lambda_2` (monotonicity makes that
    sound).  ``eps_candidates`` are tried in order (the solver's value first); then
    :math:`\epsilon = 10^{-6}\cdot 2(1+\nu)\lambda_2/\nu` (near the weakest form); finally
    :math:`\epsilon = 0` to tell "holds only with ε = 0" from "refuted".
    Since :math:`Q_i` decreases in :math:`\epsilon`, a failure at the smallest candidate
    ε > 0 tried does not exclude smaller ones: such a case is reported as ``"eps0"`` only
    when :math:`\epsilon = 0` passes, and the caller must not call it a proof of (19).

    With ``P`` (the weight of Ψ_P, read as the decimals written) the matrix is
    :math:`Q_i(P,\eta)` and the candidates are values of :math:`\eta`
    (:func:`_psi_exact_weighted`).
    """
    deltas = _distinct_rational(Delta)
    g = matrix(np.asarray(Gamma, dtype=float), decimal=True)
    nu_q, lam_q = decimal_fraction(nu), fraction(lam2)
    n = len(g)
    if any(g[i][j] != g[j][i] for i in range(n) for j in range(i)):
        return PsiExact("not_symmetric", None, lam_q, nu_q, deltas, g)
    if P is not None:
        return _psi_exact_weighted(deltas, g, P, nu_q, lam_q, eps_candidates)
    cands = _positive_fractions(eps_candidates)
    if nu_q > 0 and lam_q > 0:
        cands.append(Fraction(1, 10**6) * 2 * (1 + nu_q) * lam_q / nu_q)
    for eq in [*cands, Fraction(0)]:
        if eq > 0 and 2 * (1 + nu_q) * lam_q - nu_q * eq <= 0:
            continue
        facs: list[LDL] = []
        bad = None
        for k, d in enumerate(deltas):
            res = ldl_psd(psi_matrix_exact(d, g, nu_q, lam_q, eq))
            if not res.psd:
                bad = (k, res)
                break
            facs.append(res)
        if bad is None:
            return PsiExact("psd" if eq > 0 else "eps0", eq, lam_q, nu_q, deltas, g, facs)
        if eq == 0:
            return PsiExact(
                "not_psd", eq, lam_q, nu_q, deltas, g, witness=bad[1].witness, agent_block=bad[0]
            )
    raise AssertionError("unreachable")  # pragma: no cover


def _psi_exact_weighted(
    deltas: list[list[list[Fraction]]],
    g: list[list[Fraction]],
    P: Any,
    nu_q: Fraction,
    lam_q: Fraction,
    eta_candidates: Sequence[float | Fraction | None],
) -> PsiExact:
    r""":math:`Q_i(P,\eta) \succeq 0` exactly; η candidates in order, then
    :math:`10^{-6}\cdot 2\lambda_2\min_k P_{kk}`, then 0."""
    from ..rigorous.certificate import psi_matrix_weighted

    pq = matrix(np.asarray(P, dtype=float), decimal=True)
    n = len(pq)
    if any(pq[i][j] != pq[j][i] for i in range(n) for j in range(i)):
        return PsiExact("not_symmetric", None, lam_q, nu_q, deltas, g, P=pq)
    cands = _positive_fractions(eta_candidates)
    if lam_q > 0:
        cands.append(Fraction(1, 10**6) * 2 * lam_q * min(pq[k][k] for k in range(n)))
    for eq in [*cands, Fraction(0)]:
        facs: list[LDL] = []
        bad = None
        for k, d in enumerate(deltas):
            res = ldl_psd(psi_matrix_weighted(d, g, pq, lam_q, eq))
            if not res.psd:
                bad = (k, res)
                break
            facs.append(res)
        if bad is None:
            return PsiExact("psd" if eq > 0 else "eps0", eq, lam_q, nu_q, deltas, g, facs, P=pq)
        if eq == 0:
            return PsiExact("not_psd", eq, lam_q, nu_q, deltas, g, witness=bad[1].witness,
                            agent_block=bad[0], P=pq)  # fmt: skip
    raise AssertionError("unreachable")  # pragma: no cover


def psi_certificate(ex: PsiExact) -> dict[str, Any]:
    """Portable certificate payload (``kind = "psi_decrease"``) of a proved :class:`PsiExact`."""
    from ..rigorous.certificate import factor_payload, smat

    assert ex.proved and ex.eps is not None
    if ex.P is not None:
        return {
            "kind": "psi_decrease",
            "claim": "Q_i(P, eta) >= 0 for every distinct Delta_i: Psi_P = V + sum e_i^T P e_i "
            "decreases, dPsi_P/dt <= -sum[v^T(B+B^T)v + eta|e|^2], given lambda2 >= lam2_lower",
            "data": {
                "Delta": [smat(d) for d in ex.deltas],
                "Gamma": smat(ex.gamma),
                "P": smat(ex.P),
                "nu": str(ex.nu),
                "lam2_lower": str(ex.lam2),
                "eta": str(ex.eps),
                "factors": [factor_payload(f) for f in ex.factors],
            },
        }
    return {
        "kind": "psi_decrease",
        "claim": "Q_i(nu, eps) >= 0 for every distinct Delta_i: (19) holds with this eps, "
        "given lambda2 >= lam2_lower",
        "data": {
            "Delta": [smat(d) for d in ex.deltas],
            "Gamma": smat(ex.gamma),
            "nu": str(ex.nu),
            "lam2_lower": str(ex.lam2),
            "eps": str(ex.eps),
            "factors": [factor_payload(f) for f in ex.factors],
        },
    }


def covariance_exact(f: Any, *, decimal: bool = False) -> tuple[str, dict[str, Any] | None]:
    """Exact sign of a waypoint's covariance: ``("pd" | "psd" | "not_psd", certificate)``.

    ``f`` at its exact binary value: the moments are computed from shape variables in
    floating point, and these are the numbers the reference hands the controller.
    ``decimal=True``: ``f`` as the decimals the config wrote (a waypoint given as ``f``).
    """
    from ..rigorous.certificate import _covariance, factor_payload
    from ..rigorous.exact import decimal_fraction

    conv = decimal_fraction if decimal else fraction
    fq = [conv(x) for x in np.asarray(f, dtype=float).ravel()]
    res = ldl_psd(_covariance(fq))
    if not res.psd:
        return "not_psd", None
    kind = "pd" if res.definite else "psd"
    return kind, {
        "kind": "covariance",
        "claim": "the waypoint's moments f* have a PSD covariance (realisable)",
        "data": {"f": [str(x) for x in fq], "strict": kind == "pd", "factor": factor_payload(res)},
    }


def _round_sym(p: Any, den: int | None) -> list[list[Fraction]]:
    """Symmetric rational ``P``: entries relative to ``max |P|`` rounded to denominator ``den``
    (simpler numbers), or the exact binary values (``den=None``)."""
    a = np.asarray(p, dtype=float)
    a = 0.5 * (a + a.T)
    n = a.shape[0]
    if den is None:
        return [[Fraction(float(a[i, j])) for j in range(n)] for i in range(n)]
    top = Fraction(float(np.max(np.abs(a))) or 1.0)
    q = [[(Fraction(float(a[i, j])) / top).limit_denominator(den) * top for j in range(n)]
         for i in range(n)]  # fmt: skip
    for i in range(n):
        for j in range(i):
            q[i][j] = q[j][i]
    return q


ALLOWANCE_REL = 1e-12
"""Allowance ρ = 1e-12 · max|A_k| (2-norm) for matrices built from the config in floating point:
each entry is a short formula (a few flops, |error| ≲ 10 u |value|), so 1e-12 is a wide cushion."""


def lyapunov_exact(
    P: Any,
    As: Sequence[Any],
    *,
    allowance: float | None = None,
    exact_As: Sequence[Any] | None = None,
) -> tuple[bool, dict[str, Any] | None]:
    r"""Exact re-check of a Lyapunov certificate: :math:`P \succ 0`,
        :math:`-(A_k^TP+PA_k) - 2
    ho\|P\|_1 I \succ 0` with ``P`` rounded to rationals.

        ``exact_As`` (rational matrices) when the :math:`A_k` are known exactly (then ρ = 0,
        evidence ``exact``); otherwise the float ``As`` are taken at their binary values and
        ρ = ``allowance`` (default ``ALLOWANCE_REL * max |A|`` times the dimension), evidence
        ``interval``.  Returns ``(proved, certificate payload)``.
    """
    from ..rigorous.certificate import _lyapunov_matrix, balance_exact, factor_payload, smat
    from .cqlf import _balancing

    if exact_As is not None:
        mats = [[list(r) for r in a] for a in exact_As]
        dq = [Fraction(1)] * len(mats[0])
        rho = Fraction(0)
        p_bal = np.asarray(P, dtype=float)
    else:
        arrs = [np.asarray(a, dtype=float) for a in As]
        mats = [matrix(a) for a in arrs]
        # an exact power-of-two similarity D^-1 A D puts badly scaled systems (position and
        # velocity states of a fast loop) on one scale, so the allowance can be relative
        dsc = _balancing(arrs)
        dq = [fraction(x) for x in dsc]
        bal = [a * dsc[None, :] / dsc[:, None] for a in arrs]
        big = max(float(np.max(np.abs(a))) for a in bal)
        dim = arrs[0].shape[0]
        rho = fraction(ALLOWANCE_REL * big * dim if allowance is None else allowance)
        p_bal = np.asarray(P, dtype=float) * dsc[:, None] * dsc[None, :]  # D P D
    mats_bal = [balance_exact(a, dq) for a in mats]
    for den in (10**6, 10**12, None):
        pq = _round_sym(p_bal, den)
        pf = ldl_psd(pq)
        if not pf.definite:
            continue
        facs = []
        for a in mats_bal:
            r = ldl_psd(_lyapunov_matrix(pq, a, rho))
            if not r.definite:
                break
            facs.append(r)
        else:
            return True, {
                "kind": "lyapunov",
                "claim": "P > 0 and A^T P + P A < 0 in the coordinates y = D^-1 x, for every A "
                "with ||D^-1 (A - A_k) D||_2 <= allowance",
                "data": {
                    "P": smat(pq),
                    "D": [str(x) for x in dq],
                    "allowance": str(rho),
                    "A": [smat(a) for a in mats],
                    "P_factor": factor_payload(pf),
                    "factors": [factor_payload(f) for f in facs],
                },
            }
    return False, None
