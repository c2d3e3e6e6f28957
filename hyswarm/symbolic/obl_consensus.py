"""Section 4 and (17) obligations: transfer functions, stability and steady errors of the estimators.

Per Laplacian mode k (eigenvalue lambda_k, projector P_k), every estimator is a scalar system;
sympy decides the per-mode claims and numpy re-checks them on concrete graphs.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from ..solver import rk4_integrate
from ._spec import Outcome, Spec, experiment, latex, num

SECTION = "section4"


@functools.cache
def _syms() -> dict[str, Any]:
    import sympy as sp

    return {
        "s": sp.Symbol("s"),
        "lam": sp.Symbol("lambda", positive=True),
        "alpha": sp.Symbol("alpha", positive=True),
        "gamma": sp.Symbol("gamma", positive=True),
        "c": sp.Symbol("c", positive=True),
    }


def _path_laplacian(n: int) -> np.ndarray:
    A = np.zeros((n, n))
    i = np.arange(n - 1)
    A[i, i + 1] = A[i + 1, i] = 1.0
    return np.diag(A.sum(axis=1)) - A


def _random_laplacian(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    W = np.triu(rng.uniform(0.2, 2.0, size=(n, n)), 1)
    W = W + W.T
    return np.diag(W.sum(axis=1)) - W


def _spectral_experiment(n: int, seed: int, sv: complex, H_mode: Any, *, skip_mean: bool) -> Any:
    """max |H(L) - sum_k H_mode(lambda_k) P_k| on a random weighted graph at one complex s,
    relative to max |H(L)| (evidence only: the identity is decided mode by mode in sympy)."""
    L = _random_laplacian(n, seed)
    lam_k, V = np.linalg.eigh(L)
    first = 1 if skip_mean else 0
    spec = sum(
        H_mode(sv, lk) * np.outer(V[:, k], V[:, k]) for k, lk in enumerate(lam_k) if k >= first
    )
    return L, spec


def _eq13_tf() -> Outcome:
    import sympy as sp

    from .lemmas import laplacian_lemmas, spectral_inverse

    S = _syms()
    s, lam = S["s"], S["lam"]
    X, Z, x0, z0 = sp.symbols("X Z x_0 z_0")
    # Laplace transform of one mode of (13): s X - x0 = -lambda X + s Z - z0
    sol = sp.solve(sp.Eq(s * X - x0, -lam * X + s * Z - z0), X)[0]
    free = sp.simplify(sol - s / (s + lam) * Z)
    H = sp.simplify(sol.subs(x0, z0) / Z)
    inv = spectral_inverse(s, lam)
    sums = laplacian_lemmas()["laplacian.sums"]
    ok = sp.simplify(H - s / (s + lam)) == 0 and inv.ok and sums.ok
    sv = 0.7 + 0.3j
    L, Hs = _spectral_experiment(5, 13, sv, lambda z, lk: z / (z + lk), skip_mean=False)
    Hm = sv * np.linalg.inv(sv * np.eye(5) + L)
    err = float(np.abs(Hm - Hs).max())
    scale = float(np.abs(Hm).max())
    evidence = [
        experiment(
            "random weighted 5-node graph at s = 0.7+0.3i: s(sI+L)^-1 = spectral sum", err, 0.0,
            scale=scale, scale_name="max |H_xz(s)| entry", rtol=1e-10,
        )
    ]  # fmt: skip
    return Outcome(
        "proved" if ok else "unknown",
        None,
        "Per mode, (13) transforms to sX - x0 = -lambda X + sZ - z0, so X = s/(s+lambda) Z + "
        f"(x0 - z0)/(s+lambda) (free response {free}). For a symmetric L = sum_k lambda_k P_k "
        "(every n; projector algebra in sympy with a symbolic number of modes), (sI + L)^-1 = "
        "sum_k P_k/(s + lambda_k), hence H_xz = s(sI+L)^-1 = sum_k s/(s+lambda_k) P_k for x(0) = "
        "z(0), symbolically in s and lambda; the mode lambda_1 = 0 (P_1 = 11^T/n since L1 = 0) "
        f"passes the mean. Evidence: a random weighted 5-node graph at s = 0.7+0.3i ({err:.1e}).",
        {
            "free_response": str(free),
            "steps": [*inv.steps, sums.statement],
            "lemmas": [inv.name, sums.name],
            "recheck_max_abs_error": err,
            "evidence": evidence,
            "latex": {"H_xz": latex(H)},
        },
    )


def _final_values(H: Any, m_max: int) -> list[Any]:
    import sympy as sp

    S = _syms()
    s, c = S["s"], S["c"]
    return [sp.simplify(sp.limit(s * H * c / s**m, s, 0)) for m in range(1, m_max + 1)]


def _eq13_steady() -> Outcome:
    import sympy as sp

    from .models import mode_transfer_function

    S = _syms()
    H = mode_transfer_function("dynamic").subs(sp.Symbol("lambda", positive=True), S["lam"])
    fv = _final_values(H, 2)
    ok = fv[0] == 0 and sp.simplify(fv[1] - S["c"] / S["lam"]) == 0
    # numeric: path graph n=5, z_i = c_i t (ramp), x(0) = z(0) = 0; error -> pinv(L) c
    n = 5
    L = _path_laplacian(n)
    cvec = np.array([1.0, -0.5, 0.25, 2.0, 0.0])
    xT = rk4_integrate(lambda t, x: -L @ x + cvec, np.zeros(n), 60.0, 0.01)
    e_num = xT - cvec.mean() * 60.0
    e_pred = np.linalg.pinv(L) @ cvec
    err = float(np.abs(e_num - e_pred).max())
    # mean offset when sum x(0) != sum z(0)
    x0 = np.array([1.0, 0, 0, 0, 0])
    xT0 = rk4_integrate(lambda t, x: -L @ x, x0, 20.0, 0.01)
    offset = float(xT0.mean())
    scale = float(np.abs(e_pred).max())
    evidence = [
        experiment("RK4: path n = 5, ramps z_i = c_i t: error -> pinv(L) c", err, 0.0,
                   scale=scale, scale_name="max |pinv(L) c|", rtol=1e-6),
        experiment("RK4: x(0) = e_1, z = 0: the mean stays 1/5", offset, 0.2, scale=1.0,
                   scale_name="|x(0)|", rtol=1e-12),
    ]  # fmt: skip
    return Outcome(
        "conditional" if ok else "unknown",
        "sum_i x_i(0) = sum_i z_i(0), and Z(s) has at most one pole at s = 0, the others in Re s < 0",
        "Final value theorem per mode k > 1 on s/(s+lambda_k) Z: a step (1 pole) gives "
        f"{fv[0]}, a ramp c/s^2 gives {fv[1]} (not 0). The mean mode (lambda_1 = 0) keeps "
        "(1/n)sum(x(0) - z(0)) forever. Re-check (RK4): path graph n=5, ramps z_i = c_i t, "
        f"error -> pinv(L) c within {err:.1e}; x(0) = e_1, z = 0: mean error stays {offset:.3f} = 1/5.",
        {
            "final_values": {"step": str(fv[0]), "ramp": str(fv[1])},
            "ramp_error": "e_inf = L^+ c (per mode c_k / lambda_k)",
            "evidence": evidence,
            "counterexample": {
                "ramp_slopes": cvec.tolist(),
                "error": e_num.tolist(),
                "mean_offset": offset,
            },
            "latex": {"H_mode": latex(H), "ramp_final_value": latex(fv[1])},
        },
    )


def _ramp_mode() -> tuple[Any, Any]:
    import sympy as sp

    from .models import mode_transfer_function

    S = _syms()
    s, lam, alpha = S["s"], S["lam"], S["alpha"]
    H = mode_transfer_function("ramp")
    printed = s**2 / ((1 + lam) * s**2 + 2 * alpha * lam * s + alpha**2 * lam)
    return sp.simplify(H), printed


def _hez_spectral() -> Outcome:
    import sympy as sp

    from .lemmas import laplacian_lemmas, spectral_inverse

    S = _syms()
    s, lam, alpha = S["s"], S["lam"], S["alpha"]
    H, printed = _ramp_mode()
    G = s**2 / (s + alpha) ** 2
    inv = spectral_inverse(G, lam)  # (G I + L)^-1 = sum_k P_k/(G + lambda_k)
    per_mode = sp.simplify(G / (G + lam) - printed)  # H_xz = G (GI + L)^-1, mode by mode
    res = sp.simplify(H - printed)
    at0 = sp.simplify((G / (G + lam)).subs(lam, 0))
    sums = laplacian_lemmas()["laplacian.sums"]
    ok = res == 0 and per_mode == 0 and at0 == 1 and inv.ok and sums.ok
    n, a_num, sv = 6, 0.8, 0.4 + 1.1j
    Gv = sv**2 / (sv + a_num) ** 2

    def mode(z: complex, lk: float) -> complex:
        return z**2 / ((1 + lk) * z**2 + 2 * a_num * lk * z + a_num**2 * lk)

    L, spec = _spectral_experiment(n, 14, sv, mode, skip_mean=True)
    Hez = Gv * np.linalg.inv(Gv * np.eye(n) + L) - np.ones((n, n)) / n
    err = float(np.abs(Hez - spec).max())
    evidence = [
        experiment(
            "random weighted 6-node graph, alpha = 0.8, s = 0.4+1.1i: H_xz - 11^T/n = spectral sum",
            err, 0.0, scale=float(np.abs(Hez).max()) + 1.0 / n,
            scale_name="max |H_ez(s)| entry + 1/n", rtol=1e-10,
        )
    ]  # fmt: skip
    return Outcome(
        "proved" if ok else "unknown",
        None,
        "For a symmetric L = sum_k lambda_k P_k (every n; sympy projector algebra with a symbolic "
        "number of modes), (G I + L)^-1 = sum_k P_k/(G + lambda_k), so H_xz = G(GI + L)^-1 = "
        "sum_k G/(G + lambda_k) P_k. With G = s^2/(s+alpha)^2, G/(G+lambda) - s^2/((1+lambda)s^2 + "
        f"2 alpha lambda s + alpha^2 lambda) = {per_mode} (sympy, symbolic s, lambda, alpha; model "
        f"residual {res}); the mode lambda_1 = 0 gives {at0}, and P_1 = 11^T/n (L1 = 0), which the "
        f"subtracted (1/n)11^T cancels. Evidence: a random weighted 6-node graph ({err:.1e}).",
        {
            "steps": [*inv.steps, f"G/(G+lambda) - printed = {per_mode}", sums.statement],
            "lemmas": [inv.name, sums.name],
            "recheck_max_abs_error": err,
            "evidence": evidence,
            "latex": {"H_ez_mode": latex(printed)},
        },
    )


def _eq14_derivation() -> Outcome:
    import sympy as sp

    S = _syms()
    s, alpha = S["s"], S["alpha"]
    t = sp.Symbol("t")
    a01, a02, a12 = sp.symbols("a_01 a_02 a_12", nonnegative=True)
    A = sp.Matrix([[0, a01, a02], [a01, 0, a12], [a02, a12, 0]])
    L = sp.diag(*[sum(A.row(i)) for i in range(3)]) - A
    G = s**2 / (s + alpha) ** 2
    # s-domain: (G I + L) X = G Z  <=>  (s^2 I + (s+alpha)^2 L) X = s^2 Z
    lhs = sp.simplify(
        (s + alpha) ** 2 * (G * sp.eye(3) + L) - (s**2 * sp.eye(3) + (s + alpha) ** 2 * L)
    )
    ok = lhs == sp.zeros(3, 3)
    x = [sp.Function(f"x{i}")(t) for i in range(3)]
    z = [sp.Function(f"z{i}")(t) for i in range(3)]
    X, Zv = sp.Matrix(x), sp.Matrix(z)
    d1, d2 = X.diff(t), X.diff(t, 2)
    network = d2 + L * (d2 + 2 * alpha * d1 + alpha**2 * X) - Zv.diff(t, 2)
    for i in range(3):
        nb = [(j, A[i, j]) for j in range(3) if j != i]
        deg = sum(w for _, w in nb)
        per_agent = (
            (1 + deg) * d2[i]
            - sum(w * d2[j] for j, w in nb)
            - 2 * alpha * sum(w * (d1[j] - d1[i]) for j, w in nb)
            - alpha**2 * sum(w * (X[j] - X[i]) for j, w in nb)
            - Zv.diff(t, 2)[i]
        )
        ok = ok and sp.expand(per_agent - network[i]) == 0
    # mean mode: 1^T (I+L) xdd = 1^T zdd  => (x - z) mean is affine in t
    mean_res = sp.expand(sum(network) - sum(d2) + sum(Zv.diff(t, 2)))
    ok = ok and mean_res == 0
    # every n: the s-domain identity with L an n x n MatrixSymbol, and the row form of L
    from .lemmas import laplacian_lemmas

    nn = sp.Symbol("n", integer=True, positive=True)
    Lm, Id = sp.MatrixSymbol("L", nn, nn), sp.Identity(nn)
    G_ = s**2 / (s + alpha) ** 2
    gen = sp.simplify(
        sp.expand((s + alpha) ** 2 * (G_ * Id + Lm) - (s**2 * Id + (s + alpha) ** 2 * Lm))
    )
    lem = laplacian_lemmas()
    ok = ok and gen.doit() == sp.ZeroMatrix(nn, nn)
    ok = ok and lem["laplacian.row"].ok and lem["laplacian.sums"].ok
    return Outcome(
        "proved" if ok else "unknown",
        None,
        "Multiplying (G I + L)X = G Z by (s+alpha)^2 gives (s^2 I + (s+alpha)^2 L)X = s^2 Z (sympy, "
        "L an n x n MatrixSymbol, every n), i.e. (I+L) xdd = -2 alpha L xd - alpha^2 L x + zdd; "
        "(L y)_i = sum_j a_ij (y_i - y_j) for every n, so row i is (14) with |N_i| = deg(i) (also "
        "expanded on a generic weighted 3-node graph; for weighted graphs |N_i| is the weighted "
        "degree); 1^T L = 0 makes the rows sum to sum(xdd) = sum(zdd). (14) is "
        "implicit in xdd (neighbours' xdd), and the transfer function assumes zero initial "
        "conditions: summing the rows, sum(xdd) = sum(zdd), so the mean error is affine in t.",
        {
            "lemmas": ["laplacian.row", "laplacian.sums"],
            "steps": [f"(s+alpha)^2 (G I + L) - (s^2 I + (s+alpha)^2 L) = {gen.doit()}",
                      *lem["laplacian.row"].steps],
            "latex": {"network_form": r"(I+L)\ddot x = -2\alpha L\dot x - \alpha^2 L x + \ddot z"},
        },
    )  # fmt: skip


def _eq14_input() -> Outcome:
    import sympy as sp

    from .models import phi_sym

    t = sp.Symbol("t")
    px, py = sp.Function("p_x")(t), sp.Function("p_y")(t)
    zdd = phi_sym(sp.Matrix([px, py])).diff(t, 2)
    extra = sp.simplify(
        zdd - phi_sym(sp.Matrix([px, py])).jacobian([px, py]) * sp.Matrix([px, py]).diff(t, 2)
    )
    vx, vy = sp.symbols("v_x v_y", real=True)
    extra = extra.subs({px.diff(t): vx, py.diff(t): vy})
    # numeric: p(t) = p0 + v t (zero acceleration), second difference of phi
    p0, v, h = np.array([1.0, 2.0]), np.array([1.0, 1.0]), 1e-3

    def ph(p: np.ndarray) -> np.ndarray:
        return np.array([p[0], p[1], p[0] ** 2, p[0] * p[1], p[1] ** 2])

    zdd_num = (ph(p0 + v * h) - 2 * ph(p0) + ph(p0 - v * h)) / h**2
    # exact: at zero acceleration the input is the Hessian term, here v = (1, 1): [0, 0, 2, 2, 2]
    at = [sp.simplify(e.subs({vx: 1, vy: 1})) for e in extra]
    ok = extra[2] != 0 and at == [0, 0, 2, 2, 2]
    evidence = [
        experiment(
            "second difference of phi along p = (1, 2) + (1, 1) t, h = 1e-3",
            float(np.abs(zdd_num - [0, 0, 2, 2, 2]).max()),
            0.0,
            scale=2.0,
            scale_name="|zdd| = 2",
            rtol=1e-5,
        )
    ]
    return Outcome(
        "refuted" if ok else "unknown",
        None,
        "The input of (14) is zdd_i = d^2 phi(p_i)/dt^2 = Dphi(p_i) pdd_i + "
        f"{list(extra)}: only its first two components are the vehicle's acceleration. "
        "Counterexample: p = (1, 2), v = (1, 1), zero acceleration: zdd = "
        f"{np.round(zdd_num, 6).tolist()} (second difference) != 0.",
        {
            "hessian_terms": [str(e) for e in extra],
            "evidence": evidence,
            "counterexample": {
                "p": p0.tolist(),
                "v": v.tolist(),
                "a": [0.0, 0.0],
                "zdd": zdd_num.tolist(),
            },
            "latex": {"zdd": latex(zdd)},
        },
    )


def _eq14_hurwitz() -> Outcome:
    import sympy as sp

    S = _syms()
    s, lam, alpha = S["s"], S["lam"], S["alpha"]
    den = sp.Poly((1 + lam) * s**2 + 2 * alpha * lam * s + alpha**2 * lam, s)
    coeffs = den.all_coeffs()
    # Routh array of a quadratic: first column a2, a1, a0
    routh = [coeffs[0], coeffs[1], sp.simplify((coeffs[1] * coeffs[2] - coeffs[0] * 0) / coeffs[1])]
    ok = all(
        bool(sp.ask(sp.Q.positive(c), sp.Q.positive(lam) & sp.Q.positive(alpha))) for c in routh
    )
    grid = [(lk, al) for lk in np.geomspace(1e-3, 1e3, 13) for al in np.geomspace(1e-3, 1e3, 13)]
    rel = [
        float(np.roots([1 + lk, 2 * al * lk, al * al * lk]).real.max()) / (al * lk / (1 + lk))
        for lk, al in grid
    ]
    worst = max(float(np.roots([1 + lk, 2 * al * lk, al * al * lk]).real.max()) for lk, al in grid)
    evidence = [
        experiment("largest real part of the poles over lambda, alpha in [1e-3, 1e3]^2, relative "
                   "to alpha lambda/(1+lambda)", max(rel), 0.0, scale=1.0,
                   scale_name="alpha lambda/(1+lambda) (the predicted |Re s|)", rtol=-1e-9,
                   kind="at_most"),
    ]  # fmt: skip
    return Outcome(
        "proved" if ok else "unknown",
        None,
        f"Denominator coefficients {[str(c) for c in coeffs]} are positive for lambda > 0, alpha > 0, "
        "so the Routh first column has no sign change: every mode of H_ez is stable. Numeric: "
        f"largest real part of the poles over lambda, alpha in [1e-3, 1e3]^2 is {worst:.3e} < 0.",
        {
            "routh_first_column": [str(c) for c in routh],
            "max_real_pole": worst,
            "evidence": evidence,
            "latex": {"denominator": latex(den.as_expr())},
        },
    )


def parabola_sources() -> dict[str, Any]:
    """Which references give (14) a three-pole input in the non-mean modes (sympy).

    The t^2 part of z_i = phi(p_i(t)) leaves the error L^+ zdd / alpha^2 only through its
    components orthogonal to 1 (P_k 1 = 0 for k > 1, laplacian.sums).  Rigid translation
    p_i = r_i + mu0 + c t gives the same zdd_i for every agent (the mean mode: no error); a
    uniform expansion p_i = mu + (1 + beta t) r_i (axis lengths sqrt(a1), sqrt(a2) growing
    linearly) gives zdd_i = 2 beta^2 [0, 0, x_i^2, x_i y_i, y_i^2] in relative coordinates,
    which differs between agents: a parabola error c_k/(alpha^2 lambda_k) per mode.
    """
    import sympy as sp

    from .models import phi_sym

    t, beta = sp.symbols("t beta", real=True)
    rx, ry, m0x, m0y, cx, cy = sp.symbols("r_x r_y mu0_x mu0_y c_x c_y", real=True)
    r = sp.Matrix([rx, ry])
    trans = sp.expand(phi_sym(r + sp.Matrix([m0x + cx * t, m0y + cy * t])).diff(t, 2))
    expand = sp.expand(phi_sym(sp.Matrix([m0x, m0y]) + (1 + beta * t) * r).diff(t, 2))
    trans_agent_free = not (trans.free_symbols & {rx, ry})
    expand_agent_dep = bool(expand.free_symbols & {rx, ry})
    expected_expand = 2 * beta**2 * sp.Matrix([0, 0, rx**2, rx * ry, ry**2])
    ok = (
        trans_agent_free
        and expand_agent_dep
        and sp.expand(expand - expected_expand) == sp.zeros(5, 1)
    )
    return {
        "ok": bool(ok),
        "translation_zdd": [str(v) for v in trans],
        "expansion_zdd": [str(v) for v in expand],
        "steps": [
            f"rigid translation: zdd_i = {list(trans)}, the same for every agent (mean mode): no "
            "parabola error",
            f"uniform expansion (1 + beta t) r_i: zdd_i = {list(expand)}, different per agent: "
            "error L^+ zdd / alpha^2",
        ],
    }


def _hez_steady_experiment() -> list[dict[str, Any]]:
    lam, alpha = 1.5, 0.7
    # one mode, input z = t^2/2 (three poles): (1+lam) edd + 2 alpha lam ed + alpha^2 lam e = zdd = 1

    def mode(t: float, y: np.ndarray) -> np.ndarray:
        return np.array([y[1], (1.0 - 2 * alpha * lam * y[1] - alpha**2 * lam * y[0]) / (1 + lam)])

    e3 = float(rk4_integrate(mode, np.zeros(2), 80.0, 0.01)[0])
    # mean mode with sum xd(0) != sum zd(0): error grows linearly
    n = 3
    L = _path_laplacian(n)
    Minv = np.linalg.inv(np.eye(n) + L)

    def net(t: float, y: np.ndarray) -> np.ndarray:
        x, xd = y[:n], y[n:]
        return np.concatenate([xd, Minv @ (-2 * alpha * L @ xd - alpha**2 * L @ x)])

    yT = rk4_integrate(net, np.concatenate([np.zeros(n), [0.3, 0.0, 0.0]]), 10.0, 0.01)
    drift = float(yT[:n].mean())
    pred = 1 / (alpha**2 * lam)
    return [
        experiment("RK4: z = t^2/2 on a mode (lambda = 1.5, alpha = 0.7) leaves 1/(alpha^2 lambda)",
                   e3, pred, scale=pred, scale_name="1/(alpha^2 lambda)", rtol=1e-6),
        experiment("RK4: path n = 3, mean rate mismatch 0.3 gives mean error 0.1 t at t = 10",
                   drift, 1.0, scale=1.0, scale_name="the predicted 1.0", rtol=1e-9),
    ]  # fmt: skip


def _eq14_steady() -> Outcome:
    import sympy as sp

    from .lemmas import laplacian_lemmas

    S = _syms()
    _, H = _ramp_mode()
    fv = _final_values(H, 3)
    pred3 = S["c"] / (S["alpha"] ** 2 * S["lam"])
    par = parabola_sources()
    sums = laplacian_lemmas()["laplacian.sums"]
    ok = fv[0] == 0 and fv[1] == 0 and sp.simplify(fv[2] - pred3) == 0 and par["ok"] and sums.ok
    evidence = _hez_steady_experiment()
    return Outcome(
        "conditional" if ok else "unknown",
        "Z(s) has at most two poles at s = 0 in the non-mean modes (others in Re s < 0), and "
        "sum_i x_i(0) = sum_i z_i(0), sum_i xd_i(0) = sum_i zd_i(0)",
        "Final value theorem on each mode k > 1: c/s -> "
        f"{fv[0]}, c/s^2 -> {fv[1]}, c/s^3 -> {fv[2]} (not 0 for three poles). The mean mode of "
        "(I+L)xdd = ... gives 1^T xdd = 1^T zdd (1^T L = 0, every n), so a mismatch in the initial "
        "mean rate makes the error grow linearly. Which references are three-pole inputs in the "
        "non-mean modes (sympy): a rigidly translating swarm (ramping centre, a1, a2, theta fixed) "
        "has the same zdd_i for every agent, so its t^2 term sits in the mean mode and the error "
        "goes to 0; a uniformly expanding swarm (sqrt(a1), sqrt(a2) growing linearly) has zdd_i = "
        "2 beta^2 [0, 0, x_i^2, x_i y_i, y_i^2] (relative coordinates), different per agent, and "
        "keeps the error L^+ zdd/alpha^2. Evidence (RK4) beside it.",
        {
            "final_values": [str(v) for v in fv],
            "steps": par["steps"],
            "parabola_sources": {k: par[k] for k in ("translation_zdd", "expansion_zdd")},
            "lemmas": [sums.name],
            "evidence": evidence,
            "counterexample": {
                "three_poles": {"lambda": 1.5, "alpha": 0.7, "e_inf": evidence[0]["measured"]},
                "mean_rate_mismatch": {"n": 3, "xd0": [0.3, 0, 0],
                                       "mean_error_t10": evidence[1]["measured"]},
            },
            "latex": {"three_pole_error": latex(fv[2])},
        },
    )  # fmt: skip


def _eq17_form() -> Outcome:
    import sympy as sp

    from .models import mode_transfer_function

    S = _syms()
    s, lam, gamma = S["s"], S["lam"], S["gamma"]
    W, Z = sp.symbols("W Z")
    Wsol = sp.solve(sp.Eq(s * W, -gamma * W - lam * (W + Z)), W)[0]
    H = sp.simplify((Wsol + Z) / Z)
    model = mode_transfer_function("pi").subs(
        {sp.Symbol("gamma", nonnegative=True): gamma, sp.Symbol("lambda", positive=True): lam}
    )
    ok = sp.simplify(H - (s + gamma) / (s + gamma + lam)) == 0 and sp.simplify(H - model) == 0
    ok = ok and sp.simplify(H.subs(gamma, 0) - s / (s + lam)) == 0
    return Outcome(
        "proved" if ok else "unknown",
        None,
        "From (17), xd = wd + phid = -gamma w - L x + phid (L 1 = 0 not even needed). Per mode with "
        f"w(0) = 0: X = {H} Z, which for gamma = 0 is s/(s+lambda), the transfer function of (13) "
        "with z = phi(p).",
        {"latex": {"H_mode": latex(H)}},
    )


def _eq17_mean() -> Outcome:
    import sympy as sp

    t = sp.Symbol("t", nonnegative=True)
    gamma = sp.Symbol("gamma", nonnegative=True)
    Sw = sp.Function("S")
    sol = sp.dsolve(sp.Eq(Sw(t).diff(t), -gamma * Sw(t)), Sw(t), ics={Sw(0): sp.Symbol("S_0")})
    ok = sp.simplify(sol.rhs - sp.Symbol("S_0") * sp.exp(-gamma * t)) == 0
    n = 3
    Lc = n * np.eye(n) - np.ones((n, n))  # complete graph

    def z(t: float) -> np.ndarray:
        return np.sin(t + np.arange(n))

    def run(w0: np.ndarray, gam: float) -> float:
        def rhs(t: float, w: np.ndarray) -> np.ndarray:
            return -gam * w - Lc @ (w + z(t))

        wT = rk4_integrate(rhs, w0, 10.0, 0.005)
        return float((wT + z(10.0)).mean() - z(10.0).mean())

    inside = run(np.array([0.5, -0.2, -0.3]), 0.0)
    outside = run(np.array([1.0, 0.0, 0.0]), 0.0)
    decays = run(np.array([1.0, 0.0, 0.0]), 0.5)
    evidence = [
        experiment("RK4, sum w(0) = 0: mean error at t = 10", inside, 0.0, scale=1.0,
                   scale_name="|z| <= 1", rtol=1e-9),
        experiment("RK4, w(0) = e_1, gamma = 0: mean error 1/3", outside, 1 / 3, scale=1.0,
                   scale_name="|w(0)| = 1", rtol=1e-9),
        experiment("RK4, w(0) = e_1, gamma = 0.5: mean error e^-5/3", decays, np.exp(-5) / 3,
                   scale=1.0, scale_name="|w(0)| = 1", rtol=1e-8),
    ]  # fmt: skip
    return Outcome(
        "conditional" if ok else "unknown",
        "sum_i w_i(0) = 0 (exact tracking of the mean for every gamma >= 0; with gamma > 0 an "
        "initial sum decays as exp(-gamma t))",
        "Summing (17) over agents (1^T L = 0): d/dt sum w = -gamma sum w, so sum w(t) = "
        "exp(-gamma t) sum w(0) (sympy dsolve) and mean(x) - f = sum w / n. Re-check (RK4, complete "
        f"graph n=3, z_i = sin(t+i)): sum w(0) = 0 gives mean error {inside:.1e}; w(0) = e_1, "
        f"gamma = 0 keeps {outside:.6f} = 1/3 at t = 10; gamma = 0.5 leaves {decays:.3e} = e^-5/3.",
        {
            "counterexample": {"gamma": 0.0, "w0": [1.0, 0.0, 0.0], "mean_error_t10": outside},
            "inside": {"w0": [0.5, -0.2, -0.3], "mean_error_t10": inside},
            "evidence": evidence,
            "latex": {"sum_w": latex(sol.rhs)},
        },
    )


def _eq17_bias() -> Outcome:
    import sympy as sp

    S = _syms()
    lam, gamma = S["lam"], S["gamma"]
    w, z = sp.symbols("w z")
    wss = sp.solve(sp.Eq(0, -gamma * w - lam * (w + z)), w)[0]
    gain = sp.simplify((wss + z) / z)
    ok = sp.simplify(gain - gamma / (gamma + lam)) == 0
    n, gam = 2, 1.0
    L = np.array([[1.0, -1.0], [-1.0, 1.0]])
    zv = np.array([0.0, 1.0])
    x_ss = gam * np.linalg.solve(gam * np.eye(n) + L, zv)
    wT = rk4_integrate(lambda t, w_: -gam * w_ - L @ (w_ + zv), np.zeros(n), 30.0, 0.01)
    x_sim = wT + zv
    e = x_sim - zv.mean()
    # exact equilibrium: (gamma I + L) x = gamma z in rationals
    x_exact = (sp.Integer(1) * sp.eye(n) + sp.Matrix([[1, -1], [-1, 1]])).solve(sp.Matrix([0, 1]))
    ok = ok and list(x_exact) == [sp.Rational(1, 3), sp.Rational(2, 3)]
    evidence = [
        experiment("RK4 to t = 30 reaches the equilibrium (1/3, 2/3)",
                   float(np.abs(x_sim - [1 / 3, 2 / 3]).max()), 0.0, scale=1.0,
                   scale_name="|z| = 1", rtol=1e-9),
        experiment("numpy solve of (gamma I + L) x = gamma z", float(np.abs(x_ss - [1 / 3, 2 / 3]).max()),
                   0.0, scale=1.0, scale_name="|z| = 1", rtol=1e-12),
    ]  # fmt: skip
    return Outcome(
        "refuted" if ok else "unknown",
        None,
        "Static input z, gamma > 0: the equilibrium of (17) is x = gamma (gamma I + L)^-1 z, i.e. "
        f"mode k of z is scaled by {gain} (sympy): the mean (lambda_1 = 0) passes, every other mode "
        "stays in the estimate, so x_i does not converge to f. Counterexample: n = 2, one edge, "
        f"gamma = 1, z = (0, 1): x -> {np.round(x_sim, 9).tolist()} (RK4; predicted (1/3, 2/3)), "
        f"estimate errors {np.round(e, 9).tolist()} instead of 0.",
        {
            "bias_factor": str(gain),
            "evidence": evidence,
            "counterexample": {
                "L": L.tolist(),
                "gamma": gam,
                "z": zv.tolist(),
                "x_inf": x_sim.tolist(),
            },
            "latex": {"bias_factor": latex(gain)},
        },
    )


def _static_experiment() -> list[dict[str, Any]]:
    """Numeric evidence for sec4.static (never decides it): a random weighted 7-node graph."""
    L = _random_laplacian(7, 4)
    x0 = np.arange(7.0) ** 2
    lam2 = float(np.linalg.eigvalsh(L)[1])
    d0 = float(np.linalg.norm(x0 - x0.mean()))
    scale = float(np.linalg.norm(x0))
    # a dense eigen-decomposition reproduces exp(-Lt)x0 to ~n eps cond: 1e-9 of |x(0)| is ample
    ev = []
    for t in (0.5, 2.0, 50.0):
        xt = expm_mul(L, x0, t)
        ev.append(
            experiment(
                f"mean conserved at t = {t:g}", float(xt.mean()), float(x0.mean()),
                scale=scale, scale_name="|x(0)|_2", rtol=1e-9,
            )
        )  # fmt: skip
        ev.append(
            experiment(
                f"|delta(t)| <= exp(-lambda2 t)|delta(0)| at t = {t:g}",
                float(np.linalg.norm(xt - xt.mean())), float(np.exp(-lam2 * t) * d0),
                scale=scale, scale_name="|x(0)|_2", rtol=1e-9, kind="at_most",
            )
        )  # fmt: skip
    return ev


def _static() -> Outcome:
    import sympy as sp

    from .lemmas import laplacian_lemmas

    t = sp.Symbol("t", positive=True)
    lam = sp.Symbol("lambda", positive=True)
    xk = sp.Function("x_k")
    sol = sp.dsolve(sp.Eq(xk(t).diff(t), -lam * xk(t)), xk(t), ics={xk(0): sp.Symbol("c")}).rhs
    lim = sp.limit(sol, t, sp.oo)
    lem = laplacian_lemmas()
    used = [
        lem[k] for k in ("laplacian.sums", "laplacian.courant_fischer", "laplacian.disagreement")
    ]
    ok = lim == 0 and all(u.ok for u in used)
    steps = [f"{u.name}: {u.statement}" for u in used] + [s for u in used for s in u.steps]
    return Outcome(
        "proved" if ok else "unknown",
        "connected graph (lambda_2 > 0), as the paper assumes",
        "For every n (sympy, symbolic n and symmetric weights): 1^T L = 0 keeps the mean of x "
        "constant; the disagreement delta = x - mean(x) 1 is orthogonal to 1, deltadot = -L delta, "
        "and d|delta|^2/dt = -2 delta^T L delta <= -2 lambda_2 |delta|^2 (spectral theorem on the "
        "orthogonal complement of 1), so |delta(t)| <= exp(-lambda_2 t)|delta(0)| -> 0 and x(t) -> "
        f"(1/n) 1 1^T x(0). Per mode: x_k(t) = {sol} -> {lim}. Numeric experiments (evidence "
        "only): a random weighted 7-node graph, x(0)_i = i^2.",
        {
            "steps": steps,
            "lemmas": [u.name for u in used],
            "evidence": _static_experiment(),
            "latex": {"mode": latex(sol), **{k: v for u in used for k, v in u.latex.items()}},
        },
    )


def expm_mul(L: np.ndarray, x0: np.ndarray, t: float) -> np.ndarray:
    """exp(-L t) x0 by the eigen-decomposition of the symmetric Laplacian."""
    lam, V = np.linalg.eigh(L)
    return np.asarray(V @ (np.exp(-lam * t) * (V.T @ x0)))


def _jacobi() -> Outcome:
    import sympy as sp

    d = sp.Symbol("d", nonnegative=True)
    row = d / (1 + d)  # infinity-norm row of (I + Deg)^-1 A for a node of degree d
    gap = sp.simplify(1 - row)
    ok = bool(sp.ask(sp.Q.positive(gap), sp.Q.nonnegative(d)))
    rng = np.random.default_rng(141)
    worst_rho, worst_res = 0.0, 0.0
    for _ in range(10):
        L = _random_laplacian(12, int(rng.integers(1 << 30)))
        A = np.diag(np.diag(L)) - L
        T = A / (1.0 + np.diag(L))[:, None]
        worst_rho = max(worst_rho, float(np.abs(np.linalg.eigvals(T)).max()))
        r = rng.normal(size=12)
        x = np.zeros(12)
        for _k in range(400):
            x = (r + A @ x) / (1.0 + np.diag(L))
        worst_res = max(worst_res, float(np.abs((np.eye(12) + L) @ x - r).max()))
    evidence = [
        experiment("10 random weighted 12-node graphs: spectral radius of the Jacobi iteration",
                   worst_rho, 1.0, scale=1.0, scale_name="1 (the convergence boundary)",
                   rtol=-1e-9, kind="at_most"),
        experiment("residual after 400 sweeps", worst_res, 0.0, scale=1.0,
                   scale_name="|r| ~ 1 (standard normal right-hand side)", rtol=1e-8,
                   kind="at_most"),
    ]  # fmt: skip
    return Outcome(
        "proved" if ok else "unknown",
        None,
        "Jacobi on (I + L) xdd = r: the iteration matrix (I + Deg)^-1 A has row sums d_i/(1+d_i), and "
        f"1 - d/(1+d) = {gap} > 0, so its infinity norm is < 1 and the neighbour-to-neighbour "
        "iteration converges for every graph (rate max d_i/(1+d_i): slow on high-degree nodes). "
        f"10 random weighted 12-node graphs: spectral radius <= {worst_rho:.3f}, residual after 400 "
        f"sweeps {worst_res:.1e}.",
        {"max_spectral_radius": worst_rho, "evidence": evidence, "latex": {"row_sum": latex(row)}},
    )


SPECS: list[Spec] = [
    Spec(
        "sec4.static",
        "sec. 4, static consensus",
        "xd = -Lx converges to the average of x(0)",
        SECTION,
        _static,
    ),
    Spec("eq13.tf", "sec. 4, eq. (13)", "H_xz = s(sI + L)^-1 for xd = -Lx + zd", SECTION, _eq13_tf),
    Spec(
        "eq13.steady",
        "sec. 4, eq. (13)",
        "(13) reaches consensus on the mean of z for inputs with at most one pole at 0; ramp error c/lambda_k per mode",
        SECTION,
        _eq13_steady,
    ),
    Spec(
        "Hez.spectral",
        "sec. 4, H_ez",
        "H_ez = sum_{i>1} s^2/((1+l_i)s^2 + 2 a l_i s + a^2 l_i) P_i for H_xz = G(GI+L)^-1",
        SECTION,
        _hez_spectral,
    ),
    Spec(
        "Hez.hurwitz",
        "sec. 4, H_ez",
        "every term of H_ez is stable for all lambda_i > 0, alpha > 0",
        SECTION,
        _eq14_hurwitz,
    ),
    Spec(
        "Hez.steady",
        "sec. 4, H_ez",
        "e(t) -> 0 for inputs with at most two poles at s = 0",
        SECTION,
        _eq14_steady,
    ),
    Spec(
        "eq14.derivation",
        "eq. (14)",
        "(14) is the per-agent form of H_xz = G(GI+L)^-1",
        SECTION,
        _eq14_derivation,
    ),
    Spec(
        "eq14.jacobi",
        "eq. (14), MODEL.md",
        "a decentralised agent can solve the implicit (14) by Jacobi sweeps with its neighbours",
        SECTION,
        _jacobi,
    ),
    Spec(
        "eq14.input",
        "eq. (14)",
        "the input signal of (14) is the vehicle's acceleration",
        SECTION,
        _eq14_input,
    ),
    Spec(
        "eq17.form",
        "eq. (17)",
        "xd = -gamma w - L x + phid: (17) is (13) plus a forgetting factor",
        SECTION,
        _eq17_form,
    ),
    Spec(
        "eq17.mean",
        "eq. (17)",
        "the mean of the estimates x_i tracks f(p) (MODEL.md reconstruction)",
        SECTION,
        _eq17_mean,
    ),
    Spec(
        "eq17.bias",
        "eq. (17)",
        "with forgetting factor gamma > 0, (17) still makes x_i converge to f",
        SECTION,
        _eq17_bias,
    ),
]

_ = num
