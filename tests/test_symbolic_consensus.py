"""Section 4 of the audit against hyswarm's own estimators: which references leave (14) an error."""

from pathlib import Path

import numpy as np
import pytest

from hyswarm import moments
from hyswarm.consensus import run_estimator
from hyswarm.symbolic.obl_consensus import parabola_sources

README = Path(__file__).resolve().parents[1] / "README.md"
N = 4
L = N * np.eye(N) - np.ones((N, N))  # complete graph, lambda_k = 4 (fast transients)
R0 = np.array([[1.0, 0.5], [-0.5, 1.0], [-1.0, -0.25], [0.5, -1.25]])
R0 = R0 - R0.mean(axis=0)


def _signals(kind: str, c=(1.0, 0.5), beta=0.2):
    c = np.asarray(c)

    def p(t):
        return R0 + c * t if kind == "translate" else (1 + beta * t) * R0

    def pd(t):
        return np.broadcast_to(c, R0.shape) if kind == "translate" else beta * R0

    def z(t):
        return moments.phi(p(t))

    def zd(t):
        return np.einsum("nij,nj->ni", moments.dphi(p(t)), pd(t))

    def zdd(t):
        v = pd(t)
        return np.stack([0 * v[:, 0], 0 * v[:, 0], 2 * v[:, 0] ** 2, 2 * v[:, 0] * v[:, 1],
                         2 * v[:, 1] ** 2], axis=1)  # fmt: skip

    return z, zd, zdd


def test_symbolic_parabola_sources() -> None:
    par = parabola_sources()
    assert par["ok"]
    assert "r_x" not in " ".join(par["translation_zdd"])
    assert "r_x" in " ".join(par["expansion_zdd"])


@pytest.mark.parametrize("alpha", [1.5])
def test_rigid_translation_leaves_no_error_but_expansion_leaves_the_parabola_error(alpha) -> None:
    runs = {}
    for kind in ("translate", "expand"):
        z, zd, zdd = _signals(kind)
        runs[kind] = run_estimator("ramp", L, z, zd, zdd, t_end=25.0, dt=0.01, alpha=alpha)
    e_tr = runs["translate"].e[-1]
    e_ex = runs["expand"].e[-1]
    # predicted steady error of (14) for a three-pole input: L^+ zdd / alpha^2 per component
    _, _, zdd = _signals("expand")
    pred = np.linalg.pinv(L) @ zdd(0.0) / alpha**2
    scale_tr = np.abs(runs["translate"].f[-1]).max()  # size of the moments being estimated
    assert np.abs(e_tr).max() < 1e-6 * scale_tr
    assert np.abs(pred).max() > 1e-3
    # transients decay as exp(-alpha lambda t/(1+lambda)) = e^-30 by t = 25
    np.testing.assert_allclose(e_ex, pred, rtol=0, atol=1e-6 * np.abs(pred).max())
    # and the README says so (it once gave "a ramping centre's second moments" as the example)
    readme = " ".join(README.read_text().split())
    assert "ramping centre's second moments" not in readme
    assert "its t² term sits in the mean mode and the error goes to 0" in readme


def test_switching_growth_of_14_is_a_lower_bound_and_needs_dwell_times_scaled_by_one_over_alpha():
    """README: path <-> complete on 20 agents grows the disagreement of (14) by *at least* 1.70
    per period (the certificate's search; a finer search finds 1.79), for every alpha only when
    the dwell times scale as 1/alpha."""
    import scipy.linalg as sla
    import sympy as sp

    from hyswarm.certificates.estimator_lmi import (
        mode_matrix,
        switching_topology_check,
        universal_interval,
    )

    # alpha rescales time: A(kappa, alpha) = alpha T A(kappa, 1) T^-1, T = diag(1, alpha)
    a, k = sp.symbols("alpha kappa", positive=True)
    A = lambda al: sp.Matrix([[0, 1], [-(al**2) * k, -2 * al * k]])  # noqa: E731
    T = sp.diag(1, a)
    assert sp.simplify(A(a) - a * T * A(1) * T.inv()) == sp.zeros(2, 2)

    lo, hi = universal_interval(20)
    chk = switching_topology_check("ramp", lo, hi, alpha=1.0, realisable_by="path <-> complete")
    cex = chk.data["counterexample"]
    assert cex["modes"] == ["lambda_lo", "lambda_hi"]

    def rho(alpha, ti, tj):
        m = sla.expm(mode_matrix("ramp", hi, alpha=alpha) * tj) @ sla.expm(
            mode_matrix("ramp", lo, alpha=alpha) * ti
        )
        return float(np.abs(np.linalg.eigvals(m)).max())

    r1 = rho(1.0, cex["tau_i"], cex["tau_j"])
    assert r1 == pytest.approx(cex["rho"], rel=1e-9) and 1.69 < r1 < 1.71
    assert rho(1.0, 11.25, 1.05) > 1.79  # a finer search: 1.70 is only a lower bound
    for alpha in (0.5, 2.0):
        # dwell times scaled by 1/alpha: the same growth per period ...
        assert rho(alpha, cex["tau_i"] / alpha, cex["tau_j"] / alpha) == pytest.approx(r1, rel=1e-9)
        # ... but the same dwell times with another alpha decay: not "whatever alpha"
        assert rho(alpha, cex["tau_i"], cex["tau_j"]) < 1.0
    readme = " ".join(README.read_text().split())
    assert "whatever α" not in readme
    assert "by at least 1.70 per period" in readme and "dwell times scale as 1/α" in readme
