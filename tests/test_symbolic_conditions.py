"""hyswarm.symbolic.conditions: the block matrix of the derived condition for (19)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hyswarm import graphs, testing
from hyswarm.symbolic import numeric
from hyswarm.symbolic.conditions import (
    delta_lower_bound,
    psi_condition_margin,
    psi_condition_matrix,
)


def _gamma(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(5, 5))
    return A @ A.T + 0.5 * np.eye(5)


def test_blocks_follow_the_derivation() -> None:
    G, nu, lam2, eps = _gamma(0), 0.7, 1.3, 0.9
    Delta = np.diag([1.0, 2.0, 3.0, 4.0, 5.0])
    Q = psi_condition_matrix(Delta, G, nu, lam2, eps)
    M = (1 + nu) * np.eye(5) - G
    np.testing.assert_allclose(Q[:5, :5], 2 * Delta, rtol=0, atol=0)
    np.testing.assert_allclose(Q[5:, :5], -M, rtol=0, atol=0)
    np.testing.assert_allclose(Q[:5, 5:], -M.T, rtol=0, atol=0)
    np.testing.assert_allclose(Q[5:, 5:], (2 * (1 + nu) * lam2 - nu * eps) * np.eye(5), atol=1e-15)


def test_per_agent_stack_shape() -> None:
    D = np.stack([np.eye(5) * k for k in range(1, 4)])
    Q = psi_condition_matrix(D, _gamma(1), 1.0, 2.0, 4.0)
    assert Q.shape == (3, 10, 10)
    np.testing.assert_allclose(Q[2, :5, :5], 6 * np.eye(5))


@pytest.mark.parametrize("seed", range(4))
def test_schur_bound_is_the_boundary_when_eps_is_two_lambda2(seed: int) -> None:
    # eps = 2 lam2 makes the lower-right block eps*I, so Q >= 0  <=>  Delta >= M^T M / (2 eps)
    G, nu, lam2 = _gamma(seed), 0.5 + seed, 0.8
    eps = 2 * lam2
    D0 = delta_lower_bound(G, nu, eps)
    assert psi_condition_margin(D0 * 1.01 + 1e-9 * np.eye(5), G, nu, lam2, eps) >= 0
    assert psi_condition_margin(D0 * 0.99, G, nu, lam2, eps) < 0
    # at the boundary the smallest eigenvalue is zero to rounding (scale of the entries)
    assert abs(psi_condition_margin(D0, G, nu, lam2, eps)) < 1e-9 * max(1.0, np.abs(D0).max())


def test_zero_delta_only_works_when_gamma_is_one_plus_nu() -> None:
    nu, lam2, eps = 1.0, 2.0, 4.0
    assert psi_condition_margin(np.zeros((5, 5)), (1 + nu) * np.eye(5), nu, lam2, eps) >= 0
    assert psi_condition_margin(np.zeros((5, 5)), np.eye(5), nu, lam2, eps) < 0


def test_eps_too_large_breaks_the_condition() -> None:
    # the e-block 2(1+nu)lam2 - nu eps turns negative beyond eps = 2(1+nu)lam2/nu
    nu, lam2 = 1.0, 1.0
    G = (1 + nu) * np.eye(5)
    assert psi_condition_margin(np.eye(5), G, nu, lam2, 3.9) > 0
    assert psi_condition_margin(np.eye(5), G, nu, lam2, 4.1) < 0


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((4, 4)), np.zeros((5, 4))])
def test_bad_shapes_raise(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="Delta"):
        psi_condition_matrix(bad, np.eye(5), 1.0, 1.0, 1.0)


@settings(max_examples=25)
@given(
    graph=testing.connected_graphs(min_n=2, max_n=8, kinds=("erdos_renyi", "tree_plus")),
    Gamma=testing.spd_matrices(5, lo=0.1, hi=5.0),
    nu=st.floats(0.05, 5.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_condition_implies_claim_19_on_random_graphs_and_gains(graph, Gamma, nu, seed) -> None:
    """Inside the derived condition (eps = 2 lambda2, Delta = M^T M/(2 eps)), (19) holds."""
    L = graphs.laplacian(graph.edges, n=graph.n).toarray()
    lam2 = graphs.lambda2(graphs.laplacian(graph.edges, n=graph.n))
    eps = 2 * lam2
    Delta = delta_lower_bound(Gamma, nu, eps) + 1e-9 * np.eye(5)
    assert psi_condition_margin(Delta, Gamma, nu, lam2, eps) >= -1e-9
    rng = np.random.default_rng(seed)
    n = graph.n
    B = np.eye(2) + 0.3 * rng.normal(size=(2, 2))
    p, v = rng.normal(scale=3.0, size=(n, 2)), rng.normal(size=(n, 2))
    # estimate errors aligned with the cross term 2 e_i^T M y_i (the adversarial direction), at
    # several scales, plus a random part; sum_i e_i = 0
    M = (1 + nu) * np.eye(5) - Gamma
    my = np.einsum("nij,nj->ni", numeric.dphi(p), v) @ M
    f = numeric.phi(p).mean(axis=0)
    for t in (1e-3, 1e-2, 1e-1, 1.0):
        e = t * my / (4 * (1 + nu) * max(lam2, 1e-3)) + 0.01 * rng.normal(size=(n, 5))
        e -= e.mean(axis=0)
        w = e + f - numeric.phi(p)
        kw = dict(B=B, Delta=Delta, Gamma=Gamma, nu=nu, fstar=rng.normal(size=5))
        pd = numeric.psi_dot_complex_step(p, v, w, L, **kw)
        bound = numeric.claimed_bound(v, e, B=B, nu=nu, eps=eps)
        assert pd <= bound + 1e-9 * max(1.0, abs(pd), abs(bound))


# ------------------------------------------------------------------ exact threshold (issue 12.4)


def _exact_q_form(gdiag, nu, lam2, eps, delta_scale):
    """z^T Q z at the Schur minimiser e = M y / c, in exact rationals (diagonal Gamma)."""
    from fractions import Fraction as F

    nu, lam2, eps = F(nu), F(lam2), F(eps)
    m = [(1 + nu) - F(g) for g in gdiag]  # M diagonal
    c = 2 * (1 + nu) * lam2 - nu * eps
    k = max(range(5), key=lambda i: abs(m[i]))  # y = e_k, the largest |M_kk|
    delta_kk = F(delta_scale) * m[k] ** 2 / (4 * (1 + nu) * lam2)
    y, e = 1, m[k] / c
    return 2 * delta_kk * y * y - 2 * e * m[k] * y + c * e * e


@pytest.mark.parametrize("eps", ["1e-9", "0.01", "1", "7.9"])
def test_just_below_the_weakest_threshold_fails_for_every_eps(eps) -> None:
    from fractions import Fraction as F

    gdiag, nu, lam2 = [1, 2, "1/2", 3, "6/5"], "1/2", 4
    # Delta = (1 - 1e-6) M^T M / (4 (1+nu) lam2): the minimiser makes z^T Q z < 0 exactly
    assert _exact_q_form(gdiag, nu, lam2, F(eps), F(1) - F(1, 10**6)) < 0
    # and the numeric margin agrees (scale: the largest entry of Q)
    from hyswarm.symbolic.conditions import delta_threshold

    G = np.diag([float(F(g)) for g in gdiag])
    D = (1 - 1e-6) * delta_threshold(G, 0.5, 4.0)
    scale = np.abs(psi_condition_matrix(D, G, 0.5, 4.0, float(F(eps)))).max()
    assert psi_condition_margin(D, G, 0.5, 4.0, float(F(eps))) < -1e-12 * scale


def test_weakest_threshold_holds_as_eps_goes_to_zero_and_is_one_plus_nu_below_eps_2lambda2():
    from fractions import Fraction as F

    from hyswarm.symbolic.conditions import delta_threshold

    gdiag, nu, lam2 = [1, 2, "1/2", 3, "6/5"], "1/2", 4
    # at the threshold itself the minimiser value is 0 for eps = 0 (the boundary), > 0 above it
    assert _exact_q_form(gdiag, nu, lam2, 0, 1) == 0
    assert _exact_q_form(gdiag, nu, lam2, 0, F(1) + F(1, 10**6)) > 0
    G, n_, l2 = _gamma(3), 0.8, 1.7
    weak, at_2l2 = delta_threshold(G, n_, l2), delta_lower_bound(G, n_, 2 * l2)
    np.testing.assert_allclose(at_2l2, (1 + n_) * weak, rtol=1e-12)
    np.testing.assert_allclose(delta_threshold(G, n_, l2, 2 * l2), at_2l2, rtol=1e-12)
    # the eps = 2 lambda2 form is strictly more than needed: 1/(1+nu) of it passes at small eps
    scale = np.abs(psi_condition_matrix(weak, G, n_, l2, 1e-9)).max()
    assert psi_condition_margin(weak * (1 + 1e-6), G, n_, l2, 1e-9) >= -1e-12 * scale
    assert psi_condition_margin(weak * (1 + 1e-6), G, n_, l2, 2 * l2) < 0
    with pytest.raises(ValueError, match="eps"):
        delta_threshold(G, n_, l2, 2 * (1 + n_) * l2 / n_)


def test_condition_text_states_the_exact_threshold() -> None:
    from hyswarm.symbolic.obl_lyapunov import CONDITION, SWITCHED_CONDITION

    assert "M^T M/(4(1+nu) lambda2)" in CONDITION and "eps -> 0" in CONDITION
    for needle in ("Gamma > 0", "smallest algebraic connectivity over the graphs visited"):
        assert needle in SWITCHED_CONDITION and needle not in CONDITION


def test_the_certificate_reports_the_one_threshold() -> None:
    """One delta_threshold (this module's); gains.psi_decrease reports exactly its value."""
    import importlib

    from hyswarm.symbolic.conditions import delta_threshold

    gain_condition = importlib.import_module("hyswarm.certificates.gain_condition")

    assert not hasattr(gain_condition, "delta_threshold")  # no second copy
    for seed in range(3):
        G, nu, lam2 = _gamma(seed), 0.3 + seed, 0.7 + seed
        c = gain_condition.gain_condition_check(np.zeros((1, 5, 5)), G, lam2, nu=nu)
        np.testing.assert_array_equal(np.asarray(c.data["delta_threshold"]),
                                      delta_threshold(G, nu, lam2))  # fmt: skip
