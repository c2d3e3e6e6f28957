"""Rigorous rational bounds on transcendental constants, in the standard library only
(:class:`fractions.Fraction`): :mod:`hyswarm.rigorous.certificate` re-checks them with no
numpy, flint or LAPACK."""

from __future__ import annotations

from fractions import Fraction

__all__ = ["PI_LOWER", "path_lambda2_lower", "sin_lower"]

PI_LOWER = Fraction(314159265358979323846264338327950288, 10**35)
"""π truncated after 35 decimals (3.14159265358979323846264338327950288...), so ``< π``."""

_BITS = 64
"""The bound is rounded down to a dyadic with this many significant bits (small numbers)."""


def sin_lower(x: Fraction, *, rel: Fraction = Fraction(1, 2**80)) -> Fraction:
    r"""A rational :math:`s \le \sin x` for rational :math:`0 \le x \le \pi/2`.

    The Taylor series :math:`x - x^3/3! + x^5/5! - \dots` alternates with terms decreasing
    in modulus there (:math:`x^2 < 6`), so each partial sum ending in a subtracted term is a
    lower bound; terms are added until the next is below ``rel * x``.
    """
    if not 0 <= x <= Fraction(8, 5):
        raise ValueError(f"x: need 0 <= x <= 1.6, got {x}")
    s, term, k = Fraction(0), x, 1
    while True:
        s += term  # + x^(4j+1)/(4j+1)!
        term = term * x * x / ((k + 1) * (k + 2))
        k += 2
        s -= term  # - x^(4j+3)/(4j+3)!: s is now a lower bound
        nxt = term * x * x / ((k + 1) * (k + 2))
        if nxt <= rel * x:
            return s
        term = nxt
        k += 2


def path_lambda2_lower(n: int) -> Fraction:
    r"""A rational :math:`q \le 2(1-\cos(\pi/n))`, the :math:`\lambda_2` of the path on ``n`` nodes.

    Every connected unit-weight graph on ``n`` nodes has :math:`\lambda_2` at least this
    (Fiedler 1973: :math:`\lambda_2 \ge 2e(G)(1-\cos(\pi/n))`, edge connectivity
    :math:`e(G) \ge 1`).  :math:`2(1-\cos(\pi/n)) = 4\sin^2(\pi/(2n))` and ``sin`` increases
    on :math:`[0, \pi/2]`, so :math:`4\,s^2` with ``s`` = :func:`sin_lower` of
    :data:`PI_LOWER`/(2n) is below it; lowered by a relative 2^-40 (~1e-12, so a float
    eigenvalue of the path is not below it by round-off) and rounded down to :data:`_BITS` bits.  Exact rational arithmetic throughout: round-off cannot make it too large.
    """
    if not isinstance(n, int) or n < 2:
        raise ValueError(f"n: need an integer of at least 2 nodes, got {n!r}")
    s = sin_lower(PI_LOWER / (2 * n))
    v = 4 * s * s * (1 - Fraction(1, 2**40))  # 1e-12 below: room for floats compared with it
    shift = _BITS - (v.numerator.bit_length() - v.denominator.bit_length())
    scaled = (v.numerator << shift) // v.denominator if shift >= 0 else \
        v.numerator // (v.denominator << -shift)  # fmt: skip
    return Fraction(scaled, 1 << shift) if shift >= 0 else Fraction(scaled << -shift)
