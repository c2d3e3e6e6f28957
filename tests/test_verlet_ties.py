"""``verlet_pairs`` keeps every pair with ``hypot <= rc``, also a pair within an ulp of ``rc``
whose cell indices round two cells apart (cells of exactly ``rc`` missed 32 of 20,000 such
pairs: e.g. rc = 0.6996, (x1 - xmin)/rc = 2.9999999999999996, (x2 - xmin)/rc = 4.0)."""

from __future__ import annotations

import numpy as np

from hyswarm import _numba_loop as NL


def test_pairs_at_rc_across_cell_boundaries_are_kept() -> None:
    rng = np.random.default_rng(1)
    missed = []
    for _ in range(20000):
        rc = rng.choice([0.1, 0.3, 0.7, 1.2, 1.3, 3.3]) * (1 + rng.uniform(-1e-3, 1e-3))
        xmin = rng.uniform(-50, 50)
        x1 = xmin + rng.integers(1, 30) * rc - rng.uniform(0, 1e-12) * rc * rng.integers(0, 3)
        x2 = x1 + rc
        while abs(x2 - x1) > rc:
            x2 = np.nextafter(x2, -np.inf)
        y = rng.uniform(0, 1)
        p = np.array([[xmin, y], [x1, y], [x2, y]])
        ok, pairs = NL.verlet_pairs(p, 3, 1, rc)
        want = {(i, j) for i in range(3) for j in range(i + 1, 3)
                if np.hypot(*(p[j] - p[i])) <= rc}  # fmt: skip
        if not ok or want != {tuple(r) for r in pairs.tolist()}:
            missed.append((rc, xmin, x1, x2))
    assert not missed, missed[:3]
