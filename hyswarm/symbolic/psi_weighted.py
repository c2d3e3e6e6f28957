r"""Ψ with a general estimator-error weight: :math:`\Psi_P = V + \sum_i e_i^TPe_i`, for every n.

The paper's (18) is :math:`P = (1+\nu)I`.  With any symmetric :math:`P \succ 0`, law (16),
estimator (17) with :math:`\gamma = 0`, constant :math:`f^*` and :math:`\sum_i e_i = 0`
(:math:`\sum_i w_i(0) = 0`), :math:`y_i = D\phi_iv_i`:

.. math:: \dot\Psi_P = -\sum_i v_i^T(B_i+B_i^T)v_i - 2\sum_i y_i^T\Delta_iy_i
          - 2e^T(L\otimes P)e + 2\sum_i e_i^T(P - \Gamma)y_i,

and, since :math:`e^T(L\otimes P)e \ge \lambda_2\sum_i e_i^TPe_i` on :math:`\sum_i e_i = 0`,
:math:`\dot\Psi_P \le -\sum_i[v_i^T(B_i+B_i^T)v_i + \eta|e_i|^2]` whenever, for every agent,

.. math:: Q_i(P,\eta) = \begin{bmatrix}2\Delta_i & -(P-\Gamma)\\ -(P-\Gamma) & 2\lambda_2P - \eta I
          \end{bmatrix} \succeq 0

(affine in :math:`(P, \eta, \Delta_i, \Gamma)`).  :math:`P = (1+\nu)I`, :math:`\eta = \nu\epsilon`
is the paper's condition; :math:`P = \Gamma` makes the cross term vanish, so :math:`\Delta = 0`
is certified for every :math:`\Gamma \succ 0` with :math:`\eta = 2\lambda_2\lambda_{min}(\Gamma)`.

Every step below is a sympy identity in generic per-agent symbols (the sum over agents is
linear, so it holds for every n) or a lemma of :mod:`.lemmas` derived for a symbolic n; no
step evaluates a graph or a float.
"""

from __future__ import annotations

import functools
from typing import Any

from .lemmas import Lemma

__all__ = ["psi_p_agent_derived", "psi_p_dot_formula", "psi_p_lemma", "q_p_block_sym"]


def q_p_block_sym(Delta: Any, Gamma: Any, P: Any, lam2: Any, eta: Any) -> Any:
    """:math:`Q_i(P,\\eta)` as an explicit sympy 10x10 matrix."""
    import sympy as sp

    K = P - Gamma
    return sp.BlockMatrix(
        [[2 * Delta, -K.T], [-K, 2 * lam2 * P - eta * sp.eye(5)]]
    ).as_explicit()


def psi_p_agent_derived(a: Any, P: Any, y: Any, *, cross_sign: int = 1) -> Any:
    """Agent i's share of the derived :math:`\\dot\\Psi_P` (general γ, moving f*, Σe free);
    ``cross_sign=-1`` flips the cross term (for the test that the derivation would catch it)."""
    M = cross_sign * (P - a.Gamma)
    d = a.f - a.fstar
    return (
        -a.v.T * (a.B + a.B.T) * a.v - 2 * y.T * a.Delta * y + 2 * a.e.T * M * y
        - 2 * a.e.T * P * a.Le - 2 * a.gamma * a.e.T * P * a.w
        - 2 * d.T * a.Gamma * a.fstar_dot - 2 * a.e.T * P * a.fdot
    )[0]  # fmt: skip


@functools.cache
def psi_p_lemma() -> Lemma:
    """Derive :math:`\\dot\\Psi_P` and the sufficient condition :math:`Q_i(P,\\eta) \\succeq 0`."""
    import sympy as sp

    from .lemmas import laplacian_lemmas
    from .models import agent_acceleration, agent_symbols, dphi_sym, estimator_error_rhs, sym_matrix

    a = agent_symbols()
    P = sym_matrix("P", 5, symmetric=True)
    J = dphi_sym(a.p)
    y = J * a.v
    # 1. chain rule, agent i's share: 2 v^T pdd + 2 (f - f*)^T Gamma (Dphi v - fsd) + 2 e^T P edot
    #    (n dXi/dt split over agents by n fdot = sum_i Dphi_i v_i); mode N of (21)
    share = (
        2 * (a.v.T * agent_acceleration("N"))[0]
        + 2 * ((a.f - a.fstar).T * a.Gamma * (y - a.fstar_dot))[0]
        + 2 * (a.e.T * P * estimator_error_rhs("pi"))[0]
    )
    rem_chain = sp.expand(share - psi_p_agent_derived(a, P, y))
    # 2. the terms that vanish under the hypotheses: gamma = 0, fsd = 0, and
    #    sum_i e_i^T P fdot = (sum_i e_i)^T P fdot = 0 (linear in e_i, sum e = 0)
    hyp = {a.gamma: 0, **{s: 0 for s in a.fstar_dot}}
    red = sp.expand(psi_p_agent_derived(a, P, y).subs(hyp) + 2 * (a.e.T * P * a.fdot)[0])
    target = sp.expand(
        (-a.v.T * (a.B + a.B.T) * a.v - 2 * y.T * a.Delta * y + 2 * a.e.T * (P - a.Gamma) * y
         - 2 * a.e.T * P * a.Le)[0]
    )  # fmt: skip
    rem_hyp = sp.expand(red - target)
    # 3. Kronecker form: with P = R^T R, e_i^T P e_j = (R e_i)^T (R e_j) (generic R), so
    #    e^T(L(x)P)e = sum_ij L_ij e_i^T P e_j = sum_k (R e)_k^T L (R e)_k, column by column; the
    #    columns of R e sum to R sum e = 0, so Courant-Fischer (symbolic n) gives >= lambda2 |Re|^2
    R = sp.Matrix(5, 5, lambda i, j: sp.Symbol(f"r_{i}{j}", real=True))
    ei = sp.Matrix(sp.symbols("ei_0:5", real=True))
    ej = sp.Matrix(sp.symbols("ej_0:5", real=True))
    rem_kron = sp.expand((ei.T * (R.T * R) * ej)[0] - sum((R * ei)[k] * (R * ej)[k] for k in range(5)))
    rem_sum = sp.expand(R * ei + R * ej - R * (ei + ej))
    lem = laplacian_lemmas()
    cf, qf = lem["laplacian.courant_fischer"], lem["laplacian.quadratic_form"]
    # 4. completion per agent: agent + W_i + z^T Q_i z = 2 lambda2 e^T P e (generic symbols)
    lam2 = sp.Symbol("lambda_2", positive=True)
    eta = sp.Symbol("eta", nonnegative=True)
    yv = sp.Matrix(sp.symbols("y_0:5", real=True))
    agent = (-a.v.T * (a.B + a.B.T) * a.v - 2 * yv.T * a.Delta * yv
             + 2 * a.e.T * (P - a.Gamma) * yv)[0]  # fmt: skip
    W = (a.v.T * (a.B + a.B.T) * a.v)[0] + eta * (a.e.T * a.e)[0]
    z = yv.col_join(a.e)
    Q = q_p_block_sym(a.Delta, a.Gamma, P, lam2, eta)
    rem_comp = sp.expand(agent + W + (z.T * Q * z)[0] - 2 * lam2 * (a.e.T * P * a.e)[0])
    # 5. specialisations: P = (1+nu) I is the paper's Q (eta = nu eps); P = Gamma has no cross term
    nu, epsv = a.nu, sp.Symbol("epsilon", positive=True)
    Mp = (1 + nu) * sp.eye(5) - a.Gamma
    Q_paper = sp.BlockMatrix(
        [[2 * a.Delta, -Mp.T], [-Mp, (2 * (1 + nu) * lam2 - nu * epsv) * sp.eye(5)]]
    ).as_explicit()
    rem_paper = sp.expand(q_p_block_sym(a.Delta, a.Gamma, (1 + nu) * sp.eye(5), lam2, nu * epsv)
                          - Q_paper)  # fmt: skip
    QG = q_p_block_sym(sp.zeros(5, 5), a.Gamma, a.Gamma, lam2, eta)
    off_zero = QG[:5, 5:] == sp.zeros(5, 5) and QG[:5, :5] == sp.zeros(5, 5)
    ok = bool(
        rem_chain == 0 and rem_hyp == 0 and rem_kron == 0 and rem_sum == sp.zeros(5, 1)
        and rem_comp == 0 and rem_paper == sp.zeros(10, 10) and off_zero and cf.ok and qf.ok
    )  # fmt: skip
    return Lemma(
        "psi_P.decrease",
        "Psi_P = V + sum_i e_i^T P e_i (P symmetric > 0), gamma = 0, constant f*, sum e = 0: "
        "dPsi_P/dt = -sum v^T(B+B^T)v - 2 sum y^T Delta y - 2 e^T(L(x)P)e + 2 sum e^T(P - Gamma)y "
        "<= -sum[v^T(B+B^T)v + eta|e|^2] if Q_i = [[2 Delta_i, -(P-Gamma)], [-(P-Gamma), "
        "2 lambda2 P - eta I]] >= 0 for every agent; every n",
        ok,
        (
            f"chain rule, agent share minus derived share (generic symbols, mode N, estimator (17)): "
            f"{rem_chain}",
            f"gamma = 0, fsd = 0, sum_i e_i^T P fdot = 0 (sum e = 0): remainder {rem_hyp}",
            f"e_i^T R^T R e_j - sum_k (R e_i)_k (R e_j)_k = {rem_kron}; R is linear so the columns of "
            f"R e sum to R sum_i e_i = 0 (remainder {0 if rem_sum == sp.zeros(5, 1) else rem_sum})",
            f"{qf.name} ({qf.ok}) and {cf.name} ({cf.ok}), symbolic n, on each column of R e: "
            "e^T(L(x)P)e >= lambda2 sum_i e_i^T P e_i",
            f"agent + W_i + z_i^T Q_i z_i - 2 lambda2 e_i^T P e_i = {rem_comp}, z_i = (y_i, e_i), so "
            "dPsi_P/dt + W = -sum z^T Q z - 2(e^T(L(x)P)e - lambda2 e^T(I(x)P)e) <= -sum z^T Q z",
            f"P = (1+nu)I, eta = nu eps gives the paper's Q_i exactly: {rem_paper == sp.zeros(10, 10)}",
            f"P = Gamma, Delta = 0: Q_i = diag(0, 2 lambda2 Gamma - eta I), cross block zero: {off_zero}",
        ),
        {
            "psidot": r"\dot\Psi_P=-\sum_iv_i^T(B_i+B_i^T)v_i-2\sum_iy_i^T\Delta_iy_i"
            r"-2e^T(L\otimes P)e+2\sum_ie_i^T(P-\Gamma)y_i",
            "condition": r"\begin{bmatrix}2\Delta_i&-(P-\Gamma)\\-(P-\Gamma)&2\lambda_2P-\eta I"
            r"\end{bmatrix}\succeq0",
        },
    )


def psi_p_dot_formula(
    p: Any, v: Any, w: Any, L: Any, *, B: Any, Delta: Any, Gamma: Any, P: Any, cross_sign: int = 1
) -> float:
    """The derived :math:`\\dot\\Psi_P` in numpy (γ = 0, constant f*, needs Σ w_i = 0, i.e.
    Σ e_i = 0): the formula that the finite-difference test checks against the vector field."""
    import numpy as np

    from ..moments import dphi, phi

    p, v, w = (np.asarray(x, dtype=float) for x in (p, v, w))
    n = p.shape[0]
    b = np.broadcast_to(np.asarray(B, dtype=float), (n, 2, 2))
    dl = np.broadcast_to(np.asarray(Delta, dtype=float), (n, 5, 5))
    g, pm = np.asarray(Gamma, dtype=float), np.asarray(P, dtype=float)
    ph = phi(p)
    e = w + ph - ph.mean(axis=0)
    y = np.einsum("nij,nj->ni", dphi(p), v)
    damp = np.einsum("ni,nij,nj->", v, b + np.swapaxes(b, -1, -2), v)
    dterm = 2.0 * np.einsum("ni,nij,nj->", y, dl, y)
    lterm = 2.0 * float(np.sum(e * ((np.asarray(L, dtype=float) @ e) @ pm.T)))
    cross = 2.0 * cross_sign * float(np.einsum("ni,ij,nj->", e, pm - g, y))
    return float(-damp - dterm - lterm + cross)
