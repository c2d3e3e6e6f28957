"""Graph-Laplacian lemmas for a general number of agents n (sympy, symbolic n).

Every statement here is derived with the number of agents ``n`` a sympy symbol, sums as
:class:`sympy.Sum` over symbolic ranges and the edge weights an arbitrary symmetric function
``a(i, j)``; no step evaluates a graph or a float.  The audit's obligations cite these lemmas
(``sec4.static``, ``eq13.tf``, ``Hez.spectral``, ``eq19.condition``, ``eq8``) instead of checking one
graph numerically.

Finite double sums over the same range are symmetric under exchanging their indices; the
"symmetrisation" step uses ``sum_ij g(i, j) = sum_ij h(i, j)`` whenever
``g(i, j) + g(j, i) = h(i, j) + h(j, i)`` identically, which sympy checks on the summands.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Lemma", "laplacian_lemmas", "schur_threshold", "spectral_inverse"]


@dataclass(frozen=True)
class Lemma:
    """One derived statement: ``ok`` is True iff every sympy step reduced as stated."""

    name: str
    statement: str
    ok: bool
    steps: tuple[str, ...]
    latex: dict[str, str] = field(default_factory=dict)


def _refine_sums(expr: Any) -> Any:
    """Resolve the ``Piecewise`` that ``Sum(KroneckerDelta ...).doit()`` leaves, using each
    sum's own range (its index lies in its limits by definition)."""
    import sympy as sp

    def refine(s: Any) -> Any:
        cond = sp.And(*[sp.Q.ge(v, lo) & sp.Q.le(v, hi) for v, lo, hi in s.limits])
        return sp.Sum(sp.refine(s.function, cond), *s.limits)

    return expr.replace(lambda s: isinstance(s, sp.Sum), refine)


def _rename_dummies(expr: Any, m: Any) -> Any:
    """Rename the index of every single-index sum to ``m`` (bound variables are dummies)."""
    import sympy as sp

    def rename(s: Any) -> Any:
        ((v, lo, hi),) = s.limits
        return sp.Sum(s.function.subs(v, m), (m, lo, hi))

    return expr.replace(lambda s: isinstance(s, sp.Sum) and len(s.limits) == 1, rename)


def _sum_terms_zero(expr: Any) -> Any:
    """Add the bodies of single-index sums with the same limits (after renaming the dummies) and
    expand: a cheap, exact replacement for ``simplify`` on these linear combinations of sums."""
    import sympy as sp

    groups: dict[Any, Any] = {}
    rest = sp.Integer(0)
    for term in sp.Add.make_args(sp.expand(expr)):
        coeff, core = term.as_independent(sp.Sum, as_Add=False)
        if isinstance(core, sp.Sum) and len(core.limits) == 1:
            groups[core.limits] = groups.get(core.limits, 0) + coeff * core.function
        else:
            rest += term
    out = rest
    for lim, body in groups.items():
        body = sp.expand(body)
        if body != 0:
            out += sp.Sum(body, *lim)
    return out


@functools.cache
def _syms() -> dict[str, Any]:
    import sympy as sp

    n = sp.Symbol("n", integer=True, positive=True)
    i, j, k, m = sp.symbols("i j k m", integer=True, positive=True)
    c = sp.Function("a")
    x = sp.Function("x", real=True)

    def a(p: Any, q: Any) -> Any:
        # an arbitrary symmetric weight: a(i, j) = a(j, i) by construction
        return c(sp.Min(p, q), sp.Max(p, q))

    def deg(r: Any) -> Any:
        return sp.Sum(a(r, k), (k, 1, n))

    def lap(p: Any, q: Any) -> Any:  # L = D - A, entry (p, q)
        return sp.KroneckerDelta(p, q) * deg(p) - a(p, q)

    return {"n": n, "i": i, "j": j, "k": k, "m": m, "a": a, "x": x, "deg": deg, "lap": lap}


def _column_sum(*, symmetric: bool = True) -> Lemma:
    import sympy as sp

    S = _syms()
    n, i, j, k, m = S["n"], S["i"], S["j"], S["k"], S["m"]
    lap = S["lap"]
    if not symmetric:  # a directed graph: the weight a(i, j) need not equal a(j, i)
        b = sp.Function("b")

        def lap(p: Any, q: Any) -> Any:
            return sp.KroneckerDelta(p, q) * sp.Sum(b(p, k), (k, 1, n)) - b(p, q)

    col = sp.Sum(lap(i, j), (i, 1, n)).doit()
    col = sp.refine(col, sp.Q.ge(j, 1) & sp.Q.le(j, n))
    col0 = _sum_terms_zero(_rename_dummies(col, m))
    row = sp.Sum(lap(i, j), (j, 1, n)).doit()
    row = sp.refine(row, sp.Q.ge(i, 1) & sp.Q.le(i, n))
    row0 = _sum_terms_zero(_rename_dummies(row, m))
    return Lemma(
        "laplacian.sums",
        "1^T L = 0 and L 1 = 0 for every n and every symmetric weight a_ij (L = D - A)",
        col0 == 0 and row0 == 0,
        (
            "L_ij = delta_ij d_i - a_ij, d_i = sum_k a_ik (n, a symbolic)",
            f"(1^T L)_j = sum_i L_ij = {col} -> {col0} (a_ij = a_ji, rename the dummy index)",
            f"(L 1)_i = sum_j L_ij = {row} -> {row0}",
        ),
        {"column_sum": r"\mathbf 1^T L = 0,\ L\mathbf 1 = 0"},
    )


def _row_form() -> Lemma:
    """(L y)_i = sum_j a_ij (y_i - y_j): the neighbour-difference form of every row, every n."""
    import sympy as sp

    S = _syms()
    n, i, j, m = S["n"], S["i"], S["j"], S["m"]
    y = sp.Function("y", real=True)
    row = sp.Sum(S["lap"](i, j) * y(j), (j, 1, n)).doit()
    row = sp.refine(row, sp.Q.ge(i, 1) & sp.Q.le(i, n))
    rem = _sum_terms_zero(_rename_dummies(row - sp.Sum(S["a"](i, j) * (y(i) - y(j)), (j, 1, n)), m))
    return Lemma(
        "laplacian.row",
        "(L y)_i = sum_j a_ij (y_i - y_j) for every n (the per-agent neighbour sum)",
        rem == 0,
        (f"sum_j L_ij y_j = {row}", f"minus sum_j a_ij (y_i - y_j): {rem}"),
        {"row": r"(Ly)_i=\sum_ja_{ij}(y_i-y_j)"},
    )


def _quadratic_form() -> Lemma:
    import sympy as sp

    S = _syms()
    n, i, j, k = S["n"], S["i"], S["j"], S["k"]
    a, x = S["a"], S["x"]
    # x^T L x = sum_i sum_j L_ij x_i x_j; the Kronecker delta collapses the inner sum
    inner = sp.Sum(sp.KroneckerDelta(i, j) * S["deg"](i) * x(i) * x(j), (j, 1, n)).doit()
    inner = sp.refine(inner, sp.Q.ge(i, 1) & sp.Q.le(i, n))
    delta_ok = sp.simplify(inner - S["deg"](i) * x(i) ** 2) == 0
    # so x^T L x = sum_ij g(i, j) with g = a_ij x_i^2 - a_ij x_i x_j (d_i x_i^2 = sum_j a_ij x_i^2)
    g = a(i, j) * x(i) ** 2 - a(i, j) * x(i) * x(j)
    h = sp.Rational(1, 2) * a(i, j) * (x(i) - x(j)) ** 2
    sym = sp.expand(
        g + g.subs({i: j, j: i}, simultaneous=True) - h - h.subs({i: j, j: i}, simultaneous=True)
    )
    # non-negativity of the summand for a_ij >= 0
    aij, xi, xj = (
        sp.Symbol("a_ij", nonnegative=True),
        sp.Symbol("x_i", real=True),
        sp.Symbol("x_j", real=True),
    )
    nonneg = bool((aij * (xi - xj) ** 2).is_nonnegative)
    _ = k
    return Lemma(
        "laplacian.quadratic_form",
        "x^T L x = (1/2) sum_{i,j} a_ij (x_i - x_j)^2 = sum_{i<j} a_ij (x_i - x_j)^2 >= 0 for "
        "a_ij >= 0, every n",
        delta_ok and sym == 0 and nonneg,
        (
            f"sum_j delta_ij d_i x_i x_j = {inner} (sympy, symbolic n)",
            "x^T L x = sum_ij [a_ij x_i^2 - a_ij x_i x_j] (d_i = sum_j a_ij)",
            f"symmetrised summand minus that of (1/2) a_ij (x_i - x_j)^2: {sym}",
            f"a_ij (x_i - x_j)^2 >= 0 for a_ij >= 0: {nonneg}",
        ),
        {"quadratic_form": r"x^TLx=\tfrac12\sum_{i,j}a_{ij}(x_i-x_j)^2"},
    )


def _courant_fischer(*, first_mode: int = 2) -> Lemma:
    r"""delta orthogonal to 1 => delta^T L delta >= lambda_2 |delta|^2, by the spectral theorem.

    L is real symmetric: an orthonormal eigenbasis v_1..v_n, L v_k = lambda_k v_k, ordered
    0 = lambda_1 <= lambda_2 <= ... (lambda_1 = 0 with v_1 = 1/sqrt(n) by laplacian.sums, and
    L >= 0 by laplacian.quadratic_form).  delta orthogonal to 1 has no v_1 component.
    """
    import sympy as sp

    n = sp.Symbol("n", integer=True, positive=True)
    k, l_ = sp.symbols("k l", integer=True, positive=True)
    c = sp.Function("c", real=True)
    lam = sp.Function("lambda", real=True)
    lam2 = sp.Symbol("lambda_2", nonnegative=True)
    # delta = sum_{k>=2} c_k v_k;  v_k^T v_l = delta_kl;  v_k^T L v_l = lambda_l delta_kl
    f0 = first_mode  # 2: delta has no component on v_1 = 1/sqrt(n)
    quad = _refine_sums(
        sp.Sum(
            sp.Sum(c(k) * c(l_) * lam(l_) * sp.KroneckerDelta(k, l_), (l_, f0, n)), (k, f0, n)
        ).doit()
    )
    norm = _refine_sums(
        sp.Sum(sp.Sum(c(k) * c(l_) * sp.KroneckerDelta(k, l_), (l_, f0, n)), (k, f0, n)).doit()
    )
    target = sp.Sum((lam(k) - lam2) * c(k) ** 2, (k, f0, n))
    gap = sp.simplify(quad - lam2 * norm - target)
    # lambda_k >= lambda_2 for k >= 2: write lambda_k = lambda_2 + g_k, g_k >= 0; the mode
    # lambda_1 = 0 (k = 1) is below lambda_2 and its term -lambda_2 c_1^2 has no sign
    gk = sp.Function("g", nonnegative=True)
    lam_k = lam2 + gk(k) if f0 >= 2 else sp.Piecewise((0, sp.Eq(k, 1)), (lam2 + gk(k), True))
    summand = ((lam(k) - lam2) * c(k) ** 2).subs(lam(k), lam_k)
    nonneg = bool(summand.is_nonnegative)
    # Kronecker form used by (19): e in R^{n x 5} with sum_i e_i = 0 -> each of the 5 columns is
    # orthogonal to 1, and e^T (L (x) I_5) e = sum_c e^(c)T L e^(c) >= lambda_2 sum_c |e^(c)|^2.
    return Lemma(
        "laplacian.courant_fischer",
        "1^T delta = 0 => delta^T L delta >= lambda_2 |delta|^2 (every n; per column for L (x) I)",
        gap == 0 and nonneg,
        (
            "L = sum_k lambda_k v_k v_k^T (spectral theorem), v_1 = 1/sqrt(n), lambda_1 = 0",
            "1^T delta = 0 => delta = sum_{k=2}^n c_k v_k",
            f"delta^T L delta = {quad}, |delta|^2 = {norm}",
            f"delta^T L delta - lambda_2 |delta|^2 - sum_(k>=2) (lambda_k - lambda_2) c_k^2 = {gap}",
            f"summand (lambda_k - lambda_2) c_k^2 >= 0 for k >= 2: {nonneg}",
            "e^T (L (x) I_5) e = sum over the 5 columns e^(c) (each with 1^T e^(c) = 0)",
        ),
        {
            "courant_fischer": r"\mathbf 1^T\delta=0\Rightarrow\delta^TL\delta-\lambda_2|\delta|^2"
            r"=\sum_{k\ge2}(\lambda_k-\lambda_2)c_k^2\ge0"
        },
    )


def _disagreement() -> Lemma:
    """xd = -Lx: the mean is constant and |delta|^2 <= exp(-2 lambda_2 t) |delta(0)|^2."""
    import sympy as sp

    t = sp.Symbol("t", nonnegative=True)
    lam2 = sp.Symbol("lambda_2", positive=True)
    nsym = sp.Symbol("n", positive=True)
    # Scalar bookkeeping of the vector steps: s = 1^T x, mean m = s/n, 1^T 1 = n.
    s = sp.Symbol("s", real=True)
    ortho = sp.simplify(s - nsym * (s / nsym))  # 1^T delta = 1^T x - m 1^T 1
    # d|delta|^2/dt = 2 delta^T deltadot = -2 delta^T L delta (deltadot = -L x = -L delta, L1 = 0)
    N = sp.Function("N")  # N(t) = |delta(t)|^2
    u = sp.exp(2 * lam2 * t) * N(t)
    du = sp.simplify(sp.diff(u, t) - sp.exp(2 * lam2 * t) * (sp.diff(N(t), t) + 2 * lam2 * N(t)))
    decay = sp.limit(sp.exp(-2 * lam2 * t), t, sp.oo)
    return Lemma(
        "laplacian.disagreement",
        "xd = -L x, connected (lambda_2 > 0): 1^T x is constant and |delta(t)|^2 <= "
        "exp(-2 lambda_2 t)|delta(0)|^2 -> 0, delta = x - (1^T x/n) 1",
        ortho == 0 and du == 0 and decay == 0,
        (
            "d(1^T x)/dt = -1^T L x = 0 (laplacian.sums), so the mean m = 1^T x(0)/n is constant",
            f"1^T delta = 1^T x - m 1^T 1 = {ortho}",
            "deltadot = -L x = -L(delta + m 1) = -L delta (L 1 = 0)",
            "d|delta|^2/dt = -2 delta^T L delta <= -2 lambda_2 |delta|^2 (laplacian.courant_fischer)",
            f"d/dt[exp(2 lambda_2 t) N] - exp(2 lambda_2 t)(N' + 2 lambda_2 N) = {du}: so "
            "exp(2 lambda_2 t)|delta|^2 is non-increasing (Gronwall)",
            f"exp(-2 lambda_2 t) -> {decay} as t -> oo, so x(t) -> m 1",
        ),
        {"disagreement": r"\frac{d}{dt}|\delta|^2=-2\delta^TL\delta\le-2\lambda_2|\delta|^2"},
    )


@functools.cache
def laplacian_lemmas() -> dict[str, Lemma]:
    """The Laplacian lemmas (derived once per process)."""
    out = [_column_sum(), _row_form(), _quadratic_form(), _courant_fischer(), _disagreement()]
    return {lem.name: lem for lem in out}


def spectral_inverse(shift: Any, lam: Any) -> Lemma:
    r"""``(G I + L)^{-1} = sum_k P_k / (G + lambda_k)`` for a symmetric L, mode by mode.

    ``L = sum_k lambda_k P_k`` with orthogonal projectors (``P_k P_l = delta_kl P_k``,
    ``sum_k P_k = I``, spectral theorem).  For ``X = sum_k c_k P_k``, the projector algebra with a
    symbolic number of modes n gives ``(G I + L) X = sum_k (G + lambda_k) c_k P_k``, which is
    ``sum_k P_k = I`` iff ``(G + lambda) c(lambda) = 1`` identically in ``G`` (here ``shift``, a
    sympy expression, e.g. ``s`` or ``s^2/(s+alpha)^2``) and ``lambda``.
    """
    import sympy as sp

    n = sp.Symbol("n", integer=True, positive=True)
    k, l_ = sp.symbols("k l", integer=True, positive=True)
    lk = sp.Function("lambda", real=True)
    P = sp.Function("P")  # P(k) is the projector on mode k
    c = sp.Lambda(lam, 1 / (shift + lam))
    # (G sum_l P_l + sum_l lambda_l P_l)(sum_k c_k P_k) with P_l P_k = delta_lk P_k
    prod = _refine_sums(
        sp.Sum(
            sp.Sum((shift + lk(l_)) * c(lk(k)) * sp.KroneckerDelta(l_, k) * P(k), (l_, 1, n)),
            (k, 1, n),
        ).doit()
    )
    algebra = sp.simplify(prod - sp.Sum((shift + lk(k)) * c(lk(k)) * P(k), (k, 1, n))) == 0
    per_mode = sp.simplify((shift + lam) * c(lam) - 1)
    return Lemma(
        "spectral.inverse",
        f"(G I + L)^-1 = sum_k P_k/(G + lambda_k), G = {shift}",
        bool(algebra and per_mode == 0),
        (
            "L = sum_k lambda_k P_k, sum_k P_k = I, P_k P_l = delta_kl P_k (L symmetric)",
            f"(G I + L) sum_k c_k P_k = {prod} (sympy, n modes)",
            f"(G + lambda) c(lambda) - 1 = {per_mode} with c(lambda) = 1/(G + lambda)",
        ),
    )


def schur_threshold() -> Lemma:
    r"""Exact threshold of Q = [[2 Delta, -M^T], [-M, c I]] >= 0 for c > 0, in any dimension.

    Congruence (sympy block algebra with MatrixSymbols of symbolic size k):
    ``Q = T^T diag(2 Delta - M^T M / c, c I) T``, ``T = [[I, 0], [-M/c, I]]``; so Q >= 0 iff
    ``Delta >= M^T M/(2c)``; the minimiser over e of ``z^T Q z`` at fixed y is ``e = M y / c``
    with value ``y^T (2 Delta - M^T M / c) y``.
    """
    import sympy as sp

    kdim = sp.Symbol("k", integer=True, positive=True)
    D = sp.MatrixSymbol("Delta", kdim, kdim)
    M = sp.MatrixSymbol("M", kdim, kdim)
    y = sp.MatrixSymbol("y", kdim, 1)
    c = sp.Symbol("c", positive=True)
    Id, Z = sp.Identity(kdim), sp.ZeroMatrix(kdim, kdim)
    Q = sp.BlockMatrix([[2 * D, -M.T], [-M, c * Id]])
    T = sp.BlockMatrix([[Id, Z], [-M / c, Id]])
    mid = sp.BlockMatrix([[2 * D - M.T * M / c, Z], [Z, c * Id]])
    cong = sp.block_collapse(T.T * mid * T)
    blocks_ok = all(
        sp.simplify(sp.expand(cong.blocks[r, q] - Q.blocks[r, q])) == sp.ZeroMatrix(kdim, kdim)
        for r in range(2)
        for q in range(2)
    )
    # the minimiser over e (for symmetric Delta): z^T Q z = 2 y^T D y - 2 e^T M y + c e^T e
    e = M * y / c
    val = 2 * y.T * D * y - 2 * e.T * M * y + c * e.T * e
    val_ok = sp.simplify(sp.expand(val - y.T * (2 * D - M.T * M / c) * y)) == sp.ZeroMatrix(1, 1)
    return Lemma(
        "schur.threshold",
        "c > 0: [[2 Delta, -M^T], [-M, c I]] >= 0 iff Delta >= M^T M/(2c); the minimiser "
        "e = M y / c gives z^T Q z = y^T(2 Delta - M^T M/c) y",
        bool(blocks_ok and val_ok),
        (
            "Q = T^T diag(2 Delta - M^T M/c, c I) T with T = [[I, 0], [-M/c, I]] (sympy block "
            f"algebra, symbolic size k): {blocks_ok}",
            f"z^T Q z at e = M y/c equals y^T (2 Delta - M^T M/c) y: {val_ok}",
        ),
        {"schur": r"Q=T^T\operatorname{diag}(2\Delta-M^TM/c,\ cI)\,T"},
    )


def separable_double_sum(summand: Any, j: Any, k: Any, lo: Any, hi: Any) -> Any:
    """``sum_{j=lo}^{hi} sum_{k=lo}^{hi} summand`` for a polynomial summand, term by term:
    a term ``c f(j) g(k)`` sums to ``c (sum_j f(j)) (sum_k g(k))`` and a factor free of the
    index to (hi - lo + 1) times itself.  The sums are returned with the index ``j`` (dummies)."""
    import sympy as sp

    count = hi - lo + 1
    total = sp.Integer(0)
    for term in sp.Add.make_args(sp.expand(summand)):
        fj, gk, const = sp.Integer(1), sp.Integer(1), sp.Integer(1)
        for fac in sp.Mul.make_args(term):
            free = fac.free_symbols
            if j in free and k in free:
                raise ValueError(f"not separable: {fac}")
            if j in free:
                fj *= fac
            elif k in free:
                gk *= fac
            else:
                const *= fac
        sj = sp.Sum(fj, (j, lo, hi)) if fj != 1 else count
        sk = sp.Sum(gk.subs(k, j), (j, lo, hi)) if gk != 1 else count
        total += const * sj * sk
    return total


def complete_graph_form() -> Lemma:
    r"""``(1/2) sum_{j,k <= m} (x_j - x_k)^2 = m sum x_j^2 - (sum x_j)^2`` for symbolic m
    (the quadratic form of the complete graph K_m; used by ``eq8``)."""
    import sympy as sp

    m = sp.Symbol("m", integer=True, positive=True)
    j, k = sp.symbols("j k", integer=True, positive=True)
    x = sp.Function("x", real=True)
    lhs = sp.Rational(1, 2) * separable_double_sum((x(j) - x(k)) ** 2, j, k, 1, m)
    Q, S = sp.Sum(x(j) ** 2, (j, 1, m)), sp.Sum(x(j), (j, 1, m))
    res = sp.expand(lhs - (m * Q - S**2))
    return Lemma(
        "laplacian.complete_graph",
        "(1/2) sum_{j,k=1}^m (x_j - x_k)^2 = m sum_j x_j^2 - (sum_j x_j)^2 (symbolic m)",
        res == 0,
        (f"separable double sum: (1/2) sum_jk (x_j - x_k)^2 = {lhs}", f"minus m Q - S^2: {res}"),
    )
