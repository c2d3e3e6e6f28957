"""Section 6 obligations: gyroscopic/braking terms (20), (22) and the common Lyapunov claim (23)-(24)."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from ..solver import rk4_step
from . import numeric as nm
from ._spec import Outcome, Spec, experiment, latex
from .conditions import delta_lower_bound, delta_threshold, psi_condition_margin
from .obl_decrease import COUNTEREXAMPLE, eq19_counterexample, two_agent_state
from .obl_lyapunov import (
    CONDITION_LATEX,
    SWITCHED_CONDITION,
    _per_agent_identity,
    _threshold_derivation,
)

SECTION = "section6"
J2 = np.array([[0.0, -1.0], [1.0, 0.0]])


def _eq22_skew() -> Outcome:
    import sympy as sp

    from .models import skew

    vx, vy, s = sp.symbols("v_x v_y s", real=True)
    v = sp.Matrix([vx, vy])
    work = sp.expand((v.T * skew(s) * v)[0])
    Sg = sp.Matrix(2, 2, sp.symbols("S_00 S_01 S_10 S_11", real=True))
    # any S with S + S^T = 0: S_00 = S_11 = 0, S_10 = -S_01
    Sk = Sg.subs({Sg[0, 0]: 0, Sg[1, 1]: 0, Sg[1, 0]: -Sg[0, 1]})
    work_g = sp.expand((v.T * Sk * v)[0])
    rng = np.random.default_rng(22)
    A = rng.normal(size=(100, 2, 2))
    S = A - A.transpose(0, 2, 1)
    vv = rng.normal(size=(100, 2))
    num_ = float(np.abs(np.einsum("ni,nij,nj->n", vv, S, vv)).max())
    size = np.abs(S).max(axis=(1, 2)) * np.einsum("ni,ni->n", vv, vv)
    rel = float((np.abs(np.einsum("ni,nij,nj->n", vv, S, vv)) / size).max())
    ok = work == 0 and work_g == 0
    evidence = [
        experiment("100 random skew S: max |v^T S v| / (|S|_max |v|^2)", rel, 0.0, scale=1.0,
                   scale_name="|S|_max |v|^2", rtol=1e-14, kind="at_most")
    ]  # fmt: skip
    return Outcome(
        "proved" if ok else "unknown",
        None,
        f"v^T S v = {work} for S = s J and {work_g} for a generic S with S + S^T = 0 (sympy): the "
        f"gyroscopic force F_G = S pdot does no work; 100 random skew matrices: max |v^T S v| = {num_:.1e}.",
        {"evidence": evidence, "latex": {"work": r"\dot p^T S\dot p = 0"}},
    )


def _eq22_brake() -> Outcome:
    import sympy as sp

    vx, vy = sp.symbols("v_x v_y", real=True)
    d00, d01, d11 = sp.symbols("d_00 d_01 d_11", real=True)
    D = sp.Matrix([[d00, d01], [d01, d11]])
    v = sp.Matrix([vx, vy])
    q = (v.T * D * v)[0]
    det = d00 * d11 - d01**2
    identity = sp.expand(d00 * q - ((d00 * vx + d01 * vy) ** 2 + det * vy**2))
    ok = identity == 0
    rng = np.random.default_rng(23)
    A = rng.normal(size=(200, 2, 2))
    Dn = A @ A.transpose(0, 2, 1) + 1e-3 * np.eye(2)
    vv = rng.normal(size=(200, 2))
    mn = float(np.einsum("ni,nij,nj->n", vv, Dn, vv).min())
    evidence = [
        experiment("200 random SPD D: min v^T D v", mn, 0.0, scale=1.0, scale_name="|v|^2 ~ 1",
                   rtol=0.0, kind="at_least")
    ]  # fmt: skip
    return Outcome(
        "proved" if ok else "unknown",
        None,
        "d00 v^T D v = (d00 v_x + d01 v_y)^2 + det(D) v_y^2 (sympy identity), so d00 > 0, det D > 0 "
        "(D > 0) give v^T D v > 0 for v != 0: the braking force -D pdot removes energy "
        f"(-2 v^T D v < 0). 200 random SPD D: min v^T D v = {mn:.2e} > 0.",
        {
            "evidence": evidence,
            "latex": {
                "completing_square": latex(sp.Eq(d00 * q, (d00 * vx + d01 * vy) ** 2 + det * vy**2))
            },
        },
    )


@functools.cache
def _mode_identity() -> tuple[Any, Any, Any]:
    import sympy as sp

    from .models import agent_psi_dot, agent_symbols

    a = agent_symbols()
    dD = sp.expand(2 * (a.v.T * a.D * a.v)[0])
    tlb = sp.expand(agent_psi_dot("TLB") - agent_psi_dot("N") + dD)
    trb = sp.expand(agent_psi_dot("TRB") - agent_psi_dot("N") + dD)
    printed = sp.expand((a.v.T * (a.D + a.D.T) * a.v)[0] - dD)
    return tlb, trb, printed


def _sample_modes(Delta: np.ndarray, *, seed: int, n_samples: int = 40) -> dict[str, float]:
    """Psidot along mixed modes (compiled sympy model) vs the bound of (24), at random states."""
    from .models import psi_dot

    rng = np.random.default_rng(seed)
    n, nu, lam2 = 4, 0.5, 4.0
    L = 4 * np.eye(n) - np.ones((n, n))
    G = np.diag([1.0, 2.0, 0.5, 3.0, 1.2])
    B = np.array([[1.0, 0.4], [-0.2, 0.8]])
    eps = 2 * lam2
    worst_gap, worst_model_err = -np.inf, 0.0
    for _ in range(n_samples):
        p = rng.normal(scale=2.0, size=(n, 2))
        v = rng.normal(size=(n, 2))
        w = rng.normal(scale=rng.choice([0.01, 0.1, 1.0]), size=(n, 5))
        w -= w.mean(axis=0)
        modes = list(rng.choice(["N", "TLB", "TRB"], size=n))
        dist = rng.uniform(0.05, 2.0, size=n)
        Dm = (1.0 / dist)[:, None, None] * np.eye(2)  # D = (k_b / d) I, k_b = 1
        s = rng.choice([-1.0, 1.0], size=n) / dist  # S = sigma (k_g / d) J
        active = np.array([m != "N" for m in modes], dtype=float)[:, None, None]
        pd = psi_dot(
            p, v, w, L, B=B, Delta=Delta, Gamma=G, nu=nu, fstar=np.zeros(5), modes=modes, S=s, D=Dm
        )
        cs = nm.psi_dot_complex_step(
            p, v, w, L, B=B, Delta=Delta, Gamma=G, nu=nu, fstar=np.zeros(5),
            S=active * s[:, None, None] * J2, D=active * Dm,
        )  # fmt: skip
        e = w + nm.phi(p) - nm.phi(p).mean(axis=0)
        brake = 2 * float(np.einsum("ni,nij,nj->", v, active * Dm, v))
        bound = nm.claimed_bound(v, e, B=B, nu=nu, eps=eps) - brake
        scale = max(1.0, abs(pd), abs(bound))
        worst_gap = max(worst_gap, (pd - bound) / scale)
        worst_model_err = max(worst_model_err, abs(pd - cs) / scale)
    return {"max_scaled_gap": worst_gap, "model_vs_numpy": worst_model_err}


def _outside_tlb() -> dict[str, float]:
    c = COUNTEREXAMPLE
    G = np.diag(c["Gamma"])
    p, v, w = two_agent_state(c["R"], c["t"], Gamma=G, nu=c["nu"], fstar=np.array(c["fstar"]))
    L = np.array([[1.0, -1.0], [-1.0, 1.0]])
    Dm = np.stack([0.05 * np.eye(2), np.zeros((2, 2))])
    S = np.stack([J2, np.zeros((2, 2))])
    cs = nm.psi_dot_complex_step(
        p,
        v,
        w,
        L,
        B=np.array(c["B"]),
        Delta=0.0,
        Gamma=G,
        nu=c["nu"],
        fstar=np.array(c["fstar"]),
        S=S,
        D=Dm,
    )
    e = w + nm.phi(p) - nm.phi(p).mean(axis=0)
    bound = nm.claimed_bound(v, e, B=np.array(c["B"]), nu=c["nu"], eps=0.0) - 2 * float(
        v[0] @ Dm[0] @ v[0]
    )
    return {"psi_dot": cs, "bound_any_eps": bound}


def _delta_inside() -> np.ndarray:
    G = np.diag([1.0, 2.0, 0.5, 3.0, 1.2])
    return delta_lower_bound(G, 0.5, 8.0) + 1e-6 * np.eye(5)


def visited_graph_example(a_hi: float = 1.0, a_lo: float = 0.25) -> dict[str, float]:
    """Delta at the weakest threshold for the graph with lambda2 = 2 a_hi; Psidot + W in the graph
    with lambda2 = 2 a_lo (two agents, one edge): positive once a_lo < a_hi / 2.

    State of the eq19 family (agents at (+-3, 0), v_0 = (1, 0), v_1 = 0, e_0 = -e_1 = t M y_0)
    with the worst t = 1/(8(1+nu) a_lo); W is the eps -> 0 bound sum v^T(B+B^T)v."""
    c = COUNTEREXAMPLE
    G, nu, fstar, B = np.diag(c["Gamma"]), c["nu"], np.array(c["fstar"]), np.array(c["B"])
    Delta = delta_threshold(G, nu, 2.0 * a_hi)
    t = 1.0 / (8.0 * (1.0 + nu) * a_lo)
    p, v, w = two_agent_state(c["R"], t, Gamma=G, nu=nu, fstar=fstar)
    L = a_lo * np.array([[1.0, -1.0], [-1.0, 1.0]])
    pd = nm.psi_dot_formula(p, v, w, L, B=B, Delta=Delta, Gamma=G, nu=nu, fstar=fstar)
    W = -nm.claimed_bound(v, np.zeros((2, 5)), B=B, nu=nu, eps=0.0)
    return {"lambda2_design": 2 * a_hi, "lambda2_visited": 2 * a_lo, "psi_dot": pd, "W": W,
            "psi_dot_plus_W": pd + W}  # fmt: skip


def _switched_evidence(inside: dict[str, float]) -> list[dict[str, Any]]:
    ce = eq19_counterexample()
    vg = visited_graph_example()
    return [
        experiment("inside: max scaled (Psidot - bound) over random mixed-mode states",
                   inside["max_scaled_gap"], 0.0, scale=1.0,
                   scale_name="max(1, |Psidot|, |bound|) per state", rtol=1e-12, kind="at_most"),
        experiment("outside: eq19 counterexample (Delta = 0) violates the bound", ce["psi_dot"],
                   ce["bound_eps0"], scale=max(1.0, abs(ce["bound_eps0"])),
                   scale_name="max(1, |bound|)", rtol=-1e-9, kind="at_least"),
        experiment("outside: Delta designed for lambda2 = 2, graph visited with lambda2 = 0.5: "
                   "Psidot + W > 0", vg["psi_dot_plus_W"], 0.0, scale=max(1.0, vg["W"]),
                   scale_name="max(1, W)", rtol=-1e-9, kind="at_least"),
    ]  # fmt: skip


@functools.cache
def _eq19_symbolic() -> tuple[bool, tuple[str, ...]]:
    """The symbolic part of eq19.condition that (23), (24) and the switching claim inherit."""
    from .lemmas import laplacian_lemmas

    agent_ok, rem = _per_agent_identity()
    cf = laplacian_lemmas()["laplacian.courant_fischer"]
    thr = _threshold_derivation()
    ok = agent_ok and cf.ok and thr["ok"]
    return ok, (f"eq19.condition per-agent identity remainder {rem}", cf.statement, *thr["steps"])


def _eq23() -> Outcome:
    sym_ok, steps = _eq19_symbolic()
    inside = _sample_modes(_delta_inside(), seed=3)
    ce = eq19_counterexample()
    return Outcome(
        "conditional" if sym_ok else "unknown",
        SWITCHED_CONDITION,
        "(23) is (19) for the mode N, so it inherits the derivation of eq19.condition (per-agent "
        "identity, Courant-Fischer for every n, exact Schur threshold). With a changing graph the "
        "identity holds at each instant with L(t), so lambda2 is the smallest over the graphs "
        "visited; Gamma > 0 makes Psi a bound on the state (eq18.radial). Evidence (does not decide "
        f"the status): inside, max scaled (Psidot - bound) = {inside['max_scaled_gap']:.2e} <= 0; "
        f"outside, the eq19 counterexample (Delta = 0) has Psidot = {ce['psi_dot']:.4f} > "
        f"{ce['bound_eps0']:.4f}, and a Delta designed for lambda2 = 2 fails in a visited graph "
        "with lambda2 = 0.5.",
        {
            "steps": steps,
            "inside": inside,
            "outside": {"psi_dot": ce["psi_dot"], "bound": ce["bound_eps0"],
                        "visited_graph": visited_graph_example()},
            "evidence": _switched_evidence(inside),
            "latex": {"condition": CONDITION_LATEX},
        },
    )  # fmt: skip


def _eq24() -> Outcome:
    tlb, trb, printed = _mode_identity()
    sym_ok, steps = _eq19_symbolic()
    ok = tlb == 0 and trb == 0 and printed == 0 and sym_ok
    inside = _sample_modes(_delta_inside(), seed=4)
    out = _outside_tlb()
    evidence = [
        *_switched_evidence(inside),
        experiment("compiled sympy model vs numpy complex step", inside["model_vs_numpy"], 0.0,
                   scale=1.0, scale_name="max(1, |Psidot|, |bound|) per state", rtol=1e-10),
        experiment("outside: eq19 counterexample with agent 0 in TLB violates (24)",
                   out["psi_dot"], out["bound_any_eps"], scale=max(1.0, abs(out["bound_any_eps"])),
                   scale_name="max(1, |bound|)", rtol=-1e-9, kind="at_least"),
    ]  # fmt: skip
    return Outcome(
        "conditional" if ok else "unknown",
        SWITCHED_CONDITION + "; D_i symmetric >= 0 in TLB/TRB (S_L, S_R skew)",
        "From the one-agent models of (21): psi_TLB - psi_N = psi_TRB - psi_N = -2 v^T D v for any "
        f"skew S and symmetric D (sympy remainders {tlb}, {trb}); v^T(D + D^T)v = 2 v^T D v, so (24) "
        "as printed equals Psidot_N - 2 sum v^T D v and inherits the condition of (19), with lambda2 "
        "the smallest over the graphs visited and Gamma > 0. Evidence (does not decide the status): "
        f"inside (LMI Delta, random mixed modes) max scaled (Psidot - bound) = "
        f"{inside['max_scaled_gap']:.2e} <= 0, compiled model vs numpy complex step "
        f"{inside['model_vs_numpy']:.1e}; outside, eq19 counterexample with agent 0 in TLB "
        f"(D = 0.05 I, S = J): Psidot = {out['psi_dot']:.4f} > {out['bound_any_eps']:.4f}.",
        {
            "steps": [f"TLB - N + 2v^T D v = {tlb}", f"TRB - N + 2v^T D v = {trb}", *steps],
            "inside": inside,
            "outside": out,
            "evidence": evidence,
            "latex": {
                "condition": CONDITION_LATEX + r",\ D_i\succeq0",
                "identity": r"\dot\Psi_{TLB}=\dot\Psi_N-2\sum_{i\in TLB}\dot p_i^TD_i\dot p_i",
            },
        },
    )


def _strict_clf_counterexample() -> dict[str, Any]:
    """W = 0 at v = 0, E = 0 away from the target: Psi is not a strict CLF (numpy evaluation)."""
    n = 2
    p = np.array([[1.0, 0.0], [-1.0, 0.0]])
    v = np.zeros((n, 2))
    f = nm.phi(p).mean(axis=0)
    w = f - nm.phi(p)  # e = 0
    fstar = np.array([0.0, 0.0, 3.0, 0.0, 3.0])
    L = np.array([[1.0, -1.0], [-1.0, 1.0]])
    kw: dict[str, Any] = dict(B=np.eye(2), Delta=0.0, Gamma=np.eye(5), fstar=fstar)
    pdot = nm.psi_dot_complex_step(p, v, w, L, nu=1.0, **kw)
    psi = float(nm.psi(p, v, w, Gamma=np.eye(5), nu=1.0, fstar=fstar))
    _, acc, _ = nm.closed_loop(p, v, w, L, **kw)
    Wval = -nm.claimed_bound(v, np.zeros((n, 5)), B=np.eye(2), nu=1.0, eps=4.0)
    return {"p": p, "v": v, "w": w, "fstar": fstar, "W": Wval, "psi_dot": pdot, "psi": psi,
            "accel": acc}  # fmt: skip


CLF_CONDITION = (
    SWITCHED_CONDITION
    + "; B_i + B_i^T > 0 and eps > 0 (W > 0 unless v = 0, E = 0); D_i symmetric >= 0; S_i and "
    "D_i bounded along the trajectory (e.g. obstacle distances bounded below); any switching "
    "signal among N, TLB, TRB, no dwell time, for which solutions exist. Conclusion: v -> 0, "
    "E -> 0 and grad Xi -> 0 (Barbalat); not f -> f*, and Psi is not a strict CLF (W = 0 at "
    "v = 0, E = 0 for every p)"
)


def _barbalat_symbolic() -> tuple[bool, list[str]]:
    """The symbolic steps of the convergence argument (one agent, generic symbols, all modes)."""
    import sympy as sp

    from .models import MODES, agent_acceleration, agent_symbols, dphi_sym

    a = agent_symbols()
    tlb, trb, _ = _mode_identity()
    # at v = 0, e = 0 every mode's acceleration is -Dphi^T Gamma (f - f*) = -grad_p (n Xi / 2)
    # (eq16.gradient): S v and D v vanish with v
    target = -dphi_sym(a.p).T * a.Gamma * (a.f - a.fstar)
    rest = {c: 0 for c in [*a.v, *a.e]}
    at_rest = {m: sp.expand(agent_acceleration(m).subs(rest) - target) for m in MODES}
    # v-dot = g(state) + (S - D) v: the mode-dependent part is linear in v
    lin = {m: sp.expand(agent_acceleration(m) - agent_acceleration("N")) for m in MODES}
    lin_ok = all(
        sp.expand(expr - sp.Matrix(expr).jacobian(list(a.v)) * a.v) == sp.zeros(2, 1)
        and not (set(sp.Matrix(expr).jacobian(list(a.v)).free_symbols) & set(a.v))
        for expr in lin.values()
    )
    # integral bound: Psi(t) + int_0^t W <= Psi(0) from Psidot <= -W, Psi >= 0
    t, tau = sp.symbols("t tau", nonnegative=True)
    Wf, Pf = sp.Function("W"), sp.Function("Psi")
    int_ok = (
        sp.simplify(
            sp.integrate(sp.diff(Pf(tau), tau) + Wf(tau), (tau, 0, t))
            - (Pf(t) - Pf(0) + sp.Integral(Wf(tau), (tau, 0, t)))
        )
        == 0
    )
    ok = tlb == 0 and trb == 0 and all(r == sp.zeros(2, 1) for r in at_rest.values())
    ok = ok and lin_ok and int_ok
    return bool(ok), [
        "every mode: Psidot_mode = Psidot_N - 2 sum v^T D v <= -W, the same W (eq24 identity)",
        f"int_0^t W <= Psi(0) - Psi(t) <= Psi(0): {int_ok} (W integrable on [0, oo))",
        "Gamma > 0: Psi bounds p, v, E (eq18.radial); S, D bounded: vdot, edot bounded, so W is "
        "uniformly continuous and W -> 0 (Barbalat): v -> 0, E -> 0",
        f"vdot = g(state) + (S - D) v, the mode-dependent part linear in v: {lin_ok}; g is smooth "
        "so g(state(t)) is uniformly continuous, (S - D) v -> 0, v -> 0 => g -> 0 (Barbalat, "
        "extended to a vanishing perturbation: no dwell time needed)",
        "at v = 0, e = 0 every mode gives vdot = -Dphi_i^T Gamma (f - f*) = -grad_{p_i}(n Xi/2) "
        f"(sympy remainders {[str(list(r)) for r in at_rest.values()]}): grad Xi -> 0",
    ]


def _eq22_clf() -> Outcome:
    sym_ok, steps = _barbalat_symbolic()
    eq19_ok, steps19 = _eq19_symbolic()
    ce = _strict_clf_counterexample()
    evidence = [
        experiment("W = 0 at v = 0, E = 0 away from the target", ce["W"], 0.0, scale=1.0,
                   scale_name="1 (W is exactly 0)", rtol=0.0),
        experiment("... there Psi > 0", ce["psi"], 0.0, scale=ce["psi"], scale_name="Psi",
                   rtol=-1e-9, kind="at_least"),
        experiment("... and the state is not an equilibrium (|pdd| > 0)",
                   float(np.abs(ce["accel"]).max()), 0.0, scale=1.0, scale_name="1 m/s^2",
                   rtol=-1e-9, kind="at_least"),
    ]  # fmt: skip
    return Outcome(
        "conditional" if sym_ok and eq19_ok else "unknown",
        CLF_CONDITION,
        "Every mode has the same decrease bound Psidot <= -W, W = sum v^T(B+B^T)v + nu eps|e|^2 "
        "(eq24), and Psi does not jump at switches, so Psi(t) + int_0^t W <= Psi(0) under any "
        "switching signal. With Gamma > 0 every signal is bounded; with S and D bounded, vdot and "
        "edot are bounded, W is uniformly continuous and Barbalat gives W -> 0: v -> 0 and E -> 0. "
        "vdot = g(state) + (S - D)v with g smooth and the mode part linear in v (sympy), so "
        "g(state(t)) -> 0 (Barbalat for a function whose derivative is uniformly continuous plus a "
        "vanishing term; no dwell time is needed), and at v = 0, e = 0 every mode gives vdot = "
        "-grad_{p_i}(n Xi/2): grad Xi -> 0. This is convergence to {v = 0, E = 0, grad Xi = 0}, "
        "not f -> f*: Psi is only a weak CLF in the quoted sense (W(x) > 0 for x != 0 fails). "
        f"Example: n = 2, p = (+-1, 0), v = 0, e = 0, f* = [0,0,3,0,3], Gamma = I: W = {ce['W']}, "
        f"Psidot = {ce['psi_dot']:.1e}, Psi = {ce['psi']:.1f} > 0, |pdd| = "
        f"{np.abs(ce['accel']).max():.1f} (not an equilibrium).",
        {
            "steps": [*steps, *steps19],
            "strict_clf_counterexample": ce,
            "evidence": evidence,
            "latex": {
                "barbalat": r"\Psi(t)+\int_0^tW\le\Psi(0)\Rightarrow W\to0,\ "
                r"\dot v\to0\Rightarrow\nabla_{p_i}\Xi\to0"
            },
        },
    )  # fmt: skip


def simulate_switching(
    Delta: Any,
    *,
    t_end: float = 1.0,
    dt: float = 1e-3,
    seed: int = 5,
    start: str = "random",
    switch_every: float = 0.05,
    fstar: Any = None,
) -> dict[str, Any]:
    """RK4 on (16)+(17)+(21), n = 2, modes switched arbitrarily every ``switch_every`` s (a value
    <= dt switches at every step: no dwell time); Psi along the way and the final |v|, |E|,
    |grad Xi|."""
    rng = np.random.default_rng(seed)
    n, nu = 2, 1.0
    c = COUNTEREXAMPLE
    G = np.diag(c["Gamma"])
    fstar = np.array(c["fstar"] if fstar is None else fstar, dtype=float)
    L = np.array([[1.0, -1.0], [-1.0, 1.0]])
    B = np.array(c["B"])
    if start == "counterexample":
        p, v, w = two_agent_state(c["R"], c["t"], Gamma=G, nu=nu, fstar=fstar)
    else:
        p = rng.normal(size=(n, 2))
        v = rng.normal(size=(n, 2))
        w = rng.normal(scale=0.3, size=(n, 5))
        w -= w.mean(axis=0)
    k_switch = max(1, round(switch_every / dt))
    psis = [float(nm.psi(p, v, w, Gamma=G, nu=nu, fstar=fstar))]
    S = Dm = np.zeros((n, 2, 2))
    for k in range(round(t_end / dt)):
        if k % k_switch == 0:
            modes = rng.integers(0, 3, size=n)  # 0 N, 1 TLB, 2 TRB
            sign = np.where(modes == 1, 1.0, -1.0)
            act = (modes > 0).astype(float)[:, None, None]
            S = act * sign[:, None, None] * 2.0 * J2
            Dm = act * 0.5 * np.eye(2)

        def f(t: float, y: np.ndarray, S: np.ndarray = S, Dm: np.ndarray = Dm) -> np.ndarray:
            d = nm.closed_loop(y[:, 0:2], y[:, 2:4], y[:, 4:9], L, B=B, Delta=Delta, Gamma=G,
                               fstar=fstar, S=S, D=Dm)  # fmt: skip
            return np.concatenate(d, axis=1)

        y = rk4_step(f, k * dt, np.concatenate([p, v, w], axis=1), dt)
        p, v, w = y[:, 0:2], y[:, 2:4], y[:, 4:9]
        psis.append(float(nm.psi(p, v, w, Gamma=G, nu=nu, fstar=fstar)))
    ps = np.array(psis)
    f_now = nm.phi(p).mean(axis=0)
    e = w + nm.phi(p) - f_now
    grad = np.einsum("nki,k->ni", nm.dphi(p), G @ (f_now - fstar))
    return {
        "psi0": ps[0],
        "psi_end": ps[-1],
        "max_increase": float(np.max(np.diff(ps))),
        "v_end": float(np.linalg.norm(v)),
        "E_end": float(np.linalg.norm(e)),
        "grad_xi_end": float(np.linalg.norm(grad)),
        "xi_end": float((f_now - fstar) @ G @ (f_now - fstar)),
    }


def _hybrid_switching() -> Outcome:
    tlb, trb, _ = _mode_identity()
    sym_ok, steps = _eq19_symbolic()
    ok = tlb == 0 and trb == 0 and sym_ok
    G = np.diag(COUNTEREXAMPLE["Gamma"])
    nu, lam2 = 1.0, 2.0
    Din = delta_lower_bound(G, nu, 2 * lam2) + 0.05 * np.eye(5)
    margin = psi_condition_margin(Din, G, nu, lam2, 2 * lam2)
    inside = simulate_switching(Din, start="counterexample", t_end=0.6, dt=2e-3)
    inside_r = simulate_switching(Din, start="random", t_end=0.6, dt=2e-3)
    outside = simulate_switching(0.0, start="counterexample", t_end=0.05, dt=2e-3)
    # RK4 on a smooth flow: one-step changes of Psi below 1e-9 of Psi(0) are integration error
    evidence = [
        experiment("inside, from the eq19 state: largest one-step increase of Psi",
                   inside["max_increase"], 0.0, scale=inside["psi0"], scale_name="Psi(0)",
                   rtol=1e-9, kind="at_most"),
        experiment("inside, from a random state: largest one-step increase of Psi",
                   inside_r["max_increase"], 0.0, scale=inside_r["psi0"], scale_name="Psi(0)",
                   rtol=1e-9, kind="at_most"),
        experiment("outside (Delta = 0), eq19 state: Psi increases", outside["max_increase"], 0.0,
                   scale=outside["psi0"], scale_name="Psi(0)", rtol=-1e-9, kind="at_least"),
        *_switched_evidence(_sample_modes(_delta_inside(), seed=4, n_samples=10)),
    ]  # fmt: skip
    return Outcome(
        "conditional" if ok else "unknown",
        SWITCHED_CONDITION + "; no reset of (p, v, w) at mode switches",
        "Psi depends only on (p, v, w), which (21) does not reset at a switch, so Psi is continuous "
        "and non-increasing under arbitrary switching whenever each mode has Psidot <= 0: every "
        "mode is Psidot_N - 2 sum v^T D v (sympy, eq24), and Psidot_N <= -W under the eq19 "
        "condition (symbolic, every n), evaluated with the smallest lambda2 over the graphs "
        "visited; Gamma > 0 makes that a bound on the state. Evidence (does not decide the status): "
        "RK4 dt = 2e-3 over 0.6 s, n = 2, modes drawn at random every 0.05 s (S = +-2J, D = 0.5 I): "
        f"with Delta = M^TM/(2eps) + 0.05 I (margin {margin:.3f}) the largest one-step increase of Psi "
        f"is {inside['max_increase']:.2e} from the eq19 state and {inside_r['max_increase']:.2e} from "
        f"a random state; with Delta = 0 from the eq19 state Psi rises by "
        f"{outside['max_increase']:.2e} per step.",
        {
            "steps": [f"TLB - N + 2v^T D v = {tlb}", f"TRB - N + 2v^T D v = {trb}", *steps],
            "inside": inside,
            "inside_random": inside_r,
            "outside": outside,
            "margin": margin,
            "evidence": evidence,
            "latex": {"condition": CONDITION_LATEX},
        },
    )


SPECS: list[Spec] = [
    Spec(
        "eq22.skew",
        "eq. (20), (22)",
        "S skew => pdot^T S pdot = 0: the gyroscopic force does no work",
        SECTION,
        _eq22_skew,
    ),
    Spec(
        "eq22.brake",
        "eq. (20), (22)",
        "D > 0 => the braking force -D pdot removes energy",
        SECTION,
        _eq22_brake,
    ),
    Spec("eq23", "eq. (23)", "Psidot_N <= -W(p, pdot, E)", SECTION, _eq23),
    Spec(
        "eq24",
        "eq. (24)",
        "Psidot_TLB = Psidot_TRB <= -sum[pdot^T(B+B^T+D+D^T)pdot + nu eps|e|^2] <= -W",
        SECTION,
        _eq24,
    ),
    Spec(
        "eq22.clf",
        "sec. 6, CLF definition",
        "Psi is a common Lyapunov function of N, TLB, TRB, so the switched closed loop converges",
        SECTION,
        _eq22_clf,
    ),
    Spec(
        "hybrid.switching",
        "sec. 6, (21)-(24)",
        "Psi does not increase under arbitrary switching among N, TLB, TRB",
        SECTION,
        _hybrid_switching,
    ),
]
