r"""What to change: one sentence and one concrete change for every check that did not pass.

All the report's advice lives here, keyed on check ids (:data:`RULES`, longest matching
prefix first; :data:`CONTAINS_RULES` for ids that merely contain a word, such as the
deployment margins ``...sample_period...``).  A rule reads the check's own ``data``
and the gain set under test (:func:`hyswarm.report.gainset.gain_set`) and returns an
:class:`Advice`: the problem in one sentence, in the user's units, and the change as
config keys with values (``gains.Delta = [19.9, 19.9, 0.0523, 0.0523, 0.0523]``), so it
can be pasted into the scenario file.  A check no rule knows still gets a sentence (its
detail) and says that no automatic change is known; nothing here can fail a report.

The changes are starting points derived from the check's data, not certificates: the
new gain set must be validated again.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .gainset import compact, format_value, rk4_stable_step

__all__ = [
    "Advice",
    "AdviceContext",
    "CONTAINS_RULES",
    "RULES",
    "advise",
    "advise_all",
    "delta_threshold",
    "nice_floor",
    "round_up",
]

DELTA_SAFETY = 1.1
"""Suggested Δ = this factor × the threshold Δ (the threshold itself is only the boundary)."""
STEP_SAFETY = 0.8
"""Suggested ``max_step`` = this fraction of the RK4 stability bound of the damping term."""


@dataclass(frozen=True)
class Advice:
    """One entry of the report's "What failed and what to change" box."""

    check_id: str
    status: str
    problem: str
    """What went wrong, one sentence, in the user's units."""
    change: str
    """The concrete change, as it would be written in the scenario file (or a next step)."""
    settings: dict[str, Any] = field(default_factory=dict)
    """The change as dotted keys and values (empty when no concrete value is known)."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "check_id": self.check_id,
            "status": self.status,
            "problem": self.problem,
            "change": self.change,
            "settings": self.settings,
        }


@dataclass
class AdviceContext:
    """What the rules may read besides the check itself."""

    gains: Mapping[str, Any] = field(default_factory=dict)
    """The gain set (:func:`~hyswarm.report.gainset.gain_set`); may be empty."""
    positions: Any = None
    """Positions visited ``(..., 2)`` (the trace's, the reference's formations), for step bounds."""
    checks: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Every check of the result by id (a rule may borrow another check's data)."""


Rule = Callable[[Mapping[str, Any], AdviceContext], tuple[str, dict[str, Any], str]]
"""``rule(check, ctx) -> (problem, settings, change_text_or_empty)``."""


# ----------------------------------------------------------------------------- numbers


def round_up(x: float, sig: int = 3) -> float:
    """``x`` rounded *up* (away from zero for x > 0) to ``sig`` significant digits."""
    if x == 0 or not math.isfinite(x):
        return float(x)
    e = math.floor(math.log10(abs(x))) - sig + 1
    q = 10.0**e
    v = math.ceil(x / q - 1e-9) * q if x > 0 else math.floor(x / q + 1e-9) * q
    return float(f"{v:.12g}")  # drop the binary noise of k * 10^e


def nice_floor(x: float) -> float:
    """The largest of ``{1, 2, 5} × 10^k`` not above ``x`` (a step an engineer would type)."""
    if not (x > 0 and math.isfinite(x)):
        return float(x)
    e = math.floor(math.log10(x))
    for m in (5.0, 2.0, 1.0):
        v = m * 10.0**e
        if v <= x * (1 + 1e-12):
            return float(f"{v:.12g}")
    return float(f"{10.0 ** (e - 1) * 5:.12g}")  # pragma: no cover - unreachable


def _f(x: Any, unit: str = "", digits: int = 3) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return f"{v:.{digits}g}{(' ' + unit) if unit else ''}"


def _kv(settings: Mapping[str, Any]) -> str:
    return "; ".join(f"{k} = {format_value(v)}" for k, v in settings.items())


def _data(check: Mapping[str, Any]) -> Mapping[str, Any]:
    d = check.get("data")
    return d if isinstance(d, Mapping) else {}


def _first(data: Mapping[str, Any], *keys: str) -> Any:
    for k in keys:
        if data.get(k) is not None:
            return data[k]
    return None


# ----------------------------------------------------------------------------- Δ and steps


def delta_threshold(data: Mapping[str, Any]) -> np.ndarray | None:
    """The threshold Δ (5×5) a check's data carries, or ``None``.

    Looks for a key naming a Δ threshold (``delta_threshold``, ``threshold_delta``, any key
    with both "delta" and "threshold", then ``min_delta``, ``min_delta_at_eps_2lam2``); a
    value may be a scalar, 5 diagonal entries, a 5×5 matrix or one 5×5 matrix per agent
    (then a Δ that dominates every agent's threshold is returned).
    """
    keys = [k for k in data if "delta" in k.lower() and "threshold" in k.lower()]
    keys += ["min_delta", "min_delta_at_eps_2lam2"]
    for k in keys:
        v = data.get(k)
        if v is None or isinstance(v, bool | str | Mapping):
            continue
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            continue
        if not np.all(np.isfinite(a)):
            continue
        if a.ndim == 0:
            return float(a) * np.eye(5)
        if a.shape == (5,):
            return np.diag(a)
        if a.shape == (5, 5):
            return 0.5 * (a + a.T)
        if a.ndim == 3 and a.shape[1:] == (5, 5):
            sym = 0.5 * (a + np.swapaxes(a, 1, 2))
            off = sym - np.einsum("nii->ni", sym)[:, :, None] * np.eye(5)
            if np.all(off == 0):
                return np.diag(np.einsum("nii->ni", sym).max(axis=0))
            lam = np.linalg.eigvalsh(sym)[:, -1].max()
            total = sym.sum(axis=0)  # PSD terms: the sum dominates each one
            return lam * np.eye(5) if 5 * lam <= np.trace(total) else total
    return None


def _suggest_delta(threshold: np.ndarray) -> Any:
    """Δ a little above the threshold, rounded up, written compactly (PSD-dominates it)."""
    t = np.asarray(threshold, dtype=float)
    off = t - np.diag(np.diag(t))
    if np.all(np.abs(off) <= 1e-12 * max(float(np.abs(t).max()), 1e-300)):
        return compact(np.diag([round_up(DELTA_SAFETY * max(x, 0.0)) for x in np.diag(t)]))
    lam = float(np.linalg.eigvalsh(t)[-1])
    m = DELTA_SAFETY * t + 0.01 * lam * np.eye(5)
    return [[float(f"{x:.4g}") for x in row] for row in m]


def _largest_B(gains: Mapping[str, Any]) -> Any:
    groups = gains.get("B") or []
    best: Any = 0.0
    size = -1.0
    for g in groups:
        v = g.get("value") if isinstance(g, Mapping) else g
        s = float(np.max(np.abs(np.asarray(v, dtype=float))))
        if s > size:
            best, size = v, s
    return best


POSITION_REACH = 2.0
"""Trace positions farther than this × the formation's extent are a divergence, not a state."""


def _positions(ctx: AdviceContext) -> np.ndarray:
    """Positions the step bound is taken over: the formation's, and the trace's near them."""
    fp = np.asarray(ctx.gains.get("formation_points") or np.zeros((0, 2)), dtype=float)
    fp = fp.reshape(-1, 2)
    if ctx.positions is None:
        return fp
    p = np.asarray(ctx.positions, dtype=float).reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1)]
    if fp.size:
        reach = POSITION_REACH * float(np.max(np.linalg.norm(fp, axis=1))) + 1.0
        p = p[np.linalg.norm(p, axis=1) <= reach]
    return np.concatenate([fp, p], axis=0)


def _step_for(delta: Any, ctx: AdviceContext) -> tuple[float, float]:
    """(largest stable RK4 step with ``delta``, suggested max_step): the damping term's bound
    and, when the result has one, the simulator's own prediction (``sim.step``)."""
    h = rk4_stable_step(_largest_B(ctx.gains), delta, _positions(ctx), ctx.gains)
    sim = _data(ctx.checks.get("sim.step") or {})
    hs = sim.get("stable_step")
    if isinstance(hs, int | float) and not isinstance(hs, bool) and 0 < hs < h:
        h = float(hs)
    return h, nice_floor(STEP_SAFETY * h) if math.isfinite(h) else math.inf


def _delta_settings(ctx: AdviceContext, threshold: np.ndarray) -> tuple[dict[str, Any], str]:
    delta = _suggest_delta(threshold)
    settings: dict[str, Any] = {"gains.Delta": delta}
    note = ""
    cur = ctx.gains.get("max_step")
    if _positions(ctx).size and cur is not None:
        h, step = _step_for(delta, ctx)
        if math.isfinite(h) and float(cur) > STEP_SAFETY * h:
            settings["sim.max_step"] = step
            note = (
                f" (with that Δ the damping of law (16) is stiff: RK4 is stable only for "
                f"max_step <= {_f(h, 's')} at the positions of this run)"
            )
    return settings, note


def _borrow_delta(ctx: AdviceContext) -> np.ndarray | None:
    for cid, c in ctx.checks.items():
        if cid.startswith("gains.psi_decrease") or "threshold" in " ".join(_data(c)):
            t = delta_threshold(_data(c))
            if t is not None:
                return t
    return None


def _gamma_identity(ctx: AdviceContext) -> dict[str, Any]:
    nu = ctx.gains.get("nu")
    return {} if nu is None else {"gains.Gamma": [float(f"{1.0 + float(nu):.12g}")] * 5}


# ----------------------------------------------------------------------------- rules


def _psi_decrease_gain(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    d = _data(c)
    est = ctx.gains.get("estimator") or {}
    if c.get("status") == "inconclusive" and float(est.get("gamma") or 0.0) != 0.0:
        return (
            "The Ψ-decrease condition (19) is derived for the estimator (17) without forgetting; "
            f"this gain set has estimator.gamma = {_f(est['gamma'])}.",
            {"estimator.gamma": 0.0},
            "",
        )
    t = delta_threshold(d)
    if t is None:
        g = _gamma_identity(ctx)
        return (
            "The cross terms of dΨ/dt (19) are not dominated: Ψ can increase, so the gains give no "
            "stability guarantee.",
            g,
            "" if g else "raise gains.Delta until gains.psi_decrease passes",
        )
    settings, note = _delta_settings(ctx, t)
    excess = _first(_first(d, "counterexample") or {}, "recomputed_excess")
    where = f" (at a constructed state dΨ/dt exceeds the bound by {_f(excess)})" if excess else ""
    return (
        "The cross terms of dΨ/dt (19) are not dominated with this Δ: Ψ can increase"
        f"{where}; the threshold Δ is {format_value(compact(t), 3)}{note}.",
        settings,
        "",
    )


def _psi_decrease_sim(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    d = _data(c)
    iv = d.get("interval")
    rise = d.get("rise")
    when = (
        f" over t ∈ [{_f(iv[0], digits=4)}, {_f(iv[1], digits=4)}] s"
        if isinstance(iv, Sequence) and len(iv) == 2
        else ""
    )
    problem = (
        f"Ψ rises by {_f(rise)}{when} while the reference is constant, so the Lyapunov "
        "argument of (19) does not hold along this run."
    )
    t = _borrow_delta(ctx)
    if t is not None:
        settings, note = _delta_settings(ctx, t)
        return problem[:-1] + f"; use the threshold Δ of gains.psi_decrease{note}.", settings, ""
    g = _gamma_identity(ctx)
    return problem, g, "" if g else "raise gains.Delta until gains.psi_decrease passes"


def _audit_delta0(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    problem = (
        "The paper's claim that Ψ decreases with Δ_i = 0 is refuted and this gain set relies on "
        "it (Δ = 0 with Γ ≠ (1+ν)I)."
    )
    t = _borrow_delta(ctx)
    if t is not None:
        settings, note = _delta_settings(ctx, t)
        g = _gamma_identity(ctx)
        alt = f" — or instead {_kv(g)}, which cancels the cross term" if g else ""
        return problem[:-1] + f"{note}.", settings, _kv(settings) + alt
    g = _gamma_identity(ctx)
    return problem, g, _kv(g) + " (cancels the cross term), or a positive gains.Delta"


def _audit_generic(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    ob = _data(c).get("obligation") or {}
    claim = ob.get("claim") or c.get("title", "")
    cid = str(c.get("id", ""))
    if cid.startswith("audit.eq19.gamma") or cid.startswith("audit.eq17.bias"):
        return f"Refuted claim relied on: {claim}.", {"estimator.gamma": 0.0}, ""
    return (
        f"A claim of the paper this gain set relies on did not hold: {claim}.",
        {},
        "change the gains so that the claim is not relied on (see the check's detail)",
    )


def _tracking(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    d = _data(c)
    est = ctx.gains.get("estimator") or {}
    kind = est.get("kind")
    evals = [e for e in d.get("evaluations") or [] if isinstance(e, Mapping)]
    rel = [float(e["rel"]) for e in evals if isinstance(e.get("rel"), int | float)]
    worst = max(rel) if rel else None
    tol = d.get("tol")
    size = (
        f" by {100 * worst:.3g}% of the formation size a1 + a2 (tolerance {100 * float(tol):.3g}%)"
        if worst is not None and math.isfinite(worst) and tol is not None
        else ""
    )
    problem = f"The moment estimates lag the moving reference{size}."
    if kind == "ramp":
        alpha = float(est.get("alpha") or 1.0)
        return (
            problem[:-1] + "; the ramp estimator's parabola error falls as 1/α².",
            {"estimator.alpha": round_up(2.0 * alpha, 2)},
            "",
        )
    if kind == "pi" and float(est.get("gamma") or 0.0) > 0:
        return (
            problem[:-1] + "; the forgetting factor biases every estimate.",
            {"estimator.gamma": 0.0},
            "or estimator.kind = 'ramp' for a moving reference",
        )
    return (
        problem[:-1] + f"; the {kind or 'current'} estimator does not track ramps "
        "(the ramp estimator (14) has zero steady error on them).",
        {"estimator.kind": "ramp", "estimator.alpha": 1.0},
        "",
    )


def _chattering(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    av = ctx.gains.get("avoidance") or {}
    ch = _data(c).get("chattering") or []
    who = f"{len(ch)} agent(s)" if isinstance(ch, Sequence) and ch else "Some agents"
    hr = float(av.get("hysteresis_r") or 0.0)
    hd = float(av.get("hysteresis_deg") or 0.0)
    return (
        f"{who} switch avoidance mode many times in a short window: they slide along a shell "
        "boundary (Zeno-like) instead of committing to a manoeuvre.",
        {
            "avoidance.hysteresis_r": round_up(max(0.25, 2.0 * hr), 2),
            "avoidance.hysteresis_deg": round_up(max(20.0, 2.0 * hd), 2),
        },
        "",
    )


def _when(d: Mapping[str, Any]) -> str:
    t = _first(d, "t_min", "time", "t", "collision_t", "t_collision")
    if isinstance(t, int | float) and math.isfinite(t):
        return f" at t = {_f(t, 's', 4)}"
    ts = _first(d, "collision_times", "times")
    if isinstance(ts, Sequence) and ts and isinstance(ts[0], int | float):
        return f" at t = {_f(ts[0], 's', 4)}" + (
            f" (and {len(ts) - 1} more)" if len(ts) > 1 else ""
        )
    return ""


def _collision(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    av = ctx.gains.get("avoidance")
    m = c.get("margin")
    sr = (av or {}).get("safety_radius", 0.0)
    gap = f" {_f(float(m) + float(sr), 'm')} apart (safety radius {_f(sr, 'm')})" if isinstance(
        m, int | float) else " too close"  # fmt: skip
    problem = f"Two agents came{gap}{_when(_data(c))}."
    if av is None:
        return (
            problem[:-1] + "; without an [avoidance] section agents do not avoid each other.",
            {"avoidance.agents_as_obstacles": True},
            "add an [avoidance] section with agents_as_obstacles = true",
        )
    if not av.get("agents_as_obstacles", True):
        return (
            problem[:-1] + "; agents do not treat each other as obstacles.",
            {"avoidance.agents_as_obstacles": True},
            "",
        )
    return (
        problem[:-1] + "; braking is too weak to stop them in time.",
        {"avoidance.k_brake": round_up(2.0 * float(av.get("k_brake", 1.0)), 2)},
        "",
    )


def _clearance(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    av = ctx.gains.get("avoidance") or {}
    m = c.get("margin")
    sr = float(av.get("safety_radius", 0.0))
    gap = (
        f" within {_f(float(m) + sr, 'm')} of an obstacle (safety radius {_f(sr, 'm')})"
        if isinstance(m, int | float)
        else " too close to an obstacle"
    )
    settings: dict[str, Any] = {}
    if av:
        settings["avoidance.k_brake"] = round_up(2.0 * float(av.get("k_brake", 1.0)), 2)
        settings["avoidance.r_s"] = round_up(1.25 * float(av.get("r_s", 1.0)), 2)
    return (
        f"An agent came{gap}{_when(_data(c))}; it is not braked early enough.",
        settings,
        "" if settings else "add an [avoidance] section",
    )


def _finite(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    detail = str(c.get("detail", ""))
    if "event-budget" in detail:
        return _chattering(c, ctx)
    cur = ctx.gains.get("max_step")
    problem = f"The simulation diverged (non-finite state): {detail.split(': ', 1)[-1]}"
    problem = problem.rstrip(".") + "."
    if cur is None:
        return problem, {}, "halve sim.max_step and rerun"
    delta_groups = ctx.gains.get("Delta") or []
    delta = max(
        (g.get("value") for g in delta_groups if isinstance(g, Mapping)),
        key=lambda v: float(np.max(np.abs(np.asarray(v, dtype=float)))),
        default=0.0,
    )
    h, step = _step_for(delta, ctx)
    if math.isfinite(h) and float(cur) > STEP_SAFETY * h:
        return (
            problem[:-1] + f"; RK4 is stable only for max_step <= {_f(h, 's')} here (the "
            f"damping of law (16) and the simulator's stiffness bound; max_step = {_f(cur, 's')}).",
            {"sim.max_step": step},
            "",
        )
    return (
        problem[:-1] + f"; max_step = {_f(cur, 's')} is already within the damping term's RK4 "
        "limit, so the stiffness is elsewhere (braking and gyroscopic forces grow as k/d).",
        {"sim.max_step": nice_floor(float(cur) / 4)},
        "",
    )


GAMMA_BOOST = 4.0
"""Suggested factor on the Γ weights of the shape components that miss the target."""


def _boost_gamma(gamma: Any, components: Sequence[int]) -> Any:
    """``S Γ S`` with ``S = diag(s)``, ``s = √GAMMA_BOOST`` on ``components`` (stays PD)."""
    g = np.asarray(gamma, dtype=float)
    m = g * np.eye(5) if g.ndim == 0 else (np.diag(g) if g.ndim == 1 else g)
    sc = np.ones(5)
    sc[list(components)] = math.sqrt(GAMMA_BOOST)
    out = compact(sc[:, None] * m * sc[None, :])
    return out if not isinstance(out, list) else json_round(out)


def json_round(v: Any) -> Any:
    """Values to 4 significant digits (a gain an engineer would type)."""
    if isinstance(v, list):
        return [json_round(x) for x in v]
    return float(f"{float(v):.4g}")


ILL_CONDITIONED = 100.0
"""``sim.moment-conditioning`` condition number above which a missed shape is blamed on the raw
moments' conditioning rather than on weak Γ weights (about 4 m from the origin: 56 at
(3, 3) m, 152 at (5, 5) m, 1736 at (17, 17) m)."""


def _final_target(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    g = ctx.gains
    t_end = g.get("t_end")
    last = g.get("last_waypoint_t")
    if c.get("status") == "inconclusive" and t_end is not None and last is not None:
        return (
            f"The run ends {_f(float(t_end) - float(last), 's')} after the reference stops, too "
            "soon to judge whether the formation is reached.",
            {"sim.t_end": round_up(float(last) + max(10.0, 0.5 * float(last)), 2)},
            "",
        )
    d = _data(c)
    err = d.get("errors") if isinstance(d.get("errors"), Mapping) else {}
    tol = d.get("tolerances") if isinstance(d.get("tolerances"), Mapping) else {}
    assert isinstance(err, Mapping) and isinstance(tol, Mapping)

    def over(e: str, t: str) -> bool:
        x, y = err.get(e), tol.get(t)
        return isinstance(x, int | float) and isinstance(y, int | float) and x > y

    comps: list[int] = []
    missed: list[str] = []
    if over("center_m", "center_m"):
        comps += [0, 1]
        missed.append(
            f"centre {_f(err['center_m'], 'm')} off (tolerance {_f(tol['center_m'], 'm')})"
        )
    for k in ("a1", "a2"):
        if over(f"{k}_rel", "axes_rtol"):
            missed.append(f"{k} {100 * float(err[f'{k}_rel']):.3g}% off")
    if any(m.startswith(("a1", "a2")) for m in missed) or over("theta_rad", "theta_rad"):
        comps += [2, 3, 4]
        if over("theta_rad", "theta_rad"):
            missed.append(f"θ {_f(err['theta_rad'], 'rad')} off")
    gamma = g.get("Gamma")
    cond = _data(ctx.checks.get("sim.moment-conditioning") or {}).get("condition_number")
    if 2 in comps and isinstance(cond, int | float) and cond > ILL_CONDITIONED:
        return (
            f"The swarm settles away from the target formation ({'; '.join(missed)}). At the "
            f"final centre the raw moments are ill-conditioned (condition number {cond:.3g}, "
            "1 at the origin): a covariance error is traded for a small centre error, so the "
            "shape converges slowly, and neither stronger second-moment weights of Γ nor "
            "weights on the centre and covariance errors (Γ = TᵀWT) speed it up enough once "
            "Ψ-decrease is certified (the Δ they need damps that motion).",
            {},
            "a target centre nearer the origin, or a much longer sim.t_end; `hyswarm tune` "
            "prints the slow shape mode's time constant and sweeps Γ",
        )
    if comps and gamma is not None:
        which = "centre" if comps == [0, 1] else ("shape" if comps == [2, 3, 4] else "all")
        return (
            f"The swarm settles away from the target formation ({'; '.join(missed)}): the "
            f"potential's {which} weights are too small for the gradient to pull it there.",
            {"gains.Gamma": _boost_gamma(gamma, comps)},
            "",
        )
    settings = {}
    if t_end is not None:
        settings["sim.t_end"] = round_up(1.5 * float(t_end), 2)
    return (
        f"The swarm does not reach the target formation: {c.get('detail', '')}".rstrip(".") + ".",
        settings,
        (_kv(settings) + " to give it time, or raise gains.Gamma on the lagging components")
        if settings
        else "raise gains.Gamma on the lagging components",
    )


def _connectivity(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    g = ctx.gains
    problem = f"The communication graph is disconnected: {c.get('detail', '')}".rstrip(".") + "."
    if g.get("topology") == "radius" and g.get("radius") is not None:
        return problem, {"network.radius": round_up(1.5 * float(g["radius"]), 2)}, ""
    return problem, {}, "add edges joining the components (network.edges), or a connected topology"


def _perturbed(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    runs = _data(c).get("runs") or []
    failing: dict[str, tuple[int, Mapping[str, Any]]] = {}
    for r in runs:
        if not isinstance(r, Mapping):
            continue
        for row in r.get("checks") or []:
            if isinstance(row, Sequence) and len(row) >= 4 and row[1] == "fail":
                failing.setdefault(
                    str(row[0]),
                    (int(r.get("seed", 0)), {"id": row[0], "status": row[1], "margin": row[2],
                                             "detail": row[3], "data": {}}),
                )  # fmt: skip
    if not failing:
        return f"From perturbed starts: {c.get('detail', '')}", {}, "see the perturbed runs"
    settings: dict[str, Any] = {}
    for cid, (_, sub) in failing.items():
        main = ctx.checks.get(cid)  # the same check on the nominal run carries its data
        if main is not None and main.get("status") == "fail" and _data(main):
            sub = main
        rule = _rule_for(cid)
        if rule is not None and rule is not _perturbed:
            settings.update(rule(sub, ctx)[1])
    names = ", ".join(f"{cid} (seed {seed})" for cid, (seed, _) in failing.items())
    return f"From perturbed initial conditions these checks fail: {names}.", settings, ""


def _cqlf(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    av = ctx.gains.get("avoidance") or {}
    problem = (
        "No common quadratic Lyapunov function was found for the linearised N/TLB/TRB loops "
        "(21): switching between avoidance modes may be unstable near the target formation."
    )
    if not av:
        return problem, {}, "check the [avoidance] gains"
    return (
        problem[:-1] + "; more braking damps every avoidance mode.",
        {"avoidance.k_brake": round_up(2.0 * float(av.get("k_brake", 1.0)), 2)},
        "",
    )


def _deployed_run(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    dep = ctx.gains.get("deployment") or {}
    lossy = {k: 0.0 for k in ("comm_delay", "packet_loss") if _nonzero(dep.get(k))}
    problem = (
        f"The deployed loop ({'; '.join(f'{k} = {format_value(dep[k])}' for k in lossy) or 'as configured'}) "
        f"does not behave like the idealised one: {c.get('detail', '')}".rstrip(".")
        + "."
    )
    if lossy:
        return (
            problem[:-1] + "; delayed or lost messages make the estimates' sum drift, so the "
            "mean no longer tracks f (17).",
            {f"deployment.{k}": v for k, v in lossy.items()},
            _kv({f"deployment.{k}": v for k, v in lossy.items()})
            + " (synchronous, reliable messages), or estimator.gamma > 0 to forget the drift",
        )
    return problem, {}, "reduce deployment.control_period and the delays, then re-validate"


def _nonzero(v: Any) -> bool:
    if isinstance(v, Sequence) and not isinstance(v, str):
        return any(_nonzero(x) for x in v)
    return isinstance(v, int | float) and not isinstance(v, bool) and v != 0


SWEEP_FRACTION = 0.25
"""Suggested ``max_step``: the distance an agent covers in one step at most this × the safety radius."""


def _shell_guards(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    d = _data(c)
    cur = ctx.gains.get("max_step")
    av = ctx.gains.get("avoidance") or {}
    sweep = d.get("sweep_m")
    n = d.get("count")
    problem = (
        f"{n if isinstance(n, int) else 'Some'} detection-shell entries happen inside one "
        "integration step without a mode switch: the run does not simulate the automaton "
        "faithfully, so its pass/fail says little."
    )
    scale = float(av.get("safety_radius") or 0.0) or float(av.get("r_s") or 0.0)
    if isinstance(sweep, int | float) and sweep > 0 and cur is not None and scale > 0:
        h = float(cur) * SWEEP_FRACTION * scale / float(sweep)
        return (
            problem[:-1] + f" (an agent moves up to {_f(sweep, 'm')} per step, against a safety "
            f"radius of {_f(scale, 'm')}).",
            {"sim.max_step": nice_floor(min(h, 0.5 * float(cur)))},
            "",
        )
    return problem, {"sim.max_step": nice_floor(float(cur) / 4)} if cur else {}, ""


def _deploy_key(cid: str) -> str:
    if "sample_period" in cid:
        return "deployment.control_period"
    if "actuation_delay" in cid:
        return "deployment.actuation_delay"
    return "deployment.comm_delay"


def _deployment(c: Mapping[str, Any], ctx: AdviceContext) -> tuple[str, dict, str]:
    cid = str(c.get("id", ""))
    key = _deploy_key(cid)
    dep = ctx.gains.get("deployment") or {}
    d = _data(c)
    cur = _first(d, "value", "value_s")
    if cur is None:
        cur = dep.get(key.split(".", 1)[1])
    if isinstance(cur, Sequence) and not isinstance(cur, str) and cur:
        cur = max(float(x) for x in cur)
    m = c.get("margin")
    what = key.split(".", 1)[1].replace("_", " ")
    limit = _first(d, "bound", "bound_s", "limit", "limit_s", "max", "max_s")
    if limit is None and isinstance(cur, int | float) and isinstance(m, int | float):
        limit = float(cur) + float(m)
    if isinstance(limit, int | float) and limit > 0:
        return (
            f"The {what} ({_f(cur, 's')}) exceeds what these gains tolerate ({_f(limit, 's')}).",
            {key: nice_floor(0.8 * float(limit))},
            "",
        )
    return (
        f"The {what} is not tolerated by these gains: {c.get('detail', '')}".rstrip(".") + ".",
        {},
        "reduce it, or lower the gains (slower closed loop)",
    )


RULES: dict[str, Rule] = {
    "gains.psi_decrease": _psi_decrease_gain,
    "sim.psi-decrease": _psi_decrease_sim,
    "audit.eq19.delta0": _audit_delta0,
    "audit.": _audit_generic,
    "estimator.tracking": _tracking,
    "sim.chattering": _chattering,
    "sim.collision": _collision,
    "sim.clearance": _clearance,
    "sim.finite": _finite,
    "sim.shell-guards": _shell_guards,
    "avoidance.cqlf": _cqlf,
    "deployment.sim.": _deployed_run,
    "deployment.sim.collision": _collision,
    "deployment.sim.clearance": _clearance,
    "sim.final-xi": _final_target,
    "sim.target": _final_target,
    "sim.connectivity": _connectivity,
    "graph.": _connectivity,
    "perturbed.": _perturbed,
}
"""Advice rules by check-id prefix (the longest matching prefix wins)."""

CONTAINS_RULES: dict[str, Rule] = {
    "sample_period": _deployment,
    "actuation_delay": _deployment,
    "comm_delay": _deployment,
}
"""Advice rules for ids that contain a word (the deployment margins, in seconds)."""


def _rule_for(cid: str) -> Rule | None:
    for word, rule in CONTAINS_RULES.items():
        if word in cid:
            return rule
    best = None
    for prefix in sorted(RULES, key=len, reverse=True):
        if cid == prefix or cid.startswith(prefix):
            best = RULES[prefix]
            break
    return best


def advise(check: Mapping[str, Any], ctx: AdviceContext | None = None) -> Advice:
    """The advice for one check (see the module docstring); never raises on odd data."""
    ctx = ctx or AdviceContext()
    cid = str(check.get("id", ""))
    status = str(check.get("status", ""))
    rule = _rule_for(cid)
    problem, change = "", ""
    settings: dict[str, Any] = {}
    if rule is not None:
        try:
            problem, settings, change = rule(check, ctx)
        except (TypeError, ValueError, KeyError, IndexError, AttributeError, np.linalg.LinAlgError):
            problem, settings, change = "", {}, ""  # malformed data: fall back to the detail
    if not problem:
        detail = str(check.get("detail", "")).strip()
        problem = f"{check.get('title', cid)}: {detail}" if detail else str(check.get("title", cid))
        problem = problem.rstrip(".") + "."
    if not change:
        change = _kv(settings) if settings else "no automatic change is known for this check"
    return Advice(cid, status, problem, change, dict(settings))


def advise_all(
    checks: Sequence[Mapping[str, Any]], ctx: AdviceContext | None = None
) -> list[Advice]:
    """Advice for every failing, then every inconclusive check, in check order."""
    ctx = ctx or AdviceContext()
    if not ctx.checks:
        ctx.checks = {str(c.get("id")): c for c in checks}
    out = [advise(c, ctx) for c in checks if c.get("status") == "fail"]
    out += [advise(c, ctx) for c in checks if c.get("status") == "inconclusive"]
    return out
