"""The compiled loop's Laplacian maintenance: :func:`hyswarm._numba_loop.update_csr` (only the
rows a step's link changes touch) builds exactly the matrix :func:`~hyswarm._numba_loop.
build_csr` builds for the new links, and both are :meth:`hyswarm.model.Graph.build`'s."""

from __future__ import annotations

import numpy as np
import pytest

from hyswarm import _numba_loop as nl
from hyswarm.model import Graph


def _csr(cand, on, N):
    indptr = np.empty(N + 1, np.int64)
    indices = np.empty(N + 2 * cand.shape[0], np.int64)
    data = np.empty(N + 2 * cand.shape[0])
    nl.build_csr(cand, on, N, indptr, indices, data)
    nnz = indptr[N]
    return indptr, indices, data, nnz


def _pairs(rng, N, m):
    i, j = np.triu_indices(N, 1)
    pick = np.sort(rng.choice(i.size, size=min(m, i.size), replace=False))
    return np.ascontiguousarray(np.stack([i[pick], j[pick]], axis=1).astype(np.int64))


@pytest.mark.parametrize("seed", range(12))
def test_update_csr_is_build_csr_of_the_new_links(seed):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(2, 60))
    cand = _pairs(rng, N, int(rng.integers(1, 4 * N)))
    on = rng.random(cand.shape[0]) < 0.5
    indptr, indices, data, _ = _csr(cand, on, N)
    # the build is Graph.build's matrix (its CSR arrays, entry for entry)
    L = Graph.build(cand[on], N, ramp=False).L
    np.testing.assert_array_equal(indptr, L.indptr)
    np.testing.assert_array_equal(indices[: indptr[N]], L.indices)
    np.testing.assert_array_equal(data[: indptr[N]], L.data)
    for _ in range(6):  # a few steps of changes, applied one after the other
        nch = int(rng.integers(1, cand.shape[0] + 1))
        changed = np.sort(rng.choice(cand.shape[0], size=nch, replace=False)).astype(np.int64)
        newon = ~on[changed]
        ip2 = np.full(N + 1, -7, np.int64)
        ix2 = np.full(indices.size, -7, np.int64)
        dt2 = np.full(data.size, np.nan)
        nl.update_csr(indptr, indices, data, N, cand, changed, newon, nch, ip2, ix2, dt2)
        on = on.copy()
        on[changed] = newon
        want_ip, want_ix, want_dt, nnz = _csr(cand, on, N)
        np.testing.assert_array_equal(ip2, want_ip)
        np.testing.assert_array_equal(ix2[:nnz], want_ix[:nnz])
        np.testing.assert_array_equal(dt2[:nnz], want_dt[:nnz])
        indptr, indices, data = ip2, ix2, dt2


def test_update_csr_of_no_change_and_of_isolated_nodes():
    N = 5
    cand = np.array([[0, 1], [1, 4], [3, 4]], np.int64)
    on = np.array([True, False, False])
    indptr, indices, data, _ = _csr(cand, on, N)
    ip2 = np.empty(N + 1, np.int64)
    ix2 = np.empty(indices.size, np.int64)
    dt2 = np.empty(data.size)
    nl.update_csr(indptr, indices, data, N, cand, np.zeros(0, np.int64), np.zeros(0, bool), 0,
                  ip2, ix2, dt2)  # fmt: skip
    np.testing.assert_array_equal(ip2, indptr)
    np.testing.assert_array_equal(ix2[: indptr[N]], indices[: indptr[N]])
    # the last node gains its first links, node 0 loses its only one: degrees 0 and 2 in place
    nl.update_csr(indptr, indices, data, N, cand, np.array([0, 1, 2], np.int64),
                  np.array([False, True, True]), 3, ip2, ix2, dt2)  # fmt: skip
    dense = np.zeros((N, N))
    for r in range(N):
        dense[r, ix2[ip2[r] : ip2[r + 1]]] = dt2[ip2[r] : ip2[r + 1]]
    want = np.zeros((N, N))
    for i, j in ((1, 4), (3, 4)):
        want[i, j] = want[j, i] = -1.0
    np.fill_diagonal(want, -want.sum(axis=1))
    np.testing.assert_array_equal(dense, want)
    assert ip2[1] - ip2[0] == 1 and ix2[0] == 0 and dt2[0] == 0.0  # isolated: its 0 diagonal


def test_radius_batch_logs_each_runs_links_as_its_solo_run_and_the_reference_path():
    """K = 3 perturbed starts of a radius-graph grid as one batch: each run's graph events,
    λ2 and state equal its solo run's bit for bit, and the reference path's (``loop="python"``),
    with the log budget binding in one run only (the runs' link logs are kept apart)."""
    from hyswarm.simulate import Settings, simulate, simulate_batch
    from tests.test_loop import _grid, _identical

    cfg = _grid(6, seed=8, vmax=1.0, t_end=1.0)
    rng = np.random.default_rng(3)
    p0 = np.asarray(cfg.swarm.p0)[None] + rng.normal(scale=0.05, size=(3, cfg.n, 2))
    v0 = np.repeat(np.asarray(cfg.swarm.v0)[None], 3, axis=0)
    v0[1] *= 0.2  # a slow run: few changes, under the budget the others exceed
    s = Settings(check_halving=False, assess_safety=False, max_graph_events=12)
    batch = simulate_batch(cfg, p0=p0, v0=v0, settings=s)
    ref = simulate_batch(cfg, p0=p0, v0=v0, settings=Settings(
        check_halving=False, assess_safety=False, max_graph_events=12, loop="python"))  # fmt: skip
    logged = [tr.run.graph_events_logged for tr in batch]
    assert min(tr.run.graph_changes for tr in batch) > 0
    assert logged[1] < 12 and max(logged) == 12
    for k in range(3):
        solo = simulate(cfg, p0=p0[k], v0=v0[k], settings=s)
        _identical(batch[k], solo)
        assert np.array_equal(batch[k].lambda2, solo.lambda2)
        _identical(batch[k], ref[k])
        assert np.array_equal(batch[k].lambda2, ref[k].lambda2)
        assert sum(e.cause == "graph" for e in batch[k].events) == logged[k]
