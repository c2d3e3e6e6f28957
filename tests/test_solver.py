"""Tests of hyswarm.solver: the one RK4 step, its Hermite dense output, the vectorised Illinois."""

from __future__ import annotations

import numpy as np
import pytest

from hyswarm.solver import RK4_REAL_STABILITY, hermite, illinois, rk4_integrate, rk4_step


def test_rk4_order_four_on_a_rotation():
    A = np.array([[0.0, 1.0], [-4.0, -0.3]])
    y0 = np.array([1.0, 0.0])
    import scipy.linalg

    exact = scipy.linalg.expm(2.0 * A) @ y0
    errs = [np.abs(rk4_integrate(lambda t, y: A @ y, y0, 2.0, h) - exact).max() for h in (0.04, 0.02)]
    assert 14.0 < errs[0] / errs[1] < 18.0, errs


def test_rk4_rows_advance_by_their_own_step():
    """Per-group steps: each row equals a solo step with its own h (bit for bit)."""
    f = lambda t, y: -np.asarray(t)[np.array([0, 1])][:, None] * y  # noqa: E731
    y = np.array([[1.0, 2.0], [3.0, 4.0]])
    t = np.array([0.5, 1.5])
    h = np.array([0.1, 0.02])
    both = rk4_step(f, t, y, h, rows=np.array([0, 1]))
    for i in range(2):
        solo = rk4_step(lambda tt, yy, i=i: -tt * yy, t[i], y[i], h[i])
        np.testing.assert_array_equal(both[i], solo)


def test_rk4_stability_limit_is_the_boundary():
    """|R(z)| = 1 at z = -2.785...: just inside decays, just outside grows."""
    def growth(z):
        return abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)

    assert growth(-RK4_REAL_STABILITY * (1 - 1e-6)) < 1.0 < growth(-RK4_REAL_STABILITY * (1 + 1e-6))


def test_hermite_is_exact_on_cubics():
    c = np.array([0.3, -1.0, 2.0, 0.7])
    p = lambda x: ((c[3] * x + c[2]) * x + c[1]) * x + c[0]  # noqa: E731
    dp = lambda x: (3 * c[3] * x + 2 * c[2]) * x + c[1]  # noqa: E731
    a, h = 0.4, 0.5
    s = np.array([0.0, 0.25, 0.5, 0.9, 1.0])
    got = hermite(np.full(5, p(a)), np.full(5, dp(a)), np.full(5, p(a + h)), np.full(5, dp(a + h)), h, s)
    np.testing.assert_allclose(got, p(a + s * h), rtol=1e-14)


def test_illinois_brackets_every_root_to_tol_with_payload():
    roots = np.array([0.1, 0.5, 0.93])

    def f(c):
        return roots - c, (c * 10.0,)

    a = np.zeros(3)
    b = np.ones(3)
    fa, _ = f(a)
    fb, _ = f(b)
    tol = 1e-10
    lo, hi, fhi, (pay,) = illinois(f, a, b, fa, fb, tol, (np.full(3, 10.0),))
    assert np.all(hi - lo <= tol)
    assert np.all((lo <= roots) & (roots <= hi))
    assert np.all(fhi <= 0)
    np.testing.assert_allclose(pay, hi * 10.0)  # the payload belongs to the right ends


def test_illinois_leaves_closed_brackets_alone():
    calls = []

    def f(c):
        calls.append(c.copy())
        return 0.5 - c, ()

    lo, hi, _, _ = illinois(f, np.array([0.4]), np.array([0.4]), np.array([0.1]), np.array([-0.1]), 1e-9)
    assert calls == [] and lo[0] == hi[0] == 0.4


@pytest.mark.parametrize("bad", [np.inf, np.nan])
def test_illinois_bisects_through_nonfinite_values(bad):
    def f(c):
        v = 0.3 - c
        return np.where(np.abs(c - 0.5) < 0.05, bad, v), ()

    lo, hi, _, _ = illinois(f, np.array([0.0]), np.array([1.0]), np.array([0.3]), np.array([-0.7]), 1e-9)
    assert lo[0] <= 0.3 <= hi[0] and hi[0] - lo[0] <= 1e-9
