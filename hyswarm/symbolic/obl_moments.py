"""Section 3 obligations: orientation (6), spanning rectangle (8), moment identities (9)-(12)."""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from ._spec import Outcome, Spec, experiment, latex

SECTION = "section3"


@functools.cache
def _shape_symbols() -> dict[str, Any]:
    import sympy as sp

    mux, muy, th = sp.symbols("mu_x mu_y theta", real=True)
    a1, a2 = sp.symbols("a_1 a_2", positive=True)
    xr, yr = sp.symbols("x_rel y_rel", real=True)
    return {"mux": mux, "muy": muy, "th": th, "a1": a1, "a2": a2, "xr": xr, "yr": yr}


@functools.cache
def _moments_from_relative() -> dict[str, Any]:
    """Moments of p = mu + R(theta) r with E[r] = 0, E[x y]_rel = 0 (4), E[x^2] = a1, E[y^2] = a2 (7)."""
    import sympy as sp

    S = _shape_symbols()
    c, s = sp.cos(S["th"]), sp.sin(S["th"])
    xr, yr = S["xr"], S["yr"]
    px = S["mux"] + c * xr - s * yr
    py = S["muy"] + s * xr + c * yr
    expect = {(0, 0): 1, (1, 0): 0, (0, 1): 0, (2, 0): S["a1"], (1, 1): 0, (0, 2): S["a2"]}

    def E(expr: Any) -> Any:
        poly = sp.Poly(sp.expand(expr), xr, yr)
        return sp.Add(*[coef * expect[mon] for mon, coef in poly.terms()])

    return {"M2x": E(px**2), "Mxy": E(px * py), "M2y": E(py**2)}


def _printed9() -> dict[str, Any]:
    import sympy as sp

    S = _shape_symbols()
    mux, muy, th, a1, a2 = S["mux"], S["muy"], S["th"], S["a1"], S["a2"]
    half = sp.Rational(1, 2)
    return {
        "M2x": half * (2 * mux**2 + a1 + a2 + (a1 - a2) * sp.cos(2 * th)),
        "M2y": half * (2 * muy**2 + a1 + a2 - (a1 - a2) * sp.cos(2 * th)),
        "Mxy": mux * muy + (a1 - a2) * sp.sin(th) * sp.cos(th),
    }


def _cloud(mu: Any, theta: float, a1: float, a2: float) -> np.ndarray:
    """Four points with exactly the shape (mu, theta, a1, a2): relative (+-sqrt(2a1), 0), (0, +-sqrt(2a2))."""
    r = np.array(
        [
            [math.sqrt(2 * a1), 0],
            [-math.sqrt(2 * a1), 0],
            [0, math.sqrt(2 * a2)],
            [0, -math.sqrt(2 * a2)],
        ]
    )
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    return np.asarray(mu, dtype=float) + r @ R.T


def _moments_np(p: np.ndarray) -> dict[str, Any]:
    x, y = p[:, 0], p[:, 1]
    return {
        "mux": x.mean(),
        "muy": y.mean(),
        "M2x": (x * x).mean(),
        "Mxy": (x * y).mean(),
        "M2y": (y * y).mean(),
    }


def _eq9() -> Outcome:
    import sympy as sp

    derived, printed = _moments_from_relative(), _printed9()
    residuals = {k: sp.simplify(sp.trigsimp(derived[k] - printed[k])) for k in derived}
    ok = all(r == 0 for r in residuals.values())
    # numeric re-check on a random cloud brought to its principal axes
    rng = np.random.default_rng(9)
    p = rng.normal(size=(11, 2)) @ np.array([[2.0, 0.3], [0.0, 0.7]]) + [1.5, -2.0]
    m = _moments_np(p)
    d = p - [m["mux"], m["muy"]]
    evals, evecs = np.linalg.eigh(d.T @ d / len(p))
    a1, a2 = evals[1], evals[0]
    theta = math.atan2(evecs[1, 1], evecs[0, 1])
    c2, s2 = math.cos(2 * theta), math.sin(2 * theta)
    pred = {
        "M2x": 0.5 * (2 * m["mux"] ** 2 + a1 + a2 + (a1 - a2) * c2),
        "M2y": 0.5 * (2 * m["muy"] ** 2 + a1 + a2 - (a1 - a2) * c2),
        "Mxy": m["mux"] * m["muy"] + (a1 - a2) * 0.5 * s2,
    }
    err = max(abs(pred[k] - m[k]) for k in pred)
    scale = max(abs(m[k]) for k in ("M2x", "Mxy", "M2y"))
    evidence = [
        experiment(
            "random 11-point cloud matches (9)", err, 0.0,
            scale=scale, scale_name="max |second moment| of the cloud", rtol=1e-10,
        )
    ]  # fmt: skip
    return Outcome(
        "proved" if ok else "unknown",
        None,
        "Substituting p = mu + R(theta) r with E[x_rel] = E[y_rel] = 0, E[x_rel y_rel] = 0 (4) and "
        "E[x_rel^2] = a1, E[y_rel^2] = a2 (7) into (3) reproduces (9): every residual simplifies "
        f"to 0; a random 11-point cloud matches (9) to {err:.1e}.",
        {
            "steps": [
                "p_i = mu + R(theta) r_i, R = [[cos, -sin], [sin, cos]] (inverse of (5))",
                "M2x = mu_x^2 + cos^2 a1 + sin^2 a2 = (2mu_x^2 + a1 + a2 + (a1-a2)cos2theta)/2",
                "Mxy = mu_x mu_y + (a1 - a2) sin theta cos theta",
            ],
            "residuals": {k: str(v) for k, v in residuals.items()},
            "recheck_max_abs_error": err,
            "evidence": evidence,
            "latex": {k: latex(v) for k, v in printed.items()},
        },
    )


def _eq6() -> Outcome:
    import sympy as sp

    cxx, cyy, cxy, th = sp.symbols("C_xx C_yy C_xy theta", real=True)
    c, s = sp.cos(th), sp.sin(th)
    # cross moment in the frame rotated by theta (5): E[x_rel y_rel]
    cross = sp.expand((c * c - s * s) * cxy - s * c * (cxx - cyy))
    q = 2 * cxy / (cxx - cyy)
    theta6 = sp.atan(q) / 2
    # in terms of 2 theta: cos(atan q) = 1/sqrt(1+q^2), sin(atan q) = q/sqrt(1+q^2) (automatic)
    two = sp.Symbol("two_theta", real=True)
    cross2 = cxy * sp.cos(two) - (cxx - cyy) / 2 * sp.sin(two)
    same = sp.expand(sp.expand_trig(cross2.subs(two, 2 * th)) - cross).subs(s**2, 1 - c**2)
    residual = sp.cancel(sp.together(cross2.subs(two, 2 * theta6)))
    ok_sym = residual == 0 and sp.expand(same) == 0
    rng = np.random.default_rng(6)
    p = rng.normal(size=(9, 2)) @ np.array([[1.0, 0.8], [0.0, 0.5]])
    d = p - p.mean(axis=0)
    t6 = 0.5 * math.atan(2 * np.sum(d[:, 0] * d[:, 1]) / np.sum(d[:, 0] ** 2 - d[:, 1] ** 2))
    R = np.array([[math.cos(t6), -math.sin(t6)], [math.sin(t6), math.cos(t6)]])
    rel = d @ R
    inside = float(np.sum(rel[:, 0] * rel[:, 1]))
    square = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    ds = square - square.mean(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_sq = 0.5 * np.arctan(
            np.float64(2 * np.sum(ds[:, 0] * ds[:, 1]))
            / np.float64(np.sum(ds[:, 0] ** 2 - ds[:, 1] ** 2))
        )
    # exact: the square has C_xx = C_yy, so (6) divides by 0 (sympy: zoo / nan)
    sq_x = [sp.Integer(v) for v in (1, 0, -1, 0)]
    sq_y = [sp.Integer(v) for v in (0, 1, 0, -1)]
    den_sq = sum(a * a - b * b for a, b in zip(sq_x, sq_y, strict=True))
    status = "conditional" if ok_sym and den_sq == 0 else "unknown"
    evidence = [
        experiment("random 9-point cloud rotated by (6): cross moment", inside, 0.0,
                   scale=float(np.sum(d * d)), scale_name="sum |p_i - mu|^2", rtol=1e-12),
        experiment("numpy (6) on the square is nan", float(math.isnan(t_sq)), 1.0, scale=1.0,
                   scale_name="indicator", rtol=0.0),
    ]  # fmt: skip
    return Outcome(
        status,
        "sum_i[(p_ix - mu_x)^2 - (p_iy - mu_y)^2] != 0 (else use atan2; (6) only returns "
        "|theta| < pi/4, not the stated range [-pi/2, pi/2])",
        "In the frame rotated by theta, sum x_rel y_rel = C_xy cos2theta - (C_xx - C_yy)/2 sin2theta; "
        "with theta from (6) this is 0 (sympy). (6) is undefined when C_xx = C_yy: e.g. the "
        f"square (+-1,0),(0,+-1) gives 0/0 (numpy: {t_sq}); a random cloud gives cross moment "
        f"{inside:.1e} after rotating by (6). atan/2 only reaches |theta| < pi/4, so the axis "
        "called x_rel may be the minor one.",
        {
            "residual": str(residual),
            "counterexample": {"points": square.tolist(), "theta_6": None},
            "recheck_cross_moment": inside,
            "evidence": evidence,
            "latex": {"cross_moment": latex(cross), "theta_6": latex(theta6)},
        },
    )


def _eq8_experiment() -> tuple[float, float, list[dict[str, Any]]]:
    """Random centred clouds (n = 2, 5, 20) and the tight configuration: evidence for eq8."""
    rng = np.random.default_rng(8)
    worst = 0.0
    for n in (2, 5, 20):
        r = rng.normal(size=(200, n))
        r -= r.mean(axis=1, keepdims=True)
        a1 = (r**2).mean(axis=1)
        worst = max(worst, float(np.max(np.abs(r).max(axis=1) / np.sqrt((n - 1) * a1))))
    n = 6
    tight = np.array([1.0] + [-1.0 / (n - 1)] * (n - 1))
    ratio = float(np.abs(tight).max() / math.sqrt((n - 1) * (tight**2).mean()))
    ev = [
        experiment("random clouds: max |x_i|/sqrt((n-1) a1) <= 1", worst, 1.0,
                   scale=1.0, scale_name="the bound (ratio 1)", rtol=1e-10, kind="at_most"),
        experiment("one point at 1, n-1 at -1/(n-1) attains sqrt((n-1) a1)", ratio, 1.0,
                   scale=1.0, scale_name="the bound (ratio 1)", rtol=1e-12),
    ]  # fmt: skip
    return worst, ratio, ev


def _eq8() -> Outcome:
    import sympy as sp

    from .lemmas import complete_graph_form

    n = sp.Symbol("n", integer=True, positive=True)
    Q, S, xn = sp.symbols("Q S x_n", real=True)
    j = sp.Symbol("j", integer=True, positive=True)
    x = sp.Function("x", real=True)
    # relabel so that the agent is i = n; Q = sum_{j<n} x_j^2, S = sum_{j<n} x_j
    # (a) n a1 - x_n^2 = sum_{j<n} x_j^2 >= 0
    rest = x(j) ** 2
    ok_a = bool(rest.is_nonnegative)
    # (b) sum_j x_j = 0 => x_n = -S;  n(n-1) a1 - n x_n^2 = (n-1)(Q + S^2) - n S^2 = (n-1)Q - S^2
    lhs = sp.expand((n - 1) * (Q + xn**2) - n * xn**2).subs(xn, -S)
    ok_b = sp.expand(lhs - ((n - 1) * Q - S**2)) == 0
    # (c) (n-1)Q - S^2 = (1/2) sum_{j,k<n} (x_j - x_k)^2 >= 0 (complete graph on the other n-1)
    cg = complete_graph_form()
    ok_c = cg.ok and bool((sp.Rational(1, 2) * (x(j) - x(n)) ** 2).is_nonnegative)
    ok = ok_a and ok_b and ok_c
    worst, ratio, evidence = _eq8_experiment()
    return Outcome(
        "proved" if ok else "unknown",
        None,
        "For every n (sympy, symbolic n): n a1 = sum_j (x_j^rel)^2 = (x_i^rel)^2 + sum_{j != i} "
        "(x_j^rel)^2 >= (x_i^rel)^2, so |x_i^rel| <= sqrt(n a1) (same for y): the spanning "
        "rectangle holds. Not tight: since sum_j x_j^rel = 0, n(n-1)a1 - n x_i^2 = (n-1)Q - S^2 "
        "= (1/2) sum_{j,k != i}(x_j - x_k)^2 >= 0 (Q, S: sum of squares and sum of the other n-1, "
        "the complete-graph quadratic form) gives |x_i^rel| <= sqrt((n-1)a1), attained by one point "
        f"at 1 and n-1 at -1/(n-1). Evidence: random clouds reach {worst:.3f} of sqrt((n-1) a1); "
        f"the tight configuration {ratio:.12f}.",
        {
            "sharper_bound": "|x_i^rel| <= sqrt((n-1) a1)",
            "steps": [
                f"(a) n a1 - x_i^2 = sum_(j != i) x_j^2, summand >= 0: {ok_a}",
                f"(b) with x_i = -S: n(n-1)a1 - n x_i^2 = {lhs}: {ok_b}",
                f"(c) {cg.statement}: {cg.ok}",
            ],
            "lemmas": [cg.name],
            "recheck_max_ratio": worst,
            "evidence": evidence,
            "latex": {"bound": r"|x_i^{rel}| \le \sqrt{(n-1)a_1} \le \sqrt{n a_1}"},
        },
    )


def _theta10(m: dict[str, float], n: int = 4) -> float:
    num_ = 2 * n * (m["Mxy"] - m["mux"] * m["muy"])
    den = n * (m["M2x"] - m["mux"] ** 2 - m["M2y"] + m["muy"] ** 2)
    return 0.5 * math.atan(num_ / den)


def _eq10() -> Outcome:
    import sympy as sp

    S = _shape_symbols()
    mom = _moments_from_relative()
    mux, muy = S["mux"], S["muy"]
    ratio = 2 * (mom["Mxy"] - mux * muy) / (mom["M2x"] - mux**2 - mom["M2y"] + muy**2)
    res = sp.simplify(sp.trigsimp(ratio - sp.tan(2 * S["th"])))
    ok_sym = res == 0
    inside_theta, out_theta = 0.3, math.pi / 3
    got_in = _theta10(_moments_np(_cloud([0.5, -1.0], inside_theta, 3.0, 1.0)))
    got_out = _theta10(_moments_np(_cloud([0.5, -1.0], out_theta, 3.0, 1.0)))
    m = _moments_np(_cloud([0.5, -1.0], out_theta, 3.0, 1.0))
    at2 = 0.5 * math.atan2(
        2 * (m["Mxy"] - m["mux"] * m["muy"]), m["M2x"] - m["mux"] ** 2 - m["M2y"] + m["muy"] ** 2
    )
    # exact: atan(tan(2 theta))/2 at theta = pi/3 is -pi/6 = theta - pi/2; at 3/10 it is 3/10
    ex_out = sp.atan(sp.tan(2 * sp.pi / 3)) / 2
    ex_in = sp.atan(sp.tan(2 * sp.Rational(3, 10))) / 2
    ok = ok_sym and ex_out == sp.pi / 3 - sp.pi / 2 and ex_in == sp.Rational(3, 10)
    evidence = [
        experiment("numpy: theta = 0.3 recovered", got_in, inside_theta, scale=1.0,
                   scale_name="1 rad", rtol=1e-12),
        experiment("numpy: theta = pi/3 comes back as theta - pi/2", got_out,
                   out_theta - math.pi / 2, scale=1.0, scale_name="1 rad", rtol=1e-12),
        experiment("numpy: atan2 recovers pi/3", at2, out_theta, scale=1.0, scale_name="1 rad",
                   rtol=1e-12),
    ]  # fmt: skip
    return Outcome(
        "conditional" if ok else "unknown",
        "|theta| < pi/4 and a1 != a2 (with atan2 in place of atan: a1 > a2 and theta in (-pi/2, pi/2])",
        "By (9), 2(Mxy - mu_x mu_y)/(M2x - mu_x^2 - M2y + mu_y^2) = tan(2theta) (sympy; the n "
        "factors cancel), and atan(tan 2theta) = 2theta only for |2theta| < pi/2. Counterexample: "
        f"theta = pi/3, a1 = 3, a2 = 1 gives theta_10 = {got_out:.6f} = theta - pi/2 (the same "
        f"moments with a1, a2 swapped); theta = 0.3 is recovered ({got_in:.6f}). atan2 recovers "
        f"pi/3 ({at2:.6f}).",
        {
            "residual": str(res),
            "counterexample": {
                "mu": [0.5, -1.0],
                "theta": out_theta,
                "a1": 3.0,
                "a2": 1.0,
                "theta_10": got_out,
            },
            "inside": {"theta": inside_theta, "theta_10": got_in},
            "atan2_theta": at2,
            "evidence": evidence,
            "latex": {"ratio": r"\tan 2\theta"},
        },
    )


def _corrected(which: str) -> Any:
    import sympy as sp

    S = _shape_symbols()
    th, mux, muy = S["th"], S["mux"], S["muy"]
    M2x, Mxy, M2y = sp.symbols("M_2x M_xy M_2y", real=True)
    c, s = sp.cos(th), sp.sin(th)
    cxx, cyy, cxy = M2x - mux**2, M2y - muy**2, Mxy - mux * muy
    if which == "a1_printed":
        return cxx * c**2 + cyy * s**2 + (-mux * muy + Mxy) * s**2
    if which == "a1_fixed":
        return cxx * c**2 + cyy * s**2 + cxy * sp.sin(2 * th)
    if which == "a2_printed":
        return cyy * c**2 + cxx * s**2 + (-mux * muy - Mxy) * s**2
    if which == "a2_sin2":
        return cyy * c**2 + cxx * s**2 + (-mux * muy - Mxy) * sp.sin(2 * th)
    if which == "a2_fixed":
        return cyy * c**2 + cxx * s**2 - cxy * sp.sin(2 * th)
    raise ValueError(which)


def _residual(which: str, target: str) -> Any:
    import sympy as sp

    S = _shape_symbols()
    mom = _moments_from_relative()
    M2x, Mxy, M2y = sp.symbols("M_2x M_xy M_2y", real=True)
    expr = _corrected(which).subs({M2x: mom["M2x"], Mxy: mom["Mxy"], M2y: mom["M2y"]})
    return sp.factor(sp.trigsimp(sp.expand(expr - S[target])))


def _eval_formula(which: str, m: dict[str, float], theta: float) -> float:
    c, s = math.cos(theta), math.sin(theta)
    cxx, cyy = m["M2x"] - m["mux"] ** 2, m["M2y"] - m["muy"] ** 2
    mm = m["mux"] * m["muy"]
    return {
        "a1_printed": cxx * c * c + cyy * s * s + (-mm + m["Mxy"]) * s * s,
        "a1_fixed": cxx * c * c + cyy * s * s + (m["Mxy"] - mm) * math.sin(2 * theta),
        "a2_printed": cyy * c * c + cxx * s * s + (-mm - m["Mxy"]) * s * s,
        "a2_sin2": cyy * c * c + cxx * s * s + (-mm - m["Mxy"]) * math.sin(2 * theta),
        "a2_fixed": cyy * c * c + cxx * s * s - (m["Mxy"] - mm) * math.sin(2 * theta),
    }[which]


def _exact_at(residual: Any, ce: dict[str, Any]) -> Any:
    """A residual at the counterexample, exactly (theta = pi/6, rational mu, a1, a2)."""
    import sympy as sp

    S = _shape_symbols()
    assert abs(ce["theta"] - math.pi / 6) < 1e-15  # the counterexamples use theta = pi/6
    vals = {S["th"]: sp.pi / 6, S["a1"]: sp.Rational(ce["a1"]), S["a2"]: sp.Rational(ce["a2"]),
            S["mux"]: sp.Rational(ce["mu"][0]), S["muy"]: sp.Rational(ce["mu"][1])}  # fmt: skip
    return sp.nsimplify(sp.simplify(residual.subs(vals)))


def _eq11() -> Outcome:
    res_printed = _residual("a1_printed", "a1")
    res_fixed = _residual("a1_fixed", "a1")
    ce: dict[str, Any] = {"mu": [0.0, 0.0], "theta": math.pi / 6, "a1": 2.0, "a2": 1.0}
    m = _moments_np(_cloud(ce["mu"], ce["theta"], ce["a1"], ce["a2"]))
    got = _eval_formula("a1_printed", m, ce["theta"])
    fixed = _eval_formula("a1_fixed", m, ce["theta"])
    at = _exact_at(res_printed, ce)
    ok = res_printed != 0 and res_fixed == 0 and at != 0
    evidence = [
        experiment("numpy: printed (11) at the 4 points minus a1 equals the exact residual",
                   got - ce["a1"], float(at), scale=ce["a1"], scale_name="a1", rtol=1e-12),
        experiment("numpy: corrected (11) gives a1", fixed, ce["a1"], scale=ce["a1"],
                   scale_name="a1", rtol=1e-12),
    ]  # fmt: skip
    return Outcome(
        "refuted" if ok else "unknown",
        None,
        f"Printed (11) minus a1, with (9) substituted, is {res_printed} (not 0). Counterexample: "
        f"4 points with mu = 0, theta = pi/6, a1 = 2, a2 = 1 give (11) = {got:.6f} != 2. "
        "Correct: a1 = (M2x - mu_x^2)cos^2 + (M2y - mu_y^2)sin^2 + (Mxy - mu_x mu_y) sin(2theta) "
        f"(residual {res_fixed}; same points give {fixed:.12f}).",
        {
            "residual_printed": str(res_printed),
            "counterexample": {**ce, "a1_printed": got, "residual_exact": str(at)},
            "evidence": evidence,
            "corrected": "a1 = (M2x-mu_x^2)cos^2(theta) + (M2y-mu_y^2)sin^2(theta) + (Mxy-mu_x mu_y)sin(2theta)",
            "latex": {
                "residual_printed": latex(res_printed),
                "a1_corrected": latex(_corrected("a1_fixed")),
            },
        },
    )


def _eq12() -> Outcome:
    res_printed = _residual("a2_printed", "a2")
    res_sin2 = _residual("a2_sin2", "a2")
    res_fixed = _residual("a2_fixed", "a2")
    ce: dict[str, Any] = {"mu": [1.0, 2.0], "theta": math.pi / 6, "a1": 2.0, "a2": 1.0}
    m = _moments_np(_cloud(ce["mu"], ce["theta"], ce["a1"], ce["a2"]))
    got = _eval_formula("a2_printed", m, ce["theta"])
    got_sin2 = _eval_formula("a2_sin2", m, ce["theta"])
    fixed = _eval_formula("a2_fixed", m, ce["theta"])
    at, at2 = _exact_at(res_printed, ce), _exact_at(res_sin2, ce)
    ok = res_printed != 0 and res_sin2 != 0 and res_fixed == 0 and at != 0 and at2 != 0
    evidence = [
        experiment("numpy: printed (12) minus a2 equals the exact residual", got - ce["a2"],
                   float(at), scale=ce["a1"], scale_name="a1", rtol=1e-12),
        experiment("numpy: with sin 2theta, minus a2 equals the exact residual",
                   got_sin2 - ce["a2"], float(at2), scale=ce["a1"], scale_name="a1", rtol=1e-12),
        experiment("numpy: corrected (12) gives a2", fixed, ce["a2"], scale=ce["a1"],
                   scale_name="a1", rtol=1e-12),
    ]  # fmt: skip
    return Outcome(
        "refuted" if ok else "unknown",
        None,
        f"Printed (12) minus a2 with (9) substituted is {res_printed}; even with sin(2theta) for "
        f"sin^2(theta) it is {res_sin2} (the sign of mu_x mu_y is wrong). Counterexample: mu = "
        f"(1, 2), theta = pi/6, a1 = 2, a2 = 1: printed (12) = {got:.6f}, with sin 2theta "
        f"{got_sin2:.6f}, true a2 = 1. Correct: a2 = (M2y - mu_y^2)cos^2 + (M2x - mu_x^2)sin^2 "
        f"- (Mxy - mu_x mu_y) sin(2theta) (residual {res_fixed}; gives {fixed:.12f}).",
        {
            "residual_printed": str(res_printed),
            "residual_sin2": str(res_sin2),
            "counterexample": {
                **ce,
                "a2_printed": got,
                "a2_sin2": got_sin2,
                "residual_exact": str(at),
                "residual_sin2_exact": str(at2),
            },
            "evidence": evidence,
            "corrected": "a2 = (M2y-mu_y^2)cos^2(theta) + (M2x-mu_x^2)sin^2(theta) - (Mxy-mu_x mu_y)sin(2theta)",
            "latex": {
                "residual_printed": latex(res_printed),
                "residual_sin2": latex(res_sin2),
                "a2_corrected": latex(_corrected("a2_fixed")),
            },
        },
    )


SPECS: list[Spec] = [
    Spec(
        "eq6",
        "eq. (6)",
        "theta = atan(2 sum dx dy / sum(dx^2 - dy^2))/2 makes sum x_rel y_rel = 0 (4)",
        SECTION,
        _eq6,
    ),
    Spec(
        "eq8",
        "eq. (8)",
        "|x_i^rel| <= sqrt(n a1), |y_i^rel| <= sqrt(n a2) (spanning rectangle)",
        SECTION,
        _eq8,
    ),
    Spec("eq9", "eq. (9)", "M2x, M2y, Mxy in terms of (mu, theta, a1, a2)", SECTION, _eq9),
    Spec(
        "eq10",
        "eq. (10)",
        "theta = atan(2n(Mxy - mu_x mu_y) / n(M2x - mu_x^2 - M2y + mu_y^2))/2 inverts (9)",
        SECTION,
        _eq10,
    ),
    Spec(
        "eq11",
        "eq. (11)",
        "a1 = (M2x-mu_x^2)cos^2 + (M2y-mu_y^2)sin^2 + (Mxy - mu_x mu_y)sin^2 theta inverts (9)",
        SECTION,
        _eq11,
    ),
    Spec(
        "eq12",
        "eq. (12)",
        "a2 = (M2y-mu_y^2)cos^2 + (M2x-mu_x^2)sin^2 + (-mu_x mu_y - Mxy)sin^2 theta inverts (9)",
        SECTION,
        _eq12,
    ),
]
