"""``stiffness.rate_bound`` refuses an indefinite Γ (it fell back to Γ^(1/2) = I, which bounds
the Γ coupling ``|DφᵀΓ|`` by ``|Dφ|``: too small for a large Γ); a singular PSD Γ gets the
limit of the positive-definite bounds."""

from __future__ import annotations

import numpy as np
import pytest

from hyswarm.stiffness import rate_bound

P = np.array([[1.0, 2.0], [-1.0, 0.5], [0.0, -1.0]])


@pytest.mark.parametrize("last", [-1e-6, -5.0])
def test_rate_bound_refuses_an_indefinite_gamma(last: float) -> None:
    G = np.diag([1e4, 1e4, 1e4, 1e4, last])
    with pytest.raises(ValueError, match="gains.Gamma"):
        rate_bound(P, np.eye(2), G)


@pytest.mark.parametrize("kind", ["pi", "dynamic", "ramp"])
def test_singular_gamma_gets_the_limit_of_positive_definite_bounds(kind: str) -> None:
    v = np.array([[0.3, -0.2], [1.0, 0.5], [0.0, 2.0]])
    kw = {"v": v, "kind": kind, "gamma": 0.4, "alpha": 1.5, "lam_max": 3.0}
    G = np.diag([1e4, 1e4, 3.0, 0.0, 0.0])
    rho0 = float(rate_bound(P, np.eye(2), G, **kw)[0])
    rho_eps = float(rate_bound(P, np.eye(2), G + 1e-10 * np.eye(5), **kw)[0])
    np.testing.assert_allclose(rho0, rho_eps, rtol=1e-6)
    # the identity in place of Γ^(1/2) (the old fallback) gives a bound far below: Γ = 1e4
    rho_id = float(rate_bound(P, np.eye(2), np.eye(5), **kw)[0])
    assert rho0 > 10 * rho_id
