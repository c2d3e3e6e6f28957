"""hyswarm.symbolic.conditions: the block matrix of the derived condition for (19)."""

import numpy as np
import pytest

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
