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
