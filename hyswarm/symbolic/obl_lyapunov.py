"""Section 5 obligations, part 1: (15), (16), (18) and the derivation and condition of (19).

The symbolic derivation is done on a generic weighted three-agent network (every gain a free symbol,
estimator (17) with forgetting factor gamma, a moving reference f*(t)); the identities it proves
are sums of per-agent terms plus one Laplacian quadratic form, so they hold for any n (re-checked
numerically on larger random graphs).  Counterexamples are re-checked with the plain numpy code
of :mod:`hyswarm.symbolic.numeric` (complex-step derivative of Psi along the flow).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from . import numeric as nm
from ._spec import Outcome, Spec, experiment, latex
from .conditions import (
    delta_lower_bound,
    delta_threshold,
    psi_condition_margin,
    psi_condition_matrix,
)
from .obl_decrease import eq19_counterexample

SECTION = "section5"


@functools.cache
def network(n: int = 2) -> dict[str, Any]:
    """Generic n-agent closed loop (16)+(17): symbols, Psi, and Psi-dot by the chain rule.

    Every edge weight ``a_ij`` (i < j) is a free positive symbol, so the Laplacian is that of
    the complete weighted graph (any graph on n nodes is a specialisation).
    """
    import sympy as sp

    from .models import dphi_sym, phi_sym, sym_matrix

    P = [sp.Matrix(sp.symbols(f"px{i} py{i}", real=True)) for i in range(n)]
    V = [sp.Matrix(sp.symbols(f"vx{i} vy{i}", real=True)) for i in range(n)]
    W = [sp.Matrix(sp.symbols(f"w{i}_0:5", real=True)) for i in range(n)]
    B = [sym_matrix(f"B{i}", 2) for i in range(n)]
    Dl = [sym_matrix(f"Delta{i}", 5, symmetric=True) for i in range(n)]
    G = sym_matrix("Gamma", 5, symmetric=True)
    fs = sp.Matrix(sp.symbols("fs0:5", real=True))
    fsd = sp.Matrix(sp.symbols("fsd0:5", real=True))
    Wt = sp.zeros(n, n)
    for i in range(n):
        for j in range(i + 1, n):
            Wt[i, j] = Wt[j, i] = sp.Symbol(f"a_{i}{j}", positive=True)
    gam = sp.Symbol("gamma", nonnegative=True)
    nu = sp.Symbol("nu", positive=True)
    eps = sp.Symbol("epsilon", positive=True)
    Lap = sp.diag(*[sum(Wt.row(i)) for i in range(n)]) - Wt
    f = sum((phi_sym(P[i]) for i in range(n)), sp.zeros(5, 1)) / n
    X = [W[i] + phi_sym(P[i]) for i in range(n)]
    E = [X[i] - f for i in range(n)]
    Xi = ((f - fs).T * G * (f - fs))[0]
    Psi = sum((v.T * v)[0] for v in V) + n * Xi + (1 + nu) * sum((e.T * e)[0] for e in E)
    J = [dphi_sym(P[i]) for i in range(n)]
    acc = [-B[i] * V[i] - J[i].T * Dl[i] * J[i] * V[i] - J[i].T * G * (X[i] - fs) for i in range(n)]
    wdot = [
        -gam * W[i] - sum((Lap[i, j] * X[j] for j in range(n)), sp.zeros(5, 1)) for i in range(n)
    ]
    state, rhs = [], []
    for i in range(n):
        state += [*P[i], *V[i], *W[i]]
        rhs += [*V[i], *acc[i], *wdot[i]]
    psidot = sum(sp.diff(Psi, x) * r for x, r in zip(state, rhs, strict=True))
    psidot += sum(sp.diff(Psi, x) * r for x, r in zip(fs, fsd, strict=True))
    Y = [J[i] * V[i] for i in range(n)]
    M = (1 + nu) * sp.eye(5) - G
    Le = [sum((Lap[i, j] * E[j] for j in range(n)), sp.zeros(5, 1)) for i in range(n)]
    return dict(
        n=n, P=P, V=V, W=W, B=B, Delta=Dl, Gamma=G, fs=fs, fsd=fsd, gamma=gam, nu=nu,
        eps=eps, Lap=Lap, f=f, E=E, Y=Y, M=M, Le=Le, Psi=Psi, psidot=psidot, acc=acc,
    )  # fmt: skip


def structured_psidot(net: dict[str, Any]) -> Any:
    """The derived form of Psi-dot (the formula of :func:`numeric.psi_dot_formula`)."""
    import sympy as sp

    n, V, B, Y, E, W, M = net["n"], net["V"], net["B"], net["Y"], net["E"], net["W"], net["M"]
    nu, gam, G = net["nu"], net["gamma"], net["Gamma"]
    fdot = sum(Y, sp.zeros(5, 1)) / n
    sumE = sum(E, sp.zeros(5, 1))
    terms = sp.Integer(0)
    for i in range(n):
        terms += (
            -V[i].T * (B[i] + B[i].T) * V[i]
            - 2 * Y[i].T * net["Delta"][i] * Y[i]
            + 2 * E[i].T * M * Y[i]
            - 2 * (1 + nu) * E[i].T * net["Le"][i]
            - 2 * gam * (1 + nu) * E[i].T * W[i]
        )[0]
    terms += (-2 * n * (net["f"] - net["fs"]).T * G * net["fsd"])[0]
    terms += (-2 * (1 + nu) * sumE.T * fdot)[0]
    return terms


def _eq16_gradient() -> Outcome:
    import sympy as sp

    from .models import dphi_sym, phi_sym, sym_matrix

    # every n: f = (phi(p_i) + R)/n, R = sum_{j != i} phi(p_j) does not depend on p_i
    n = sp.Symbol("n", positive=True)
    pi = sp.Matrix(sp.symbols("px py", real=True))
    Rs = sp.Matrix(sp.symbols("R0:5", real=True))
    fs = sp.Matrix(sp.symbols("fs0:5", real=True))
    G = sym_matrix("Gamma", 5, symmetric=True)
    f = (phi_sym(pi) + Rs) / n
    Xi = ((f - fs).T * G * (f - fs))[0]
    grad = sp.Matrix([sp.diff(n * Xi / 2, c) for c in pi])
    rem = sp.simplify(sp.expand(grad - dphi_sym(pi).T * G * (f - fs)))
    ok = rem == sp.zeros(2, 1)
    return Outcome(
        "proved" if ok else "unknown",
        "x_i = f(p) (exact estimate); with x_i != f the term is -Dphi_i^T Gamma(f - f*) - Dphi_i^T Gamma e_i",
        "d(n Xi/2)/dp_i = Dphi(p_i)^T Gamma (f - f*) for every n (sympy, n symbolic, f = (phi(p_i) + "
        "R)/n with R the other agents' sum, generic symmetric Gamma): the last term of (16) is "
        "minus the gradient of n Xi/2 once the estimate x_i equals f(p).",
        {"latex": {"gradient": r"\nabla_{p_i}\tfrac{n}{2}\Xi = D\phi(p_i)^T\Gamma(f-f^*)"}},
    )


def _psidot_per_agent() -> tuple[bool, Any]:
    """Agent i's chain-rule share of Psidot (models.agent_psi_dot, mode N) against its share of the
    derived form: generic symbols for one agent, so the identity holds for every n."""
    import sympy as sp

    from .models import agent_psi_dot, agent_symbols, dphi_sym

    a = agent_symbols()
    y = dphi_sym(a.p) * a.v
    M = (1 + a.nu) * sp.eye(5) - a.Gamma
    d = a.f - a.fstar
    derived = (
        -a.v.T * (a.B + a.B.T) * a.v - 2 * y.T * a.Delta * y + 2 * a.e.T * M * y
        - 2 * (1 + a.nu) * a.e.T * a.Le - 2 * a.gamma * (1 + a.nu) * a.e.T * a.w
        - 2 * d.T * a.Gamma * a.fstar_dot - 2 * (1 + a.nu) * a.e.T * a.fdot
    )[0]  # fmt: skip
    rem = sp.expand(agent_psi_dot("N") - derived)
    return rem == 0, rem


def _eq19_psidot() -> Outcome:
    import sympy as sp

    from .models import MODES

    net = network(3)
    diff = sp.expand(net["psidot"] - structured_psidot(net))
    ok = diff == 0
    # numeric: the same formula on a random 7-agent graph, gamma > 0, moving f*, sum e != 0
    rng = np.random.default_rng(19)
    n = 7
    A = np.triu((rng.uniform(size=(n, n)) < 0.5).astype(float), 1)
    A = A + A.T
    L = np.diag(A.sum(1)) - A
    Dl = rng.normal(size=(n, 5, 5))
    Dl = Dl + Dl.transpose(0, 2, 1)
    G = rng.normal(size=(5, 5))
    G = G + G.T
    kw: dict[str, Any] = dict(B=rng.normal(size=(n, 2, 2)), Delta=Dl, Gamma=G, nu=0.6, fstar=rng.normal(size=5),
              fstar_dot=rng.normal(size=5), gamma=0.4)  # fmt: skip
    p, v, w = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)), rng.normal(size=(n, 5))
    cs = nm.psi_dot_complex_step(p, v, w, L, **kw)
    fm = nm.psi_dot_formula(p, v, w, L, **kw)
    rel = abs(cs - fm) / max(1.0, abs(cs))
    gen_ok, gen_rem = _psidot_per_agent()
    ok = ok and gen_ok
    evidence = [
        experiment("random 7-agent graph: complex-step Psidot vs the derived formula", fm, cs,
                   scale=max(1.0, abs(cs)), scale_name="max(1, |Psidot|)", rtol=1e-12),
    ]  # fmt: skip
    cross = sp.expand(2 * (net["E"][0].T * net["M"] * net["Y"][0])[0])
    return Outcome(
        "proved" if ok else "unknown",
        None,
        "Chain rule on Psi = sum|v|^2 + n Xi + (1+nu) sum|e|^2 along (16)+(17) with a moving f*: "
        "Psidot = sum_i[-v^T(B+B^T)v - 2 y^T Delta y + 2 e^T((1+nu)I - Gamma) y - 2(1+nu) e^T(Le) "
        "- 2 gamma(1+nu) e^T w] - 2n(f-f*)^T Gamma fstar_dot - 2(1+nu)(sum e)^T fdot, y_i = Dphi_i v_i "
        f"(sympy: difference expands to {diff} on the generic 3-agent network, all three edge "
        "weights free). The cross term "
        "2 e_i^T((1+nu)I - Gamma) Dphi_i v_i is what Delta_i must dominate. Random 7-agent graph: "
        f"complex-step Psidot {cs:.6f} vs formula {fm:.6f} (rel {rel:.1e}).",
        {
            "modes": list(MODES),
            "recheck": {"complex_step": cs, "formula": fm},
            "evidence": evidence,
            "steps": [
                f"per-agent chain-rule share minus the per-agent derived terms: {gen_rem} (generic "
                "agent symbols; the shares sum to Psidot for every n since n fdot = sum_i y_i and "
                "(Lx)_i = (Le)_i by L1 = 0)",
                f"generic weighted 3-agent network, chain rule vs derived form: {diff}",
            ],
            "latex": {
                "psidot": r"\dot\Psi=\sum_i\big[-v_i^T(B_i+B_i^T)v_i-2y_i^T\Delta_iy_i+2e_i^TMy_i"
                r"-2(1+\nu)e_i^T(Le)_i-2\gamma(1+\nu)e_i^Tw_i\big]-2n(f-f^*)^T\Gamma\dot f^*"
                r"-2(1+\nu)\big(\textstyle\sum_ie_i\big)^T\dot f",
                "M": r"M=(1+\nu)I-\Gamma",
                "cross_term_agent0": latex(cross),
            },
        },
    )


def _inside_outside_samples(
    Delta: np.ndarray, *, seed: int, n_samples: int = 200
) -> tuple[float, float]:
    """max over random states (sum w = 0) of Psidot - bound(eps = 2 lambda2), and of Psidot."""
    rng = np.random.default_rng(seed)
    n, nu = 4, 0.5
    L = 4 * np.eye(n) - np.ones((n, n))  # complete graph, lambda2 = 4
    lam2 = 4.0
    eps = 2 * lam2
    G = np.diag([1.0, 2.0, 0.5, 3.0, 1.2])
    B = np.array([[1.0, 0.4], [-0.2, 0.8]])
    worst_gap, worst = -np.inf, -np.inf
    for _ in range(n_samples):
        p = rng.normal(scale=2.0, size=(n, 2))
        v = rng.normal(size=(n, 2))
        w = rng.normal(scale=rng.choice([0.01, 0.1, 1.0]), size=(n, 5))
        w -= w.mean(axis=0)
        pd = nm.psi_dot_formula(p, v, w, L, B=B, Delta=Delta, Gamma=G, nu=nu, fstar=np.zeros(5))
        e = w + nm.phi(p) - nm.phi(p).mean(axis=0)
        bound = nm.claimed_bound(v, e, B=B, nu=nu, eps=eps)
        scale = max(1.0, abs(pd), abs(bound))
        worst_gap = max(worst_gap, (pd - bound) / scale)
        worst = max(worst, pd)
    return worst_gap, worst


CONDITION_LATEX = (
    r"\begin{bmatrix}2\Delta_i & -M^T\\ -M & (2(1+\nu)\lambda_2-\nu\epsilon)I_5\end{bmatrix}"
    r"\succeq0\iff\Delta_i\succeq\frac{M^TM}{2(2(1+\nu)\lambda_2-\nu\epsilon)},\quad"
    r"M=(1+\nu)I-\Gamma,\quad\text{weakest }(\epsilon\to0):\ \Delta_i\succeq"
    r"\frac{M^TM}{4(1+\nu)\lambda_2},\quad \gamma=0,\ \dot f^*=0,\ \textstyle\sum_iw_i(0)=0"
)
CONDITION = (
    "Q_i = [[2 Delta_i, -M^T], [-M, (2(1+nu) lambda2 - nu eps) I5]] >= 0 for every agent i, "
    "M = (1+nu)I - Gamma, i.e. (Schur, c = 2(1+nu) lambda2 - nu eps > 0) Delta_i >= M^T M/(2c); "
    "weakest as eps -> 0: Delta_i >= M^T M/(4(1+nu) lambda2) (the eps = 2 lambda2 form "
    "M^T M/(2 eps) = M^T M/(4 lambda2) is stricter by 1+nu); gamma = 0; f* constant; "
    "sum_i w_i(0) = 0; lambda2 > 0"
)
SWITCHED_CONDITION = (
    CONDITION.replace(
        "lambda2 > 0", "lambda2 > 0 the smallest algebraic connectivity over the graphs visited"
    )
    + "; Gamma > 0 (so that Psi bounds the state, eq18.radial)"
)


@functools.cache
def _threshold_derivation() -> dict[str, Any]:
    """Exact threshold of the (19) condition: Schur complement, its dependence on eps, its limit."""
    import sympy as sp

    from .lemmas import schur_threshold

    nu, lam2, eps = (sp.Symbol(s_, positive=True) for s_ in ("nu", "lambda_2", "epsilon"))
    c = 2 * (1 + nu) * lam2 - nu * eps
    factor = 1 / (2 * c)  # Delta_i >= factor * M^T M
    grows = sp.simplify(sp.diff(factor, eps) - nu / (2 * c**2)) == 0  # > 0: increasing in eps
    weakest = sp.limit(factor, eps, 0, "+")
    at_2lam2 = sp.simplify(factor.subs(eps, 2 * lam2))
    ratio = sp.simplify(at_2lam2 / weakest)
    eps_max = sp.solve(sp.Eq(c, 0), eps)[0]
    schur = schur_threshold()
    ok = (
        schur.ok
        and grows
        and sp.simplify(weakest - 1 / (4 * (1 + nu) * lam2)) == 0
        and sp.simplify(at_2lam2 - 1 / (2 * (2 * lam2))) == 0
        and sp.simplify(ratio - (1 + nu)) == 0
    )
    return {
        "ok": bool(ok),
        "lemma": schur,
        "steps": [
            *schur.steps,
            f"c = 2(1+nu) lambda2 - nu eps > 0 iff eps < {eps_max}",
            f"threshold factor 1/(2c); d/d eps = nu/(2c^2) > 0: {grows} (weakest as eps -> 0)",
            f"eps -> 0+: 1/(2c) -> {weakest}; eps = 2 lambda2: {at_2lam2} = 1/(2 eps); ratio {ratio}",
        ],
        "latex": {"weakest": latex(weakest), "eps_2lambda2": latex(at_2lam2)},
    }


@functools.cache
def _per_agent_identity() -> tuple[bool, Any]:
    """Per-agent summand of Psidot + W + sum z^T Q z (gamma = 0, f* constant, sum e = 0).

    By eq19.psidot, Psidot = sum_i [-v^T(B+B^T)v - 2 y^T Delta y + 2 e^T M y] - 2(1+nu) e^T(L(x)I)e;
    the per-agent remainder must be 2(1+nu) lambda2 |e_i|^2, for generic agent symbols (so for
    every n: the sum over agents is linear)."""
    import sympy as sp

    from .models import sym_matrix

    nu, eps, lam2 = (sp.Symbol(s_, positive=True) for s_ in ("nu", "epsilon", "lambda_2"))
    v = sp.Matrix(sp.symbols("v_x v_y", real=True))
    y = sp.Matrix(sp.symbols("y_0:5", real=True))
    e = sp.Matrix(sp.symbols("e_0:5", real=True))
    B = sym_matrix("B", 2)
    Dl = sym_matrix("Delta", 5, symmetric=True)
    M = (1 + nu) * sp.eye(5) - sym_matrix("Gamma", 5, symmetric=True)
    agent = (-v.T * (B + B.T) * v - 2 * y.T * Dl * y + 2 * e.T * M * y)[0]
    W = (v.T * (B + B.T) * v)[0] + nu * eps * (e.T * e)[0]
    z = y.col_join(e)
    Q = sp.BlockMatrix([[2 * Dl, -M.T], [-M, (2 * (1 + nu) * lam2 - nu * eps) * sp.eye(5)]])
    quad = (z.T * Q.as_explicit() * z)[0]
    rem = sp.expand(agent + W + quad - 2 * (1 + nu) * lam2 * (e.T * e)[0])
    return rem == 0, rem


def _cf_experiment() -> list[dict[str, Any]]:
    """Courant-Fischer on 20 random 8-node graphs (evidence; the step is the symbolic lemma)."""
    rng = np.random.default_rng(20)
    worst, scale = np.inf, 1.0
    for _ in range(20):
        n = 8
        Wt = np.triu(rng.uniform(size=(n, n)) * (rng.uniform(size=(n, n)) < 0.6), 1)
        Wt = Wt + Wt.T + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)
        Lr = np.diag(Wt.sum(1)) - Wt
        lam = np.linalg.eigvalsh(Lr)
        en = rng.normal(size=(n, 5))
        en -= en.mean(axis=0)
        gap = float(np.sum(en * (Lr @ en)) - lam[1] * np.sum(en * en))
        if gap < worst:
            worst, scale = gap, float(lam[-1] * np.sum(en * en))
    return [
        experiment(
            "e^T(L(x)I)e - lambda2|e|^2 >= 0, sum e = 0, 20 random 8-node graphs", worst, 0.0,
            scale=scale, scale_name="lambda_max |e|^2", rtol=1e-12, kind="at_least",
        )
    ]  # fmt: skip


def _eq19_condition() -> Outcome:
    from .lemmas import laplacian_lemmas

    agent_ok, rem = _per_agent_identity()
    cf = laplacian_lemmas()["laplacian.courant_fischer"]
    thr = _threshold_derivation()
    ok = agent_ok and cf.ok and thr["ok"]
    # evidence: inside / outside at eps = 2 lambda2 and at the weakest threshold, the eq19 state
    nu_n, lam2_n = 0.5, 4.0
    G = np.diag([1.0, 2.0, 0.5, 3.0, 1.2])
    eps_n = 2 * lam2_n
    Din = delta_lower_bound(G, nu_n, eps_n) + 1e-6 * np.eye(5)
    margin_in = psi_condition_margin(Din, G, nu_n, lam2_n, eps_n)
    D_weak = delta_threshold(G, nu_n, lam2_n)
    qscale = float(np.abs(psi_condition_matrix(D_weak, G, nu_n, lam2_n, 0.0)).max())
    margin_weak = psi_condition_margin(D_weak, G, nu_n, lam2_n, 0.0)
    margin_below = psi_condition_margin((1 - 1e-3) * D_weak, G, nu_n, lam2_n, 0.0)
    margin_out = psi_condition_margin(np.zeros((5, 5)), G, nu_n, lam2_n, eps_n)
    gap_in, _ = _inside_outside_samples(Din, seed=1, n_samples=80)
    ce = eq19_counterexample()
    evidence = [
        *_cf_experiment(),
        experiment("inside: margin of Q at Delta = M^TM/(2eps) + 1e-6 I, eps = 2 lambda2",
                   margin_in, 0.0, scale=qscale, scale_name="max |Q| entry", rtol=1e-12,
                   kind="at_least"),
        experiment("weakest threshold M^TM/(4(1+nu)lambda2), eps -> 0: margin of Q >= 0",
                   margin_weak, 0.0, scale=qscale, scale_name="max |Q| entry", rtol=1e-12,
                   kind="at_least"),
        experiment("just below it ((1 - 1e-3) M^TM/(4(1+nu)lambda2)): margin of Q < 0",
                   margin_below, 0.0, scale=qscale, scale_name="max |Q| entry", rtol=-1e-9,
                   kind="at_most"),
        experiment("inside: max (Psidot - bound)/scale over 80 random states", gap_in, 0.0,
                   scale=1.0, scale_name="max(1, |Psidot|, |bound|) per state", rtol=1e-12,
                   kind="at_most"),
        experiment("outside: Delta = 0 gives a negative margin", margin_out, 0.0,
                   scale=qscale, scale_name="max |Q| entry", rtol=-1e-9, kind="at_most"),
        experiment("outside: eq19 counterexample violates the bound", ce["psi_dot"], ce["bound_eps0"],
                   scale=max(1.0, abs(ce["bound_eps0"])), scale_name="max(1, |bound|)",
                   rtol=-1e-9, kind="at_least"),
    ]  # fmt: skip
    return Outcome(
        "conditional" if ok else "unknown",
        CONDITION,
        "With gamma = 0, constant f* and sum e = 0, eq19.psidot gives Psidot = sum_i[-v^T(B+B^T)v "
        "- 2y^T Delta y + 2e^T M y] - 2(1+nu) e^T(L(x)I)e; per agent (generic symbols, so for every "
        f"n) Psidot_i + W_i + z_i^T Q_i z_i = 2(1+nu) lambda2 |e_i|^2 (sympy remainder {rem}), "
        "z_i = (Dphi_i v_i, e_i), hence Psidot + W = -sum_i z_i^T Q_i z_i - 2(1+nu)(e^T(L(x)I)e - "
        "lambda2|e|^2) <= -sum_i z_i^T Q_i z_i by Courant-Fischer on each of the 5 columns of e "
        "(orthogonal to 1 since sum e = 0; lemma for symbolic n), so Q_i >= 0 suffices (not "
        "necessary: y_i only spans range Dphi(p_i)). Exact threshold (Schur complement in sympy, "
        "any dimension): Q_i >= 0 iff Delta_i >= M^T M/(2(2(1+nu)lambda2 - nu eps)), increasing in "
        "eps, so weakest as eps -> 0: Delta_i >= M^T M/(4(1+nu)lambda2); eps = 2 lambda2 gives "
        "M^T M/(2 eps), stricter by 1+nu; the minimiser e = M y/c shows that any Delta_i below it "
        "in one direction makes Q_i indefinite. For a radius graph the identity holds at each "
        "instant with L(t), so lambda2 must be the smallest over the graphs visited; a "
        "disconnection (lambda2 = 0) voids it (the e-block becomes -nu eps I). Numeric experiments "
        f"(evidence only): margin inside {margin_in:.1e}, at the weakest threshold "
        f"{margin_weak:.1e}, 0.1% below it {margin_below:.1e}, Delta = 0 {margin_out:.2f}.",
        {
            "steps": [f"per-agent identity remainder: {rem}", cf.statement, *thr["steps"]],
            "lemmas": [cf.name, thr["lemma"].name],
            "threshold": "Delta_i >= M^T M / (2(2(1+nu) lambda2 - nu eps)); eps -> 0: M^T M / (4(1+nu) lambda2)",
            "condition_latex": CONDITION_LATEX,
            "evidence": evidence,
            "inside": {"nu": nu_n, "lambda2": lam2_n, "eps": eps_n, "Gamma_diag": [1.0, 2.0, 0.5, 3.0, 1.2],
                       "Delta": Din, "margin": margin_in, "max_scaled_gap": gap_in},
            "outside": {"Delta": 0.0, "margin": margin_out, "below_weakest_margin": margin_below},
            "latex": {
                "condition": CONDITION_LATEX,
                "schur": r"\Delta_i\succeq\frac{M^TM}{2(2(1+\nu)\lambda_2-\nu\epsilon)}\ "
                r"\xrightarrow{\epsilon\to0}\ \frac{M^TM}{4(1+\nu)\lambda_2}",
                **thr["latex"],
            },
        },
    )  # fmt: skip


def _xi_min_over_swarms(
    Gamma: np.ndarray, fstar: np.ndarray, *, n: int = 4, starts: int = 3
) -> float:
    """min over positions of Xi (15), by BFGS from a few random starts."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(15)

    def xi(flat: np.ndarray) -> float:
        d = nm.phi(flat.reshape(n, 2)).mean(axis=0) - fstar
        return float(d @ Gamma @ d)

    return min(minimize(xi, rng.normal(size=2 * n), method="BFGS").fun for _ in range(starts))


def _eq15() -> Outcome:
    import sympy as sp

    from .models import sym_matrix

    d = sp.Matrix(sp.symbols("d0:5", real=True))
    G = sym_matrix("Gamma", 5, symmetric=True)
    # Cholesky-type witness: Gamma = R^T R (R upper triangular, positive diagonal) => Xi = |R d|^2
    R = sp.Matrix(5, 5, lambda i, j: sp.Symbol(f"r_{i}{j}", real=True) if j >= i else 0)
    xi = (d.T * G * d)[0]
    ok = (
        sp.expand(xi.subs(dict(zip(list(G), list(R.T * R), strict=True))) - (R * d).dot(R * d)) == 0
    )
    inside = _xi_min_over_swarms(
        np.diag([1.0, 1.0, 2.0, 1.0, 0.5]), np.array([1.0, -1.0, 3.0, -0.5, 2.0])
    )
    G_sing = np.diag([1.0, 1.0, 1.0, 1.0, 0.0])
    fstar = np.array([0.0, 0.0, 3.0, 0.0, 3.0])
    f_other = fstar + np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    xi_other = float((f_other - fstar) @ G_sing @ (f_other - fstar))
    unreal = np.array([0.0, 0.0, 1.0, 2.0, 1.0])  # covariance [[1, 2], [2, 1]] is indefinite
    out_unreal = _xi_min_over_swarms(np.eye(5), unreal)
    # exact outside cases: a singular Gamma has Xi = 0 at f = f* + e5; the covariance of
    # f* = [0,0,1,2,1] has determinant 1 - 4 < 0, while every swarm's covariance is PSD
    e5 = sp.Matrix([0, 0, 0, 0, 1])
    ok = ok and (e5.T * sp.diag(1, 1, 1, 1, 0) * e5)[0] == 0
    ok = ok and sp.Matrix([[1, 2], [2, 1]]).det() < 0
    evidence = [
        experiment("inside: BFGS reaches a realisable f* (min Xi over 4-agent swarms)", inside,
                   0.0, scale=float(np.sum(np.array([1.0, -1.0, 3.0, -0.5, 2.0]) ** 2)),
                   scale_name="|f*|^2", rtol=1e-10, kind="at_most"),
        experiment("outside: BFGS cannot reach the unrealisable f*", out_unreal, 0.0,
                   scale=1.0, scale_name="|f*|^2 / 6", rtol=-0.1, kind="at_least"),
        experiment("outside: singular Gamma, Xi(f* + e5)", xi_other, 0.0, scale=1.0,
                   scale_name="|e5|^2", rtol=0.0),
    ]  # fmt: skip
    return Outcome(
        "conditional" if ok else "unknown",
        "Gamma symmetric positive definite, and f* realisable (its covariance [[M2x - mu_x^2, "
        "Mxy - mu_x mu_y], [., M2y - mu_y^2]] positive semidefinite; of rank <= 1 if n = 2)",
        "For Gamma = R^T R (R invertible) Xi = |R(f - f*)|^2 (sympy), zero only at f = f*. Inside: "
        f"a realisable f* is reached (min over 4-agent swarms {inside:.1e}). Outside: Gamma = "
        "diag(1,1,1,1,0) gives Xi = 0 at f = f* + e5 != f*; f* = [0,0,1,2,1] (indefinite "
        f"covariance) cannot be reached: min Xi over swarms = {out_unreal:.3f} > 0. The minimiser "
        "is unique in f, not in p (every swarm with the same moments).",
        {"counterexample": {"Gamma_singular": np.diag(G_sing), "f": f_other, "fstar": fstar,
                            "unrealisable_fstar": unreal, "min_xi": out_unreal},
         "evidence": evidence},
    )  # fmt: skip


def _eq18_radial() -> Outcome:
    import sympy as sp

    u3, u5 = sp.symbols("u3 u5", real=True)
    ok = sp.expand(2 * (u3**2 + u5**2) - (u3 + u5) ** 2 - (u3 - u5) ** 2) == 0
    # Psi >= n lmin(Gamma) |f - f*|^2 >= n lmin/2 ((M2x + M2y) - (f*_3 + f*_5))^2, and
    # M2x + M2y = (1/n) sum |p_i|^2 >= max|p_i|^2 / n
    rng = np.random.default_rng(18)
    n, G, fstar = 4, np.diag([1.0, 2.0, 0.5, 1.0, 3.0]), np.array([0.0, 0.0, 3.0, 0.0, 3.0])
    lmin = float(np.linalg.eigvalsh(G)[0])
    worst = np.inf
    for R in (1.0, 10.0, 100.0):
        for _ in range(20):
            p = rng.normal(size=(n, 2)) * R
            v, w = rng.normal(size=(n, 2)), rng.normal(size=(n, 5))
            val = float(nm.psi(p, v, w, Gamma=G, nu=0.5, fstar=fstar))
            s2 = float(np.sum(p * p)) / n
            lower = n * lmin / 2 * (s2 - fstar[2] - fstar[4]) ** 2
            worst = min(worst, val - lower)
    G_sing = np.diag([1.0, 1.0, 0.0, 0.0, 0.0])
    big = [float(nm.psi(np.array([[R, 0.0], [-R, 0.0]]), np.zeros((2, 2)),
                        nm.phi(np.array([[R, 0.0], [-R, 0.0]])).mean(0) - nm.phi(np.array([[R, 0.0], [-R, 0.0]])),
                        Gamma=G_sing, nu=1.0, fstar=fstar)) for R in (1.0, 1e3)]  # fmt: skip
    # exact outside: Gamma = diag(1,1,0,0,0), agents at (+-R, 0), v = 0, e = 0: Psi = n Xi = 0
    Rr = sp.Symbol("R", positive=True)
    f_c = sp.Matrix([0, 0, Rr**2, 0, 0])  # moments of (+-R, 0)
    d_c = f_c - sp.Matrix([0, 0, 3, 0, 3])
    ok = ok and sp.expand(2 * (d_c.T * sp.diag(1, 1, 0, 0, 0) * d_c)[0]) == 0
    evidence = [
        experiment("random states at scales 1, 10, 100 respect the lower bound (min slack)",
                   worst, 0.0, scale=1e8, scale_name="Psi at scale 100 (~1e8)", rtol=1e-12,
                   kind="at_least"),
        experiment("outside: Psi stays 0 for R = 1 and R = 1000", max(big), 0.0, scale=1.0,
                   scale_name="Psi", rtol=0.0),
    ]  # fmt: skip
    return Outcome(
        "conditional" if ok else "unknown",
        "Gamma positive definite",
        "Psi >= |v|^2 + (1+nu)|E|^2 + n lmin(Gamma)|f - f*|^2 and 2(u3^2 + u5^2) >= (u3 + u5)^2 (sympy), "
        "with M2x + M2y = (1/n) sum|p_i|^2: Psi -> infinity as |(p, v, E)| -> infinity, so a "
        "non-increasing Psi (eq19.condition, eq24) bounds every signal. Random states at scales 1, "
        f"10, 100 respect the lower bound (min slack {worst:.2e}). Outside: Gamma = diag(1,1,0,0,0) "
        f"(only the centre weighted): agents at (+-R, 0), v = 0, E = 0 give Psi = {big[0]} for R = 1 "
        f"and {big[1]} for R = 1000 -- the positions are not bounded by Psi.",
        {
            "counterexample": {
                "Gamma_diag": [1.0, 1.0, 0.0, 0.0, 0.0],
                "R": [1.0, 1000.0],
                "psi": big,
            },
            "evidence": evidence,
        },
    )


SPECS: list[Spec] = [
    Spec(
        "eq15",
        "eq. (15)",
        "Xi has the unique global minimum at f(p) = f*",
        SECTION,
        _eq15,
    ),
    Spec(
        "eq16.gradient",
        "eq. (16)",
        "the last term of (16) follows the gradient of Xi",
        SECTION,
        _eq16_gradient,
    ),
    Spec(
        "eq18.radial",
        "eq. (18)",
        "Psi bounds all signals (radially unbounded in p, pdot, E)",
        SECTION,
        _eq18_radial,
    ),
    Spec(
        "eq19.psidot",
        "eq. (18)-(19)",
        "derivation of Psidot along (16)+(17): cross term 2 e_i^T((1+nu)I - Gamma) Dphi_i v_i",
        SECTION,
        _eq19_psidot,
    ),
    Spec(
        "eq19.condition",
        "eq. (19)",
        "(19) holds under the derived matrix condition on Delta_i",
        SECTION,
        _eq19_condition,
    ),
]
