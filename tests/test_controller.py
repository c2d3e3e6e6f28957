"""Tests of hyswarm.controller: law (16), Xi (15), V/U/Psi (18), bound (19), exact Psi-dot."""

from __future__ import annotations

import numpy as np

from hyswarm import controller, moments


def _random_problem(seed: int, n: int = 6):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 2))
    v = rng.normal(size=(n, 2))
    x = rng.normal(size=(n, 5))
    fs = rng.normal(size=5)
    B = rng.normal(size=(n, 2, 2)) + 3 * np.eye(2)  # not symmetric
    M = rng.normal(size=(5, 5))
    Gamma = M @ M.T + np.eye(5)
    D = rng.normal(size=(n, 5, 5))
    Delta = np.einsum("nij,nkj->nik", D, D)
    return p, v, x, fs, B, Gamma, Delta


def _jacobian_by_hand(pi: np.ndarray) -> np.ndarray:
    x, y = pi
    return np.array([[1, 0], [0, 1], [2 * x, 0], [y, x], [0, 2 * y]], dtype=float)


def test_control_law_matches_per_agent_formula():
    p, v, x, fs, B, Gamma, Delta = _random_problem(0)
    a = controller.control_law(p, v, x, fs, B, Gamma, Delta)
    for i in range(p.shape[0]):
        Jp = _jacobian_by_hand(p[i])
        expect = -B[i] @ v[i] - Jp.T @ Delta[i] @ Jp @ v[i] - Jp.T @ Gamma @ (x[i] - fs)
        np.testing.assert_allclose(a[i], expect, rtol=1e-12, atol=1e-12)


def test_control_law_without_delta_equals_zero_delta():
    p, v, x, fs, B, Gamma, _ = _random_problem(1)
    a0 = controller.control_law(p, v, x, fs, B, Gamma, None)
    a1 = controller.control_law(p, v, x, fs, B, Gamma, np.zeros((p.shape[0], 5, 5)))
    np.testing.assert_allclose(a0, a1, rtol=0, atol=1e-15)


def test_control_law_is_the_negative_gradient_of_xi_with_exact_estimates():
    """With x_i = f(p) and v = 0, (16) is -(1/2) d(n Xi)/dp_i (the gradient law of section 5)."""
    p, _, _, fs, B, Gamma, _ = _random_problem(2)
    n = p.shape[0]
    f = moments.swarm_moments(p)
    a = controller.control_law(p, np.zeros_like(p), np.tile(f, (n, 1)), fs, B, Gamma)
    eps = 1e-6
    grad = np.zeros_like(p)
    for i in range(n):
        for k in range(2):
            dp = np.zeros_like(p)
            dp[i, k] = eps
            xp = controller.xi(moments.swarm_moments(p + dp), fs, Gamma)
            xm = controller.xi(moments.swarm_moments(p - dp), fs, Gamma)
            grad[i, k] = (xp - xm) / (2 * eps)
    # d(n Xi)/dp_i = 2 Dphi_i^T Gamma (f - f*)  =>  a_i = -(n/2) dXi/dp_i
    np.testing.assert_allclose(a, -(n / 2) * grad, rtol=1e-6, atol=1e-8)


def test_lyapunov_functions_by_definition():
    p, v, x, fs, B, Gamma, _ = _random_problem(3)
    n = p.shape[0]
    f = moments.swarm_moments(p)
    xi = float((f - fs) @ Gamma @ (f - fs))
    np.testing.assert_allclose(controller.xi(f, fs, Gamma), xi, rtol=1e-13)
    V = float(np.sum(v**2)) + n * xi
    U = float(sum(np.sum((x[i] - f) ** 2) for i in range(n)))
    np.testing.assert_allclose(controller.V_function(v, f, fs, Gamma), V, rtol=1e-13)
    np.testing.assert_allclose(controller.U_function(x, f), U, rtol=1e-13)
    np.testing.assert_allclose(controller.psi(v, x, f, fs, Gamma, 0.7), V + 1.7 * U, rtol=1e-13)
    eps = 0.3
    rhs = -sum(
        v[i] @ (B[i] + B[i].T) @ v[i] + 0.7 * eps * np.sum((x[i] - f) ** 2) for i in range(n)
    )
    np.testing.assert_allclose(controller.bound19_rhs(v, x, f, B, 0.7, eps), rhs, rtol=1e-12)


def test_lyapunov_functions_vectorise_over_time():
    rng = np.random.default_rng(4)
    v = rng.normal(size=(7, 5, 2))
    x = rng.normal(size=(7, 5, 5))
    f = rng.normal(size=(7, 5))
    fs = rng.normal(size=(7, 5))
    G = np.eye(5)
    stacked = controller.psi(v, x, f, fs, G, 1.0)
    single = [controller.psi(v[k], x[k], f[k], fs[k], G, 1.0) for k in range(7)]
    np.testing.assert_allclose(stacked, single, rtol=1e-13)


def test_psi_terms_are_psi_and_its_parts_bit_for_bit():
    """The traces' (Xi, V, U, Psi) are controller.psi's numbers, with and without gains.P."""
    rng = np.random.default_rng(6)
    v, x = rng.normal(size=(7, 5, 2)), rng.normal(size=(7, 5, 5))
    f, fs = rng.normal(size=(7, 5)), rng.normal(size=(7, 5))
    G = np.diag([1.0, 2.0, 0.5, 0.3, 0.7])
    A = rng.normal(size=(5, 5))
    for P in (None, A @ A.T + np.eye(5)):
        xi, V, U, psi = controller.psi_terms(v, x, f, fs, G, 0.4, P)
        assert np.array_equal(psi, controller.psi(v, x, f, fs, G, 0.4, P))
        assert np.array_equal(xi, controller.xi(f, fs, G))
        assert np.array_equal(V, controller.V_function(v, f, fs, G))
        assert np.array_equal(U, controller.U_function(x, f))


def test_psi_dot_matches_finite_differences_of_psi():
    """Exact Psi-dot along an arbitrary smooth trajectory vs central differences of Psi."""
    rng = np.random.default_rng(5)
    n = 4
    c = rng.normal(size=(3, n, 2))
    cx = rng.normal(size=(3, n, 5))
    cf = rng.normal(size=(2, 5))
    Gamma = np.diag([1.0, 2.0, 0.5, 0.3, 0.7])
    nu = 0.8

    def traj(t):
        p = c[0] + c[1] * t + c[2] * t**2
        v = c[1] + 2 * c[2] * t
        a = 2 * c[2]
        x = cx[0] + cx[1] * np.sin(t) + cx[2] * t**2
        xd = cx[1] * np.cos(t) + 2 * cx[2] * t
        fs = cf[0] + cf[1] * t
        return p, v, a, x, xd, fs, cf[1]

    def psi_at(t):
        p, v, _, x, _, fs, _ = traj(t)
        return float(controller.psi(v, x, moments.swarm_moments(p), fs, Gamma, nu))

    for t in (0.0, 0.4, 1.3):
        p, v, a, x, xd, fs, fsd = traj(t)
        exact = controller.psi_dot(p, v, a, x, xd, fs, fsd, Gamma, nu)
        h = 1e-5
        fd = (psi_at(t + h) - psi_at(t - h)) / (2 * h)
        # central differences: O(h^2) ~ 1e-10 relative, plus round-off ~ 1e-16 * Psi / h
        np.testing.assert_allclose(exact, fd, rtol=1e-7, atol=1e-7)
