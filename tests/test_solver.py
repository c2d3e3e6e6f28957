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


def test_rk4_stages_are_fresh_arrays_and_k1_is_not_written():
    """A right-hand side that returns its argument (y' = y) still gets the Taylor polynomial of
    exp(h): every stage state is a new array, and a reused ``k1`` is left as it was."""
    y = np.array([[1.0, -2.0], [0.5, 3.0]])
    h = np.array([0.1, 0.3])
    k1 = y.copy()
    got = rk4_step(lambda t, x: x, 0.0, y, h, k1=k1)
    hh = h[:, None]
    np.testing.assert_allclose(got, y * (1 + hh + hh**2 / 2 + hh**3 / 6 + hh**4 / 24),
                               rtol=4e-16 * 4)  # a few roundings of a quantity of size |y|
    np.testing.assert_array_equal(k1, y)


def test_rk4_step_is_the_numpy_formula_bit_for_bit():
    """The compiled stage arithmetic is the numpy expression of the classical step, operation for
    operation (scalar h on a 1-D state; per-row h on a 3-D state)."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4))

    def f(t, x):
        return np.cos(x) @ A + np.sum(t)

    def numpy_rk4(t, y, h):
        hh = np.asarray(h).reshape(np.shape(h) + (1,) * (y.ndim - np.ndim(h)))
        a1 = f(t, y)
        a2 = f(t + 0.5 * h, y + (0.5 * hh) * a1)
        a3 = f(t + 0.5 * h, y + (0.5 * hh) * a2)
        a4 = f(t + h, y + hh * a3)
        return y + (hh / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)

    y1 = rng.normal(size=4)
    np.testing.assert_array_equal(rk4_step(f, 0.3, y1, 0.07), numpy_rk4(0.3, y1, 0.07))
    y3 = rng.normal(size=(3, 5, 4))
    h3 = np.array([0.01, 0.2, 0.0])
    np.testing.assert_array_equal(rk4_step(f, 0.3, y3, h3), numpy_rk4(0.3, y3, h3))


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


def test_hermite_is_the_numpy_formula_bit_for_bit_in_every_broadcast():
    """Per-row or shared fractions and steps, 1-D to 3-D states: the compiled rows give the numpy
    expression of the basis, operation for operation."""
    rng = np.random.default_rng(5)

    def numpy_hermite(y0, d0, y1, d1, h, s):
        s = np.asarray(s).reshape(np.shape(s) + (1,) * (y0.ndim - np.ndim(s)))
        hh = np.asarray(h).reshape(np.shape(h) + (1,) * (y0.ndim - np.ndim(h)))
        u = 1.0 - s
        h00, h10 = (1.0 + 2.0 * s) * u * u, s * u * u
        h01, h11 = s * s * (3.0 - 2.0 * s), s * s * (s - 1.0)
        return h00 * y0 + (h10 * hh) * d0 + h01 * y1 + (h11 * hh) * d1

    for shape, s, h in [((6,), 0.3, 0.1), ((6,), rng.uniform(size=6), rng.uniform(size=6)),
                        ((4, 2), rng.uniform(size=4), 0.05), ((3, 4, 2), 0.7, rng.uniform(size=3)),
                        ((3, 4, 2), rng.uniform(size=(3, 4)), rng.uniform(size=(3, 4)))]:  # fmt: skip
        arrs = [rng.normal(size=shape) for _ in range(4)]
        got = hermite(*arrs, h, s)
        assert got.shape == shape
        np.testing.assert_array_equal(got, numpy_hermite(*arrs, h, s))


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
