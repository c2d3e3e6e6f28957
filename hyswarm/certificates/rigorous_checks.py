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

from ..rigorous.exact import LDL, decimal_fraction, fraction, ldl_psd, matrix

__all__ = [
    "EVIDENCE_ORDER",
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
    r""":math:`Q = [[2\,\mathrm{sym}\Delta, -M^T], [-M, (2(1+\nu)\lambda_2 - \nu\epsilon)I]]`,
    :math:`M = (1+\nu)I - \Gamma`, in exact rationals (the same block as
    :func:`hyswarm.symbolic.conditions.psi_condition_matrix`; a test checks they agree)."""
    n = len(Gamma)
    m = [[(1 + nu) * int(i == j) - Gamma[i][j] for j in range(n)] for i in range(n)]
    c = 2 * (1 + nu) * lam2 - nu * eps
    q = [[Fraction(0)] * (2 * n) for _ in range(2 * n)]
    for i in range(n):
        for j in range(n):
            q[i][j] = Delta[i][j] + Delta[j][i]  # 2 sym(Delta)
            q[i][n + j] = -m[j][i]
            q[n + i][j] = -m[i][j]
        q[n + i][n + i] = c
    return q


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

    @property
    def proved(self) -> bool:
        return self.status == "psd"


def psi_exact(
    Delta: Any,
    Gamma: Any,
    nu: float,
    lam2: float | Fraction,
    *,
    eps_candidates: Sequence[float | Fraction | None] = (),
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
    """
    deltas = _distinct_rational(Delta)
    g = matrix(np.asarray(Gamma, dtype=float), decimal=True)
    nu_q, lam_q = decimal_fraction(nu), fraction(lam2)
    n = len(g)
    if any(g[i][j] != g[j][i] for i in range(n) for j in range(i)):
        return PsiExact("not_symmetric", None, lam_q, nu_q, deltas, g)
    cands: list[Fraction] = []
    for e in eps_candidates:
        if e is None:
            continue
        try:
            eq = fraction(e)
        except ValueError:
            continue
        if eq > 0:
            cands.append(eq.limit_denominator(10**12) or eq)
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
