"""Communication graphs: edge sets, Laplacians, connectivity and spectra.

The paper (section 4) uses an undirected graph with adjacency matrix ``A``
(``A_ij = 1`` when agents ``i`` and ``j`` communicate), degree matrix
``D_ii = sum_j A_ij`` and Laplacian ``L = D - A``.  For a connected graph the
eigenvalues are ``0 = lambda_1 < lambda_2 <= ... <= lambda_n``.

Edges are ``(m, 2)`` integer arrays with ``i < j`` in every row, rows sorted
lexicographically.  Laplacians are ``scipy.sparse.csr_array`` of dtype float64.
The communication-radius graph of section 2 is built with a k-d tree
(:func:`radius_edges`), in time close to linear in ``n``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .errors import ConfigError

__all__ = [
    "TOPOLOGIES",
    "DENSE_MAX",
    "validate_edges",
    "laplacian",
    "topology_edges",
    "radius_edges",
    "edges_of",
    "degrees",
    "is_connected",
    "spectrum",
    "lambda2",
    "lambda2_lower_bound",
    "lambda_max",
]

#: Topology names accepted by the configuration (``network.topology``).
TOPOLOGIES: tuple[str, ...] = ("complete", "path", "cycle", "star", "radius", "explicit")

#: Largest ``n`` for which :func:`lambda2` / :func:`lambda_max` use a dense ``eigh``.
DENSE_MAX = 500

#: Up to this ``n`` :func:`lambda2` decides everything on the dense matrix (no sparse
#: conversions: campaign trials and small batch runs call it once per graph change).
SMALL_MAX = 64

_NAMED = ("complete", "path", "cycle", "star")


def _check_n(n: Any, field: str = "n") -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ConfigError(field, f"expected a positive integer number of agents, got {n!r}")
    if int(n) < 1:
        raise ConfigError(field, f"expected a positive integer number of agents, got {n!r}")
    return int(n)


def _sort_rows(e: NDArray[np.int64]) -> NDArray[np.int64]:
    if e.shape[0] == 0:
        return e
    order = np.lexsort((e[:, 1], e[:, 0]))
    return np.ascontiguousarray(e[order])


def validate_edges(edges: ArrayLike, n: int, *, field: str = "edges") -> NDArray[np.int64]:
    """Check an undirected edge list and return it in canonical form.

    Parameters
    ----------
    edges : array_like, shape (m, 2)
        Integer node pairs; ``(i, j)`` and ``(j, i)`` denote the same edge.
    n : int
        Number of nodes; every index must lie in ``[0, n)``.
    field : str, keyword-only
        Dotted name used in error messages (e.g. ``"network.edges"``).

    Returns
    -------
    ndarray of int64, shape (m, 2)
        Rows ``(i, j)`` with ``i < j``, sorted lexicographically.

    Raises
    ------
    ConfigError
        Wrong shape, non-integer entries, an index out of range, a self loop or
        a duplicate edge (the message names the offending row).
    """
    n = _check_n(n)
    raw = np.asarray(edges)
    if raw.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if raw.ndim != 2 or raw.shape[1] != 2:
        raise ConfigError(field, f"expected an (m, 2) array of node pairs, got shape {raw.shape}")
    if raw.dtype.kind == "f":
        if not np.all(np.isfinite(raw)) or not np.all(raw == np.round(raw)):
            bad = int(np.argmax(~np.isfinite(raw).all(axis=1) | (raw != np.round(raw)).any(axis=1)))
            raise ConfigError(
                field, f"expected integer node indices, got row {bad} = {raw[bad].tolist()}"
            )
    elif raw.dtype.kind not in "iu":
        raise ConfigError(field, f"expected integer node indices, got dtype {raw.dtype}")
    e = raw.astype(np.int64)
    out = (e < 0) | (e >= n)
    if out.any():
        bad = int(np.argmax(out.any(axis=1)))
        raise ConfigError(
            field, f"edge {bad} = {e[bad].tolist()} has a node index outside [0, {n - 1}] (n={n})"
        )
    loops = e[:, 0] == e[:, 1]
    if loops.any():
        bad = int(np.argmax(loops))
        raise ConfigError(field, f"edge {bad} = {e[bad].tolist()} is a self loop; expected i != j")
    canon = np.sort(e, axis=1)
    key = canon[:, 0] * n + canon[:, 1]
    uniq, first, counts = np.unique(key, return_index=True, return_counts=True)
    if uniq.size != key.size:
        dup_key = uniq[np.argmax(counts > 1)]
        rows = np.flatnonzero(key == dup_key)
        raise ConfigError(
            field,
            f"duplicate edge {canon[rows[0]].tolist()} (rows {rows.tolist()}); "
            "each undirected edge must appear once",
        )
    return _sort_rows(canon)


def _laplacian_from_adjacency(a: sp.csr_array) -> sp.csr_array:
    deg = np.asarray(a.sum(axis=1)).ravel()
    lap = sp.diags_array(deg, format="csr") - a
    lap = sp.csr_array(lap, dtype=np.float64)
    lap.sum_duplicates()
    lap.eliminate_zeros()
    lap.sort_indices()
    return lap


def _adjacency_from_edges(e: NDArray[np.int64], n: int) -> sp.csr_array:
    rows = np.concatenate([e[:, 0], e[:, 1]])
    cols = np.concatenate([e[:, 1], e[:, 0]])
    data = np.ones(rows.size, dtype=np.float64)
    return sp.csr_array(sp.coo_array((data, (rows, cols)), shape=(n, n)))


def _validate_adjacency(adjacency: Any, n: int) -> sp.csr_array:
    field = "adjacency"
    if sp.issparse(adjacency):
        a = sp.csr_array(adjacency, dtype=np.float64)
    else:
        arr = np.asarray(adjacency)
        if arr.dtype.kind not in "biuf":
            raise ConfigError(field, f"expected a numeric (n, n) matrix, got dtype {arr.dtype}")
        a = sp.csr_array(arr.astype(np.float64))
    if a.shape != (n, n):
        raise ConfigError(field, f"expected shape ({n}, {n}), got {a.shape}")
    a.sum_duplicates()
    if not np.all(np.isfinite(a.data)):
        raise ConfigError(field, "entries must be finite, got NaN or inf")
    if np.any(a.data < 0):
        raise ConfigError(
            field, f"entries must be non-negative weights, got {float(a.data.min())!r}"
        )
    diag = a.diagonal()
    if np.any(diag != 0):
        i = int(np.argmax(diag != 0))
        raise ConfigError(
            field, f"diagonal entry ({i}, {i}) = {diag[i]!r}: self loops are not allowed"
        )
    asym = abs(a - a.T)
    if asym.nnz and float(asym.max()) > 0:
        coo = sp.coo_array(asym)
        k = int(np.argmax(coo.data))
        i, j = int(coo.row[k]), int(coo.col[k])
        raise ConfigError(
            field,
            f"must be symmetric (undirected graph): A[{i},{j}] = {a[i, j]!r} but "
            f"A[{j},{i}] = {a[j, i]!r}",
        )
    return a


def _edges_from_networkx(graph: Any, n: int) -> NDArray[np.int64]:
    field = "graph"
    if not hasattr(graph, "nodes") or not hasattr(graph, "edges"):
        raise ConfigError(field, f"expected a networkx graph, got {type(graph).__name__}")
    if getattr(graph, "is_directed", lambda: False)():
        raise ConfigError(field, "expected an undirected networkx graph, got a directed one")
    if getattr(graph, "is_multigraph", lambda: False)():
        raise ConfigError(field, "expected a simple graph, got a multigraph")
    nodes = set(graph.nodes)
    if nodes != set(range(n)):
        extra = sorted(nodes - set(range(n)), key=repr)[:3]
        raise ConfigError(
            field,
            f"nodes must be exactly the integers 0..{n - 1} (n={n}); got {len(nodes)} nodes"
            + (f", e.g. unexpected {extra}" if extra else ""),
        )
    e = np.array(list(graph.edges), dtype=np.int64).reshape(-1, 2)
    return validate_edges(e, n, field=field)


def laplacian(
    edges: ArrayLike | None = None,
    *,
    n: int,
    adjacency: Any = None,
    graph: Any = None,
) -> sp.csr_array:
    r"""Graph Laplacian :math:`L = D - A` (section 4 of the paper).

    Exactly one of ``edges``, ``adjacency`` or ``graph`` must be given.

    Parameters
    ----------
    edges : array_like, shape (m, 2), optional
        Undirected edge list (unit weights); validated by :func:`validate_edges`.
    n : int, keyword-only
        Number of agents.
    adjacency : array_like or sparse, shape (n, n), optional
        Symmetric non-negative adjacency matrix with zero diagonal (weights allowed).
    graph : networkx.Graph, optional
        Undirected simple graph whose nodes are ``0..n-1`` (edge weights ignored).

    Returns
    -------
    scipy.sparse.csr_array, float64, shape (n, n)
        Symmetric, rows summing to zero, positive semidefinite.
    """
    n = _check_n(n)
    given = [x is not None for x in (edges, adjacency, graph)]
    if sum(given) != 1:
        raise ConfigError(
            "edges",
            f"give exactly one of edges=, adjacency=, graph= (got {sum(given)})",
        )
    if adjacency is not None:
        return _laplacian_from_adjacency(_validate_adjacency(adjacency, n))
    if graph is not None:
        e = _edges_from_networkx(graph, n)
    else:
        assert edges is not None
        e = validate_edges(edges, n)
    return _laplacian_from_adjacency(_adjacency_from_edges(e, n))


def topology_edges(name: str, n: int) -> NDArray[np.int64]:
    """Edges of a named topology on ``n`` nodes.

    ``complete``: every pair; ``path``: ``i -- i+1`` (the paper's Figures 1-2
    graph); ``cycle``: the path plus ``0 -- n-1`` (for ``n >= 3``); ``star``:
    node 0 linked to every other node.

    Returns
    -------
    ndarray of int64, shape (m, 2), ``i < j``, rows sorted.
    """
    n = _check_n(n)
    if name in ("radius", "explicit"):
        raise ConfigError(
            "topology",
            f"{name!r} has no fixed edge set: use radius_edges(p, radius) for 'radius' "
            "or give the edges for 'explicit'",
        )
    if name not in _NAMED:
        raise ConfigError("topology", f"unknown topology {name!r}; expected one of {TOPOLOGIES}")
    idx = np.arange(n, dtype=np.int64)
    if name == "complete":
        i, j = np.triu_indices(n, k=1)
        e = np.stack([i, j], axis=1).astype(np.int64)
    elif name == "path":
        e = np.stack([idx[:-1], idx[1:]], axis=1)
    elif name == "cycle":
        e = np.stack([idx[:-1], idx[1:]], axis=1)
        if n >= 3:
            e = np.concatenate([e, np.array([[0, n - 1]], dtype=np.int64)])
    else:  # star
        e = np.stack([np.zeros(n - 1, dtype=np.int64), idx[1:]], axis=1)
    return _sort_rows(e.reshape(-1, 2))


def radius_edges(p: ArrayLike, radius: float) -> NDArray[np.int64]:
    """Edges of the communication-radius graph: ``i -- j`` iff ``|p_i - p_j| <= radius``.

    Built with ``scipy.spatial.cKDTree.query_pairs`` (cost close to linear in
    ``n`` at bounded density), never with a dense distance matrix.

    Parameters
    ----------
    p : array_like, shape (n, 2)
        Agent positions (finite).
    radius : float
        Communication radius, finite and ``> 0``.

    Returns
    -------
    ndarray of int64, shape (m, 2), ``i < j``, rows sorted.
    """
    pos = np.asarray(p, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ConfigError("p", f"expected positions of shape (n, 2), got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ConfigError("p", "positions must be finite, got NaN or inf")
    r = float(radius)
    if not np.isfinite(r) or r <= 0:
        raise ConfigError("radius", f"expected a finite communication radius > 0, got {radius!r}")
    if pos.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = cKDTree(pos).query_pairs(r, output_type="ndarray")
    return _sort_rows(np.asarray(pairs, dtype=np.int64).reshape(-1, 2))


def edges_of(L: Any) -> NDArray[np.int64]:
    """Edge list ``(i < j)`` of the non-zero off-diagonal pattern of ``L``."""
    coo = sp.coo_array(sp.triu(sp.csr_array(L), k=1))
    mask = coo.data != 0
    e = np.stack([coo.row[mask], coo.col[mask]], axis=1).astype(np.int64)
    return _sort_rows(e.reshape(-1, 2))


def degrees(L: Any) -> NDArray[np.float64]:
    """Diagonal of ``L`` (the weighted degree of each node)."""
    return np.asarray(sp.csr_array(L).diagonal(), dtype=np.float64)


def _as_laplacian(L: Any) -> sp.csr_array:
    lap = sp.csr_array(L, dtype=np.float64)
    if lap.ndim != 2 or lap.shape[0] != lap.shape[1]:
        raise ConfigError("L", f"expected a square Laplacian, got shape {lap.shape}")
    return lap


def _negative_weight(i: int, j: int, value: float) -> ConfigError:
    return ConfigError("L", f"negative edge weight {-value:.6g} between nodes {i} and {j} (a "
                       "positive off-diagonal entry): lambda2 is defined for Laplacians of graphs "
                       "with non-negative weights")  # fmt: skip


def _check_weights(lap: sp.csr_array) -> None:
    """Raise :class:`ConfigError` naming the first negative edge weight (a positive
    off-diagonal entry) of ``lap``: every spectral function here assumes ``L = D - A``, ``A >= 0``."""
    rows = np.repeat(np.arange(lap.shape[0]), np.diff(lap.indptr))
    bad = np.flatnonzero((lap.indices != rows) & (lap.data > 0))
    if bad.size:
        k = int(bad[0])
        raise _negative_weight(int(rows[k]), int(lap.indices[k]), float(lap.data[k]))


def is_connected(L: Any) -> bool:
    """True when the graph of ``L`` has a single connected component."""
    lap = _as_laplacian(L)
    if lap.shape[0] <= 1:
        return True
    ncomp, _ = connected_components(abs(lap), directed=False)
    return bool(ncomp == 1)


def spectrum(L: Any) -> NDArray[np.float64]:
    """All eigenvalues of ``L`` in ascending order (dense ``eigvalsh``; O(n^3))."""
    lap = _as_laplacian(L)
    return np.asarray(np.linalg.eigvalsh(lap.toarray()), dtype=np.float64)


def _start_vector(n: int) -> NDArray[np.float64]:
    v0 = np.random.default_rng(20060614).standard_normal(n)
    return v0 - v0.mean()


BANDED_WORK_MAX = 5e7
""":func:`_lambda2_banded` is used while its Cholesky costs at most this many multiply-adds
(``n b²``, ``b`` the bandwidth of the reverse Cuthill-McKee order: a 32 x 32 radius grid has
``b`` about 50); wider graphs take SuperLU."""

LANCZOS_WORDS_MAX = 4_000_000
"""At most this many floats of Lanczos basis (``n`` per iteration) for :func:`_lambda2_banded`."""


def _lambda2_banded(lap: sp.csr_array, k: int, tol: float) -> float | None:
    """:func:`_lambda2_sparse`'s method and stopping rule, compiled
    (:mod:`hyswarm._numba_lambda2`: banded Cholesky of the grounded Laplacian in reverse
    Cuthill-McKee order, fully re-orthogonalised Lanczos on ``L^+``, ARPACK's acceptance test
    ``|beta s| <= tol theta``, then the Rayleigh quotient with ``L``).  ``None`` when the band
    is too wide (:data:`BANDED_WORK_MAX`) or the compiled iteration does not converge within
    :data:`LANCZOS_WORDS_MAX` (the caller then uses SuperLU and ARPACK)."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    from . import _numba_lambda2

    n = lap.shape[0]
    maxit = min(300, LANCZOS_WORDS_MAX // n)
    if n < 3 or maxit < 8:
        return None
    csr = sp.csr_array(lap)
    csr.sort_indices()
    indptr = np.asarray(csr.indptr, dtype=np.int64)
    indices = np.asarray(csr.indices, dtype=np.int64)
    data = np.asarray(csr.data, dtype=np.float64)
    perm = np.asarray(reverse_cuthill_mckee(csr, symmetric_mode=True), dtype=np.int64)
    order = np.ascontiguousarray(perm[perm != k])
    pos = np.full(n, -1, np.int64)
    pos[order] = np.arange(n - 1)
    kern: Any = _numba_lambda2
    b = int(kern.bandwidth(indptr, indices, n, k, pos))
    if (n - 1) * float(b + 1) ** 2 > BANDED_WORK_MAX:
        return None
    ok, theta, rq = kern.lambda2_banded(indptr, indices, data, n, k, order, pos, b,
                                        _start_vector(n), float(tol), maxit)  # fmt: skip
    if not ok:
        return None
    if not np.isfinite(rq) or rq <= 0:  # pragma: no cover - defensive (as _lambda2_sparse)
        return float(1.0 / theta)
    return float(rq)


def _lambda2_sparse(lap: sp.csr_array, *, tol: float) -> float:
    """lambda_2 of a connected Laplacian via Lanczos on its pseudo-inverse.

    ``L^+`` restricted to ``1^perp`` is applied exactly with a sparse LU of the
    grounded Laplacian (``L`` with the row and column of the highest-degree node
    removed, non-singular when the graph is connected): for ``b`` with zero mean,
    ``y`` solving the grounded system (``y_k = 0``) satisfies ``L y = b`` and its
    mean-free part is ``L^+ b``.  The largest eigenvalue of ``L^+`` is
    ``1/lambda_2``, well separated from ``1/lambda_3`` in the graphs we meet, so
    Lanczos converges in few iterations even when ``lambda_2`` is tiny.  The
    eigenvector is then refined by one Rayleigh quotient with ``L`` itself.
    """
    n = lap.shape[0]
    k = int(np.argmax(lap.diagonal()))
    fast = _lambda2_banded(lap, k, tol)
    if fast is not None:
        return fast
    keep = np.concatenate([np.arange(k), np.arange(k + 1, n)])
    grounded = sp.csc_array(lap[keep][:, keep])
    lu = spla.splu(grounded)

    def matvec(b: NDArray[np.float64]) -> NDArray[np.float64]:
        b = np.asarray(b, dtype=np.float64).ravel()
        b = b - b.mean()
        y = np.zeros(n)
        y[keep] = lu.solve(b[keep])
        return y - y.mean()

    op = spla.LinearOperator((n, n), matvec=matvec, dtype=np.float64)
    vals, vecs = spla.eigsh(op, k=1, which="LA", v0=_start_vector(n), tol=tol, maxiter=10 * n)
    v = vecs[:, 0]
    v = v - v.mean()
    rq = float(v @ (lap @ v) / (v @ v))
    if not np.isfinite(rq) or rq <= 0:  # pragma: no cover - defensive
        return float(1.0 / vals[0])
    return rq


def lambda2_lower_bound(L: Any) -> float:
    r"""A proved lower bound on :math:`\lambda_2(L)` from the graph alone (0 if disconnected).

    :math:`L \succeq w_{min} L_u` (Loewner order) with :math:`w_{min}` the smallest positive
    edge weight and :math:`L_u` the unit-weight Laplacian of the same edge set, since the
    difference is a Laplacian with non-negative weights; and every connected unit-weight
    graph on ``n`` nodes has :math:`\lambda_2(L_u) \ge 2(1-\cos(\pi/n))` (Fiedler 1973).
    The product is evaluated in exact rationals against a ball-arithmetic bound on the
    cosine term (:func:`hyswarm.rigorous.bounds.path_lambda2_lower`) and rounded down.
    """
    import math

    from .rigorous.bounds import path_lambda2_lower

    lap = _as_laplacian(L)
    _check_weights(lap)
    n = lap.shape[0]
    if n < 2 or not is_connected(lap):
        return 0.0
    off = sp.coo_array(lap)
    w = -off.data[(off.row != off.col) & (off.data < 0)]
    from fractions import Fraction

    q = Fraction(float(w.min())) * path_lambda2_lower(n)
    f = float(q)
    return f if f <= q else math.nextafter(f, 0.0)


def _weak_cut_upper(lap: sp.csr_array, rel: float = 1e-6) -> float | None:
    r"""Upper bound on :math:`\lambda_2` from a cut through weak edges, or ``None``.

    Edges lighter than ``rel`` times the heaviest are removed; if that disconnects the graph,
    the indicator :math:`x = \mathbf 1_S - |S|/n` of the largest remaining component gives
    :math:`\lambda_2 \le x^TLx/x^Tx = w(S, \bar S)\, n / (|S|(n-|S|))`.
    """
    coo = sp.coo_array(lap)
    off = (coo.row != coo.col) & (coo.data < 0)
    w = -coo.data[off]
    if w.size == 0:
        return None
    keep = w >= rel * float(w.max())
    if np.all(keep):
        return None
    n = lap.shape[0]
    r, c = coo.row[off][keep], coo.col[off][keep]
    strong = sp.csr_array((np.ones(r.size), (r, c)), shape=(n, n))
    ncomp, lab = connected_components(strong, directed=False)
    if ncomp == 1:
        return None
    big = int(np.argmax(np.bincount(lab)))
    ins = lab == big
    s_size = int(ins.sum())
    cut = float(np.sum(w[ins[coo.row[off]] != ins[coo.col[off]]])) / 2.0
    return cut * n / (s_size * (n - s_size))


def dense_block(L: Any, start: int, n: int) -> NDArray[np.float64]:
    """The dense ``n x n`` diagonal block of the CSR matrix ``L`` at rows/columns
    ``start:start + n`` (a run of a batch), read from its arrays (no sparse slicing)."""
    csr = L if isinstance(L, sp.csr_array | sp.csr_matrix) else sp.csr_array(L)
    a, b = int(csr.indptr[start]), int(csr.indptr[start + n])
    cols = np.asarray(csr.indices[a:b], dtype=np.int64) - start
    rows = np.repeat(np.arange(n), np.diff(csr.indptr[start : start + n + 1]))
    keep = (cols >= 0) & (cols < n)
    out = np.zeros((n, n))
    np.add.at(out, (rows[keep], cols[keep]), np.asarray(csr.data[a:b], dtype=float)[keep])
    return out


def _lambda2_small(D: NDArray[np.float64]) -> float | None:
    """:func:`lambda2`'s answer on a small dense Laplacian when it is the plain estimate
    (connected, no weak edges, estimate above the resolution), else ``None`` (the caller
    takes the general path).  The same decisions on the same numbers: connectivity from the
    non-zero off-diagonal pattern, ``scale`` the largest absolute row sum accumulated in
    column order (as the sparse row sum does), ``eigvalsh`` of the same matrix."""
    n = D.shape[0]
    if not np.all(np.isfinite(D)):
        return None
    adj = D != 0
    np.fill_diagonal(adj, False)
    off = D[adj]
    if np.any(off > 0):  # as _check_weights on the general path
        i, j = (int(a[0]) for a in np.nonzero(adj & (D > 0)))
        raise _negative_weight(i, j, float(D[i, j]))
    seen = np.zeros(n, bool)
    seen[0] = True
    front = seen.copy()
    while front.any():
        nxt = adj[front].any(axis=0) & ~seen
        seen |= nxt
        front = nxt
    if not seen.all():
        return 0.0
    w = -off[off < 0]
    if w.size == 0 or np.any(w < 1e-6 * float(w.max())):  # weak edges: the general path
        return None
    scale = float(np.cumsum(np.abs(D), axis=1)[:, -1].max())
    est = float(np.linalg.eigvalsh(D)[1])
    return est if est > 8.0 * n * np.finfo(float).eps * scale else None


def lambda2(L: Any, *, method: str = "auto", tol: float = 1e-10) -> float:
    r"""Algebraic connectivity :math:`\lambda_2(L)` (second-smallest eigenvalue).

    Parameters
    ----------
    L : sparse or array, shape (n, n), ``n >= 2``
        Graph Laplacian.
    method : {"auto", "dense", "sparse"}, keyword-only
        ``"auto"`` uses dense ``eigvalsh`` for ``n <= DENSE_MAX`` and otherwise a
        sparse Lanczos iteration on the pseudo-inverse (see ``_lambda2_sparse``).
    tol : float, keyword-only
        Relative tolerance of the sparse iteration.

    Returns
    -------
    float
        Raises :class:`~hyswarm.errors.ConfigError` (field ``L``) for a negative edge weight
        (a positive off-diagonal entry), on every path: ``L`` must be a Laplacian of a graph
        with non-negative weights (a config never builds another).
        ``0.0`` exactly when the graph is disconnected, decided **combinatorially** on the
        edges of positive weight (never from the sign of a floating-point eigenvalue).  For a
        connected graph, the estimate when floating point resolves it; when it does not
        (below ``8 n u ||L||`` for the dense path, or above the upper bound of a cut through
        weak edges, :func:`_weak_cut_upper`), the proved lower bound
        :func:`lambda2_lower_bound` instead — a small honest number, never
        :math:`\lambda_3`.
    """
    small = method in ("auto", "dense")  # the dense path: decided on the dense matrix
    if (small and isinstance(L, np.ndarray) and L.ndim == 2 and L.shape[0] == L.shape[1]
            and 2 <= L.shape[0] <= SMALL_MAX):  # fmt: skip
        fast = _lambda2_small(np.asarray(L, dtype=np.float64))
        if fast is not None:
            return fast
        small = False
    lap = _as_laplacian(L)
    n = lap.shape[0]
    if n < 2:
        raise ConfigError("L", f"lambda2 needs at least 2 nodes, got n={n}")
    if method not in ("auto", "dense", "sparse"):
        raise ConfigError("method", f"expected 'auto', 'dense' or 'sparse', got {method!r}")
    _check_weights(lap)
    if small and n <= SMALL_MAX:
        fast = _lambda2_small(lap.toarray())
        if fast is not None:
            return fast
    if not is_connected(lap):
        return 0.0
    scale = float(abs(lap).sum(axis=1).max())
    if method == "dense" or (method == "auto" and n <= DENSE_MAX):
        ev = np.linalg.eigvalsh(lap.toarray())
        est = float(ev[1])
        resolution = 8.0 * n * np.finfo(float).eps * scale
    else:
        est = _lambda2_sparse(lap, tol=tol)
        resolution = 1e3 * n * np.finfo(float).eps * scale
    ub = _weak_cut_upper(lap)
    if est > resolution and (ub is None or est <= ub * (1.0 + 1e-9)):
        return est
    return max(lambda2_lower_bound(lap), est - resolution if ub is None else 0.0)


def lambda_max(L: Any, *, method: str = "auto", tol: float = 1e-10) -> float:
    """Largest eigenvalue of ``L`` (dense for ``n <= DENSE_MAX``, else Lanczos)."""
    lap = _as_laplacian(L)
    n = lap.shape[0]
    if method not in ("auto", "dense", "sparse"):
        raise ConfigError("method", f"expected 'auto', 'dense' or 'sparse', got {method!r}")
    if lap.nnz == 0:
        return 0.0
    if method == "dense" or (method == "auto" and n <= DENSE_MAX) or n < 3:
        return float(np.linalg.eigvalsh(lap.toarray())[-1])
    try:
        vals = spla.eigsh(
            lap,
            k=1,
            which="LA",
            v0=_start_vector(n) + 1e-3,
            tol=tol,
            maxiter=30,
            return_eigenvectors=False,
        )
        return float(vals[0])
    except spla.ArpackNoConvergence:
        pass
    # Clustered top of the spectrum (e.g. a long path): shift-invert just above a proven
    # upper bound, so the eigenvalue nearest the shift is lambda_max itself.
    d = lap.diagonal()
    ub = 2.0 * float(d.max())  # Gershgorin
    e = edges_of(lap)
    if e.size and np.all(
        lap.data[lap.indices != np.repeat(np.arange(n), np.diff(lap.indptr))] == -1
    ):
        ub = min(ub, float((d[e[:, 0]] + d[e[:, 1]]).max()))  # Anderson-Morley (unit weights)
    sigma = ub * (1 + 1e-6) + 1e-9
    vals = spla.eigsh(
        lap,
        k=1,
        sigma=sigma,
        which="LM",
        v0=_start_vector(n) + 1e-3,
        tol=tol,
        return_eigenvectors=False,
    )
    return float(vals[0])
