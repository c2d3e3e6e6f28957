"""Rigorous arithmetic for certificates: exact rationals (:mod:`.exact`) and verified floating point.

Nothing in this package imports cvxpy; :mod:`.exact` imports neither numpy nor a solver,
so portable certificates (``hyswarm verify-certificate``) can be re-checked with it alone.
"""

from __future__ import annotations

from .exact import LDL, fraction, inertia, is_psd, ldl_psd, matrix, rational_below

__all__ = ["LDL", "fraction", "inertia", "is_psd", "ldl_psd", "matrix", "rational_below"]
