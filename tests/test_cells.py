"""The one compiled cell list (:mod:`hyswarm._numba_cells`), shared by the Verlet list of the
radius graph (``_numba_loop.verlet_pairs``) and the safety screen's smallest distance
(``_numba_safety.min_pair_distance_cells``); both callers' results are tested against brute
force in tests/test_loop.py, tests/test_verlet_ties.py and tests/test_safety.py."""

from __future__ import annotations

import numpy as np
import pytest

from hyswarm import _numba_cells as C


def _points(seed: int, n: int, lo: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.uniform(-3.0, 3.0, size=(lo + n, 2))
    p[lo : lo + n : 7] = np.round(p[lo : lo + n : 7] * 2) / 2  # points on cell boundaries
    return p


@pytest.mark.parametrize(("seed", "lo", "cs"), [(0, 0, 0.5), (1, 13, 1.0), (2, 5, 0.37)])
def test_every_point_is_in_its_cell_once_in_ascending_order(seed, lo, cs):
    n = 200
    p = _points(seed, n, lo)
    xmin, ymin, xmax, ymax = C.bounds(p, lo, n)
    q = p[lo:]
    assert (xmin, ymin, xmax, ymax) == (q[:, 0].min(), q[:, 1].min(), q[:, 0].max(), q[:, 1].max())
    ok, ncx, ncy = C.grid_shape(xmin, ymin, xmax, ymax, cs, n)
    assert ok
    start, items, xs, ys = C.cell_list(p, lo, n, xmin, ymin, cs, ncx, ncy)
    assert start[0] == 0 and start[-1] == n and np.all(np.diff(start) >= 0)
    assert sorted(items.tolist()) == list(range(n))  # every point exactly once
    cx = np.minimum(((q[:, 0] - xmin) / cs).astype(np.int64), ncx - 1)
    cy = np.minimum(((q[:, 1] - ymin) / cs).astype(np.int64), ncy - 1)
    want = cx + ncx * cy
    for c in range(ncx * ncy):
        got = items[start[c] : start[c + 1]]
        np.testing.assert_array_equal(got, np.flatnonzero(want == c))  # ascending, and all of c
    np.testing.assert_array_equal(xs, q[items, 0])
    np.testing.assert_array_equal(ys, q[items, 1])


def test_grid_shape_refuses_more_than_4n_plus_64_cells():
    n = 10
    # (fx + 1)(fy + 1) = 104 = 4 n + 64: accepted; a box one ulp wider is refused
    ok, ncx, ncy = C.grid_shape(0.0, 0.0, 103.0, 0.0, 1.0, n)
    assert ok and (ncx, ncy) == (104, 1)
    ok, _, _ = C.grid_shape(0.0, 0.0, np.nextafter(103.0, np.inf), 0.0, 1.0, n)
    assert not ok
    assert not C.grid_shape(0.0, 0.0, np.inf, 0.0, 1.0, n)[0]
    assert not C.grid_shape(0.0, 0.0, np.nan, 0.0, 1.0, n)[0]


@pytest.mark.parametrize(("ncx", "ncy"), [(1, 1), (4, 1), (1, 5), (3, 4), (6, 6)])
def test_the_stencil_visits_every_pair_of_touching_cells_once(ncx, ncy):
    seen: dict[tuple[int, int], int] = {}
    for cy in range(ncy):
        for cx in range(ncx):
            c = cx + ncx * cy
            for nb in range(5):
                g = C.forward_cell(cx, cy, nb, ncx, ncy)
                if g < 0:
                    continue
                assert 0 <= g < ncx * ncy
                key = (min(c, g), max(c, g))
                seen[key] = seen.get(key, 0) + 1
    want = set()
    for c in range(ncx * ncy):
        for g in range(ncx * ncy):
            if abs(c % ncx - g % ncx) <= 1 and abs(c // ncx - g // ncx) <= 1:
                want.add((min(c, g), max(c, g)))
    assert set(seen) == want
    assert all(v == 1 for v in seen.values())
