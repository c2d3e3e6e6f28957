"""Section 5 obligations, part 2: the decrease claim (19) as printed, and where it breaks.

Counterexamples (re-checked with the plain numpy code of :mod:`hyswarm.symbolic.numeric`,
complex-step derivative of Psi along the flow) for (19) without a condition on Delta_i, with
Delta_i = 0, with a forgetting factor, with a moving reference and with sum w(0) != 0; and the
gain choice that makes Delta_i unnecessary.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from . import numeric as nm
from ._spec import Outcome, Spec, experiment, latex
from .conditions import psi_condition_margin

SECTION = "section5"


def two_agent_state(
    R: float, t: float, *, Gamma: np.ndarray, nu: float, fstar: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The counterexample family: agents at (+-R, 0), agent 0 moving along x, e_0 = t M y_0 = -e_1."""
    p = np.array([[R, 0.0], [-R, 0.0]])
    v = np.array([[1.0, 0.0], [0.0, 0.0]])
    M = (1 + nu) * np.eye(5) - Gamma
    y0 = nm.dphi(p[0]) @ v[0]
    e0 = t * (M @ y0)
    e = np.stack([e0, -e0])
    f = nm.phi(p).mean(axis=0)
    w = e + f - nm.phi(p)
    _ = fstar
    return p, v, w


def _q(a: Any) -> Any:
    """Exact rationals of a float array (every binary float is a rational)."""
    import sympy as sp

    arr = np.asarray(a, dtype=float)
    return np.vectorize(lambda x: sp.Rational(float(x)), otypes=[object])(arr)


def exact_psidot(
    p: Any,
    v: Any,
    w: Any,
    L: Any,
    *,
    B: Any,
    Delta: Any,
    Gamma: Any,
    nu: float,
    fstar: Any,
    fstar_dot: Any = None,
    gamma: float = 0.0,
) -> Any:
    """Psidot at a state in exact rational arithmetic: the sympy chain-rule derivative of Psi
    along (16)+(17) on the generic n-agent network (obligation eq19.psidot), values substituted."""
    from .obl_lyapunov import network

    p, v, w = (np.asarray(a, dtype=float) for a in (p, v, w))
    n = p.shape[0]
    net = network(n)
    Bm = np.broadcast_to(np.asarray(B, dtype=float), (n, 2, 2))
    Dl = np.asarray(Delta, dtype=float)
    Dl = np.broadcast_to(Dl * np.eye(5) if Dl.ndim == 0 else Dl, (n, 5, 5))
    G = np.asarray(Gamma, dtype=float)
    G = np.diag(G) if G.ndim == 1 else G
    fsd = np.zeros(5) if fstar_dot is None else np.asarray(fstar_dot, dtype=float)
    sub: dict[Any, Any] = {}

    def put(symbols: Any, values: Any) -> None:
        for sym, val in zip(list(symbols), list(np.ravel(_q(values))), strict=True):
            prev = sub.setdefault(sym, val)
            if prev != val:  # a symmetric matrix shares its (i, j) and (j, i) symbol
                raise ValueError(f"{sym}: asymmetric value {prev} vs {val}")

    for i in range(n):
        put(net["P"][i], p[i])
        put(net["V"][i], v[i])
        put(net["W"][i], w[i])
        put(net["B"][i], Bm[i])
        put(net["Delta"][i], Dl[i])
    put(net["Gamma"], G)
    put(net["fs"], fstar)
    put(net["fsd"], fsd)
    Lm = np.asarray(L, dtype=float)
    for i in range(n):
        for j in range(i + 1, n):
            (a_ij,) = net["Lap"][i, j].free_symbols  # Lap_ij = -a_ij
            put([a_ij], [-Lm[i, j]])
    put([net["nu"], net["gamma"]], [nu, gamma])
    return net["psidot"].xreplace(sub)


def exact_bound(p: Any, v: Any, w: Any, *, B: Any, nu: float, eps: float) -> Any:
    """The right-hand side of (19) in exact rationals, e_i = w_i + phi(p_i) - f."""
    pq, vq, wq = _q(p), _q(v), _q(w)
    n = pq.shape[0]
    Bq = np.broadcast_to(_q(B), (n, 2, 2))
    ph = np.stack([pq[:, 0], pq[:, 1], pq[:, 0] ** 2, pq[:, 0] * pq[:, 1], pq[:, 1] ** 2], axis=1)
    e = wq + ph - ph.sum(axis=0) / n
    vbv = sum(vq[i] @ (Bq[i] + Bq[i].T) @ vq[i] for i in range(n))
    return -vbv - _q(nu).item() * _q(eps).item() * (e * e).sum()


COUNTEREXAMPLE: dict[str, Any] = {
    "n": 2,
    "edge_weight": 1.0,
    "lambda2": 2.0,
    "B": [[1.0, 0.0], [0.0, 1.0]],
    "Delta": 0.0,
    "Gamma": [1.0, 1.0, 1.0, 1.0, 1.0],
    "nu": 1.0,
    "fstar": [0.0, 0.0, 3.0, 0.0, 3.0],
    "R": 3.0,
    "t": 1.0 / 16.0,
}


def eq19_counterexample() -> dict[str, Any]:
    """Evaluate the (19) counterexample with plain numpy (complex step and formula)."""
    c = COUNTEREXAMPLE
    G = np.diag(c["Gamma"])
    fstar = np.array(c["fstar"])
    p, v, w = two_agent_state(c["R"], c["t"], Gamma=G, nu=c["nu"], fstar=fstar)
    L = c["edge_weight"] * np.array([[1.0, -1.0], [-1.0, 1.0]])
    kw: dict[str, Any] = dict(B=np.array(c["B"]), Delta=0.0, Gamma=G, nu=c["nu"], fstar=fstar)
    cs = nm.psi_dot_complex_step(p, v, w, L, **kw)
    fm = nm.psi_dot_formula(p, v, w, L, **kw)
    e = w + nm.phi(p) - nm.phi(p).mean(axis=0)
    b0 = nm.claimed_bound(v, e, B=np.array(c["B"]), nu=c["nu"], eps=0.0)
    return {"p": p, "v": v, "w": w, "psi_dot": cs, "psi_dot_formula": fm, "bound_eps0": b0,
            **_exact_eq19()}  # fmt: skip


@functools.cache
def _exact_eq19() -> dict[str, Any]:
    c = COUNTEREXAMPLE
    G = np.diag(c["Gamma"])
    fstar = np.array(c["fstar"])
    p, v, w = two_agent_state(c["R"], c["t"], Gamma=G, nu=c["nu"], fstar=fstar)
    L = c["edge_weight"] * np.array([[1.0, -1.0], [-1.0, 1.0]])
    kw: dict[str, Any] = dict(B=np.array(c["B"]), Delta=0.0, Gamma=G, nu=c["nu"], fstar=fstar)
    ex = exact_psidot(p, v, w, L, **kw)
    b0 = exact_bound(p, v, w, B=np.array(c["B"]), nu=c["nu"], eps=0.0)
    return {"psi_dot_exact": ex, "bound_eps0_exact": b0}


def recheck(name: str, numeric: float, exact: Any) -> dict[str, Any]:
    """Evidence: the numpy complex-step value against the exact rational one."""
    return experiment(name, numeric, float(exact), scale=max(1.0, abs(float(exact))),
                      scale_name="max(1, |exact Psidot|)", rtol=1e-9)  # fmt: skip


def _eq19() -> Outcome:
    ce = eq19_counterexample()
    ok = bool(ce["psi_dot_exact"] > ce["bound_eps0_exact"])  # exact rationals
    evidence = [
        recheck("numpy complex-step Psidot", ce["psi_dot"], ce["psi_dot_exact"]),
        recheck("numpy derived formula", ce["psi_dot_formula"], ce["psi_dot_exact"]),
    ]
    return Outcome(
        "refuted" if ok else "unknown",
        None,
        f"Exactly (rational arithmetic on the sympy Psidot): Psidot = {ce['psi_dot_exact']} > "
        f"{ce['bound_eps0_exact']}. Without a condition on Delta_i, (19) fails. Counterexample (n = 2, one edge, lambda2 = 2, "
        "B = I, Delta = 0, Gamma = I, nu = 1, f* = [0,0,3,0,3], p = (+-3, 0), v_0 = (1, 0), v_1 = 0, "
        "e_0 = -e_1 = M Dphi(p_0) v_0 / 16, sum w = 0): Psidot = "
        f"{ce['psi_dot']:.6f} > -sum v^T(B+B^T)v = {ce['bound_eps0']:.6f}, so the inequality is "
        "violated for every epsilon > 0 (the nu eps |e|^2 term only lowers the bound). Re-checked by "
        "complex-step differentiation of Psi along the numpy closed loop.",
        {
            "counterexample": {**COUNTEREXAMPLE, "p": ce["p"], "v": ce["v"], "w": ce["w"],
                               "psi_dot": ce["psi_dot"], "bound_any_eps": ce["bound_eps0"],
                               "psi_dot_exact": str(ce["psi_dot_exact"])},
            "evidence": evidence,
            "latex": {"claim": r"\dot\Psi\le-\sum_i[v_i^T(B_i+B_i^T)v_i+\nu\epsilon|e_i|^2]"},
        },
    )  # fmt: skip


def _eq19_delta0() -> Outcome:
    ce = eq19_counterexample()
    ok = bool(ce["psi_dot_exact"] > 0)  # exact rationals
    # the same construction grows with the distance R for any B: max over t is
    # -b + |M y|^2 / (8 a (1+nu)) with |y|^2 = 1 + 4R^2
    return Outcome(
        "refuted" if ok else "unknown",
        None,
        "With Delta_i = 0 (the paper's simulations) Psi is not non-increasing: the (19) "
        f"counterexample has Psidot = {ce['psi_dot_exact']} > 0 (exact). With agents at (+-R, 0), v_1 = 0 and "
        "e_0 = -e_1 = M y_0/(8a(1+nu)), Psidot = -v_0^T(B+B^T)v_0 + |M Dphi(p_0) v_0|^2/(8a(1+nu)); "
        "Dphi(p_0) v_0 grows with |p_0| in the second-moment rows, so for every B the state can be "
        "chosen with Psidot > 0 as soon as M = (1+nu)I - Gamma has a nonzero entry in a "
        "second-moment column (3-5). If M only acts on the centre columns the cross term does not "
        "grow with |p| and a large enough B + B^T restores the decrease.",
        {"counterexample": {**COUNTEREXAMPLE, "psi_dot": ce["psi_dot"],
                            "psi_dot_exact": str(ce["psi_dot_exact"])},
         "evidence": [recheck("numpy complex-step Psidot", ce["psi_dot"], ce["psi_dot_exact"])]},
    )  # fmt: skip


def _eq19_gamma() -> Outcome:
    n, nu, gamma = 2, 1.0, 0.5
    L = np.array([[1.0, -1.0], [-1.0, 1.0]])
    G = np.eye(5)
    p = np.array([[1.0, 0.5], [-1.0, 0.0]])
    v = np.zeros((n, 2))
    f = nm.phi(p).mean(axis=0)
    t = 0.05
    e = t * (nm.phi(p) - f)
    w = e + f - nm.phi(p)
    kw: dict[str, Any] = dict(
        B=np.eye(2), Delta=0.0, Gamma=G, nu=nu, fstar=np.zeros(5), gamma=gamma
    )
    cs = nm.psi_dot_complex_step(p, v, w, L, **kw)
    ex = exact_psidot(p, v, w, L, **kw)
    extra = -2 * gamma * (1 + nu) * float(np.sum(e * w))
    ok = bool(ex > 0) and all(x == 0 for x in _q(w).sum(axis=0))  # exact: sum w = 0 too
    return Outcome(
        "refuted" if ok else "unknown",
        "gamma = 0",
        "With gamma > 0 the derived Psidot has the extra term -2 gamma (1+nu) sum_i e_i^T w_i, "
        "w_i = e_i + f - phi(p_i), which is positive for e_i = t(phi(p_i) - f), 0 < t < 1; at v = 0 "
        "no choice of Delta helps (y_i = 0). Counterexample: n = 2, one edge, gamma = 0.5, nu = 1, "
        f"Gamma = I, f* = 0, p = (1, .5), (-1, 0), v = 0, t = 0.05: Psidot = {cs:.6f} > 0 "
        f"(exactly {float(ex):.17g} > 0; extra term {extra:.6f}); the estimates keep the bias of "
        "eq17.bias, so Psi does not decay to 0.",
        {"counterexample": {"gamma": gamma, "nu": nu, "p": p, "v": v, "w": w, "psi_dot": cs,
                            "psi_dot_exact": str(ex)},
         "evidence": [recheck("numpy complex-step Psidot", cs, ex)]},
    )  # fmt: skip


def _eq19_ramp() -> Outcome:
    n, nu = 3, 1.0
    L = 3 * np.eye(n) - np.ones((n, n))
    G = np.eye(5)
    p = np.array([[-1.0, -1.0], [-0.5, -1.5], [-1.5, -0.5]])
    v = np.zeros((n, 2))
    f = nm.phi(p).mean(axis=0)
    w = f - nm.phi(p)  # e = 0
    fstar = np.array([0.0, 0.0, 3.0, 0.0, 3.0])
    fstar_dot = np.array([1.0, 1.0, 0.0, 0.0, 0.0])  # centre of mass ramping at (1, 1) from mu = 0
    kw: dict[str, Any] = dict(
        B=np.eye(2), Delta=0.0, Gamma=G, nu=nu, fstar=fstar, fstar_dot=fstar_dot
    )
    cs = nm.psi_dot_complex_step(p, v, w, L, **kw)
    ex = exact_psidot(p, v, w, L, **kw)
    extra = float(-2 * n * (f - fstar) @ G @ fstar_dot)
    ok = bool(ex > 0)
    return Outcome(
        "refuted" if ok else "unknown",
        "fstar_dot = 0 (f* constant)",
        "While f* moves, Psidot gets -2n (f - f*)^T Gamma fstar_dot, of either sign. Counterexample: "
        "n = 3 (complete), Gamma = I, swarm centred at (-1, -1) at rest with exact estimates, f* = "
        f"[0,0,3,0,3] ramping its centre at (1, 1)/s: Psidot = {ex} > 0 exactly (= the extra term "
        f"{extra:.6f}). This is the situation of the paper's experiment (3 s < t < 21 s).",
        {"counterexample": {"p": p, "fstar": fstar, "fstar_dot": fstar_dot, "psi_dot": cs,
                            "psi_dot_exact": str(ex)},
         "evidence": [recheck("numpy complex-step Psidot", cs, ex),
                      recheck("the extra term -2n (f - f*)^T Gamma fstar_dot", extra, ex)]},
    )  # fmt: skip


def _eq19_sumw() -> Outcome:
    n, nu, eps = 2, 1.0, 4.0
    L = np.array([[1.0, -1.0], [-1.0, 1.0]])
    p = np.array([[1.0, 0.0], [-1.0, 0.5]])
    v = np.zeros((n, 2))
    f = nm.phi(p).mean(axis=0)
    c = np.array([0.1, 0.0, 0.0, 0.0, 0.0])
    w = c + f - nm.phi(p)  # e_i = c for both agents: sum w = n c != 0
    kw: dict[str, Any] = dict(B=np.eye(2), Delta=0.0, Gamma=np.eye(5), nu=nu, fstar=np.zeros(5))
    cs = nm.psi_dot_complex_step(p, v, w, L, **kw)
    bound = nm.claimed_bound(v, np.stack([c, c]), B=np.eye(2), nu=nu, eps=eps)
    ex = exact_psidot(p, v, w, L, **kw)
    ex_bound = exact_bound(p, v, w, B=np.eye(2), nu=nu, eps=eps)
    ok = bool(ex > ex_bound) and bool(ex_bound < 0)
    return Outcome(
        "refuted" if ok else "unknown",
        "sum_i w_i(0) = 0",
        "With gamma = 0 and sum_i w_i(0) != 0 the estimate errors keep a common offset "
        "(eq17.mean) that the Laplacian term cannot see. Counterexample: n = 2, v = 0, e_0 = e_1 = "
        f"(0.1,0,0,0,0): Psidot = {ex} (exact) but the bound of (19) is {float(ex_bound):.3f} < 0 "
        "(eps = 4, nu = 1); it fails for every eps > 0.",
        {"counterexample": {"p": p, "w": w, "psi_dot": cs, "bound": bound,
                            "psi_dot_exact": str(ex), "bound_exact": str(ex_bound)},
         "evidence": [recheck("numpy complex-step Psidot", cs, ex),
                      recheck("numpy bound", bound, ex_bound)]},
    )  # fmt: skip


def _eq19_delta_free() -> Outcome:
    import sympy as sp

    g, nu, lam2, eps = sp.symbols("g nu lambda_2 epsilon", positive=True)
    M = (1 + nu) * sp.eye(5) - g * sp.eye(5)
    M_at = M.subs(nu, g - 1)
    eps_max = sp.solve(sp.Eq(2 * (1 + nu) * lam2 - nu * eps, 0), eps)[0].subs(nu, g - 1)
    ok = M_at == sp.zeros(5, 5) and sp.simplify(eps_max - 2 * g * lam2 / (g - 1)) == 0
    gi, nui, lam2i = 2.0, 1.0, 4.0
    epsi = 2 * lam2i
    margin_in = psi_condition_margin(np.zeros((5, 5)), gi * np.eye(5), nui, lam2i, epsi)
    rng = np.random.default_rng(191)
    n = 4
    L = 4 * np.eye(n) - np.ones((n, n))
    B = np.array([[1.0, 0.4], [-0.2, 0.8]])
    worst = -np.inf
    for _ in range(60):
        p, v = rng.normal(scale=3.0, size=(n, 2)), rng.normal(size=(n, 2))
        w = rng.normal(scale=rng.choice([0.01, 1.0]), size=(n, 5))
        w -= w.mean(axis=0)
        kw: dict[str, Any] = dict(B=B, Delta=0.0, Gamma=gi * np.eye(5), nu=nui, fstar=np.zeros(5))
        pd = nm.psi_dot_formula(p, v, w, L, **kw)
        bound = nm.claimed_bound(v, w + nm.phi(p) - nm.phi(p).mean(axis=0), B=B, nu=nui, eps=epsi)
        worst = max(worst, (pd - bound) / max(1.0, abs(bound)))
    ce = eq19_counterexample()
    ok = ok and bool(ce["psi_dot_exact"] > ce["bound_eps0_exact"])
    evidence = [
        experiment("inside: margin of Q at Gamma = 2I, nu = 1, Delta = 0", margin_in, 0.0,
                   scale=2 * (1 + nui) * lam2i, scale_name="the e-block 2(1+nu) lambda2",
                   rtol=1e-12, kind="at_least"),
        experiment("inside: max scaled (Psidot - bound) over 60 random states", worst, 0.0,
                   scale=1.0, scale_name="max(1, |bound|) per state", rtol=1e-12, kind="at_most"),
    ]  # fmt: skip
    return Outcome(
        "conditional" if ok else "unknown",
        "Gamma = g I with g > 1 and nu = g - 1 (so M = 0), eps <= 2 g lambda2 / (g - 1); gamma = 0, "
        "f* constant, sum_i w_i(0) = 0",
        "The cross term vanishes when M = (1+nu)I - Gamma = 0, i.e. Gamma = gI and nu = g - 1 > 0 "
        "(sympy); then Psidot = -sum v^T(B+B^T)v - 2(1+nu) e^T L e and (19) holds with Delta_i = 0 "
        f"for eps up to {eps_max} (sympy). Inside: Gamma = 2I, nu = 1, lambda2 = 4, eps = 8, Delta = 0 "
        f"(margin {margin_in:.2f}): max scaled (Psidot - bound) over 60 random states = {worst:.2e} "
        "<= 0. Outside: Gamma = I forces M = nu I != 0 for every nu > 0, and the eq19 counterexample "
        f"(Delta = 0) violates (19) (Psidot = {ce['psi_dot']:.4f}). The paper's simulations drop "
        "Delta; this is the gain choice under which that is justified.",
        {"inside": {"g": gi, "nu": nui, "lambda2": lam2i, "eps": epsi, "margin": margin_in,
                    "max_scaled_gap": worst},
         "evidence": evidence,
         "latex": {"eps_max": latex(eps_max)}},
    )  # fmt: skip


SPECS: list[Spec] = [
    Spec(
        "eq19",
        "eq. (19)",
        "Psidot <= -sum_i[v_i^T(B_i+B_i^T)v_i + nu eps |e_i|^2] along (16)+(17)",
        SECTION,
        _eq19,
    ),
    Spec(
        "eq19.delta_free",
        "eq. (16), (19)",
        "(19) can hold without the second damping term (Delta_i = 0)",
        SECTION,
        _eq19_delta_free,
    ),
    Spec(
        "eq19.delta0",
        "eq. (16), (19)",
        "Psi is non-increasing with Delta_i = 0 (as in the paper's simulations)",
        SECTION,
        _eq19_delta0,
    ),
    Spec(
        "eq19.gamma",
        "eq. (17), (19)",
        "(19) holds with forgetting factor gamma > 0",
        SECTION,
        _eq19_gamma,
    ),
    Spec(
        "eq19.ramp",
        "eq. (19), sec. 7",
        "(19) holds while the reference f* ramps",
        SECTION,
        _eq19_ramp,
    ),
    Spec(
        "eq19.sumw",
        "eq. (17), (19)",
        "(19) holds for any initial estimator state w(0)",
        SECTION,
        _eq19_sumw,
    ),
]
