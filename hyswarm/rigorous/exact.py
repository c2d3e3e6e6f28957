r"""Exact rational linear algebra for certificates: LDL^T, PSD decisions and inertia.

Everything here uses :class:`fractions.Fraction` only (no numpy, no solver), so a
certificate checked with it is a proof about the rational matrix it was given.
Floating-point inputs are converted **exactly** (``Fraction(0.1)`` is the binary
double nearest 0.1, not 1/10): a verdict is about the numbers the configuration holds.

PSD decision (:func:`ldl_psd`).  Symmetric elimination without pivoting,
:math:`A = LDL^T` with :math:`L` unit lower triangular and :math:`D` diagonal.  At
step :math:`k` with pivot :math:`a_{kk}`:

* :math:`a_{kk} < 0`: not PSD (witness :math:`x = L^{-T}e_k`, :math:`x^TAx = a_{kk} < 0`);
* :math:`a_{kk} = 0` and some :math:`a_{kj} \ne 0` (:math:`j > k`): not PSD (a PSD matrix
  with a zero diagonal entry has a zero row; the witness is
  :math:`x = L^{-T}(t e_k - \operatorname{sign}(a_{kj}) e_j)` for large :math:`t`);
* :math:`a_{kk} = 0` and a zero row: :math:`d_k = 0`, nothing to eliminate;
* otherwise eliminate.

So singular PSD matrices (boundary designs) are recognised exactly and the factors
satisfy :math:`A = LDL^T` with :math:`D \ge 0`, which anyone can re-multiply.

Inertia (:func:`inertia`): the same elimination with symmetric pivoting on any non-zero
diagonal entry, and a 2x2 pivot :math:`\begin{bmatrix}0&b\\b&0\end{bmatrix}` (inertia
(1, 0, 1)) when every remaining diagonal entry is zero; by Sylvester's law the inertia of
the (block-)diagonal factor is that of :math:`A`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

__all__ = [
    "LDL",
    "Rational",
    "decimal_fraction",
    "fraction",
    "inertia",
    "is_psd",
    "ldl_psd",
    "matrix",
    "matmul",
    "transpose",
    "rational_below",
]

Rational = Fraction
RMatrix = list[list[Fraction]]


def fraction(x: Any) -> Fraction:
    """Exact rational value of ``x`` (int, float, Fraction, numpy scalar, or a string ``"p/q"``).

    Raises ``ValueError`` on NaN or infinity.
    """
    if isinstance(x, Fraction):
        return x
    if isinstance(x, str):
        return Fraction(x)
    if isinstance(x, bool):
        return Fraction(int(x))
    if isinstance(x, int):
        return Fraction(x)
    if hasattr(x, "item"):  # numpy scalar / 0-d array
        x = x.item()
    if isinstance(x, int):
        return Fraction(x)
    xf = float(x)
    if xf != xf or xf in (float("inf"), float("-inf")):
        raise ValueError(f"cannot represent {x!r} as a rational")
    return Fraction(xf)


def decimal_fraction(x: Any) -> Fraction:
    """The decimal a configuration value was written as: ``Fraction(repr(float(x)))``.

    TOML ``Gamma = 1.1`` is parsed to the double nearest 11/10; its shortest ``repr`` is
    ``"1.1"``, so this returns exactly 11/10 — the number the user wrote.  (``fraction``
    would return the binary double, 1.100000000000000088817841970012523...)  Integers and
    Fractions are returned unchanged.  Certified *bounds* computed in floating point must
    use :func:`fraction` instead (their binary value is what was proved).
    """
    if isinstance(x, (Fraction, int, str)) and not isinstance(x, bool):
        return fraction(x)
    if hasattr(x, "item"):
        x = x.item()
    if isinstance(x, int):
        return Fraction(x)
    xf = float(x)
    if xf != xf or xf in (float("inf"), float("-inf")):
        raise ValueError(f"cannot represent {x!r} as a rational")
    return Fraction(repr(xf))


def matrix(a: Any, *, decimal: bool = False) -> RMatrix:
    """A nested list of exact rationals from any nested sequence/array.

    ``decimal=True`` reads floats as the decimals they print as (:func:`decimal_fraction`).
    """
    rows = a.tolist() if hasattr(a, "tolist") else a
    conv = decimal_fraction if decimal else fraction
    return [[conv(x) for x in row] for row in rows]


def transpose(a: RMatrix) -> RMatrix:
    return [list(col) for col in zip(*a, strict=True)] if a else []


def matmul(a: RMatrix, b: RMatrix) -> RMatrix:
    bt = transpose(b)
    return [
        [sum((x * y for x, y in zip(row, col, strict=True)), Fraction(0)) for col in bt]
        for row in a
    ]


def rational_below(x: float, *, max_den: int = 10**6) -> Fraction:
    """A rational ``q <= x`` with denominator at most ``max_den`` (simpler numbers, same bound)."""
    fx = fraction(x)
    q = fx.limit_denominator(max_den)
    if q > fx:
        q -= Fraction(1, max_den)
    return q if q <= fx else fx


@dataclass(frozen=True)
class LDL:
    """Exact :math:`A = LDL^T` (PSD case) or a witness :math:`x^TAx < 0`.

    ``psd``: the decision; ``L`` (unit lower triangular) and ``D`` (diagonal entries)
    when ``psd``; ``witness`` a rational vector with ``witness^T A witness < 0`` otherwise;
    ``rank`` the number of positive pivots; ``min_pivot`` the smallest positive pivot
    (``None`` if none).
    """

    psd: bool
    L: RMatrix | None
    D: list[Fraction] | None
    witness: list[Fraction] | None
    rank: int
    min_pivot: Fraction | None

    @property
    def definite(self) -> bool:
        """Positive definite: PSD with every pivot positive."""
        return self.psd and self.D is not None and all(d > 0 for d in self.D)


def _check_square(a: Sequence[Sequence[Fraction]]) -> int:
    n = len(a)
    if any(len(r) != n for r in a):
        raise ValueError("expected a square matrix")
    return n


def _solve_lt(l_mat: RMatrix, b: list[Fraction]) -> list[Fraction]:
    """Solve :math:`L^T x = b` for unit lower-triangular ``L`` (back substitution)."""
    n = len(b)
    x = list(b)
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            if l_mat[j][i]:
                s -= l_mat[j][i] * x[j]
        x[i] = s
    return x


def ldl_psd(a_in: Any) -> LDL:
    """Decide :math:`A \\succeq 0` exactly for a symmetric rational matrix (see module doc).

    ``a_in`` is converted with :func:`matrix`; it must be exactly symmetric
    (``ValueError`` otherwise: a non-symmetric matrix's PSD-ness is about its symmetric part,
    which the caller must form explicitly).
    """
    a = matrix(a_in)
    n = _check_square(a)
    for i in range(n):
        for j in range(i):
            if a[i][j] != a[j][i]:
                raise ValueError(f"matrix is not exactly symmetric at ({i}, {j})")
    l_mat: RMatrix = [[Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    d: list[Fraction] = []
    w = [row[:] for row in a]  # working Schur complement (full, symmetric)
    for k in range(n):
        p = w[k][k]
        if p < 0:
            e = [Fraction(0)] * n
            e[k] = Fraction(1)
            return _not_psd(a, l_mat, e, len([x for x in d if x > 0]), d)
        if p == 0:
            jn = next((jj for jj in range(k + 1, n) if w[k][jj] != 0), None)
            if jn is not None:
                j = jn
                # x = t e_k - sign(b) e_j on the Schur complement: x^T S x = -2t|b| + s_jj < 0
                b = w[k][j]
                t = (abs(w[j][j]) + 1) / (2 * abs(b)) + 1
                e = [Fraction(0)] * n
                e[k] = t
                e[j] = Fraction(-1 if b > 0 else 1)
                return _not_psd(a, l_mat, e, len([x for x in d if x > 0]), d)
            d.append(Fraction(0))
            continue
        d.append(p)
        rk = w[k]
        for i in range(k + 1, n):
            f = w[i][k] / p
            if f == 0:
                continue
            l_mat[i][k] = f
            ri = w[i]
            for j in range(k + 1, n):
                if rk[j]:
                    ri[j] -= f * rk[j]
    pos = [x for x in d if x > 0]
    return LDL(True, l_mat, d, None, len(pos), min(pos) if pos else None)


def _not_psd(a: RMatrix, l_mat: RMatrix, e: list[Fraction], rank: int, d: list[Fraction]) -> LDL:
    """Witness :math:`x = L^{-T}e` (``L`` the partial factor); re-verified exactly."""
    x = _solve_lt(l_mat, e)
    q = sum((x[i] * a[i][j] * x[j] for i in range(len(x)) for j in range(len(x))), Fraction(0))
    if not q < 0:  # pragma: no cover - would be a bug in the elimination
        raise AssertionError("internal error: PSD witness does not verify")
    pos = [v for v in d if v > 0]
    return LDL(False, None, None, x, rank, min(pos) if pos else None)


def is_psd(a: Any) -> bool:
    """:math:`A \\succeq 0`, decided exactly (:func:`ldl_psd`)."""
    return ldl_psd(a).psd


def quad_form(x: Iterable[Fraction], a: RMatrix) -> Fraction:
    xs = list(x)
    return sum(
        (xs[i] * a[i][j] * xs[j] for i in range(len(xs)) for j in range(len(xs))), Fraction(0)
    )


def inertia(a_in: Any) -> tuple[int, int, int]:
    """``(n_neg, n_zero, n_pos)`` of a symmetric rational matrix, exactly (module docstring)."""
    w = matrix(a_in)
    n = _check_square(w)
    for i in range(n):
        for j in range(i):
            if w[i][j] != w[j][i]:
                raise ValueError(f"matrix is not exactly symmetric at ({i}, {j})")
    neg = zero = pos = 0
    idx = list(range(n))
    while idx:
        k = next((i for i in idx if w[i][i] != 0), None)
        if k is not None:
            p = w[k][k]
            if p > 0:
                pos += 1
            else:
                neg += 1
            idx.remove(k)
            rk = w[k]
            for i in idx:
                f = rk[i] / p
                if f:
                    ri = w[i]
                    for j in idx:
                        if rk[j]:
                            ri[j] -= f * rk[j]
            continue
        pair = next(((i, j) for i in idx for j in idx if j > i and w[i][j] != 0), None)
        if pair is None:
            zero += len(idx)
            break
        i0, j0 = pair
        b = w[i0][j0]
        neg += 1
        pos += 1
        idx.remove(i0)
        idx.remove(j0)
        # Schur complement of the 2x2 block [[0, b], [b, 0]] (inverse [[0, 1/b], [1/b, 0]])
        ci = {i: w[i][i0] for i in idx}
        cj = {i: w[i][j0] for i in idx}
        for i in idx:
            for j in idx:
                w[i][j] -= (ci[i] * cj[j] + cj[i] * ci[j]) / b
    return neg, zero, pos


def inertia_integer_scaled(
    a_int: Sequence[Sequence[int]], p: int, q: int
) -> tuple[int, int, int] | None:
    r"""Inertia of :math:`A - (p/q)I` for an integer matrix ``A`` by fraction-free elimination.

    Works on the integer matrix :math:`qA - pI` (same inertia, :math:`q > 0`) with Bareiss'
    algorithm: the pivots are the leading principal minors :math:`D_k` exactly, and when none
    is zero Jacobi's rule gives the number of negative eigenvalues as the number of sign
    changes in :math:`1, D_1, \dots, D_n` (no zero eigenvalue since :math:`D_n \ne 0`).
    Returns ``None`` when some :math:`D_k = 0` (the caller falls back to :func:`inertia`).
    Python integers only: much faster than :class:`~fractions.Fraction` elimination.
    """
    if q <= 0:
        raise ValueError("q must be > 0")
    n = len(a_int)
    m = [[q * int(a_int[i][j]) - (p if i == j else 0) for j in range(n)] for i in range(n)]
    prev = 1
    neg = 0
    sign_prev = 1
    for k in range(n):
        piv = m[k][k]
        if piv == 0:
            return None
        s = 1 if piv > 0 else -1
        if s != sign_prev:
            neg += 1
        sign_prev = s
        rk = m[k]
        for i in range(k + 1, n):
            ri = m[i]
            aik = ri[k]
            for j in range(k + 1, n):
                ri[j] = (piv * ri[j] - aik * rk[j]) // prev
        prev = piv
    return neg, 0, n - neg
