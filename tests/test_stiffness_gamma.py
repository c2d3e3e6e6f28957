"""``stiffness.rate_bound`` refuses a Γ that is not positive definite (it fell back to Γ^(1/2)
= I, which bounds the Γ coupling ``|DφᵀΓ|`` by ``|Dφ|``: too small for a large Γ)."""

from __future__ import annotations

import numpy as np
import pytest

from hyswarm.stiffness import rate_bound

P = np.array([[1.0, 2.0], [-1.0, 0.5], [0.0, -1.0]])


@pytest.mark.parametrize("last", [-1e-9, 0.0, -5.0])
def test_rate_bound_refuses_gamma_not_positive_definite(last: float) -> None:
    G = np.diag([1e4, 1e4, 1e4, 1e4, last])
    with pytest.raises(ValueError, match="gains.Gamma"):
        rate_bound(P, np.eye(2), G)


def test_rate_bound_for_large_gamma_exceeds_the_identity_scaling() -> None:
    # the positive-definite neighbour of the case above: its bound is of the order of Γ's
    # coupling, far above what the identity scaling (|Dφ|, about 4 here) would give
    G = np.diag([1e4, 1e4, 1e4, 1e4, 1e-9])
    rho = float(rate_bound(P, np.eye(2), G)[0])
    J = np.array([[1, 0], [0, 1], [2, 0], [2, 1], [0, 4.0]])  # Dφ at (1, 2)
    assert rho >= np.linalg.norm(J.T @ G @ J, 2) ** 0.5 * 0.99
