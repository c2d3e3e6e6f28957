"""Rigorous rational bounds on transcendental constants (python-flint ``arb`` balls)."""

from __future__ import annotations

import math
from fractions import Fraction

__all__ = ["path_lambda2_lower"]


def path_lambda2_lower(n: int) -> Fraction:
    r"""A rational :math:`q \le 2(1-\cos(\pi/n))`, the :math:`\lambda_2` of the path on ``n`` nodes.

    Every connected unit-weight graph on ``n`` nodes has :math:`\lambda_2` at least this
    (Fiedler 1973: :math:`\lambda_2 \ge 2e(G)(1-\cos(\pi/n))`, edge connectivity
    :math:`e(G) \ge 1`).  The float value is lowered by a relative 1e-12 and the inequality
    is verified in ball arithmetic (``arb``), so round-off of ``cos`` cannot make it too large.
    """
    import flint

    if n < 2:
        raise ValueError(f"n: need at least 2 nodes, got {n}")
    v = 4 * (flint.arb(1) / (2 * n)).sin_pi() ** 2  # = 2(1 - cos(pi/n)), no cancellation
    q = Fraction(4.0 * math.sin(math.pi / (2 * n)) ** 2) * (1 - Fraction(1, 10**12))
    for _ in range(60):
        if flint.arb(flint.fmpq(q.numerator, q.denominator)) < v:
            return q
        q /= 2
    raise AssertionError(
        "internal error: no rational bound below 2(1-cos(pi/n))"
    )  # pragma: no cover
