"""Tests for hyswarm.graphs: Laplacians, topologies, radius graphs, spectra."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from hyswarm import graphs
from hyswarm.errors import ConfigError

settings.register_profile("hyswarm-graphs", max_examples=60, deadline=None, derandomize=True)
PROFILE = settings.get_profile("hyswarm-graphs")


# -- strategies ---------------------------------------------------------------------------------


@st.composite
def edge_sets(draw, max_n: int = 12):
    """A random simple undirected graph: n and a subset of the n(n-1)/2 pairs."""
    n = draw(st.integers(2, max_n))
    iu, ju = np.triu_indices(n, k=1)
    mask = draw(st.lists(st.booleans(), min_size=iu.size, max_size=iu.size))
    mask = np.asarray(mask, dtype=bool)
    return n, np.stack([iu[mask], ju[mask]], axis=1).astype(np.int64)


@st.composite
def point_clouds(draw, max_n: int = 40):
    n = draw(st.integers(1, max_n))
    coords = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
    pts = draw(st.lists(st.tuples(coords, coords), min_size=n, max_size=n))
    radius = draw(st.floats(0.05, 8.0))
    return np.asarray(pts, dtype=np.float64).reshape(n, 2), radius


# -- Laplacian properties (hypothesis) ----------------------------------------------------------


@settings(PROFILE)
@given(edge_sets())
def test_laplacian_rows_sum_zero_symmetric_psd(g):
    n, e = g
    L = graphs.laplacian(e, n=n)
    assert isinstance(L, sp.csr_array) and L.dtype == np.float64 and L.shape == (n, n)
    dense = L.toarray()
    np.testing.assert_array_equal(dense.sum(axis=1), 0.0)  # integer arithmetic: exact
    np.testing.assert_array_equal(dense, dense.T)
    ev = np.linalg.eigvalsh(dense)
    # PSD up to rounding of a symmetric eigensolver: |err| <= ~n eps ||L||, ||L|| <= 2(n-1)
    assert ev[0] >= -1e-12 * 2 * n * n
    # degree = number of incident edges
    np.testing.assert_array_equal(np.diag(dense), np.bincount(e.ravel(), minlength=n))


@settings(PROFILE)
@given(edge_sets())
def test_lambda2_positive_iff_connected(g):
    n, e = g
    L = graphs.laplacian(e, n=n)
    lam2 = graphs.lambda2(L)
    G = nx.empty_graph(n)
    G.add_edges_from(map(tuple, e))
    ref = nx.is_connected(G)
    assert graphs.is_connected(L) == ref
    if ref:
        # smallest non-zero Laplacian eigenvalue of a connected graph on n <= 12 nodes is
        # >= 4/(n*diam) >= 4/n^2 > 0.02 (Mohar's bound), far above rounding
        assert lam2 > 4.0 / (n * n) - 1e-12
    else:
        assert lam2 == 0.0


@settings(PROFILE)
@given(edge_sets())
def test_adjacency_and_networkx_inputs_agree_with_edges(g):
    n, e = g
    L = graphs.laplacian(e, n=n)
    A = np.zeros((n, n))
    A[e[:, 0], e[:, 1]] = 1.0
    A[e[:, 1], e[:, 0]] = 1.0
    G = nx.empty_graph(n)
    G.add_edges_from(map(tuple, e[:, ::-1]))  # reversed orientation must not matter
    np.testing.assert_array_equal(graphs.laplacian(n=n, adjacency=A).toarray(), L.toarray())
    np.testing.assert_array_equal(graphs.laplacian(n=n, graph=G).toarray(), L.toarray())
    np.testing.assert_array_equal(graphs.edges_of(L), e)


@settings(PROFILE)
@given(point_clouds())
def test_radius_graph_equals_brute_force(cloud):
    p, r = cloud
    e = graphs.radius_edges(p, r)
    n = p.shape[0]
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    iu, ju = np.triu_indices(n, k=1)
    dij = d[iu, ju]
    got = np.zeros(iu.size, dtype=bool)
    pos = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(iu, ju, strict=True))}
    for a, b in e:
        got[pos[(int(a), int(b))]] = True
    # pairs at distance within rounding of the radius may go either way (kd-tree vs. brute
    # force compute |p_i - p_j| in different orders); all others must agree exactly
    clear = np.abs(dij - r) > 1e-9 * max(1.0, r)
    np.testing.assert_array_equal(got[clear], (dij <= r)[clear])
    assert np.all(e[:, 0] < e[:, 1]) if e.size else True


# -- named topologies ---------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 3, 7, 25])
def test_named_topologies_closed_form_spectra(n):
    k = np.arange(n)
    expected = {
        "complete": np.r_[0.0, np.full(n - 1, float(n))],
        "path": np.sort(2 - 2 * np.cos(np.pi * k / n)),
        "cycle": np.sort(2 - 2 * np.cos(2 * np.pi * k / n)) if n >= 3 else np.array([0.0, 2.0]),
        "star": np.r_[0.0, np.ones(max(n - 2, 0)), float(n)] if n >= 2 else np.array([0.0]),
    }
    for name, ev in expected.items():
        L = graphs.laplacian(graphs.topology_edges(name, n), n=n)
        np.testing.assert_allclose(graphs.spectrum(L), ev, atol=1e-10 * n, err_msg=name)
        assert graphs.is_connected(L)


def test_path_edges_are_the_papers_fig1_graph():
    e = graphs.topology_edges("path", 25)
    assert e.shape == (24, 2)
    np.testing.assert_array_equal(e, np.stack([np.arange(24), np.arange(1, 25)], axis=1))
    deg = graphs.degrees(graphs.laplacian(e, n=25))
    assert deg[0] == deg[-1] == 1 and np.all(deg[1:-1] == 2)


def test_topologies_tuple():
    assert graphs.TOPOLOGIES == ("complete", "path", "cycle", "star", "radius", "explicit")


# -- spectra: sparse iterative vs dense ---------------------------------------------------------


@pytest.mark.parametrize(
    "name,n",
    [("path", 600), ("cycle", 800), ("star", 700), ("complete", 60)],
)
def test_lambda2_sparse_matches_dense_named(name, n):
    L = graphs.laplacian(graphs.topology_edges(name, n), n=n)
    dense = graphs.lambda2(L, method="dense")
    sparse = graphs.lambda2(L, method="sparse")
    # path n=600: lambda2 ~ 2.7e-5, so this is a relative test of a tiny eigenvalue
    np.testing.assert_allclose(sparse, dense, rtol=1e-8)
    np.testing.assert_allclose(
        graphs.lambda_max(L, method="sparse"), graphs.lambda_max(L, method="dense"), rtol=1e-8
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lambda2_sparse_matches_dense_random_geometric(seed):
    rng = np.random.default_rng(seed)
    n = 700
    side = np.sqrt(n / 3.0)  # ~3 agents per unit area -> well connected at r=1.5
    p = rng.uniform(0, side, (n, 2))
    L = graphs.laplacian(graphs.radius_edges(p, 1.5), n=n)
    dense_ev = graphs.spectrum(L)
    if graphs.is_connected(L):
        np.testing.assert_allclose(graphs.lambda2(L, method="sparse"), dense_ev[1], rtol=1e-8)
    else:
        assert graphs.lambda2(L, method="sparse") == 0.0
        assert dense_ev[1] < 1e-10
    np.testing.assert_allclose(graphs.lambda_max(L), dense_ev[-1], rtol=1e-8)


def test_lambda2_large_path_closed_form():
    # n = 20000: dense is out of reach in a unit test; the path spectrum is known in closed form
    n = 20000
    L = graphs.laplacian(graphs.topology_edges("path", n), n=n)
    # closed form written as 4 sin^2(pi/2n): 2 - 2cos(pi/n) loses ~1e-8 relative to cancellation
    np.testing.assert_allclose(graphs.lambda2(L), 4 * np.sin(np.pi / (2 * n)) ** 2, rtol=1e-9)
    np.testing.assert_allclose(graphs.lambda_max(L), 2 - 2 * np.cos(np.pi * (n - 1) / n), rtol=1e-9)


def test_lambda2_disconnected_sparse_is_zero():
    e = np.concatenate(
        [graphs.topology_edges("path", 300), graphs.topology_edges("path", 400) + 300]
    )
    L = graphs.laplacian(e, n=700)
    assert not graphs.is_connected(L)
    assert graphs.lambda2(L) == 0.0


def test_weighted_adjacency():
    A = np.array([[0, 2.0, 0], [2.0, 0, 0.5], [0, 0.5, 0]])
    L = graphs.laplacian(n=3, adjacency=A)
    np.testing.assert_allclose(L.toarray(), np.diag(A.sum(1)) - A)


# -- bad input ----------------------------------------------------------------------------------

BAD_EDGES = [
    ("out-of-range", [[0, 5]], 3, "outside"),
    ("negative", [[-1, 2]], 3, "outside"),
    ("self-loop", [[1, 1]], 3, "self loop"),
    ("duplicate", [[0, 1], [0, 1]], 3, "duplicate"),
    ("duplicate-reversed", [[0, 1], [1, 0]], 3, "duplicate"),
    ("wrong-shape", [[0, 1, 2]], 3, "shape"),
    ("non-integer", [[0.5, 1.0]], 3, "integer"),
    ("nan", [[np.nan, 1.0]], 3, "integer"),
    ("strings", [["a", "b"]], 3, "integer"),
]


@pytest.mark.parametrize(
    "edges,n,needle", [b[1:] for b in BAD_EDGES], ids=[b[0] for b in BAD_EDGES]
)
def test_bad_edges(edges, n, needle):
    with pytest.raises(ConfigError, match=needle) as ei:
        graphs.laplacian(edges, n=n)
    assert ei.value.field == "edges"
    assert isinstance(ei.value, ValueError)


def test_validate_edges_field_name_is_configurable():
    with pytest.raises(ConfigError) as ei:
        graphs.validate_edges([[0, 9]], 3, field="network.edges")
    assert str(ei.value).startswith("network.edges:") and "[0, 9]" in str(ei.value)


BAD_ADJ = [
    ("non-symmetric", np.array([[0, 1.0], [0, 0]]), "symmetric"),
    ("self-loop", np.array([[1.0, 1], [1, 0]]), "self loop"),
    ("negative", np.array([[0, -1.0], [-1.0, 0]]), "non-negative"),
    ("wrong-shape", np.zeros((3, 3)), "shape"),
    ("nan", np.array([[0, np.nan], [np.nan, 0]]), "finite"),
]


@pytest.mark.parametrize("A,needle", [b[1:] for b in BAD_ADJ], ids=[b[0] for b in BAD_ADJ])
def test_bad_adjacency(A, needle):
    with pytest.raises(ConfigError, match=needle) as ei:
        graphs.laplacian(n=2, adjacency=A)
    assert ei.value.field == "adjacency"


def test_bad_graph_inputs():
    with pytest.raises(ConfigError, match="directed"):
        graphs.laplacian(n=2, graph=nx.DiGraph([(0, 1)]))
    with pytest.raises(ConfigError, match="nodes must be"):
        graphs.laplacian(n=2, graph=nx.Graph([("a", "b")]))
    with pytest.raises(ConfigError, match="self loop"):
        graphs.laplacian(n=2, graph=nx.Graph([(0, 1), (1, 1)]))
    with pytest.raises(ConfigError, match="exactly one"):
        graphs.laplacian([[0, 1]], n=2, adjacency=np.zeros((2, 2)))
    with pytest.raises(ConfigError, match="exactly one"):
        graphs.laplacian(n=2)
    with pytest.raises(ConfigError) as ei:
        graphs.laplacian([[0, 1]], n=0)
    assert ei.value.field == "n"


def test_bad_topology_and_radius_inputs():
    with pytest.raises(ConfigError, match="unknown topology"):
        graphs.topology_edges("ring", 4)
    with pytest.raises(ConfigError, match="radius_edges"):
        graphs.topology_edges("radius", 4)
    with pytest.raises(ConfigError) as ei:
        graphs.radius_edges(np.zeros((3, 2)), -1.0)
    assert ei.value.field == "radius"
    with pytest.raises(ConfigError) as ei:
        graphs.radius_edges(np.zeros((3, 3)), 1.0)
    assert ei.value.field == "p"
    with pytest.raises(ConfigError) as ei:
        graphs.radius_edges(np.array([[0.0, np.inf], [0, 0]]), 1.0)
    assert ei.value.field == "p"
    with pytest.raises(ConfigError):
        graphs.lambda2(sp.csr_array((1, 1)))


def test_radius_edges_boundary_is_inclusive():
    # |p_i - p_j| <= radius (docstring and DESIGN.md): distances exactly 1 and 5 (3-4-5) link
    p = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 4.0]])
    np.testing.assert_array_equal(graphs.radius_edges(p, 1.0), [[0, 1]])
    np.testing.assert_array_equal(graphs.radius_edges(p, 5.0), [[0, 1], [0, 2], [1, 2]])
    assert graphs.radius_edges(p, 1.0 - 1e-12).shape == (0, 2)


# --------------------------------------------------------------------------- issue 12.5


def _two_cliques(k: int, w: float) -> object:
    a = np.ones((2 * k, 2 * k))
    a[:k, k:] = 0.0
    a[k:, :k] = 0.0
    np.fill_diagonal(a, 0.0)
    a[k - 1, k] = a[k, k - 1] = w
    return graphs.laplacian(adjacency=a, n=2 * k)


@pytest.mark.parametrize(("k", "w"), [(300, 1e-12), (100, 1e-14), (60, 1e-9)])
def test_lambda2_below_resolution_is_an_honest_lower_bound_never_lambda3(k: int, w: float) -> None:
    lap = _two_cliques(k, w)
    lam = graphs.lambda2(lap)
    # true lambda2 of two K_k joined by one edge of weight w is close to 2w/k (< the cut
    # bound w * n / (k * k) = 2w/k); lambda3 = k
    upper = w * 2 * k / (k * k)
    assert 0 < lam <= upper
    assert graphs.lambda2_lower_bound(lap) <= lam


def test_resolvable_bridge_is_still_estimated() -> None:
    lap = _two_cliques(100, 1e-3)
    lam = graphs.lambda2(lap)
    dense = np.linalg.eigvalsh(lap.toarray())[1]
    np.testing.assert_allclose(lam, dense, rtol=1e-6)


def test_connected_graph_with_tiny_bridge_is_not_reported_disconnected() -> None:
    from hyswarm.certificates.spectral import lambda2_check

    c = lambda2_check(_two_cliques(100, 1e-14))
    assert c.status == "pass" and c.evidence == "interval"
    assert 0 < c.data["t"] <= 2e-16
    # and a truly disconnected pair is a fail, decided on the edge set
    c0 = lambda2_check(_two_cliques(100, 0.0))
    assert c0.status == "fail"
    assert graphs.lambda2(_two_cliques(100, 0.0)) == 0.0


def test_lambda2_lower_bound_on_weighted_graphs() -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        n = int(rng.integers(2, 12))
        a = np.triu(rng.uniform(0.01, 3.0, (n, n)) * (rng.random((n, n)) < 0.6), 1)
        a = a + a.T
        lap = graphs.laplacian(adjacency=a, n=n)
        lb = graphs.lambda2_lower_bound(lap)
        ev = np.linalg.eigvalsh(lap.toarray())
        if graphs.is_connected(lap):
            assert 0 < lb <= ev[1] + 1e-12 * ev[-1]
        else:
            assert lb == 0.0


def test_graph_check_near_cut_is_not_reported_disconnected() -> None:
    from types import SimpleNamespace

    from hyswarm.validate.checks import graph_check

    cfg = SimpleNamespace(network=SimpleNamespace(topology="explicit", radius=None))
    weak = graph_check(cfg, _two_cliques(100, 1e-14))  # type: ignore[arg-type]
    assert weak.status == "inconclusive" and "DISCONNECTED" not in weak.detail
    cut = graph_check(cfg, _two_cliques(100, 0.0))  # type: ignore[arg-type]
    assert cut.status == "fail" and "DISCONNECTED" in cut.detail
    ok = graph_check(cfg, _two_cliques(100, 1.0))  # type: ignore[arg-type]
    assert ok.status == "pass"


def test_certificates_never_call_a_connected_near_cut_disconnected() -> None:
    # issue 12.5: two K_100 joined by 1e-14; the estimator's per-mode check used to count two
    # "zero" eigenvalues and report the graph disconnected
    import hyswarm.certificates as certs

    lap = _two_cliques(100, 1e-14)
    eig = np.linalg.eigvalsh(lap.toarray())
    assert np.sum(np.abs(eig) <= 1e-9 * eig[-1]) == 2  # what a float spectrum shows
    checks = certs.per_mode_checks(
        "pi",
        np.concatenate([[0.0], np.maximum(eig[1:], graphs.lambda2_lower_bound(lap))]),
        connected=graphs.is_connected(lap),
    )
    assert checks[0].status == "pass" and "disconnected" not in checks[0].detail
    # the same path run_checks takes, compared with a truly cut graph
    cut = _two_cliques(100, 0.0)
    ev = np.linalg.eigvalsh(cut.toarray())
    got = certs.per_mode_checks("pi", ev, connected=graphs.is_connected(cut))[0]
    assert got.status == "fail" and "disconnected" in got.detail


def _small_cases():
    rng = np.random.default_rng(21)
    out = []
    for n in (2, 5, 12, 40, 64):
        e = graphs.topology_edges("cycle", n)
        out.append(("unit cycle", graphs.laplacian(e, n=n)))
        A = (rng.uniform(size=(n, n)) < 0.3) * rng.uniform(0.1, 3.0, size=(n, n))
        A = np.triu(A, 1)
        A = A + A.T
        out.append(("weighted", np.diag(A.sum(axis=1)) - A))
    two = np.zeros((6, 6))
    two[:3, :3] = graphs.laplacian(graphs.topology_edges("complete", 3), n=3).toarray()
    two[3:, 3:] = two[:3, :3]
    out.append(("disconnected", two))
    weak = two.copy()
    weak[2, 3] = weak[3, 2] = -1e-12
    weak[2, 2] += 1e-12
    weak[3, 3] += 1e-12
    out.append(("weak bridge", weak))
    return out


@pytest.mark.parametrize("case", range(len(_small_cases())))
def test_small_dense_lambda2_is_the_general_paths(case, monkeypatch):
    """Up to SMALL_MAX agents lambda2 decides on the dense matrix (no sparse conversions):
    the same value, bit for bit, as the general path, dense or sparse input, disconnected
    (0) and weakly bridged (the general path's proved bound) included."""
    name, L = _small_cases()[case]
    D = np.asarray(L.toarray() if sp.issparse(L) else L, dtype=float)
    fast_dense = graphs.lambda2(D)
    fast_sparse = graphs.lambda2(sp.csr_array(D))
    monkeypatch.setattr(graphs, "SMALL_MAX", 0)
    general = graphs.lambda2(sp.csr_array(D))
    assert fast_dense == general and fast_sparse == general, name
    if name == "disconnected":
        assert general == 0.0
    if name == "weak bridge":
        assert 0.0 < general < 1e-9


def test_dense_block_is_the_sliced_block():
    rng = np.random.default_rng(3)
    blocks = []
    for n in (7, 7, 7):
        A = np.triu((rng.uniform(size=(n, n)) < 0.5) * rng.uniform(0.5, 2.0, size=(n, n)), 1)
        blocks.append(np.diag((A + A.T).sum(axis=1)) - (A + A.T))
    L = sp.csr_array(sp.block_diag(blocks))
    for k in range(3):
        rows = slice(7 * k, 7 * k + 7)
        np.testing.assert_array_equal(graphs.dense_block(L, 7 * k, 7), L[rows][:, rows].toarray())
