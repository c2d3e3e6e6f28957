"""Tests of hyswarm.moments against section 3 of the paper.

Each printed equation is checked against an independent computation from the
agents' positions, never against itself.  Tolerances: the round trips are
exact up to floating-point cancellation in ``M2x - mu_x**2``, so they scale
with ``1 + |mu|**2``.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hyswarm import moments as m

finite = st.floats(-20, 20, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-3, 20, allow_nan=False, allow_infinity=False)
angle = st.floats(-math.pi / 2, math.pi / 2, allow_nan=False)


def swarm_with_shape(mu, theta, a1, a2, n=8, seed=0):
    """Agents whose relative coordinates have exactly second moments a1, a2, zero cross moment."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n, 2))
    z -= z.mean(axis=0)
    # whiten: exact identity covariance
    c = z.T @ z / n
    w = np.linalg.cholesky(np.linalg.inv(c))
    z = z @ w
    rel = z * np.sqrt([a1, a2])
    c, s = math.cos(theta), math.sin(theta)
    r = np.array([[c, -s], [s, c]])
    return np.asarray(mu) + rel @ r.T


def test_phi_and_jacobian_against_finite_differences():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(6, 2))
    h = 1e-6
    num = np.stack([(m.phi(p + h * e) - m.phi(p - h * e)) / (2 * h) for e in np.eye(2)], axis=-1)
    np.testing.assert_allclose(m.dphi(p), num, atol=1e-8)
    assert m.phi(p).shape == (6, 5)
    np.testing.assert_allclose(m.phi(p)[:, 3], p[:, 0] * p[:, 1])


def test_phi_ddot_matches_second_difference_along_a_trajectory():
    # p(t) = p0 + v0 t + a t^2 / 2 : exact second derivative of phi by central differences
    rng = np.random.default_rng(2)
    p0, v0, a = rng.normal(size=(3, 5, 2))
    h = 1e-4

    def traj(t):
        return p0 + v0 * t + 0.5 * a * t * t

    num = (m.phi(traj(h)) - 2 * m.phi(traj(0.0)) + m.phi(traj(-h))) / h**2
    np.testing.assert_allclose(m.phi_ddot(p0, v0, a), num, atol=1e-5)


def test_swarm_moments_equation_3():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(11, 2))
    f = m.swarm_moments(p)
    np.testing.assert_allclose(
        f,
        [
            p[:, 0].mean(),
            p[:, 1].mean(),
            (p[:, 0] ** 2).mean(),
            (p[:, 0] * p[:, 1]).mean(),
            (p[:, 1] ** 2).mean(),
        ],
    )


@settings(max_examples=200, deadline=None)
@given(mx=finite, my=finite, theta=angle, a1=positive, a2=positive)
def test_equation_9_against_agents_built_with_that_shape(mx, my, theta, a1, a2):
    p = swarm_with_shape([mx, my], theta, a1, a2)
    f_agents = m.swarm_moments(p)
    f9 = m.moments_from_shape([mx, my], theta, a1, a2)
    scale = 1 + mx * mx + my * my + a1 + a2
    np.testing.assert_allclose(f9, f_agents, atol=1e-9 * scale)


@settings(max_examples=300, deadline=None)
@given(mx=finite, my=finite, theta=angle, a1=positive, a2=positive)
def test_round_trip_is_canonical(mx, my, theta, a1, a2):
    f = m.moments_from_shape([mx, my], theta, a1, a2)
    mu, th, b1, b2 = m.shape_from_moments(f)
    scale = 1 + mx * mx + my * my + a1 + a2
    # canonical form: major axis first, theta in (-pi/2, pi/2]
    assert b1 >= b2
    assert -math.pi / 2 < th <= math.pi / 2
    np.testing.assert_allclose(mu, [mx, my], atol=1e-12 * scale)
    np.testing.assert_allclose([b1, b2], [max(a1, a2), min(a1, a2)], atol=1e-9 * scale)
    # moments are reproduced exactly, whatever representative was returned
    np.testing.assert_allclose(m.moments_from_shape(mu, th, b1, b2), f, atol=1e-9 * scale)
    # and the angle is the original one modulo the symmetry group of the ellipse
    gap = abs(a1 - a2) / (a1 + a2)
    if gap > 1e-3:
        expected = theta if a1 >= a2 else theta + math.pi / 2
        d = (th - expected) % math.pi
        assert min(d, math.pi - d) < 1e-6 / gap


def test_round_trip_near_plus_minus_half_pi_and_isotropic():
    for theta in (math.pi / 2, -math.pi / 2 + 1e-12, math.pi / 2 - 1e-9, 0.0):
        f = m.moments_from_shape([1.0, -2.0], theta, 4.0, 1.0)
        mu, th, a1, a2 = m.shape_from_moments(f)
        np.testing.assert_allclose(m.moments_from_shape(mu, th, a1, a2), f, atol=1e-12)
        assert -math.pi / 2 < th <= math.pi / 2
    mu, th, a1, a2 = m.shape_from_moments(m.moments_from_shape([0, 0], 0.7, 3.0, 3.0))
    assert th == 0.0 and a1 == pytest.approx(3.0) and a2 == pytest.approx(3.0)
    # an isotropic cloud whose covariance is isotropic only up to rounding (a rotated
    # square): the raw arctan2 angle is noise, the canonical form says theta = 0
    c, s = math.cos(0.7), math.sin(0.7)
    sq = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]]) @ [[c, s], [-s, c]]
    f = m.swarm_moments(sq + [0.3, -1.1])
    cov = m.covariance(f)
    assert cov[0, 1] != 0.0 or cov[0, 0] != cov[1, 1]  # not exactly isotropic in floats
    _, th, a1, a2 = m.shape_from_moments(f)
    assert th == 0.0
    np.testing.assert_allclose([a1, a2], [1.0, 1.0], rtol=1e-13)


def printed_11_12(f):
    """Equations (10)-(12) exactly as printed in the paper."""
    mx, my, m2x, mxy, m2y = f
    th = 0.5 * math.atan(2 * (mxy - mx * my) / (m2x - mx**2 - m2y + my**2))
    s2, c2 = math.sin(th) ** 2, math.cos(th) ** 2
    a1 = (m2x - mx**2) * c2 + (m2y - my**2) * s2 + (-mx * my + mxy) * s2
    a2 = (m2y - my**2) * c2 + (m2x - mx**2) * s2 + (-mx * my - mxy) * s2
    return th, a1, a2


def test_printed_equations_11_and_12_are_wrong_and_the_code_does_not_use_them():
    # a rotated ellipse: the printed formulas do not return a1, a2
    f = m.moments_from_shape([1.0, 2.0], 0.3, 4.0, 1.0)
    th, a1p, a2p = printed_11_12(f)
    assert th == pytest.approx(0.3)  # (10) is right on (-pi/4, pi/4)
    assert abs(a1p - 4.0) > 0.1 and abs(a2p - 1.0) > 0.01  # 3.596 and 1.055 here
    _, th_c, a1, a2 = m.shape_from_moments(f)
    np.testing.assert_allclose([th_c, a1, a2], [0.3, 4.0, 1.0], atol=1e-12)


def test_printed_equation_10_loses_the_quadrant():
    f = m.moments_from_shape([0.0, 0.0], 1.2, 4.0, 1.0)  # |theta| > pi/4
    th, _, _ = printed_11_12(f)
    assert abs(th - 1.2) > 0.5
    assert m.shape_from_moments(f)[1] == pytest.approx(1.2)


def test_realisability_margin_and_covariance():
    good = m.moments_from_shape([1.0, 1.0], 0.2, 2.0, 0.5)
    assert m.realisability_margin(good) == pytest.approx(0.5)
    bad = np.array([0.0, 0.0, 1.0, 2.0, 1.0])  # |Cxy| > sqrt(Cxx Cyy)
    assert m.realisability_margin(bad) < 0
    rng = np.random.default_rng(4)
    p = rng.normal(size=(30, 2))
    np.testing.assert_allclose(m.covariance(m.swarm_moments(p)), np.cov(p.T, bias=True))


@settings(max_examples=100, deadline=None)
@given(mx=finite, my=finite, theta=angle, a1=positive, a2=positive, seed=st.integers(0, 100))
def test_spanning_rectangle_equation_8_contains_every_agent(mx, my, theta, a1, a2, seed):
    n = 7
    p = swarm_with_shape([mx, my], theta, a1, a2, n=n, seed=seed)
    rel = m.relative_coordinates(p, [mx, my], theta)
    scale = 1e-9 * (1 + abs(mx) + abs(my) + a1 + a2)
    assert np.all(np.abs(rel[:, 0]) <= np.sqrt(n * a1) + scale)
    assert np.all(np.abs(rel[:, 1]) <= np.sqrt(n * a2) + scale)
    # (4): the relative cross moment vanishes in the frame of theta
    assert abs(np.mean(rel[:, 0] * rel[:, 1])) < 1e-8 * (1 + a1 + a2)
    corners = m.spanning_rectangle([mx, my], theta, a1, a2, n)
    np.testing.assert_allclose(corners.mean(axis=0), [mx, my], atol=1e-9 * (1 + abs(mx) + abs(my)))
    # half-sides sqrt(n a1) along the theta axis, sqrt(n a2) across it
    local = np.abs(m.relative_coordinates(corners, [mx, my], theta))
    np.testing.assert_allclose(local[:, 0], np.sqrt(n * a1), rtol=1e-9, atol=scale)
    np.testing.assert_allclose(local[:, 1], np.sqrt(n * a2), rtol=1e-9, atol=scale)


def test_shape_errors_name_the_argument():
    with pytest.raises(ValueError, match="p: expected"):
        m.phi(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="f: expected"):
        m.covariance(np.zeros(4))
