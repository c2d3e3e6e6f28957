"""The compiled λ2 route of the sparse path (:func:`hyswarm.graphs._lambda2_banded`: banded
Cholesky of the grounded Laplacian, fully re-orthogonalised Lanczos on ``L^+`` with ARPACK's
acceptance test, the Rayleigh quotient with ``L``) against dense ``eigvalsh`` and against
the SuperLU/ARPACK route it replaces; and the cases where it must hand over."""

from __future__ import annotations

import numpy as np
import pytest

from hyswarm import graphs


def _lap(edges, n):
    return graphs.laplacian(edges, n=n)


def _k(L):
    return int(np.argmax(L.diagonal()))


@pytest.mark.parametrize("seed", range(6))
def test_banded_lambda2_is_the_dense_one_relative_to_lambda_max(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(80, 700))
    side = np.sqrt(n / 3.0)
    p = rng.uniform(0, side, (n, 2))
    r = float(rng.uniform(1.3, 2.2))
    L = _lap(graphs.radius_edges(p, r), n)
    while not graphs.is_connected(L):  # λ2 = 0 is decided before any iteration
        r *= 1.2
        L = _lap(graphs.radius_edges(p, r), n)
    ev = np.linalg.eigvalsh(L.toarray())
    got = graphs._lambda2_banded(L, _k(L), 1e-10)
    assert got is not None
    # the Rayleigh quotient of a mean-free vector: never below λ2 by more than round-off
    assert abs(got - ev[1]) <= 1e-12 * ev[-1]
    assert abs(got - ev[1]) <= 1e-8 * ev[1]
    # the same answer as the SuperLU/ARPACK route, to the same accuracy
    old = _superlu_arpack(L)
    assert abs(got - old) <= 1e-12 * ev[-1]


def _superlu_arpack(L):
    keep = graphs._lambda2_banded
    graphs._lambda2_banded = lambda *a: None
    try:
        return graphs._lambda2_sparse(L, tol=1e-10)
    finally:
        graphs._lambda2_banded = keep


def test_a_jittered_grid_with_nearly_equal_lambda2_and_lambda3():
    rng = np.random.default_rng(0)
    g = np.stack(np.meshgrid(np.arange(32), np.arange(32)), -1).reshape(-1, 2).astype(float)
    p = g + rng.uniform(-0.15, 0.15, size=g.shape)
    L = _lap(graphs.radius_edges(p, 1.3), 1024)
    got = graphs._lambda2_banded(L, _k(L), 1e-10)
    ev = np.linalg.eigvalsh(L.toarray())
    assert ev[2] - ev[1] < 0.1 * ev[1]  # a near-double eigenvalue (a square's symmetry)
    assert got is not None and abs(got - ev[1]) <= 1e-12 * ev[-1]


@pytest.mark.parametrize(("name", "n"), [("path", 5000), ("star", 300), ("cycle", 400)])
def test_named_graphs(name, n):
    L = _lap(graphs.topology_edges(name, n), n)
    got = graphs._lambda2_banded(L, _k(L), 1e-10)
    want = {"path": 4 * np.sin(np.pi / (2 * n)) ** 2, "star": 1.0,
            "cycle": 4 * np.sin(np.pi / n) ** 2}[name]  # fmt: skip
    assert got is not None
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_it_hands_over_when_the_band_is_too_wide_or_the_iteration_too_short(monkeypatch):
    n = 400
    L = _lap(graphs.topology_edges("complete", n), n)  # bandwidth n - 2: n b^2 = 6.3e7
    assert (n - 1) * (n - 1) ** 2 > graphs.BANDED_WORK_MAX
    assert graphs._lambda2_banded(L, _k(L), 1e-10) is None
    np.testing.assert_allclose(graphs.lambda2(L, method="sparse"), float(n), rtol=1e-9)
    # a path of 3000 nodes needs more than 8 Lanczos steps: with a basis of 8 it hands over
    m = 3000
    P = _lap(graphs.topology_edges("path", m), m)
    monkeypatch.setattr(graphs, "LANCZOS_WORDS_MAX", 8 * m)
    assert graphs._lambda2_banded(P, _k(P), 1e-10) is None
    np.testing.assert_allclose(graphs.lambda2(P, method="sparse"),
                               4 * np.sin(np.pi / (2 * m)) ** 2, rtol=1e-9)  # fmt: skip
