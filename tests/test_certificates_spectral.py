"""Tests for hyswarm.certificates.spectral: lambda2 / lambda_max certificates."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hyswarm.certificates import spectral as S
from hyswarm.graphs import laplacian, radius_edges, topology_edges


def _graph(name: str, n: int) -> sp.csr_array:
    return laplacian(topology_edges(name, n), n=n)


def _radius_graph(n: int, seed: int) -> sp.csr_array:
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, np.sqrt(n), size=(n, 2))
    return laplacian(radius_edges(p, 2.5), n=n)


GRAPHS = [
    ("path12", _graph("path", 12)),
    ("cycle15", _graph("cycle", 15)),
    ("star9", _graph("star", 9)),
    ("complete7", _graph("complete", 7)),
    ("radius200", _radius_graph(200, 3)),
]


def test_orthonormal_complement() -> None:
    q = S.orthonormal_complement(7)
    np.testing.assert_allclose(q.T @ q, np.eye(6), atol=1e-14)
    np.testing.assert_allclose(q.T @ np.ones(7), 0.0, atol=1e-14)


@pytest.mark.parametrize(("name", "lap"), GRAPHS, ids=[g[0] for g in GRAPHS])
def test_structured_lambda2_just_below_above_and_at(name: str, lap: sp.csr_array) -> None:
    from hyswarm.graphs import is_connected

    assert is_connected(lap), name
    lam = np.linalg.eigvalsh(lap.toarray())
    l2 = lam[1]
    # relative gap 1e-6 is >> the rounding margin 1e-9 * ||L||_inf used by the certificate
    assert S.certify_lambda2(lap, l2 * (1 - 1e-6)).status == "pass"
    assert S.certify_lambda2(lap, l2 * (1 + 1e-6)).status == "fail"
    # exactly at lambda2 (within the rounding margin): neither provable
    assert S.certify_lambda2(lap, l2).status == "inconclusive"
    assert S.certify_lambda2(lap, 0.5 * l2).status == "pass"
    assert S.certify_lambda2(lap, 2.0 * l2 + 1e-3).status == "fail"


def test_structured_lambda2_default_bound_matches_dense() -> None:
    lap = _radius_graph(160, 5)
    c = S.certify_lambda2(lap)
    l2 = np.linalg.eigvalsh(lap.toarray())[1]
    assert c.status == "pass"
    # the default bound is the estimate less a relative 1e-6
    np.testing.assert_allclose(c.t, l2, rtol=2e-6)
    assert c.t < l2


def test_structured_lambda2_disconnected_is_fail() -> None:
    e = np.array([[0, 1], [1, 2], [3, 4]])
    lap = laplacian(e, n=5)
    assert S.certify_lambda2(lap, 1e-3).status == "fail"
    chk = S.lambda2_check(lap)
    assert chk.status == "fail"


def test_nonpositive_bound_is_a_theorem_for_laplacians_only() -> None:
    lap = _graph("path", 5)
    assert S.certify_lambda2(lap, 0.0).status == "pass"
    not_lap = lap.toarray()
    not_lap[0, 1] = not_lap[1, 0] = 0.5  # positive off-diagonal: not a Laplacian
    assert S.certify_lambda2(not_lap, -1.0).status == "inconclusive"


def test_ldl_inertia_matches_eigenvalues() -> None:
    rng = np.random.default_rng(0)
    n = 60
    a = sp.random_array((n, n), density=0.08, random_state=1)
    a = (a + a.T).tocsc() + sp.diags_array(rng.normal(size=n) * 2)
    w = np.linalg.eigvalsh(a.toarray())
    assert np.min(np.abs(w)) > 1e-6  # well away from singular for this seed
    inert = S.ldl_inertia(a)
    assert inert.valid
    assert inert.residual_bound < 1e-10
    assert (inert.n_neg, inert.n_zero, inert.n_pos) == (int(np.sum(w < 0)), 0, int(np.sum(w > 0)))


@pytest.mark.parametrize(("name", "lap"), GRAPHS[:4], ids=[g[0] for g in GRAPHS[:4]])
def test_lambda_max_certificate(name: str, lap: sp.csr_array) -> None:
    lmax = np.linalg.eigvalsh(lap.toarray())[-1]
    assert S.certify_lambda_max(lap, lmax * (1 + 1e-6)).status == "pass"
    assert S.certify_lambda_max(lap, lmax * (1 - 1e-6)).status == "fail"
    assert S.certify_lambda_max(lap, lmax).status == "inconclusive"
    assert lmax <= S.lambda_max_degree_bound(lap) + 1e-12


def test_subspace_sdp_value_and_check() -> None:
    lap = _graph("path", 10)
    l2 = np.linalg.eigvalsh(lap.toarray())[1]
    res = S.lambda2_sdp_subspace(lap)
    assert res.info.status == "optimal"
    np.testing.assert_allclose(res.t, l2, rtol=1e-6)  # interior-point accuracy ~1e-8
    assert S.lambda2_check(lap, 0.9 * l2, method="subspace").status == "pass"
    assert S.lambda2_check(lap, 1.1 * l2, method="subspace").status == "fail"
    # at the SDP optimum itself the re-checked margin is ~0: not a pass
    assert S.lambda2_check(lap, l2, method="subspace").status == "inconclusive"


def test_direct_sdp_never_has_a_positive_margin() -> None:
    # L - t(I - 11^T/n) has 1 in its kernel for every t: no Slater point, so the
    # numpy re-check margin is 0 up to round-off and the check cannot pass.
    lap = _graph("cycle", 12)
    l2 = np.linalg.eigvalsh(lap.toarray())[1]
    res = S.lambda2_sdp_direct(lap)
    assert res.margin is not None and abs(res.margin) < 1e-8
    chk = S.lambda2_check(lap, 0.5 * l2, method="direct")
    assert chk.status == "inconclusive"
    assert chk.margin is not None and abs(chk.margin) < 1e-8


SWEEP = [(name, n) for name in ("path", "cycle", "star", "complete") for n in (9, 16, 31)]


@pytest.mark.parametrize(("name", "n"), SWEEP, ids=[f"{a}{b}" for a, b in SWEEP])
def test_verdicts_never_contradict_dense_eigenvalues_near_the_spectrum(name: str, n: int) -> None:
    # Shifts within 1e-9..1e-5 (relative) of an eigenvalue are where diagonal pivoting
    # loses accuracy (cycle16 at lambda2 * (1 - 1e-9) factors with >= 2 negative pivots
    # although L - tau I has one negative eigenvalue): only the a-posteriori residual
    # bound keeps such a count from being trusted.  Dropping it makes this test fail.
    lap = _graph(name, n)
    lam = np.linalg.eigvalsh(lap.toarray())
    for j in (1, 2, n - 1):
        for rel in (-1e-5, -1e-7, -1e-9, 1e-9, 1e-7, 1e-5):
            t = lam[j] * (1 + rel)
            c2 = S.certify_lambda2(lap, t)
            # dense eigvalsh is accurate to ~n * eps * ||L|| << |rel| * lam
            allowed2 = {"pass", "inconclusive"} if lam[1] > t else {"fail", "inconclusive"}
            assert c2.status in allowed2, (j, rel, c2.status)
            cm = S.certify_lambda_max(lap, t)
            allowedm = {"pass", "inconclusive"} if lam[-1] < t else {"fail", "inconclusive"}
            assert cm.status in allowedm, (j, rel, cm.status)


def test_off_diagonal_pivoting_is_not_trusted() -> None:
    # [[0, 1], [1, 0]] has inertia (1, 0, 1); SuperLU must swap rows (perm_r != perm_c),
    # after which L D L^T reproduces Pr A Pc = I exactly (residual ~1e-16) with two positive
    # pivots.  Only the symmetric-permutation test keeps that count from being used.
    inert = S.ldl_inertia(np.array([[0.0, 1.0], [1.0, 0.0]]))
    assert not inert.valid
    assert not S._verified(inert, 1.0)


def test_a_too_high_estimate_does_not_fail_a_connected_graph(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # lambda2_check(t=None) certifies "connected with lambda2 > margin"; if the iterative
    # estimate overshoots (a misconverged Lanczos returning lambda3, say), the refutation of
    # lambda2 >= estimate must not become a "fail" of a connected graph.
    lap = _graph("path", 12)
    l2 = np.linalg.eigvalsh(lap.toarray())[1]
    monkeypatch.setattr(S, "_lambda2_estimate", lambda a: 3.0 * l2)
    chk = S.lambda2_check(lap)
    assert chk.status == "pass"
    assert chk.margin is not None and 0 < chk.margin < l2  # a certified lower bound
    assert S.certify_lambda2(lap).status == "fail"  # what the unguarded path said


# --------------------------------------------------------------------------- rigour


def test_residual_bound_dominates_the_exact_residual() -> None:
    # the bound of ldl_inertia must exceed || L^ D^ L^T - A ||_F computed in exact rationals
    # from the floating-point factors, shifted Laplacians near lambda2 included
    from fractions import Fraction

    from hyswarm.certificates.spectral import _ldl_factors, ldl_inertia
    from hyswarm.graphs import laplacian, radius_edges

    rng = np.random.default_rng(4)
    for trial in range(6):
        n = 30
        p = rng.uniform(0, 3, (n, 2))
        lap = laplacian(radius_edges(p, 1.5), n=n)
        ev = np.linalg.eigvalsh(lap.toarray())
        tau = [0.3, ev[1] * (1 - 1e-7), 0.5 * (ev[1] + ev[2])][trial % 3] * (1 + 0.1 * trial)
        a = sp.csc_array(lap - tau * sp.eye_array(n))
        inert = ldl_inertia(a)
        got = _ldl_factors(a)
        assert got is not None
        lf, d, b, valid = got
        assert valid
        lq = [[Fraction(float(x)) for x in r] for r in lf.toarray()]
        bq = [[Fraction(float(x)) for x in r] for r in b.toarray()]
        dq = [Fraction(float(x)) for x in d]
        err2 = Fraction(0)
        for i in range(n):
            for j in range(n):
                sij = sum((lq[i][k] * dq[k] * lq[j][k] for k in range(n)), Fraction(0))
                err2 += (sij - bq[i][j]) ** 2
        assert float(err2) ** 0.5 <= inert.residual_bound
