"""Psi_P = V + sum e_i^T P e_i: symbolic derivation (every n) and a finite-difference re-check."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from hyswarm.certificates.gain_condition import psi_dot_fd
from hyswarm.symbolic.psi_weighted import psi_p_agent_derived, psi_p_dot_formula, psi_p_lemma


def test_lemma_derived_symbolically() -> None:
    lem = psi_p_lemma()
    assert lem.ok
    assert not any("False" in s for s in lem.steps)
    assert lem.steps[0].endswith(": 0") and lem.steps[1].endswith("remainder 0")


def test_wrong_cross_sign_is_caught_symbolically() -> None:
    from hyswarm.symbolic.models import (
        agent_acceleration,
        agent_symbols,
        dphi_sym,
        estimator_error_rhs,
        sym_matrix,
    )

    a = agent_symbols()
    P = sym_matrix("P", 5, symmetric=True)
    y = dphi_sym(a.p) * a.v
    share = (
        2 * (a.v.T * agent_acceleration("N"))[0]
        + 2 * ((a.f - a.fstar).T * a.Gamma * (y - a.fstar_dot))[0]
        + 2 * (a.e.T * P * estimator_error_rhs("pi"))[0]
    )
    assert sp.expand(share - psi_p_agent_derived(a, P, y)) == 0
    assert sp.expand(share - psi_p_agent_derived(a, P, y, cross_sign=-1)) != 0


def _state(rng: np.random.Generator, n: int) -> dict:
    A = np.triu((rng.uniform(size=(n, n)) < 0.6).astype(float), 1)
    A = A + A.T + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)
    L = np.diag(A.sum(1)) - A
    p = rng.normal(scale=1.5, size=(n, 2))
    v = rng.normal(size=(n, 2))
    w = rng.normal(size=(n, 5))
    w -= w.mean(axis=0)  # sum w = 0, so sum e = 0
    G = rng.normal(size=(5, 5))
    G = G @ G.T + 0.5 * np.eye(5)
    R = rng.normal(size=(5, 5))
    P = R @ R.T + 0.1 * np.eye(5)
    D = rng.normal(size=(n, 5, 5))
    D = D @ np.swapaxes(D, 1, 2)
    B = rng.normal(size=(n, 2, 2)) + 2 * np.eye(2)
    return dict(p=p, v=v, w=w, L=L, B=B, Delta=D, Gamma=G, P=P)


@pytest.mark.parametrize("seed", range(6))
def test_formula_matches_finite_difference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    s = _state(rng, 6)
    fd = psi_dot_fd(s["p"], s["v"], s["w"], f_star=rng.normal(size=5), Gamma=s["Gamma"], B=s["B"],
                    Delta=s["Delta"], L=s["L"], nu=0.0, P=s["P"], h=1e-5)  # fmt: skip
    kw = {k: s[k] for k in ("B", "Delta", "Gamma", "P")}
    fm = psi_p_dot_formula(s["p"], s["v"], s["w"], s["L"], **kw)
    wrong = psi_p_dot_formula(s["p"], s["v"], s["w"], s["L"], cross_sign=-1, **kw)
    scale = max(1.0, abs(fd))  # the size of dPsi_P/dt
    assert abs(fd - fm) <= 1e-6 * scale
    assert abs(fd - wrong) > 1e-3 * scale  # a flipped cross term is caught


def test_default_weight_is_the_papers_psi() -> None:
    rng = np.random.default_rng(9)
    s = _state(rng, 5)
    nu = 0.7
    common = dict(f_star=np.zeros(5), Gamma=s["Gamma"], B=s["B"], Delta=s["Delta"], L=s["L"])
    a = psi_dot_fd(s["p"], s["v"], s["w"], nu=nu, **common)
    b = psi_dot_fd(s["p"], s["v"], s["w"], nu=0.0, P=(1 + nu) * np.eye(5), **common)
    assert a == pytest.approx(b, rel=1e-9)


def test_p_gamma_has_no_cross_term_and_decreases() -> None:
    """P = Gamma, Delta = 0: dPsi_G/dt <= -sum v^T(B+B^T)v - 2 lambda2 lambda_min(Gamma)|e|^2."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        s = _state(rng, 5)
        G = s["Gamma"]
        lam2 = float(np.linalg.eigvalsh(s["L"])[1])
        fd = psi_dot_fd(s["p"], s["v"], s["w"], f_star=np.zeros(5), Gamma=G, B=s["B"],
                        Delta=np.zeros((5, 5, 5)), L=s["L"], nu=0.0, P=G, h=1e-5)  # fmt: skip
        e = s["w"] + (lambda ph: ph - ph.mean(0))(np.stack(
            [s["p"][:, 0], s["p"][:, 1], s["p"][:, 0] ** 2, s["p"][:, 0] * s["p"][:, 1],
             s["p"][:, 1] ** 2], -1))  # fmt: skip
        b = s["B"]
        bound = -np.einsum("ni,nij,nj->", s["v"], b + np.swapaxes(b, 1, 2), s["v"]) - 2 * lam2 * float(
            np.linalg.eigvalsh(G)[0]) * float(np.sum(e * e))  # fmt: skip
        assert fd <= bound + 1e-6 * max(1.0, abs(bound))
