"""Tests for hyswarm.certificates.realisability."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from hyswarm.certificates.realisability import realisability_check, waypoints_checks
from hyswarm.moments import moments_from_shape


def test_realisable_shape_passes_with_margin_a2() -> None:
    f = moments_from_shape(np.array([2.0, -1.0]), 0.4, 3.0, 1.0)
    c = realisability_check(f)
    assert c.status == "pass"
    # the covariance of (9) has eigenvalues a1, a2: margin = a2 (solver tol ~1e-8)
    np.testing.assert_allclose(c.margin, 1.0, rtol=1e-9)


def test_unrealisable_moments_fail_with_witness() -> None:
    f = np.array([1.0, 0.0, 0.5, 0.0, 1.0])  # M2x < mu_x^2: negative variance in x
    c = realisability_check(f)
    assert c.status == "fail"
    v = np.asarray(c.data["witness"])
    cov = np.array([[0.5 - 1.0, 0.0], [0.0, 1.0]])
    assert v @ cov @ v < 0  # recomputed here from f, independently of the module


def test_degenerate_line_formation_is_inconclusive() -> None:
    f = moments_from_shape(np.array([0.0, 0.0]), 0.3, 2.0, 0.0)  # a2 = 0: all on a line
    c = realisability_check(f)
    assert c.status == "inconclusive"


@pytest.mark.parametrize("a2", [1e-3, 0.5, 4.0])
def test_waypoints_checks_one_per_waypoint(a2: float) -> None:
    wps = tuple(
        SimpleNamespace(t=float(t), f=moments_from_shape(np.array([t, 0.0]), 0.0, 3.0, a2))
        for t in range(3)
    )
    checks = waypoints_checks(SimpleNamespace(waypoints=wps))
    assert [c.id for c in checks] == [f"reference.realisable[{k}]" for k in range(3)]
    assert all(c.status == "pass" for c in checks)
    np.testing.assert_allclose([c.margin for c in checks], min(3.0, a2), rtol=1e-6)
