"""Neighbour queries of a batch (K runs of ``n`` agents, rows ``k n .. (k+1) n - 1``).

Pairs are always *within* a run.  Runs are placed side by side for one k-d tree
(run ``k`` shifted by ``k * W`` along x, ``W`` larger than any run's extent plus
the query radius) and every distance that decides is recomputed from the
unshifted positions, so the shift never changes a result: a run of a batch sees
exactly the pairs it sees alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = ["min_distance_runs", "near_pairs", "radius_pairs"]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def _shifted(p: Array, n: int, K: int, radius: float) -> Array:
    if K == 1:
        return p
    lo = p.min(axis=0)
    span = float(np.max(p.max(axis=0) - lo))
    W = 2.0 * span + 4.0 * radius + 1.0
    q = p - lo
    q = q.copy()
    q[:, 0] += np.repeat(np.arange(K) * W, n)
    return q


def _slack(radius: float, p: Array, K: int) -> float:
    """Query enlargement covering the rounding of the shifted coordinates."""
    scale = float(np.max(np.abs(p))) + radius if p.size else radius
    return 1e-9 * (scale * (2 * K + 1)) + 1e-12


def _exact(p: Array, i: IntArray, j: IntArray, radius: float) -> NDArray[np.bool_]:
    r = p[j] - p[i]
    return np.asarray(np.hypot(r[:, 0], r[:, 1]) <= radius)


def radius_pairs(p: Array, radius: float, n: int, K: int) -> IntArray:
    """Undirected edges ``|p_i - p_j| <= radius`` within each run, ``i < j``, rows sorted.

    The distance test is ``hypot(p_j - p_i) <= radius`` (as the radius graph's link test):
    by the compiled cell list :func:`hyswarm._numba_loop.verlet_pairs` when the runs are
    compact enough for it (10^5 agents: 19 ms against 150 ms for the k-d tree), else by the
    k-d tree with every candidate re-decided by ``hypot``."""
    if p.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    r = float(radius)
    if r > 0 and np.isfinite(r) and np.all(np.isfinite(p)):
        from . import _numba_loop

        ok, pairs = _numba_loop.verlet_pairs(np.ascontiguousarray(p, dtype=float), n, K, r)
        if ok:
            return np.asarray(pairs)
    q = _shifted(p, n, K, radius)
    r = radius * (1.0 + 1e-12) + _slack(radius, p, K)  # a superset, then hypot decides
    pr = cKDTree(q).query_pairs(r, output_type="ndarray").astype(np.int64)
    if pr.size:
        pr = pr[_exact(p, pr[:, 0], pr[:, 1], radius)]
    if pr.size:
        pr = np.sort(pr, axis=1)
        pr = pr[np.lexsort((pr[:, 1], pr[:, 0]))]
    return np.ascontiguousarray(pr.reshape(-1, 2))


def near_pairs(p: Array, agents: IntArray | None, radius: Any, n: int, K: int) -> IntArray:
    """Directed pairs ``(a, j)``, ``a`` in ``agents`` (all if ``None``), ``j != a`` in the same
    run with ``|p_j - p_a| <= radius`` (a scalar, or one radius per agent of ``agents``)."""
    if agents is None:
        up = radius_pairs(p, float(radius), n, K)
        if not up.size:
            return np.zeros((0, 2), np.int64)
        return np.concatenate([up, up[:, ::-1]])
    if agents.size == 0:
        return np.zeros((0, 2), np.int64)
    rad = np.broadcast_to(np.asarray(radius, dtype=float), agents.shape)
    big = float(np.max(rad))
    q = _shifted(p, n, K, big)
    r = rad if K == 1 else rad + _slack(big, p, K)
    lists = cKDTree(q).query_ball_point(q[agents], r)
    lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    dst = np.fromiter((j for x in lists for j in x), dtype=np.int64, count=int(lens.sum()))
    src = np.repeat(agents, lens)
    rs = np.repeat(rad, lens)
    keep = dst != src
    src, dst, rs = src[keep], dst[keep], rs[keep]
    if K > 1 and src.size:
        d = p[dst] - p[src]
        ok = np.hypot(d[:, 0], d[:, 1]) <= rs
        src, dst = src[ok], dst[ok]
    return np.stack([src, dst], axis=1)


def min_distance_runs(p: Array, n: int, K: int) -> Array:
    """Smallest pairwise agent distance of each run, (K,) (``inf`` for a single agent)."""
    if n < 2:
        return np.full(K, np.inf)
    P = p.reshape(K, n, 2)
    if n <= 64:  # all pairs, compiled
        out = np.empty(K)
        _jit().min_pair_distance(np.ascontiguousarray(P), out)
        return out
    out = np.empty(K)
    if np.all(np.isfinite(P)):  # a compiled cell list (10^5 agents: ~20 ms, the k-d tree ~300 ms)
        from . import _numba_safety

        if _numba_safety.min_pair_distance_cells(np.ascontiguousarray(P, dtype=float), out):
            return out
    for k in range(K):
        dk, jk = cKDTree(P[k]).query(P[k], k=2)
        j = jk[:, 1]
        r = P[k][j] - P[k]
        out[k] = float(np.min(np.hypot(r[:, 0], r[:, 1])))
    return out


# --------------------------------------------------------------------------------- compiled RHS
#
# Law (16) and the estimators (17)/(13)/(14) as numba kernels over agent rows, with the
# Laplacian in CSR form (diagonal included).  hyswarm.controller.control_law and
# hyswarm.consensus are the reference formulas; tests/test_simulate.py checks the kernels
# against them.  Compiled once per machine (``cache=True`` writes to __pycache__).

_NUMBA: Any = None


def _jit() -> Any:
    """The compiled kernels (imported lazily: numba costs ~0.3 s to import)."""
    global _NUMBA
    if _NUMBA is None:
        from . import _numba_kernels

        _NUMBA = _numba_kernels
    return _NUMBA
