"""graph.initial: connectivity from the edge set, lambda2 judged relative to the weight scale."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from hyswarm import graphs
from hyswarm.validate.checks import graph_check

NET = SimpleNamespace(network=SimpleNamespace(topology="path", radius=None))


def _path(n: int, offset: int = 0) -> np.ndarray:
    return np.stack([np.arange(n - 1), np.arange(1, n)], axis=1) + offset


def test_a_path_of_1e5_agents_is_connected() -> None:
    """lambda2 = 2(1 - cos(pi/n)) = 9.87e-10 < the old absolute 1e-9 (inconclusive before)."""
    n = 100_000
    c = graph_check(NET, graphs.laplacian(_path(n), n=n))
    assert c.status == "pass", c.detail
    assert c.margin is not None and 0.0 < c.margin <= 2 * (1 - np.cos(np.pi / n)) * (1 + 1e-6)


def test_two_long_paths_are_disconnected() -> None:
    n = 50_000
    e = np.concatenate([_path(n), _path(n, offset=n)])
    c = graph_check(NET, graphs.laplacian(e, n=2 * n))
    assert c.status == "fail" and c.margin == 0.0 and "DISCONNECTED" in c.detail


def test_relative_to_the_weight_scale() -> None:
    """The same path with every weight times 1e-6 (lambda2 9.87e-16) is the same verdict; a
    bridge at 1e-14 of the other weights between two cliques stays inconclusive."""
    n = 100_000
    A = graphs.laplacian(_path(n), n=n) * 1e-6
    assert graph_check(NET, A).status == "pass"
    k = 50
    full = np.ones((2 * k, 2 * k))
    full[:k, k:] = full[k:, :k] = 0.0
    full[k - 1, k] = full[k, k - 1] = 1e-14
    np.fill_diagonal(full, 0.0)
    c = graph_check(NET, graphs.laplacian(adjacency=full, n=2 * k))
    assert c.status == "inconclusive", c.detail
