"""reference.realisable decided exactly at every scale (targets of 1e-6 m and 1e6 m)."""

from __future__ import annotations

from fractions import Fraction

import pytest

from hyswarm.config import config_from_dict
from hyswarm.errors import ConfigError
from hyswarm.validate.checks import realisability_check


def _f(mu: list[str], cov: list[str]) -> list[float]:
    """Raw moments [mu_x, mu_y, M2x, Mxy, M2y] of centre ``mu`` and covariance ``[a, b, c]``,
    exact in decimals (asserted: each float prints as the exact decimal)."""
    mx, my = (Fraction(x) for x in mu)
    a, b, c = (Fraction(x) for x in cov)
    exact = [mx, my, mx * mx + a, mx * my + b, my * my + c]
    out = [float(x) for x in exact]
    assert all(Fraction(repr(x)) == q for x, q in zip(out, exact, strict=True))
    return out


def _cfg(f: list[float]):
    return config_from_dict({
        "name": "r",
        "swarm": {"n": 3, "initial": {"kind": "explicit",
                                      "positions": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]}},
        "network": {"topology": "complete"},
        "estimator": {"kind": "pi", "gamma": 0.0},
        "gains": {"B": 1.0, "Delta": 0.0, "Gamma": 2.0, "nu": 1.0},
        "reference": {"waypoints": [{"t": 0.0, "f": f}]},
        "sim": {"t_end": 1.0, "max_step": 0.01},
    })  # fmt: skip


def test_collinear_target_at_1e6_m_is_realisable() -> None:
    """Covariance [[4, 2], [2, 1]] e10 m^2 (singular, PSD) about (500000.7, 300000.2) m: the
    float margin is -1.7e-5 from the cancellation in M2x - mu_x^2 (main refused it, exit 2)."""
    c = realisability_check(_cfg(_f(["500000.7", "300000.2"], ["4e10", "2e10", "1e10"])))
    assert c.margin is not None and c.margin < -1e-9  # round-off says 'not PSD'
    assert c.status == "pass" and c.evidence == "exact" and "degenerate" in c.detail


def test_near_boundary_at_1e6_m_is_decided_exactly() -> None:
    """b = 2.00000001e10: exactly not PSD (det -4e12), relative -3e-10 (config accepts it);
    b = 2.0000001e10 (relative -3e-9) is refused by the config, naming the field."""
    c = realisability_check(_cfg(_f(["500000.7", "300000.2"], ["4e10", "2.00000001e10", "1e10"])))
    assert c.status == "fail" and c.evidence == "exact" and "not realisable" in c.detail
    with pytest.raises(ConfigError) as exc:
        _cfg(_f(["500000.7", "300000.2"], ["4e10", "2.0000001e10", "1e10"]))
    assert exc.value.field == "reference.waypoints[0].f"


def test_targets_at_1e_minus_6_m_scale() -> None:
    """At 1e-6 m a definite covariance (eigenvalues 7e-13, 4.3e-12 m^2) is not 'degenerate'
    (main: |margin| <= 1e-9), and a covariance with eigenvalue -1e-12 m^2 (relative -1/3) is
    refused (main passed it: -1e-12 >= -1e-9)."""
    c = realisability_check(_cfg(_f(["1e-6", "2e-6"], ["4e-12", "1e-12", "1e-12"])))
    assert c.status == "pass" and "degenerate" not in c.detail
    with pytest.raises(ConfigError) as exc:
        _cfg(_f(["1e-6", "2e-6"], ["1e-12", "2e-12", "1e-12"]))
    assert exc.value.field == "reference.waypoints[0].f"


def test_the_realisability_certificate_is_relative_too() -> None:
    """certificates.realisability: the tolerance was tol * max(1, |C|), absolute below 1 m^2."""
    from hyswarm.certificates.realisability import realisability_check as cert_check

    small = cert_check(_f(["1e-6", "2e-6"], ["4e-12", "1e-12", "1e-12"]))
    assert small.status == "pass" and small.evidence == "exact"  # was inconclusive
    assert cert_check(_f(["1e-6", "2e-6"], ["1e-12", "2e-12", "1e-12"])).status == "fail"
    # exactly singular at 1e5 m: within round-off of the second moments, honestly degenerate
    assert cert_check(_f(["500000.7", "300000.2"], ["4e10", "2e10", "1e10"])).status == "inconclusive"
    assert cert_check(_f(["1", "2"], ["4", "1", "1"])).status == "pass"
