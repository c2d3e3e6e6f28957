"""Tests for hyswarm.rigorous: exact rational LDL^T, PSD decisions, inertia, rigorous bounds."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hyswarm.rigorous.bounds import path_lambda2_lower
from hyswarm.rigorous.exact import (
    decimal_fraction,
    fraction,
    inertia,
    ldl_psd,
    matrix,
    rational_below,
)


def _mul(a: list[list[Fraction]], b: list[list[Fraction]]) -> list[list[Fraction]]:
    return [[sum((a[i][k] * b[k][j] for k in range(len(b))), Fraction(0)) for j in range(len(b[0]))]
            for i in range(len(a))]  # fmt: skip


def _quad(x: list[Fraction], a: list[list[Fraction]]) -> Fraction:
    return sum((x[i] * a[i][j] * x[j] for i in range(len(x)) for j in range(len(x))), Fraction(0))


@st.composite
def int_sym(draw: st.DrawFn) -> np.ndarray:
    n = draw(st.integers(1, 6))
    r = draw(st.integers(0, n))
    x = np.array(draw(st.lists(st.integers(-3, 3), min_size=n * r, max_size=n * r)), dtype=int)
    x = x.reshape(n, r)
    shift = draw(st.integers(-1, 1))
    return x @ x.T + shift * np.eye(n, dtype=int)


@given(int_sym())
def test_ldl_psd_matches_eigenvalues_and_factors_exactly(a: np.ndarray) -> None:
    res = ldl_psd(a)
    ev = np.linalg.eigvalsh(a.astype(float))
    # integer matrices: eigenvalues of PSD ones are >= 0 exactly; numpy is within 1e-9 here
    assert res.psd == bool(ev.min() > -1e-9)
    aq = matrix(a)
    if res.psd:
        assert res.L is not None and res.D is not None
        d = [[res.D[i] if i == j else Fraction(0) for j in range(len(a))] for i in range(len(a))]
        lt = [list(c) for c in zip(*res.L, strict=True)]
        assert _mul(_mul(res.L, d), lt) == aq  # A = L D L^T exactly
        assert all(x >= 0 for x in res.D)
    else:
        assert res.witness is not None and _quad(res.witness, aq) < 0


@given(int_sym())
def test_inertia_matches_eigenvalues(a: np.ndarray) -> None:
    ev = np.linalg.eigvalsh(a.astype(float))
    neg, zero = int(np.sum(ev < -1e-9)), int(np.sum(np.abs(ev) <= 1e-9))
    assert inertia(a) == (neg, zero, len(a) - neg - zero)


def test_singular_psd_is_psd_and_tiny_violation_is_not() -> None:
    # the boundary case of issue 12.5: [[0, m], [m, c]] is PSD only for m = 0 exactly
    assert ldl_psd([[0, 0], [0, 1]]).psd
    m = Fraction("1e-13")
    res = ldl_psd([[0, -m], [-m, 1]])
    assert not res.psd and res.witness is not None
    assert _quad(res.witness, [[Fraction(0), -m], [-m, Fraction(1)]]) < 0
    assert not ldl_psd([[1, 0], [0, Fraction(-1, 10**30)]]).psd


def test_inertia_needs_two_by_two_pivots() -> None:
    # zero diagonal everywhere: only a 2x2 pivot can proceed
    assert inertia([[0, 1], [1, 0]]) == (1, 0, 1)
    assert inertia([[0, 1, 0], [1, 0, 0], [0, 0, 0]]) == (1, 1, 1)
    assert inertia([[0, 2, 1], [2, 0, 3], [1, 3, 0]]) == (2, 0, 1)  # det 12 > 0, trace 0


def test_non_symmetric_is_rejected() -> None:
    with pytest.raises(ValueError, match="symmetric"):
        ldl_psd([[1, 2], [0, 1]])


def test_decimal_and_binary_fractions() -> None:
    assert decimal_fraction(1.1) == Fraction(11, 10)
    assert fraction(1.1) != Fraction(11, 10)  # the binary double
    assert fraction(1.1) == Fraction(1.1)
    assert decimal_fraction(2.0000000000001) - 2 == Fraction(1, 10**13)
    with pytest.raises(ValueError):
        fraction(float("nan"))


@given(st.floats(1e-9, 1e9))
def test_rational_below_is_below(x: float) -> None:
    q = rational_below(x)
    assert q <= Fraction(x)
    assert float(q) >= x * (1 - 1e-5) - 1e-6


@pytest.mark.parametrize("n", [2, 3, 7, 20, 600, 10_000])
def test_path_lambda2_lower_is_a_lower_bound_and_tight(n: int) -> None:
    q = path_lambda2_lower(n)
    true = 4 * math.sin(math.pi / (2 * n)) ** 2
    assert q < Fraction(true) * (1 + Fraction(1, 10**14))
    assert float(q) > true * (1 - 1e-11)
    if n <= 20:  # against the path graph's spectrum
        lap = np.diag([1.0] + [2.0] * (n - 2) + [1.0]) if n > 2 else np.array([[1.0, -1], [-1, 1]])
        lap -= np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)
        lap[0, 0] = lap[-1, -1] = 1.0
        assert float(q) <= np.linalg.eigvalsh(lap)[1]


@pytest.mark.parametrize(("gamma", "nu", "relied"), [(2.0, 1.0, False), (2.0000000000001, 1.0, True),
                                                     (1.1, 0.1, False), (1.9999999, 1.0, True)])  # fmt: skip
def test_audit_delta0_decides_gamma_equals_one_plus_nu_exactly(
    gamma: float, nu: float, relied: bool
) -> None:
    # issue 12.5: no allclose(M, 0, atol=1e-12): exactly (1+nu)I or not
    from hyswarm.config import config_from_dict
    from hyswarm.validate.audit import relied_on

    cfg = config_from_dict({
        "swarm": {"n": 4}, "network": {"topology": "complete"},
        "estimator": {"kind": "pi", "gamma": 0.0},
        "gains": {"B": 2.0, "Delta": 0.0, "Gamma": gamma, "nu": nu},
        "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0,
                                     "theta": 0.0}]},
        "sim": {"t_end": 1.0, "max_step": 0.01},
    })  # fmt: skip
    assert relied_on(cfg, "eq19.delta0")[0] is relied


@given(int_sym(), st.integers(-40, 40), st.integers(1, 7))
def test_bareiss_inertia_matches_rational_elimination(a: np.ndarray, p: int, q: int) -> None:
    from hyswarm.rigorous.exact import inertia_integer_scaled

    got = inertia_integer_scaled(a.tolist(), p, q)
    tau = Fraction(p, q)
    want = inertia([[Fraction(int(a[i, j])) - (tau if i == j else 0) for j in range(len(a))]
                    for i in range(len(a))])  # fmt: skip
    if got is None:  # only when a leading principal minor is exactly zero
        shifted = [[Fraction(int(a[i, j])) - (tau if i == j else 0) for j in range(len(a))]
                   for i in range(len(a))]  # fmt: skip
        assert any(inertia([r[:k] for r in shifted[:k]])[1] > 0 for k in range(1, len(a) + 1))
    else:
        assert got == want
