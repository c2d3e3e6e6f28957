r"""``hyswarm tune CONFIG --out NEW.toml``: a gain set that passes ``validate``, or the reason none can.

Five stages, each reported as it runs:

1. **Blockers** (no search).  Checks no gain of the family (Δ, Γ, ν, the avoidance gains,
   ``sim.max_step``) can change: a disconnected network (``graph.initial``: the estimator
   error is not damped, so (19) cannot hold), an unrealisable reference
   (``reference.realisable``), an estimator whose Ψ-decrease condition is not derived
   (``estimator.kind = "ramp"`` or ``gamma > 0``: ``gains.psi_decrease`` is inconclusive for
   every gain), a non-zero ``sum w(0)`` (``estimator.mean_mode``).  Tune says which, exits 1.
2. **Ψ-decrease synthesis** (an SDP, cvxpy + Clarabel).  The per-agent condition of
   :mod:`hyswarm.certificates.gain_condition`,

   .. math:: Q = \begin{bmatrix}2\Delta & -M^T\\ -M & (2(1+\nu)\lambda_2 - \nu\epsilon)I\end{bmatrix}
             \succeq 0,\qquad M = (1+\nu)I - \Gamma,

   built by :func:`~hyswarm.certificates.gain_condition.psi_block_expr`, is affine in
   :math:`(\Delta, \Gamma, \nu, \nu\epsilon)` jointly.  It is imposed at
   :math:`\lambda_2/(1+m)` instead of the certified bound :math:`\lambda_2` (the one
   ``validate`` uses): the certificate survives the algebraic connectivity dropping by the
   factor :math:`1+m` (``margin``, default ``m = 0.25``).  ``--objective min-gain`` (default)
   minimises the gain change measured against the current loop,

   .. math:: J = \frac{\operatorname{tr}(W\Delta)}{c_{ref}} + \frac{\operatorname{tr}(W(\Gamma^+ + \Gamma^-))}{k_{ref}},
             \quad \Gamma = \Gamma_0 + \Gamma^+ - \Gamma^-,\ \Gamma^\pm \succeq 0,

   with :math:`W` the mean of :math:`D\phi(p)D\phi(p)^T` over the corners
   :math:`(\pm R_x, \pm R_y)` of the region the swarm visits (start positions and the
   reference's 2-sigma extent), so that :math:`\operatorname{tr}(W\Delta)` is the added damping
   :math:`\operatorname{tr}(D\phi^T\Delta D\phi)` [1/s] there and
   :math:`\operatorname{tr}(W\Gamma)` the stiffness [1/s²]; :math:`k_{ref} = \operatorname{tr}(W\Gamma_0)/2`
   and :math:`c_{ref} = 2\sqrt{k_{ref}}` (critical damping) make both terms dimensionless.
   Γ stays above half its smallest eigenvalue and ν in [:data:`NU_MIN`, 10³] (ν does not
   enter law (16), only Ψ).  ``--objective max-margin`` then maximises :math:`m` at the
   chosen ν with :math:`J` at most :data:`MAX_MARGIN_COST` times the min-gain optimum.
   ``--fix Delta,Gamma,nu`` holds any of them.  The written Δ is the closed form
   :math:`M^TM/(2c)` at the chosen (Γ, ν) and :math:`\lambda_2/(1+m)` -- the least Δ in the
   Loewner order, which the SDP's Δ can only exceed -- rounded up to 4 significant digits
   (Γ entries within 10⁻³ of 1 + ν are snapped to it: M = 0 there), and re-checked with
   :func:`~hyswarm.certificates.gain_condition.gain_condition` at the written ν, the re-check
   ``validate`` runs; a re-check that does not pass is *inconclusive* (exit 3).
3. **Stable step.**  A large Δ makes the loop stiff (Δ = 1350 on the centre rows puts a
   real eigenvalue near −1350/s; RK4's real stability interval is 2.785/|λ|, so
   ``max_step = 0.01`` diverges).  :func:`stable_step` takes the engine's bound on the
   closed loop's fastest linear rate (:func:`hyswarm.stiffness.rate_bound`, at the start and
   at the start formation moved onto every waypoint) and halves ``sim.max_step`` until
   ``1.25 h`` is within RK4's stable half-disk (1.25: room for the state dependence).  A
   changed step is said.
4. **Validation and the avoidance search.**  The candidate's nominal run comes first
   (validate's own simulation and checks, :func:`_nominal_checks`): if it fails, those checks
   decide (validate would report them) and the rest of validate is not run.  Otherwise the
   candidate is validated (:func:`hyswarm.validate.run`; ``--quick`` shortens it).  If it passes, ``--out`` is
   written (only then) and the TOML diff printed.  If collision, clearance, chattering, the
   simulated Ψ or the perturbed batch fail, :func:`avoidance_search` climbs over ``k_brake``,
   ``r_s``, ``hysteresis_r``, ``hysteresis_deg``, ``alpha_s_deg``, ``k_gyro`` and
   ``max_step`` (first-improvement moves: those aimed at the failing checks, :data:`FIXES`,
   together and then alone, then the rest of :data:`MOVES`; each judged by a simulation of the
   scenario and, once the nominal start passes, by the perturbed starts the validation runs,
   same seeds and horizon, :func:`hyswarm.validate.perturbed_initial_conditions`), within ``--budget`` seconds of
   wall time (default :data:`DEFAULT_BUDGET_S`).  Other failing checks are outside the
   family and are named as the blocker.
5. **Target sweep.**  When ``sim.target-reached`` blocks every variant (as asked, Γ's weak
   weights raised to 1 + ν, Γ held), :func:`target_sweep` runs Γ's second-moment weights at
   :data:`SHAPE_RATIOS` of its centre weight, each with ν and Δ certified, as batched nominal
   runs; a point that reaches the target is tuned on (stages 3-4), else the sweep's rows and
   the slowest shape mode's time constant (:func:`settling_mode`) say why in numbers.

Nothing outside ``gains.Delta``, ``gains.Gamma``, ``gains.nu``, the avoidance gains and
``sim.max_step`` changes (:data:`TUNABLE`; asserted before writing).  Exit status: 0 the new
gain set passes ``validate``; 1 none found (the blocking check is named: a blocker, or the
search tried every move without a pass); 2 bad input; 3 inconclusive (a solver, a re-check or
the final validation was inconclusive, or the search budget ran out).
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from dataclasses import replace as _replace
from pathlib import Path
from typing import Any

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from . import _toml
from .config import Config, config_from_dict, load_config
from .errors import ConfigError
from .solver import RK4_DISK_STABILITY
from .verdict import EXIT_CODES, Check, Result

__all__ = [
    "DEFAULT_BUDGET_S",
    "MOVES",
    "TUNABLE",
    "Synthesis",
    "TuneResult",
    "avoidance_search",
    "blockers",
    "cli_main",
    "settling_mode",
    "stable_step",
    "synthesize",
    "tune",
]

Array = NDArray[np.float64]

TUNABLE = (
    "gains.B",
    "gains.Delta",
    "gains.Gamma",
    "gains.nu",
    "gains.P",
    "avoidance.k_gyro",
    "avoidance.k_brake",
    "avoidance.r_s",
    "avoidance.alpha_s_deg",
    "avoidance.hysteresis_r",
    "avoidance.hysteresis_deg",
    "sim.max_step",
)
"""The only keys ``hyswarm tune`` may change."""
FIXABLE = ("Delta", "Gamma", "nu", "B")
"""Gains ``--fix`` can hold (B: the centred families then keep the configured ``gains.B``)."""
DEFAULT_MARGIN = 0.25
"""λ2 robustness of the synthesised certificate: it holds with λ2 / (1 + margin)."""
MAX_MARGIN_COST = 4.0
"""``max-margin``: the gain change may be this many times the min-gain optimum."""
DEFAULT_BUDGET_S = 600.0
"""Wall-time budget of the avoidance search, seconds (counted from the search's start; a
validation already started is finished)."""
NU_MIN = 0.1
"""Smallest ν the synthesis picks: (19) guarantees the estimator decay ν ε |e|², which
vanishes with ν (and so does the re-checked margin)."""
RK4_SAFETY = 1.25
"""The step must keep ``RK4_SAFETY * h * rho`` inside RK4's stability half-disk."""
MIN_STEP = 1e-4
"""Below this step tune gives up on the step (the loop is too stiff to simulate)."""

AVOIDANCE_CHECKS = ("sim.collision", "sim.clearance", "sim.chattering", "perturbed.batch",
                    "sim.psi-decrease", "sim.finite", "sim.shell-guards")  # fmt: skip
"""Failing checks the avoidance/step search may fix."""
BLOCK_HINTS = {
    "sim.target-reached": "; what would change it is outside the gains: a longer sim.t_end or a "
    "target nearer the origin (raw moments are ill-conditioned far from it: "
    "sim.moment-conditioning)",
    "estimator.tracking": "; the check predicts the estimation error from the agents' moment "
    "rates on the simulated run, so a velocity spread across agents at the end of a ramp raises "
    "it: more velocity damping (gains.B; the damping ladder above, when a swept point was tuned "
    "on) lowers the spread, otherwise a slower reference, a better-connected network or another "
    "estimator.kind",
}
"""What to change when a check outside the tuned family blocks."""
RUN_DERIVED = ("estimator.tracking", "sim.target-reached", "sim.final-xi", "sim.connectivity")
"""Checks computed from the simulated motion: not blockers while the run itself stops."""
GAIN_CHECKS = ("gains.psi_decrease", "audit.eq19.delta0")
"""Failing checks the Ψ-decrease synthesis fixes."""

MOVES: tuple[tuple[str, str, float], ...] = (
    ("k_brake", "times", 2.0),
    ("hysteresis_deg", "atleast", 20.0),
    ("hysteresis_r", "atleast", 0.25),
    ("r_s", "times", 1.25),
    ("max_step", "times", 0.5),
    ("k_gyro", "times", 0.5),
    ("alpha_s_deg", "times", 1.5),
    ("k_brake", "times", 4.0),
    ("k_gyro", "times", 2.0),
    ("r_s", "times", 1.5),
)
"""Search moves, tried in this order from the current best: ``times`` multiplies the value,
``atleast`` raises it to at least the number (and then doubles it if it already was)."""
MOVE_KEYS = tuple(dict.fromkeys(mv[0] for mv in MOVES))
FIXES: dict[str, tuple[tuple[str, str, float], ...]] = {
    "sim.chattering": (("hysteresis_deg", "atleast", 20.0), ("hysteresis_r", "atleast", 0.25)),
    "sim.shell-guards": (("max_step", "times", 0.5), ("hysteresis_r", "atleast", 0.25),
                         ("alpha_s_deg", "times", 1.5)),
    "sim.psi-decrease": (("max_step", "times", 0.5),),
    "sim.finite": (("max_step", "times", 0.5), ("k_gyro", "times", 0.5)),
    "sim.collision": (("alpha_s_deg", "times", 1.5), ("k_brake", "times", 2.0),
                      ("r_s", "times", 1.25)),
    "sim.clearance": (("k_brake", "times", 2.0), ("r_s", "times", 1.25)),
}
"""The moves aimed at each failing check (the hysteresis regularises chattering; a shell entered
and left within one step needs a shorter step; a wider shell, braking and a longer shell keep
agents apart: on ``sims/paper_fig4_7.toml`` the fast formation's collisions are agents that
converge side by side, both in mode N at 0.5 m/s closing speed, outside each other's 40-degree
shell until 1 cm apart -- widened to 90 degrees, 0 of 16 perturbed starts collide, and braking
harder, k_brake 1 -> 3, lets agents creep into the obstacle).
From the current best the search first tries all of them at once for every check it fails
(one run instead of one per move), then each alone, then the rest of :data:`MOVES`."""


# ----------------------------------------------------------------------------- stage 1


def _fail_check(id: str, detail: str) -> Check:
    return Check(id, id, "fail", None, detail)


def blockers(config: Config, certs: Sequence[Check]) -> list[tuple[str, str]]:
    """``[(check id, why no gain of the family can pass)]`` from the config and its certificates."""
    from .validate.checks import graph_check, initial_laplacian

    out: list[tuple[str, str]] = []
    g = graph_check(config, initial_laplacian(config))
    if g.status == "fail":
        out.append(("graph.initial", f"{g.detail}; (19) needs lambda2 > 0, which no gain changes"))
    by = {c.id: c for c in certs}
    for c in certs:
        if c.id.startswith("reference.realisable") and c.status == "fail":
            out.append((c.id, f"{c.detail}: the reference is not a formation any gain can reach"))
    mm = by.get("estimator.mean_mode")
    if mm is not None and mm.status == "fail":
        out.append(("estimator.mean_mode", f"{mm.detail}; set estimator.w0 with zero sum"))
    est = config.estimator
    if est.kind == "ramp":
        out.append(("gains.psi_decrease", "(19) is derived for estimators (17)/(13), not the "
                    "ramp estimator (14): inconclusive for every gain"))  # fmt: skip
    elif est.kind == "pi" and est.gamma != 0.0:
        out.append(("gains.psi_decrease", f"estimator.gamma = {est.gamma:g} > 0: (19) is derived "
                    "for gamma = 0, inconclusive for every gain"))  # fmt: skip
    psi = by.get("gains.psi_decrease")
    if psi is not None and not out and float(psi.data.get("lam2_lower", 0.0) or 0.0) <= 0:
        out.append(("gains.psi_decrease", "no positive lambda2 bound: the estimator error is "
                    "not damped, so no gain satisfies (19)"))  # fmt: skip
    return out


# ----------------------------------------------------------------------------- stage 2


@dataclass(frozen=True)
class Synthesis:
    """A synthesised gain set: Δ, Γ (5×5), ν, the λ2 margin, the cost and the re-check."""

    Delta: Array
    Gamma: Array
    nu: float
    margin: float
    cost: float
    lam2: float
    recheck: Any
    """:class:`~hyswarm.certificates.gain_condition.GainResult` at the written (rounded) values."""
    status: str
    detail: str


def region_weights(config: Config) -> tuple[Array, float, float]:
    """``(W, R_x, R_y)``: mean of Dφ Dφᵀ over the corners of the region the swarm visits."""
    from .moments import dphi

    p0 = np.asarray(config.swarm.p0, dtype=float)
    ext = np.abs(p0).max(axis=0)
    for w in config.reference.waypoints:
        s = 2.0 * math.sqrt(max(w.a1, w.a2, 0.0))
        ext = np.maximum(ext, np.abs(np.asarray(w.mu)) + s)
    rx, ry = float(ext[0]), float(ext[1])
    corners = np.array([[rx, ry], [rx, -ry], [-rx, ry], [-rx, -ry]])
    d = dphi(corners)  # (4, 5, 2)
    return np.einsum("kij,klj->il", d, d) / 4.0, rx, ry


def _round_up(x: Array, digits: int = 4) -> Array:
    out = np.zeros_like(x)
    nz = x > 0
    e = np.floor(np.log10(x[nz])) - (digits - 1)
    out[nz] = np.ceil(x[nz] / 10.0**e) * 10.0**e
    return out


def _round(x: Array, digits: int = 6) -> Array:
    return np.array([float(f"{v:.{digits}g}") for v in np.ravel(x)]).reshape(np.shape(x))


def synthesize(
    config: Config,
    lam2: float,
    *,
    objective: str = "min-gain",
    fix: Sequence[str] = (),
    margin: float = DEFAULT_MARGIN,
) -> Synthesis:
    """Stage 2 of the module docstring: Δ (and Γ, ν unless fixed) satisfying (19) with a margin."""
    from .certificates._sdp import EPS, solve, sym
    from .certificates.gain_condition import NU_MAX, gain_condition, psi_block_expr

    g = config.gains
    G0 = sym(g.Gamma)
    D0 = sym(np.asarray(g.Delta)[0])
    diag = bool(np.allclose(G0, np.diag(np.diag(G0)), rtol=0, atol=0)) and bool(
        np.allclose(D0, np.diag(np.diag(D0)), rtol=0, atol=0)
    )
    W, _, _ = region_weights(config)
    k_ref = max(float(np.trace(W @ G0)) / 2.0, 1e-12)
    c_ref = 2.0 * math.sqrt(k_ref)
    gmin = 0.5 * float(np.linalg.eigvalsh(G0)[0])

    def mat() -> Any:
        return cp.diag(cp.Variable(5, nonneg=True)) if diag else cp.Variable((5, 5), PSD=True)

    def problem(nu_fixed: float | None, s_var: bool, cost_cap: float | None) -> tuple[Any, ...]:
        Dv: Any = D0 if "Delta" in fix else mat()
        if "Gamma" in fix:
            Gv: Any = G0
            gp = gm = None
        else:
            gp, gm = mat(), mat()
            Gv = G0 + gp - gm
        nuv: Any = (float(g.nu) if "nu" in fix else None) if nu_fixed is None else nu_fixed
        nu_var = None
        if nuv is None:
            nu_var = cp.Variable()
            nuv = nu_var
        eta = cp.Variable()
        s: Any = cp.Variable() if s_var else 1.0 / (1.0 + margin)
        # lam2 * s is affine in s at fixed nu (max-margin fixes nu), so Q stays an LMI
        q = psi_block_expr(Dv, Gv, nuv, lam2 * s, eta)
        cons: list[Any] = [eta >= EPS * nuv]
        if s_var:
            cons += [s >= 1e-3, s <= 1.0]
        cons.append(0.5 * (q + q.T) >> 0)
        if nu_var is not None:
            cons += [nu_var >= NU_MIN, nu_var <= NU_MAX]
        if gp is not None:
            cons.append(Gv >> gmin * np.eye(5))
        cost: Any = 0.0
        if not isinstance(Dv, np.ndarray):
            cost = cost + cp.trace(W @ Dv) / c_ref
        if gp is not None:
            cost = cost + cp.trace(W @ (gp + gm)) / k_ref
        if cost_cap is not None:
            cons.append(cost <= cost_cap)
        obj = cp.Minimize(s) if s_var else cp.Minimize(cost)
        info = solve(cp.Problem(obj, cons))
        return info, Dv, Gv, nuv, s, cost

    info, Dv, Gv, nuv, s, cost = problem(None, False, None)
    if not info.ok:
        return Synthesis(D0, G0, float(g.nu), margin, math.nan, lam2, None, "inconclusive",
                         f"synthesis SDP: solver status {info.status}")  # fmt: skip

    def val(x: Any) -> Any:
        return x if isinstance(x, np.ndarray | float | int) else np.asarray(x.value, dtype=float)

    nu_out = float(val(nuv))
    cost_min = float(val(cost)) if not isinstance(cost, float) else 0.0
    m_out = margin
    if objective == "max-margin":
        cap = MAX_MARGIN_COST * cost_min if cost_min > 0 else None
        info2, _, Gv2, _, s2, cost2 = problem(nu_out, True, cap)
        if info2.ok:
            Gv, cost = Gv2, cost2
            m_out = 1.0 / float(val(s2)) - 1.0
        else:
            return Synthesis(D0, G0, nu_out, margin, cost_min, lam2, None, "inconclusive",
                             f"max-margin SDP: solver status {info2.status}")  # fmt: skip
    G = sym(val(Gv))
    # written values: nu and Gamma to 6 significant digits, Gamma entries within 1e-3
    # (relative) of 1 + nu snapped to it (M = 0 there, an exact structural zero), then Delta
    # from the closed form M^T M / (2c) at the synthesis lambda2 -- the least Delta in the
    # Loewner order for this (Gamma, nu) -- rounded up (which only helps Q)
    if "nu" not in fix:
        nu_out = float(_round(np.array(nu_out)))
    if "Gamma" not in fix:
        G = np.diag(_round(np.diag(G))) if diag else sym(_round(G))
        if diag:
            gd = np.diag(G).copy()
            gd[np.abs(gd - (1 + nu_out)) <= 1e-3 * (1 + nu_out)] = 1 + nu_out
            G = np.diag(gd)
    if "Delta" in fix:
        D = D0
    else:
        M = (1 + nu_out) * np.eye(5) - G
        c_eff = 2 * (1 + nu_out) * lam2 / (1 + m_out) - nu_out * EPS
        D = sym(M.T @ M) / (2 * c_eff)
        if diag:
            D = np.diag(_round_up(np.maximum(np.diag(D), 0.0)))
        else:
            w, v = np.linalg.eigh(D)
            # eigenvalues rounded up, entries kept at full precision: a Delta as ill-conditioned
            # as a centred Gamma makes (T^T W T) loses its small directions to 8-digit entries
            D = sym(v @ np.diag(_round_up(np.maximum(w, 0.0))) @ v.T)
    rc = gain_condition(D, G, lam2, nu=nu_out)
    cost_val = float(val(cost)) if not isinstance(cost, float) else 0.0
    status = "pass" if rc.status == "pass" else "inconclusive"
    detail = (
        f"Q >= {rc.margin:.3g} I at nu = {nu_out:g} (lambda2 >= {lam2:.4g}; synthesised at "
        f"lambda2/{1 + m_out:.3g}), gain change J = {cost_val:.3g}"
        if rc.margin is not None
        else f"re-check {rc.status}"
    )
    return Synthesis(D, G, nu_out, m_out, cost_val, lam2, rc, status, detail)


# ----------------------------------------------------------------------------- stage 3


def _fd_jacobian(model: Any, t: float, y0: Array, hyb: Any) -> Array:
    """Central-difference Jacobian (O(h^2)) of ``model.rhs`` at ``(t, y0)``, hybrid held."""
    shape = y0.shape
    flat = y0.ravel()
    d = flat.size
    jac = np.empty((d, d))
    hs = 1e-6 * np.maximum(1.0, np.abs(flat))
    for k in range(d):
        e = np.zeros(d)
        e[k] = hs[k]
        fp = model.rhs(t, (flat + e).reshape(shape), hyb).ravel()
        fm = model.rhs(t, (flat - e).reshape(shape), hyb).ravel()
        jac[:, k] = (fp - fm) / (2 * hs[k])
    return jac


def stable_step(config: Config) -> tuple[float, float, str]:
    """``(h, rho, why)``: the largest ``sim.max_step / 2^k`` with ``RK4_SAFETY * h`` inside
    the step :func:`hyswarm.stiffness.stable_step` allows on the engine's bound ``rho``
    (:meth:`hyswarm.model.ClosedLoop.fastest_linear_rate`, module docstring)."""
    from . import stiffness
    from .model import ClosedLoop

    model = ClosedLoop.from_configs([config])
    y0 = model.initial_state(np.asarray(config.swarm.p0, dtype=float),
                             np.asarray(config.swarm.v0, dtype=float))  # fmt: skip
    rho = float(model.fastest_linear_rate(y0, model.initial_hybrid(y0))[0])
    hs = float(stiffness.stable_step(rho)) / RK4_SAFETY
    h = float(config.sim.max_step)
    h0 = h
    while h > hs and h >= MIN_STEP:
        h *= 0.5
    if h == h0:
        why = f"max_step = {h0:g} s is RK4-stable: fastest mode |lambda| <= {rho:.4g} /s"
    else:
        why = (f"max_step {h0:g} -> {h:g} s: the fastest closed-loop mode has |lambda| <= "
               f"{rho:.4g} /s (RK4 is stable on the left half-disk h |lambda| <= "
               f"{RK4_DISK_STABILITY:.4g}; {RK4_SAFETY}x room kept)")  # fmt: skip
    return h, rho, why


SETTLE_MAX_AGENTS = 60
""":func:`settling_mode` linearises the whole loop (a dense Jacobian of ``n (4 + 5)`` states):
above this many agents it is not computed."""
MOMENT_MODE_RTOL = 1e-4
"""A closed-loop mode moves the moments when ``|δf|`` exceeds this fraction of the largest
``|δf|`` over all modes (the position null space of ``f``, 2n - 5 directions, gives exact
zeros up to the finite differences' ~1e-8)."""


@dataclass(frozen=True)
class SettleMode:
    """The slowest moment mode of the loop linearised at the final formation (:func:`settling_mode`)."""

    rate: float
    """Decay rate of the slowest mode that moves the moments f, 1/s."""
    t_settle: float
    """When the reference settles (the last waypoint), s."""
    window: float
    """``sim.t_end - t_settle``, s."""
    mu: tuple[float, float]
    """The final centre, m."""

    @property
    def tau(self) -> float:
        """Its time constant, s (``inf`` when the mode does not decay)."""
        return 1.0 / self.rate if self.rate > 0 else math.inf

    @property
    def residual(self) -> float:
        """Fraction of that mode's error at ``t_settle`` left at ``t_end``: ``exp(-window / tau)``."""
        return math.exp(-self.rate * self.window) if self.rate > 0 else 1.0

    def sentence(self) -> str:
        return (f"the loop linearised at the final formation (centre ({self.mu[0]:g}, "
                f"{self.mu[1]:g}) m) has its slowest shape mode at tau = {self.tau:.3g} s, so the "
                f"{self.window:g} s from the last waypoint (t = {self.t_settle:g} s) to sim.t_end "
                f"leave {100 * self.residual:.0f}% of its error at t = {self.t_settle:g} s")  # fmt: skip


def final_formation(config: Config) -> Array:
    """The start formation mapped affinely onto the last waypoint: ``mu* + A (p0 - mean p0)``
    with ``A = C*^(1/2) C0^(-1/2)`` (C the covariances), so its moments are exactly ``f*``
    (:func:`hyswarm.stiffness.formations`, the map the step bound uses); ``nan`` for a
    collinear start, which no such map widens."""
    from .stiffness import formations

    p0 = np.asarray(config.swarm.p0, dtype=float)
    P = formations(p0, np.asarray(config.reference.waypoints[-1].f, dtype=float))[0]
    return P if P.shape[0] == p0.shape[0] else np.full_like(p0, np.nan)


def settling_mode(config: Config) -> SettleMode | None:
    """The slowest closed-loop mode that moves the moments, linearised at rest at the final
    formation (:func:`final_formation`, estimates at consensus ``x_i = f = f*``, every agent in
    mode N): an equilibrium of law (16) and estimator (17)/(13).  Its rate bounds how fast a
    shape error left when the reference settles can vanish (an error along it decays like
    ``exp(-rate t)``, to first order).  ``None`` for the ramp estimator or more than
    :data:`SETTLE_MAX_AGENTS` agents.  Far from the origin the raw second moments are
    ill-conditioned (``M2x = mu_x^2 + var_x``): a covariance error is traded for a small
    centre error, and this mode is slow."""
    from .model import ClosedLoop, EstimatorKind, Graph, Hybrid
    from .moments import dphi, phi

    if config.estimator.kind == "ramp" or config.n > SETTLE_MAX_AGENTS:
        return None
    model = ClosedLoop.from_configs([config])
    N = model.N
    p = final_formation(config)
    wl = config.reference.waypoints[-1]
    graph = Graph.build(model.graph_edges(p), N, ramp=False)
    hyb = Hybrid(np.zeros(N, np.int8), np.full(N, -1, np.int64), graph)
    y0 = model.initial_state(p, np.zeros_like(p))
    f = phi(p).mean(axis=0)
    y0[:, 4:9] = (f - phi(p)) if model.kind is EstimatorKind.PI else f  # x_i = f (consensus)
    jac = _fd_jacobian(model, float(wl.t), y0, hyb)
    # restrict to the invariant subspace the run lives in: (17) conserves sum_i w_i (decays
    # with gamma), (13) conserves sum_i (x_i - phi(p_i)); off it every displacement is a
    # zero mode (w absorbs it: x_i = f* is kept while f moves)
    w = y0.shape[1]
    cons = np.zeros((5, N, w))
    for k in range(5):
        cons[k, :, 4 + k] = 1.0
        if model.kind is EstimatorKind.DYNAMIC:
            cons[k, :, 0:2] = -dphi(p)[:, k, :]
    _, sv, vt = np.linalg.svd(cons.reshape(5, -1))
    basis = vt[int(np.sum(sv > 1e-12 * sv[0])):].T  # orthonormal basis of the subspace
    lam, z = np.linalg.eig(basis.T @ jac @ basis)
    vec = basis @ z
    dp = vec.reshape(N, w, -1)[:, 0:2, :]  # (N, 2, modes)
    df = np.abs(np.einsum("nkj,njm->km", dphi(p), dp)).max(axis=0) / N
    moving = df > MOMENT_MODE_RTOL * float(df.max())
    rate = float(np.min(-lam.real[moving])) if np.any(moving) else math.inf
    t_s = float(wl.t)
    return SettleMode(rate, t_s, max(float(config.sim.t_end) - t_s, 0.0),
                      (float(wl.mu[0]), float(wl.mu[1])))  # fmt: skip


def centring(mu: Sequence[float]) -> Array:
    r"""``T(mu)`` (5×5): raw moment deviations -> centred ones, linearised at the centre ``mu``.

    With :math:`\Sigma = M_2 - \mu\mu^T`, :math:`\delta\Sigma = \delta M_2 - (\mu\delta\mu^T +
    \delta\mu\mu^T)`: rows :math:`\delta\Sigma_{xx} = \delta M_{2x} - 2\mu_x\delta\mu_x`,
    :math:`\delta\Sigma_{xy} = \delta M_{xy} - \mu_y\delta\mu_x - \mu_x\delta\mu_y`,
    :math:`\delta\Sigma_{yy} = \delta M_{2y} - 2\mu_y\delta\mu_y` (order of :func:`hyswarm.moments.phi`).
    ``T(mu) Dphi(p)`` is the Jacobian of the moments of ``p - mu``, so ``Gamma = T^T W T`` weights
    the error in centre/covariance terms (well conditioned at ``mu`` whatever ``|mu|``), and
    ``T(a) T(b)^{-1} = T(a - b)``."""
    mx, my = float(mu[0]), float(mu[1])
    t = np.eye(5)
    t[2, 0] = -2.0 * mx
    t[3, 0], t[3, 1] = -my, -mx
    t[4, 1] = -2.0 * my
    return t


def linear_jacobian(p: Array, Gamma: Array, Delta: Array, B: Array, L: Array,
                    gamma: float = 0.0) -> Array:  # fmt: skip
    r"""Jacobian ``(9n, 9n)`` of law (16) with estimator (17) (or (13), the same loop at
    ``gamma = 0``) at rest at ``p`` (n, 2), estimates at consensus on ``f(p) = f*``, every agent
    in mode N, in the engine's state layout (per agent ``p, v, w``: :class:`hyswarm.model.ClosedLoop`).

    ``dx_i = dw_i + Dphi_i dp_i``; ``dv' = -(B_i + Dphi_i^T Delta_i Dphi_i) dv - Dphi_i^T Gamma
    dx_i`` (the Hessian and velocity terms vanish at rest on the target); ``dw' = -gamma dw -
    (L (x) I) dx``.  The closed form of what :func:`settling_mode` takes by finite differences
    of the engine (the tests check they agree): a few milliseconds at n = 20 instead of 360
    right-hand sides, so gain searches can screen thousands of candidates with it.  ``B``
    (n, 2, 2) or (2, 2), ``Delta`` (n, 5, 5) or (5, 5), ``L`` dense (n, n)."""
    from .moments import dphi

    n = p.shape[0]
    D = dphi(p)  # (n, 5, 2)
    Dl = np.broadcast_to(np.asarray(Delta, dtype=float), (n, 5, 5))
    Bm = np.broadcast_to(np.asarray(B, dtype=float), (n, 2, 2))
    C = Bm + np.einsum("nki,nkl,nlj->nij", D, Dl, D)
    GD = np.einsum("kl,nlj->nkj", np.asarray(Gamma, dtype=float), D)
    J = np.zeros((n, 9, n, 9))
    i = np.arange(n)
    J[i, 0:2, i, 2:4] = np.eye(2)
    J[i, 2:4, i, 2:4] = -C
    J[i, 2:4, i, 0:2] = -np.einsum("nki,nkj->nij", D, GD)
    J[i, 2:4, i, 4:9] = -np.transpose(GD, (0, 2, 1))
    for k in range(5):
        J[:, 4 + k, :, 4 + k] = -L
    J[i, 4:9, i, 4:9] -= gamma * np.eye(5)
    J[:, 4:9, :, 0:2] = -L[:, None, :, None] * np.transpose(D, (1, 0, 2))[None]
    return J.reshape(9 * n, 9 * n)


def linear_modes(p: Array, Gamma: Array, Delta: Array, B: Array, L: Array,
                 gamma: float = 0.0) -> tuple[Array, Array]:  # fmt: skip
    """Eigenvalues of :func:`linear_jacobian` (for ``gamma = 0`` on the invariant subspace
    ``sum_i dw_i = 0``, as :func:`settling_mode`) and for each whether it moves the moments
    (:data:`MOMENT_MODE_RTOL`)."""
    from .moments import dphi

    n = p.shape[0]
    D = dphi(p)
    J2 = linear_jacobian(p, Gamma, Delta, B, L, gamma)
    if gamma == 0.0:  # sum_i dw_i is conserved: restrict to sum dw = 0
        cons = np.zeros((5, n, 9))
        for k in range(5):
            cons[k, :, 4 + k] = 1.0
        basis = np.linalg.svd(cons.reshape(5, -1))[2][5:].T
    else:
        basis = np.eye(9 * n)
    lam, z = np.linalg.eig(basis.T @ J2 @ basis)
    dp = (basis @ z).reshape(n, 9, -1)[:, 0:2, :]
    df = np.abs(np.einsum("nkj,njm->km", D, dp)).max(axis=0) / n
    return lam, df > MOMENT_MODE_RTOL * float(df.max())


def shape_rate(p: Array, Gamma: Array, Delta: Array, B: Array, L: Array,
               gamma: float = 0.0) -> float:  # fmt: skip
    """Decay rate (1/s) of the slowest moment-moving mode of :func:`linear_modes`."""
    lam, moving = linear_modes(p, Gamma, Delta, B, L, gamma)
    return float(np.min(-lam.real[moving])) if np.any(moving) else math.inf


# ----------------------------------------------------------------------------- stage 4


def _with(raw: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    doc = copy.deepcopy(raw)
    for k, v in changes.items():
        _toml.set_dotted(doc, k, v)
    return doc


_DEFAULTS = {"k_gyro": 1.0, "k_brake": 1.0, "hysteresis_r": 0.0, "hysteresis_deg": 0.0,
             "max_step": 0.01}  # fmt: skip
"""The schema's defaults of the searched keys (hyswarm/_schema.py)."""


def _avoid_values(doc: dict[str, Any]) -> dict[str, float]:
    av = doc.get("avoidance", {})
    return {
        "k_gyro": float(av.get("k_gyro", _DEFAULTS["k_gyro"])),
        "k_brake": float(av.get("k_brake", _DEFAULTS["k_brake"])),
        "r_s": float(av["r_s"]),
        "alpha_s_deg": float(av["alpha_s_deg"]),
        "hysteresis_r": float(av.get("hysteresis_r", _DEFAULTS["hysteresis_r"])),
        "hysteresis_deg": float(av.get("hysteresis_deg", _DEFAULTS["hysteresis_deg"])),
        "max_step": float(doc.get("sim", {}).get("max_step", _DEFAULTS["max_step"])),
    }


def _apply_move(vals: dict[str, float], move: tuple[str, str, float]) -> dict[str, float] | None:
    key, how, x = move
    new = dict(vals)
    cur = vals[key]
    if how == "times":
        new[key] = cur * x
    else:
        new[key] = x if cur < x else 2.0 * cur
    if key == "alpha_s_deg":
        new[key] = min(new[key], 180.0 - new["hysteresis_deg"])
    if key == "hysteresis_deg":
        new[key] = min(new[key], 180.0 - new["alpha_s_deg"])
    new[key] = float(f"{new[key]:.6g}")
    return None if new[key] == cur else new


def _doc_of(raw: dict[str, Any], vals: dict[str, float]) -> dict[str, Any]:
    """``raw`` with the searched values; a key ``raw`` leaves out stays out at its default
    (the diff shows only what changed)."""
    ch = {}
    for k, v in vals.items():
        key = "sim.max_step" if k == "max_step" else f"avoidance.{k}"
        sec = raw.get(key.split(".")[0], {})
        if key.split(".")[1] in sec or v != _DEFAULTS.get(k):
            ch[key] = v
    return _with(raw, ch)


_SCORED = ("sim.collision", "sim.clearance", "sim.chattering", "sim.finite", "sim.psi-decrease",
           "sim.shell-guards")
_WEIGHT = {"sim.finite": 3}
"""A run that stops (non-finite state) counts as three failures: it hides the others."""


def _score_checks(checks: Sequence[Check]) -> tuple[int, float, list[str]]:
    cks = {c.id: c for c in checks}
    bad = [i for i in _SCORED if i in cks and cks[i].status in ("fail", "inconclusive")]
    m = [cks[i].margin for i in ("sim.collision", "sim.clearance") if i in cks]
    worst = min((x for x in m if x is not None), default=math.inf)
    return sum(_WEIGHT.get(i, 1) for i in bad), float(worst), bad


def _score_run(config: Config, p0: Any = None, v0: Any = None, t_end: float | None = None
               ) -> list[tuple[int, float, list[str]]]:  # fmt: skip
    """``[(non-passing checks, worst distance margin in metres, their ids)]``: of the nominal
    run, or of every start of ``p0``/``v0`` ``(K, n, 2)`` simulated as one batch
    (:func:`hyswarm.simulate.simulate_batch`)."""
    from .simulate import simulate_batch
    from .trace import trace_checks

    if p0 is None and t_end is None:
        cks = _nominal_checks(config)
        if any(c.id == "sim.run" for c in cks):
            return [(len(_SCORED), -math.inf, ["sim.run"])]
        return [_score_checks(cks)]
    try:
        trs = simulate_batch(config, p0=p0, v0=v0, t_end=t_end, progress=False,
                             check_halving=True)  # fmt: skip
    except ConfigError:
        raise
    except Exception as exc:  # a failing run is a bad candidate
        k = 1 if p0 is None else len(p0)
        return [(len(_SCORED), -math.inf, [f"sim.run ({type(exc).__name__})"])] * k
    return [_score_checks(trace_checks(tr, config)) for tr in trs]


@dataclass
class SearchLog:
    evaluations: int = 0
    lines: list[str] = field(default_factory=list)
    exhausted: bool = False
    """True when no move improved (the family was searched out), False when the budget ran out."""


def avoidance_search(
    config: Config,
    *,
    budget_s: float,
    quick: bool,
    accept: Callable[[dict[str, Any]], bool],
    say: Callable[[str], None],
    t0: float | None = None,
) -> tuple[dict[str, Any] | None, SearchLog]:
    """First-improvement climb over :data:`MOVES` (module docstring, stage 4).

    ``accept(doc)`` runs the final validation of a candidate that passed the nominal and
    perturbed runs; the first accepted document is returned (``None`` when the budget runs
    out or no move improves).
    """
    from .validate import Settings, perturbed_initial_conditions
    from .validate.batch import perturb_horizon

    start = time.monotonic() if t0 is None else t0
    log = SearchLog()
    raw = dict(config.raw)
    if "avoidance" not in raw:
        return None, log
    settings = Settings.for_mode(quick)
    horizon = perturb_horizon(config, settings)

    def over() -> bool:
        return time.monotonic() - start > budget_s

    failing: dict[tuple[float, ...], list[str]] = {}

    hard: list[int] = []
    """Perturbed starts that failed an earlier candidate, in the order they first failed."""

    def score(vals: dict[str, float], bound: float = math.inf) -> tuple[int, float]:
        """``(penalty, -worst distance margin)``: nominal failures weigh 10x the perturbed ones
        (which only run once the nominal start passes); 0 = a candidate for validation.  The
        starts that failed before run first, as one batch: when their penalty alone exceeds
        ``bound`` (the best candidate's) the candidate cannot improve and the rest is not run."""
        try:
            cfg = config_from_dict(_doc_of(raw, vals), source=config.source)
        except ConfigError:
            return (10**6, math.inf)
        log.evaluations += 1
        ((nbad, worst, bad),) = _score_run(cfg)
        key = tuple(vals.values())
        failing[key] = list(bad)
        say(f"  search {log.evaluations}: {_fmt_vals(vals)} -> "
            f"{'nominal start passes' if not nbad else 'fails ' + ', '.join(bad)}")  # fmt: skip
        if nbad or settings.perturbations <= 0:
            return (10 * (nbad + settings.perturbations), -worst)
        if over():
            return (10**6, math.inf)
        # validate's own perturbed starts (same seeds and horizon): the hard ones first
        rest = [k for k in range(settings.perturbations) if k not in hard]
        pen = 0
        for part in ([k for k in hard], rest):
            if not part:
                continue
            starts = [perturbed_initial_conditions(cfg, k, settings) for k in part]
            log.evaluations += len(starts)
            scores = _score_run(cfg, p0=np.stack([s[0] for s in starts]),
                                v0=np.stack([s[1] for s in starts]), t_end=horizon)  # fmt: skip
            for k, (pb, w, bad) in zip(part, scores, strict=True):
                worst = min(worst, w)
                if pb:
                    say(f"    perturbed start {k} fails {', '.join(bad)}")
                    pen += pb
                    failing[key] += [b for b in bad if b not in failing[key]]
                    if k not in hard:
                        hard.append(k)
            if pen > bound and part is not rest:
                say(f"    worse than the best on the {len(part)} start(s) that failed before: "
                    f"the other {len(rest)} not run")  # fmt: skip
                break
        return (pen, -worst)

    def candidates(vals: dict[str, float], nxt: int) -> list[dict[str, float]]:
        """Directed moves for what ``vals`` fails (:data:`FIXES`), then the round robin."""
        aimed = [mv for cid in failing.get(tuple(vals.values()), []) for mv in FIXES.get(cid, ())]
        out: list[dict[str, float]] = []
        firsts: dict[str, tuple[str, str, float]] = {}
        for cid in failing.get(tuple(vals.values()), []):
            for mv in FIXES.get(cid, ())[:1]:
                firsts.setdefault(mv[0], mv)
        if len(firsts) > 1:  # every failing check's first fix, at once
            comb: dict[str, float] | None = dict(vals)
            for mv in firsts.values():
                step = _apply_move(comb, mv) if comb is not None else None
                comb = step if step is not None else comb
            if comb is not None and comb != vals:
                out.append(comb)
        for mv in [*dict.fromkeys(aimed), *(MOVES[(nxt + j) % len(MOVES)] for j in range(len(MOVES)))]:
            new = _apply_move(vals, mv)
            if new is not None:
                out.append(new)
        return out

    cur = _avoid_values(raw)
    best = score(cur)
    tried: set[tuple[float, ...]] = {tuple(cur.values())}
    nxt = 0
    while not over():
        if best[0] == 0:
            doc = _doc_of(raw, cur)
            if accept(doc):
                return doc, log
            best = (1, best[1])  # rejected by the validation: climb on from here
        moved = False
        for new in candidates(cur, nxt):  # round robin: after a move, the next parameter first
            if over():
                break
            if tuple(new.values()) in tried:
                continue
            tried.add(tuple(new.values()))
            sc = score(new, best[0])
            if _improves(sc, best) or sc[0] == 0:
                changed = next((k for k in MOVE_KEYS if new[k] != cur[k]), None)
                cur, best, moved = new, sc, True
                nxt = next((j + 1 for j, mv in enumerate(MOVES) if mv[0] == changed), nxt) % len(MOVES)
                break
        if not moved:
            if not over():
                say("  search: no move improves on the best candidate")
                log.exhausted = True
            break
    return None, log


def agents_hint(config: Config, failing: Sequence[str]) -> str:
    """What to say when agents collide with each other and do not avoid each other.

    ``avoidance.agents_as_obstacles = false`` means an agent's shell ignores the other agents:
    no avoidance gain can then keep two agents apart, only the formation's own spacing does.
    Turning it on changes the avoidance *model* (which neighbours an agent reacts to), not a
    gain of it, so tune does not make that change for the user (:data:`TUNABLE`): it says so.
    ``""`` when it does not apply (no agent collision, no avoidance, or agents already avoid
    each other)."""
    av = config.avoidance
    if av is None or av.agents_as_obstacles or not {"sim.collision", "perturbed.batch"} & set(failing):
        return ""
    return ("  note: avoidance.agents_as_obstacles = false, so agents do not see each other in "
            "their shells and no avoidance gain keeps two agents apart; set it to true if the "
            "agents are to avoid each other (a change of the avoidance model, not a gain: tune "
            "does not make it for you)")  # fmt: skip


MARGIN_GAIN = (1e-3, 0.01)
"""A move that leaves the failures as they were must raise the worst distance margin by at
least 1 mm or 1% of it (a halved step moves the margins by round-off amounts, and each halving
doubles the cost of every later run)."""


def _improves(new: tuple[int, float], best: tuple[int, float]) -> bool:
    if new[0] != best[0]:
        return new[0] < best[0]
    if not (math.isfinite(new[1]) and math.isfinite(best[1])):
        return new[1] < best[1]
    return -new[1] > -best[1] + max(MARGIN_GAIN[0], MARGIN_GAIN[1] * abs(best[1]))


def _fmt_vals(v: dict[str, float]) -> str:
    return ", ".join(f"{k}={x:g}" for k, x in v.items())


# ----------------------------------------------------------------------------- driver


@dataclass
class TuneResult:
    """What ``tune`` did: the final status, the new document (when one passed), the messages."""

    status: str
    """``pass``, ``fail`` (none found / blocked) or ``inconclusive``."""
    doc: dict[str, Any] | None
    blocking: list[tuple[str, str]]
    messages: list[str]
    result: Result | None = None
    base_raw: dict[str, Any] = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.status]

    def diff(self) -> str:
        """Unified diff of the old and new TOML (the tuned keys only ever change)."""
        if self.doc is None:
            return ""
        a = _toml.dumps(self.base_raw).splitlines(keepends=True)
        b = _toml.dumps(self.doc).splitlines(keepends=True)
        return "".join(difflib.unified_diff(a, b, "old.toml", "new.toml", n=0))


def _gains_changes(syn: Synthesis, diag: bool, fix: Sequence[str]) -> dict[str, Any]:
    ch: dict[str, Any] = {}
    if "Delta" not in fix:
        ch["gains.Delta"] = np.diag(syn.Delta).tolist() if diag else syn.Delta.tolist()
    if "Gamma" not in fix:
        ch["gains.Gamma"] = np.diag(syn.Gamma).tolist() if diag else syn.Gamma.tolist()
    if "nu" not in fix:
        ch["gains.nu"] = syn.nu
    return ch


def _validate(doc: dict[str, Any], source: str | None, quick: bool) -> tuple[Result, Config]:
    from .validate import run

    cfg = config_from_dict(doc, source=source)
    return run(cfg, quick=quick).result, cfg


_NOMINAL: dict[str, list[Check]] = {}
"""Checks of nominal runs by the config's TOML text (a search revisits the candidate it
started from, and :func:`target_sweep` and the variants may meet the same gains)."""


def _nominal_checks(config: Config) -> list[Check]:
    """The checks of validate's nominal run of ``config``: the trace checks and the tracking
    check on it (:func:`hyswarm.validate.run`: same simulation, same settings)."""
    from .simulate import simulate
    from .trace import trace_checks
    from .validate.tracking import tracking_check

    raw = dict(config.raw)
    try:  # the search writes the avoidance gains and the step out, defaults included
        vals = _avoid_values(raw) if "avoidance" in raw else {}
        key = json.dumps(_toml.flatten(_with(raw, {("sim." if k == "max_step" else "avoidance.")
                                                   + k: v for k, v in vals.items()})),
                         sort_keys=True, default=repr)  # fmt: skip
    except KeyError:
        key = json.dumps(_toml.flatten(raw), sort_keys=True, default=repr)
    if key not in _NOMINAL:
        if len(_NOMINAL) > 64:
            _NOMINAL.clear()
        cfg = config if config.deployment is None else _replace(config, deployment=None)
        try:
            tr = simulate(cfg, progress=False, check_halving=True)
        except ConfigError:
            raise
        except Exception as exc:  # the simulator failing is a finding, never a pass
            return [Check("sim.run", "simulation of the scenario", "inconclusive", None,
                          f"the simulation unavailable: {type(exc).__name__}: {exc}")]  # fmt: skip
        _NOMINAL[key] = [*trace_checks(tr, cfg), tracking_check(config, tr)]
    return list(_NOMINAL[key])


def _not_passing(res: Result) -> str:
    bad = _failing(res)
    return "; not passing: " + ", ".join(f"{c.id} ({c.status})" for c in bad) if bad else ""


def _failing(res: Result) -> list[Check]:
    return [c for c in res.checks if c.status in ("fail", "inconclusive")]


def tune(
    config: Config,
    *,
    objective: str = "min-gain",
    fix: Sequence[str] = (),
    quick: bool = False,
    budget_s: float = DEFAULT_BUDGET_S,
    say: Callable[[str], None] = lambda s: None,
) -> TuneResult:
    """Run the five stages of the module docstring on ``config``; see :class:`TuneResult`."""
    from .certificates import run_checks

    msgs: list[str] = []

    def note(s: str) -> None:
        msgs.append(s)
        say(s)

    base = copy.deepcopy(dict(config.raw))
    certs = run_checks(config)
    blocks = blockers(config, certs)
    if blocks:
        for cid, why in blocks:
            note(f"blocked by {cid}: {why}")
        return TuneResult("fail", None, blocks, msgs, None, base)
    psi = next(c for c in certs if c.id == "gains.psi_decrease")
    lam2 = float(psi.data["lam2_lower"])
    # variants: as asked; then (if the target is not reached) Gamma's weights below 1 + nu
    # raised to it -- the cross term vanishes there and those moments converge faster; then
    # Gamma held as configured
    variants: list[tuple[tuple[str, ...], dict[str, Any], str]] = [(tuple(fix), {}, "")]
    if "Gamma" not in fix:
        nu0 = float(config.gains.nu)
        g0 = np.asarray(config.gains.Gamma, dtype=float)
        w, q = np.linalg.eigh(g0)
        if np.any(w < 1 + nu0):
            if np.count_nonzero(g0 - np.diag(np.diag(g0))) == 0:  # diagonal: entry by entry
                g_val: Any = _round(np.maximum(np.diag(g0), 1 + nu0)).tolist()
            else:
                g_val = _round(q @ np.diag(np.maximum(w, 1 + nu0)) @ q.T).tolist()
            variants.append(((*fix, "Gamma", "nu"), {"gains.Gamma": g_val, "gains.nu": nu0},
                             f"retrying with Gamma's weights below 1 + nu = {1 + nu0:g} raised to "
                             f"it (Gamma = {g_val}): the target was not reached"))  # fmt: skip
        variants.append(((*fix, "Gamma"), {}, "retrying with Gamma held at its configured value"))
    out: TuneResult | None = None
    for fx, extra, why in variants:
        if why:
            note(why)
        cfg_v = config if not extra else config_from_dict(_with(base, extra), source=config.source)
        out = _tune_variant(cfg_v, base, psi if not extra else None, lam2, objective, fx, quick,
                            budget_s, note, extra)  # fmt: skip
        blocked = {cid for cid, _ in out.blocking}
        if out.status == "pass" or not blocked or not blocked <= FALLBACK_CHECKS:
            break
    assert out is not None
    if out.status != "pass" and "Gamma" not in fix and "sim.target-reached" in {
        cid for cid, _ in out.blocking
    }:
        out = _sweep_and_tune(config, base, lam2, objective, fix, quick, budget_s, note, out)
    out.messages = msgs
    return out


def _sweep_and_tune(config: Config, base: dict[str, Any], lam2: float, objective: str,
                    fix: Sequence[str], quick: bool, budget_s: float,
                    note: Callable[[str], None], out: TuneResult) -> TuneResult:  # fmt: skip
    """The target sweep (:func:`target_sweep`) after every variant failed sim.target-reached:
    a candidate whose nominal run reaches the formation is tuned on (Γ, ν, Δ held, then the
    step, the validation and the avoidance search); otherwise the sweep's numbers are said."""
    note("sweeping Gamma's second-moment weights against its centre weight (nu and Delta "
         "synthesised for each; nominal runs, batched)...")  # fmt: skip
    pts = target_sweep(config, lam2, base)
    for p in pts:
        note(f"  {p.row()}")
    ok = [p for p in pts if p.target.status == "pass"]
    cpts: list[SweepPoint] = []
    if not ok and not {"nu", "Delta"} & set(fix):
        note("weighting the error in centred coordinates instead (Gamma = T^T W T, W diagonal on "
             "the centre and covariance errors; W, nu and B chosen for the fastest shape mode of "
             "the loop linearised at the final formation, Delta the least (19) allows; nominal "
             "runs)...")  # fmt: skip
        cpts = centred_sweep(config, lam2, base, keep_B="B" in fix)
        for p in cpts:
            note(f"  {p.row()}")
        ok = [p for p in cpts if p.target.status == "pass"]
    if not ok:
        taus = [p.tau for p in (*pts, *cpts) if math.isfinite(p.tau)]
        if taus:
            sm = settling_mode(config)
            window = sm.window if sm is not None else math.nan
            best = min(taus)
            left = math.exp(-window / best) if math.isfinite(window) else math.nan
            note(f"no swept gain set reaches the formation by sim.t_end: each leaves a shape "
                 f"error when the reference settles, and with Psi-decrease certified the "
                 f"slowest shape mode at the final formation has tau >= {best:.3g} s (the "
                 f"best of the gain sets searched, not a proof), "
                 f"against the {window:g} s between the last waypoint and sim.t_end "
                 f"({100 * left:.0f}% of a shape error at the last waypoint is left at t_end; "
                 f"table above)" + (CENTRED_WHY if cpts else ""))  # fmt: skip
        return out
    best_p = min(ok, key=lambda p: len(p.bad))
    note(f"tuning on from the swept gain set {best_p.row()}")
    keys = ("gains.Gamma", "gains.nu", "gains.Delta", "gains.B", "gains.P", "sim.max_step")
    extra = {k: _toml_get(best_p.doc, k) for k in keys if _toml_has(best_p.doc, k)
             and (k not in ("gains.B", "gains.P") or not _toml_has(base, k)
                  or _toml_get(best_p.doc, k) != _toml_get(base, k))}  # fmt: skip
    if "B" not in fix:
        extra = _damping_ladder(config, base, extra, note)
    cfg_v = config_from_dict(_with(base, extra), source=config.source)
    psi = None
    if "gains.P" in extra:  # the weighted Psi's certificate, the check validate runs
        from .certificates import run_checks

        psi = next((c for c in run_checks(cfg_v) if c.id == "gains.psi_decrease"), None)
    return _tune_variant(cfg_v, base, psi, lam2, objective, (*fix, "Gamma", "nu", "Delta"),
                         quick, budget_s, note, extra)  # fmt: skip


DAMPING_LADDER = (2.0, 4.0, 6.0, 8.0)
"""Multiples of ``gains.B`` :func:`_damping_ladder` tries (one batched nominal run)."""


def _damping_ladder(config: Config, base: dict[str, Any], extra: dict[str, Any],
                    note: Callable[[str], None]) -> dict[str, Any]:  # fmt: skip
    """``extra`` with ``gains.B`` raised to the first of :data:`DAMPING_LADDER` whose nominal
    run passes every check, when the swept point's own run fails ``estimator.tracking``
    (else ``extra`` as it was).  That check predicts the estimation error from the agents'
    moment rates on the simulated trace (:func:`hyswarm.validate.tracking.tracking_check`):
    a spread of velocities across agents at the end of a ramp raises it, and velocity damping
    lowers the spread (``sims/paper_fig4_7.toml``, damped design: 0.67 m/s rms, 20% of a1+a2
    at B = 1.59; B = 8 brings it under the 10% tolerance)."""
    from .simulate import simulate_batch
    from .trace import trace_checks
    from .validate.tracking import tracking_check

    doc = _with(base, extra)
    cfg = config_from_dict(doc, source=config.source)
    first = {c.id: c for c in _nominal_checks(cfg)}.get("estimator.tracking")
    b0 = _scalar_B(cfg)
    if first is None or first.status == "pass" or not (math.isfinite(b0) and b0 > 0):
        return extra
    note(f"  estimator.tracking fails on the simulated motion ({first.detail.split(': ')[-1][:80]}"
         f"...): trying more velocity damping, B = {b0:g} x {DAMPING_LADDER}")  # fmt: skip
    bs = [float(_round(np.array(b0 * m), 3)) for m in DAMPING_LADDER]
    cfgs = [config_from_dict(_with(doc, {"gains.B": b}), source=config.source) for b in bs]
    try:
        trs = simulate_batch(cfgs, progress=False, check_halving=True)
    except ConfigError:
        return extra
    for b, c, tr in zip(bs, cfgs, trs, strict=True):
        cks = [*trace_checks(tr, c), tracking_check(c, tr)]
        bad = [k.id for k in cks if k.status in ("fail", "inconclusive")]
        trk = next(k for k in cks if k.id == "estimator.tracking")
        m = trk.margin if trk.margin is not None else math.nan
        note(f"    B = {b:g}: estimator.tracking margin {m:.3g}; "
             + (f"failing {', '.join(bad)}" if bad else "nominal run passes"))  # fmt: skip
        if not bad:
            return {**extra, "gains.B": b}
    return extra


CENTRED_WHY = (
    ". Why no certified gain is fast there: (19) with the paper's Psi needs "
    "Delta >= M^T M/(4(1+nu)lambda2), "
    "M = (1+nu)I - Gamma, so Delta is small only where Gamma is near (1+nu)I; far from the "
    "origin a Gamma that weights the centre and covariance errors (T^T W T) is as "
    "ill-conditioned as T, its Delta over-damps the shape, and a nearly isotropic Gamma leaves "
    "the shape to estimator (17)'s lag, which damps agent i by about "
    "Dphi_i^T Gamma Dphi_i/lambda2 (the same scale as the stiffness Gamma f'(p): tau does not "
    "depend on Gamma's size or on B). And T centred far from where the swarm starts is as "
    "ill-conditioned there (T(a) T(b)^-1 = T(a - b)): the formation spreads during the ramp "
    "(rows above). Psi weighted by P = Gamma (gains.P = \"Gamma\") certifies Delta = 0 for "
    "every Gamma; its centred rows are above too"
)
"""The mechanism behind a far target's blocker (README, issue 14)."""


def _toml_has(doc: dict[str, Any], key: str) -> bool:
    try:
        _toml_get(doc, key)
    except (KeyError, TypeError):
        return False
    return True


def _toml_get(doc: dict[str, Any], key: str) -> Any:
    cur: Any = doc
    for part in key.split("."):
        cur = cur[part]
    return cur


FALLBACK_CHECKS = frozenset({"sim.final-xi", "sim.target-reached"})
"""Blocking checks after which the synthesis is retried with Γ's weak weights raised to 1 + ν,
then with Γ held (performance, not safety: a weak Γ converges slowly)."""


def _tune_variant(
    config: Config,
    base: dict[str, Any],
    psi: Check | None,
    lam2: float,
    objective: str,
    fix: Sequence[str],
    quick: bool,
    budget_s: float,
    note: Callable[[str], None],
    extra: dict[str, Any] | None = None,
) -> TuneResult:
    """Stages 2-4 for one choice of the held gains (``extra``: changes made before them)."""
    msgs: list[str] = []
    # stage 2: the gain condition
    changes: dict[str, Any] = dict(extra or {})
    if psi is not None and psi.status == "pass" and objective == "min-gain":
        note(f"Psi-decrease (19) already holds: {psi.detail}")
    else:
        syn = synthesize(config, lam2, objective=objective, fix=fix)
        if syn.status != "pass":
            note(f"synthesis inconclusive: {syn.detail}")
            return TuneResult("inconclusive", None, [("gains.psi_decrease", syn.detail)], msgs,
                              None, base)  # fmt: skip
        diag = bool(np.count_nonzero(syn.Gamma - np.diag(np.diag(syn.Gamma))) == 0) and bool(
            np.count_nonzero(syn.Delta - np.diag(np.diag(syn.Delta))) == 0
        )
        changes.update(_gains_changes(syn, diag, fix))
        note(f"Psi-decrease synthesis ({objective}): {syn.detail}")
    doc = _with(base, changes)
    try:
        cfg = config_from_dict(doc, source=config.source)
    except ConfigError as exc:  # pragma: no cover - the SDP keeps Gamma > 0, Delta >= 0
        note(f"synthesised gains rejected: {exc}")
        return TuneResult("inconclusive", None, [], msgs, None, base)
    # stage 3: the step
    h, rho, why = stable_step(cfg)
    note(why)
    if h < MIN_STEP:
        return TuneResult("fail", None, [("sim.finite", why)], msgs, None, base)
    if h != cfg.sim.max_step:
        doc = _with(doc, {"sim.max_step": h})
    # stage 4: the nominal run first (validate's own, same config and start: its checks are the
    # ones validate would report), then validate, then search the avoidance gains
    cfg = config_from_dict(doc, source=config.source)
    pre = _nominal_checks(cfg)
    pre_bad = _failing(Result(tuple(pre), {}))
    note(f"nominal run: {', '.join(c.id + ' (' + c.status + ')' for c in pre_bad) or 'passes'}")
    if pre_bad:  # validate would fail on these: decide from them, without the rest of it
        res = Result(tuple(pre), {"mode": "nominal run"})
    else:
        note(f"validating the candidate ({'quick' if quick else 'full'})...")
        res, cfg = _validate(doc, config.source, quick)
        note(f"  validate: {res.verdict} ({res.summary_line()}){_not_passing(res)}")
    final: tuple[str, dict[str, Any] | None, Result] = (res.verdict, doc, res)
    if res.verdict != "pass":
        bad = _failing(res)
        outside = [c for c in bad if c.id not in AVOIDANCE_CHECKS]
        if any(c.id == "sim.finite" for c in bad):  # the run stopped: what it derived is moot
            outside = [c for c in outside if c.id not in RUN_DERIVED]
        # an obligation the audit left undecided (its time budget) is no gain's doing: it is
        # reported, and the final validation's verdict (inconclusive) says so
        undecided = [c for c in outside if c.id.startswith("audit.") and c.status == "inconclusive"]
        for c in undecided:
            note(f"  {c.id} inconclusive ({c.detail}): not a gain question, carried on")
        outside = [c for c in outside if c not in undecided]
        if not outside and not any(c.id in AVOIDANCE_CHECKS for c in bad):
            return TuneResult("inconclusive", None, [(c.id, c.detail) for c in undecided], msgs,
                              res, base)  # fmt: skip
        if outside:
            blocks = [(c.id, c.detail) for c in outside]
            for cid, d in blocks:
                note(f"blocked by {cid} (outside the tuned family): {d}" + BLOCK_HINTS.get(cid, "")
                     + (_settle_note(cfg) if cid == "sim.target-reached" else ""))  # fmt: skip
            status = "fail" if any(c.status == "fail" for c in outside) else "inconclusive"
            return TuneResult(status, None, blocks, msgs, res, base)
        if cfg.avoidance is None:
            blocks = [(c.id, c.detail) for c in bad]
            for cid, d in blocks:
                note(f"blocked by {cid}: {d} (no [avoidance] section to tune)")
            return TuneResult("fail", None, blocks, msgs, res, base)
        hint = agents_hint(cfg, [c.id for c in bad])
        if hint:
            note(hint)
        note(f"searching the avoidance gains for "
             f"{', '.join(c.id for c in bad if c.id in AVOIDANCE_CHECKS)} "
             f"(budget {budget_s:g} s)")  # fmt: skip
        holder: dict[str, Any] = {}

        def accept(d: dict[str, Any]) -> bool:
            note("  candidate passes the nominal and perturbed starts; validating...")
            r, _ = _validate(d, config.source, quick)
            note(f"  validate: {r.verdict} ({r.summary_line()}){_not_passing(r)}")
            holder["res"] = r
            rest = [c for c in _failing(r)
                    if not (c.id.startswith("audit.") and c.status == "inconclusive")]  # fmt: skip
            return not rest  # pass, or inconclusive only by an undecided obligation

        found, log = avoidance_search(cfg, budget_s=budget_s, quick=quick, accept=accept,
                                      say=note)  # fmt: skip
        if found is None:
            r = holder.get("res", res)
            worst = _failing(r)
            blocks = [(c.id, c.detail) for c in worst]
            why = "no move improves" if log.exhausted else f"the budget of {budget_s:g} s ran out"
            note(f"no passing avoidance gains ({why}; {log.evaluations} runs); "
                 f"blocking: {', '.join(c.id for c in worst)}")  # fmt: skip
            hint = agents_hint(cfg, [c.id for c in worst])
            if hint:
                note(hint)
            # a budget that runs out is inconclusive (DESIGN.md); a searched-out family fails
            status = ("fail" if log.exhausted and any(c.status == "fail" for c in worst)
                      else "inconclusive")  # fmt: skip
            return TuneResult(status, None, blocks, msgs, r, base)
        final = (holder["res"].verdict, found, holder["res"])
    status, doc_f, res_f = final
    assert doc_f is not None
    changed = {d["key"].split("[")[0] for d in _toml.key_diff(base, doc_f)}
    assert changed <= set(TUNABLE), changed - set(TUNABLE)
    assert "B" not in fix or "gains.B" not in changed, "--fix B: gains.B changed"
    blocks = [] if status == "pass" else [(c.id, c.detail) for c in _failing(res_f)]
    return TuneResult(status, doc_f, blocks, msgs, res_f, base)


SHAPE_RATIOS = (1.0, 0.25, 0.05, 0.01)
"""Target sweep: Γ's second-moment weights as these fractions of its centre weight (1 is an
isotropic Γ), beside the configured ratio (:func:`target_sweep`)."""


@dataclass(frozen=True)
class SweepPoint:
    """One gain set of :func:`target_sweep` or :func:`centred_sweep` and what its nominal run
    reached."""

    doc: dict[str, Any]
    label: str
    """The gain set, in words (Γ, ν, Δ)."""
    nu: float
    step: float
    tau: float
    """:func:`settling_mode`'s time constant, s."""
    target: Check
    bad: tuple[str, ...]
    """Checks of the nominal run that do not pass."""

    def row(self) -> str:
        others = [b for b in self.bad if b not in ("sim.target-reached", "sim.finite")]
        e = (self.target.data or {}).get("errors") or {}
        fin = (self.target.data or {}).get("final") or {}
        err = (f"centre error {e['center_m']:.3g} m, a1 {fin['a1']:.3g} ({100 * e['a1_rel']:.0f}% "
               f"off), a2 {fin['a2']:.3g} ({100 * e['a2_rel']:.0f}% off)"
               if e and "sim.finite" not in self.bad else
               f"the run stopped at t = {fin.get('t', math.nan):.3g} s (sim.finite)")  # fmt: skip
        return (f"{self.label}, max_step {self.step:g} s: tau = {self.tau:.3g} s; "
                f"{'at t_end ' if 'sim.finite' not in self.bad else ''}{err}"
                + (f"; also failing {', '.join(others)}" if others else ""))  # fmt: skip


def _candidate(doc: dict[str, Any], config: Config) -> tuple[dict[str, Any], Config, float, float] | None:
    """``(doc, cfg, step, tau)``: ``doc`` with the step :func:`stable_step` needs and the
    time constant of :func:`settling_mode`; ``None`` when the loop is too stiff to simulate."""
    cfg = config_from_dict(doc, source=config.source)
    h, _, _ = stable_step(cfg)
    if h < MIN_STEP:
        return None
    doc = _with(doc, {"sim.max_step": h})
    cfg = config_from_dict(doc, source=config.source)
    sm = settling_mode(cfg)
    return doc, cfg, h, sm.tau if sm is not None else math.nan


def _simulate_points(config: Config, cands: Sequence[tuple[dict[str, Any], Config, str, float,
                                                            float, float]]) -> list[SweepPoint]:  # fmt: skip
    """Nominal runs of ``(doc, cfg, label, nu, step, tau)`` candidates, batched by step
    (:func:`hyswarm.simulate.simulate_batch`), with their trace checks."""
    from .simulate import simulate_batch
    from .trace import trace_checks

    out: list[SweepPoint] = []
    for h in sorted({c[4] for c in cands}, reverse=True):
        group = [c for c in cands if c[4] == h]
        try:
            traces = simulate_batch([c[1] for c in group], t_end=float(config.sim.t_end),
                                    max_step=h, progress=False, check_halving=True)  # fmt: skip
        except ConfigError:
            continue
        for (doc, cfg, label, nu, _, tau), tr in zip(group, traces, strict=True):
            cks = list(trace_checks(tr, cfg))
            tgt = next(c for c in cks if c.id == "sim.target-reached")
            bad = tuple(c.id for c in cks if c.status in ("fail", "inconclusive"))
            out.append(SweepPoint(doc, label, nu, h, tau, tgt, bad))
    order = {id(c[0]): k for k, c in enumerate(cands)}
    return sorted(out, key=lambda p: order.get(id(p.doc), 0))


def target_sweep(config: Config, lam2: float, base: dict[str, Any],
                 ratios: Sequence[float] = SHAPE_RATIOS) -> list[SweepPoint]:  # fmt: skip
    """Diagonal Γ with the configured centre weight and second-moment weights at each ratio of
    ``ratios``, ν and Δ from :func:`synthesize` (Γ held), the step from :func:`stable_step`;
    every candidate's nominal run, batched by step (:func:`_simulate_points`).

    Each point's row says what its nominal run reached at ``t_end`` and the time constant of
    its slowest shape mode at the final formation (:func:`settling_mode`): a shape error left
    when the reference settles (by the obstacle, or by estimator (17)'s lag during a ramp,
    which puts agent i's second-moment estimates off by about ``2 |p_i - mu| |v| / lambda2``
    and acts through the second-moment weights) decays no faster than that.  On
    ``sims/paper_fig4_7.toml`` every point fails ``sim.target-reached`` with tau >= 375 s
    against the 9 s left after the last waypoint (README).  Candidates whose nominal run
    reaches the target are tuned on by :func:`tune`."""
    g0 = np.asarray(config.gains.Gamma, dtype=float)
    if np.count_nonzero(g0 - np.diag(np.diag(g0))):
        return []
    gmu = float(min(g0[0, 0], g0[1, 1]))
    cands: list[tuple[dict[str, Any], Config, str, float, float, float]] = []
    for r in ratios:
        gm = float(_round(np.array(gmu * r)))
        doc = _with(base, {"gains.Gamma": [gmu, gmu, gm, gm, gm]})
        try:
            cfg = config_from_dict(doc, source=config.source)
        except ConfigError:
            continue
        syn = synthesize(cfg, lam2, fix=("Gamma",))
        if syn.status != "pass":
            continue
        doc = _with(doc, {"gains.Delta": np.diag(syn.Delta).tolist(), "gains.nu": syn.nu})
        cand = _candidate(doc, config)
        if cand is None:
            continue
        dd = np.diag(syn.Delta)
        label = (f"Gamma = [{gmu:g} x2, {gm:.4g} x3], nu = {syn.nu:.4g}, "
                 f"Delta = [{dd[0]:.4g} x2, {dd[2]:.4g} x3]")  # fmt: skip
        cands.append((cand[0], cand[1], label, syn.nu, cand[2], cand[3]))
    return _simulate_points(config, cands)
CENTRED_EVALS = 400
"""Nelder-Mead evaluations of :func:`centred_design` (each one :func:`shape_rate`, ~20 ms at
n = 20)."""
B_MIN = 0.05
"""Smallest velocity damping :func:`centred_design` picks, 1/s (B_i + B_i^T > 0 is all (19)
needs; the rate of the moment-moving modes does not depend on it once Δ dominates)."""


def _least_delta(G: Array, nu: float, lam2: float, margin: float) -> Array:
    """The least Δ of (19) at ``(Gamma, nu)`` and ``lambda2 / (1 + margin)``: ``M^T M / (2c)``
    (the closed form :func:`synthesize` writes, before rounding up)."""
    from .certificates._sdp import EPS, sym

    M = (1 + nu) * np.eye(5) - G
    return sym(M.T @ M) / (2 * (2 * (1 + nu) * lam2 / (1 + margin) - nu * EPS))


def _dense_laplacian(config: Config, p: Array) -> Array:
    from .validate.tracking import _laplacian_at

    return np.asarray(_laplacian_at(config, p).toarray(), dtype=float)


@dataclass(frozen=True)
class CentredDesign:
    """A gain set of the centred family (:func:`centred_design`)."""

    mu_T: tuple[float, float]
    """Where the centre/covariance weights are linearised, m."""
    W: Array
    """Diagonal weights (5,) on (mu_x, mu_y, Sigma_xx, Sigma_xy, Sigma_yy)."""
    nu: float
    B: float
    rate: float
    """Linearised slowest shape-mode rate at the final formation, 1/s (:func:`shape_rate`)."""
    weight_gamma: bool = False
    """Ψ weighs the estimator error by P = Γ (``gains.P = "Gamma"``) and Δ = 0."""

    @property
    def Gamma(self) -> Array:
        from .certificates._sdp import sym

        t = centring(self.mu_T)
        return np.asarray(sym(t.T @ np.diag(self.W) @ t))

    def label(self) -> str:
        w = ", ".join(f"{x:.4g}" for x in self.W)
        if self.weight_gamma:
            return (f"Gamma = T^T diag([{w}]) T, T centred at ({self.mu_T[0]:g}, "
                    f"{self.mu_T[1]:g}) m, P = Gamma, Delta = 0, B = {self.B:.3g}")  # fmt: skip
        return (f"Gamma = T^T diag([{w}]) T, T centred at ({self.mu_T[0]:g}, {self.mu_T[1]:g}) m, "
                f"nu = {self.nu:.4g}, B = {self.B:.3g}")  # fmt: skip


def centred_design(config: Config, lam2: float, mu_T: Sequence[float], *,
                   margin: float = DEFAULT_MARGIN, evals: int = CENTRED_EVALS,
                   weight_gamma: bool = False, keep_B: bool = False) -> CentredDesign:  # fmt: skip
    r"""The gain set of the family :math:`\Gamma = T(\mu_T)^T W T(\mu_T)` (:func:`centring`, W
    diagonal: weights on the centre and covariance errors), :math:`\nu`, :math:`B = bI` and Δ
    the least one (19) allows at :math:`\lambda_2/(1+m)` (:func:`_least_delta`) that maximises
    the slowest shape-mode rate of the loop linearised at the final formation
    (:func:`shape_rate`; Nelder-Mead in log-parameters from W = (2, 2, 0.2, 0.4, 0.2),
    ν = 0.1, b = 0.5; ν in [:data:`NU_MIN`, 10³], b in [:data:`B_MIN`, configured B]).

    The family matters because the raw moments are ill-conditioned far from the origin
    (``sim.moment-conditioning``): ``T Dphi`` is the Jacobian of the centred moments, so the
    stiffness ``Dphi^T Gamma Dphi`` is well conditioned at ``mu_T``.  The certificate pulls
    the other way: Δ >= M^T M / (4 (1+nu) lambda2) with M = (1+nu)I - Gamma is large when
    Gamma is (T is ill-conditioned, |T| ~ 2 |mu_T|), and it damps the very mode the weights
    were meant to speed up.

    ``weight_gamma=True``: the certificate's Ψ weighs the estimator error by P = Γ
    (``gains.P = "Gamma"``, lemma ``psi_P.decrease``): the cross term vanishes, Δ = 0 is
    certified for every Γ, and the design maximises the rate with Δ = 0 (ν plays no part)."""
    from scipy.optimize import minimize

    def delta_of(G: Array, nu: float) -> Array:
        return np.zeros((5, 5)) if weight_gamma else _least_delta(G, nu, lam2, margin)

    p = final_formation(config)
    L = _dense_laplacian(config, p)
    t = centring(mu_T)
    gamma = float(config.estimator.gamma) if config.estimator.kind == "pi" else 0.0
    b_max = max(float(np.linalg.eigvalsh(0.5 * (config.gains.B + np.swapaxes(config.gains.B, 1, 2)))
                      .min()), B_MIN)  # fmt: skip
    lo = np.array([-12.0] * 5 + [math.log(NU_MIN), math.log(B_MIN)])
    hi = np.array([12.0] * 5 + [math.log(1e3), math.log(b_max)])

    def unpack(z: Array) -> tuple[Array, float, float]:
        z = np.clip(z, lo, hi)
        return np.exp(z[:5]), float(math.exp(z[5])), float(math.exp(z[6]))

    B0 = np.asarray(config.gains.B, dtype=float)

    def bmat(b: float) -> Array:
        return B0 if keep_B else b * np.eye(2)

    def cost(z: Array) -> float:
        W, nu, b = unpack(z)
        G = t.T @ np.diag(W) @ t
        try:
            r = shape_rate(p, G, delta_of(G, nu), bmat(b), L, gamma)
        except np.linalg.LinAlgError:
            return 1e3
        return -math.log(r) if r > 0 and math.isfinite(r) else 1e3

    z0 = np.log(np.array([2.0, 2.0, 0.2, 0.4, 0.2, NU_MIN, min(0.5, b_max)]))
    res = minimize(cost, z0, method="Nelder-Mead", options={"maxfev": evals, "adaptive": True})
    W, nu, b = unpack(res.x)
    W = _round(W, 4)
    nu = float(_round(np.array(nu), 4))
    b = float(_round(np.array(b), 3))
    G = t.T @ np.diag(W) @ t
    rate = shape_rate(p, G, delta_of(G, nu), bmat(b), L, gamma)
    if keep_B:
        b = _scalar_B(config)
    return CentredDesign((float(mu_T[0]), float(mu_T[1])), W, nu, b, rate, weight_gamma)


def _scalar_B(config: Config) -> float:
    """``gains.B`` as the scalar b of ``B_i = b I`` (``nan`` when it is not one for every agent)."""
    B = np.asarray(config.gains.B, dtype=float)
    b = float(B[0, 0, 0])
    return b if bool(np.all(B == b * np.eye(2))) else math.nan


START_KICK_MAX = 0.3
""":func:`damped_design` keeps :func:`start_kick` at most this (dimensionless: the fraction of its
offset from the swarm an agent is thrown by its own start estimate).  Calibrated on
``sims/paper_fig4_7.toml``: the undamped fast design has 10.8 (the swarm implodes, mean radius
3.1 -> 0.7 m at t = 0.16 s, 48 m/s, agents 2 mm apart); the paper's gains 0.84 (vmax 7 m/s);
0.3 gives 14 m/s and no collision in the first second."""
DAMPED_EVALS = 800
"""Nelder-Mead evaluations of :func:`damped_design` (11 log-parameters)."""
DAMPED_START_RATIO = 0.05
""":func:`damped_design` starts from Δ's weights at this fraction of Γ's."""


def start_kick(p0: Array, Gamma: Array, Delta: Array, B: Array, lam2: float) -> float:
    r"""How far agent i's own start estimate throws it, as a fraction of the offset behind it:
    :math:`\max_i \rho(C_i^{-1} K_i)/\lambda_2` at the start positions ``p0`` (n, 2), with
    :math:`K_i = D\phi_i^T\Gamma D\phi_i` (stiffness) and
    :math:`C_i = B_i + D\phi_i^T\Delta D\phi_i` (damping).

    Estimator (17) starts at :math:`x_i(0) = \phi(p_i)` (``w(0) = 0``), not at the swarm's
    moments f: agent i's error :math:`e_i(0) = \phi(p_i) - f` pushes it with
    :math:`-D\phi_i^T\Gamma e_i`, a force that decays no slower than
    :math:`e^{-\lambda_2 t}` as the estimates agree.  A damped point mass
    :math:`\ddot x + C\dot x = F e^{-\lambda_2 t}` that starts at rest moves
    :math:`x(\infty) = C^{-1}F/\lambda_2` in all (integrate once; the restoring force
    neglected), so with :math:`e_i \approx D\phi_i\,\delta p_i` the ratio is
    :math:`C_i^{-1}K_i/\lambda_2`.  Far from the origin a centred Γ (:func:`centring`) makes
    :math:`K_i` at the start hundreds of times its value at the target (arms ``2|p - mu_T|``),
    which is why the fast design implodes (:data:`START_KICK_MAX`); Δ damps along the same
    arms, so it tames the start while it hardly slows the target."""
    from .moments import dphi

    D = dphi(np.asarray(p0, dtype=float))
    K = np.einsum("nki,kl,nlj->nij", D, np.asarray(Gamma, dtype=float), D)
    Bm = np.broadcast_to(np.asarray(B, dtype=float), K.shape)
    C = Bm + np.einsum("nki,kl,nlj->nij", D, np.asarray(Delta, dtype=float), D)
    return float(np.abs(np.linalg.eigvals(np.linalg.solve(C, K))).max()) / float(lam2)


@dataclass(frozen=True)
class DampedDesign:
    """A gain set of the damped centred family (:func:`damped_design`): P = Γ."""

    mu_T: tuple[float, float]
    W: Array
    """Γ's weights (5,) on (mu_x, mu_y, Sigma_xx, Sigma_xy, Sigma_yy)."""
    WD: Array
    """Δ's weights (5,), in the same coordinates."""
    B: float
    rate: float
    """Linearised slowest shape-mode rate at the final formation, 1/s (:func:`shape_rate`)."""
    kick: float
    """:func:`start_kick` of the design."""

    def _mat(self, w: Array) -> Array:
        from .certificates._sdp import sym

        t = centring(self.mu_T)
        return np.asarray(sym(t.T @ np.diag(w) @ t))

    @property
    def Gamma(self) -> Array:
        return self._mat(self.W)

    @property
    def Delta(self) -> Array:
        return self._mat(self.WD)

    def label(self) -> str:
        w = ", ".join(f"{x:.4g}" for x in self.W)
        wd = ", ".join(f"{x:.4g}" for x in self.WD)
        return (f"Gamma = T^T diag([{w}]) T, Delta = T^T diag([{wd}]) T, T centred at "
                f"({self.mu_T[0]:g}, {self.mu_T[1]:g}) m, P = Gamma, B = {self.B:.3g}, "
                f"start kick {self.kick:.2g}")  # fmt: skip


def damped_design(config: Config, lam2: float, mu_T: Sequence[float], *,
                  kick_max: float = START_KICK_MAX, evals: int = DAMPED_EVALS,
                  start: CentredDesign | None = None, keep_B: bool = False) -> DampedDesign:  # fmt: skip
    r"""Γ = T^T W T, Δ = T^T W_Δ T (W, W_Δ diagonal, :func:`centring` at ``mu_T``), B = bI and
    P = Γ (``gains.P = "Gamma"``: (19) holds for every Δ ⪰ 0, lemma ``psi_P.decrease``) that
    maximise the slowest shape-mode rate at the final formation (:func:`shape_rate`) with the
    start kick (:func:`start_kick`) at most ``kick_max``: Nelder-Mead in log-parameters (a
    penalty ``10 log(kick / kick_max)`` above it) from ``start`` (default
    :func:`centred_design` with ``weight_gamma=True``), Δ's weights at
    :data:`DAMPED_START_RATIO` of Γ's; b in [:data:`B_MIN`, 100] 1/s.

    Why: the undamped design (Δ = 0) is fast at the target (tau 0.73 s on the paper scenario)
    but throws the swarm together at the start (kick 10.8: agents 2 mm apart at t = 0.14 s,
    48 m/s).  Δ's damping grows with the same arms as Γ's stiffness, so it is strong at the
    start, where the arms are long, and weak at the target."""
    from scipy.optimize import minimize

    if start is None:
        start = centred_design(config, lam2, mu_T, weight_gamma=True, keep_B=keep_B)
    p = final_formation(config)
    L = _dense_laplacian(config, p)
    p0 = np.asarray(config.swarm.p0, dtype=float)
    t = centring(mu_T)
    gamma = float(config.estimator.gamma) if config.estimator.kind == "pi" else 0.0
    lo = np.array([-12.0] * 10 + [math.log(B_MIN)])
    hi = np.array([12.0] * 10 + [math.log(100.0)])

    def unpack(z: Array) -> tuple[Array, Array, float]:
        z = np.clip(z, lo, hi)
        return np.exp(z[:5]), np.exp(z[5:10]), float(math.exp(z[10]))

    B0 = np.asarray(config.gains.B, dtype=float)

    def evaluate(W: Array, WD: Array, b: float) -> tuple[float, float]:
        G, D = t.T @ np.diag(W) @ t, t.T @ np.diag(WD) @ t
        Bm = B0 if keep_B else b * np.eye(2)
        return (shape_rate(p, G, D, Bm, L, gamma), start_kick(p0, G, D, Bm, lam2))

    def cost(z: Array) -> float:
        try:
            r, k = evaluate(*unpack(z))
        except np.linalg.LinAlgError:
            return 1e3
        if not (r > 0 and math.isfinite(r) and math.isfinite(k)):
            return 1e3
        return -math.log(r) + 10.0 * max(0.0, math.log(k / kick_max))

    W0 = np.maximum(np.asarray(start.W, dtype=float), 1e-4)
    b0 = start.B if math.isfinite(start.B) else 1.0
    z0 = np.log(np.concatenate([W0, DAMPED_START_RATIO * W0, [max(b0, B_MIN)]]))
    res = minimize(cost, z0, method="Nelder-Mead", options={"maxfev": evals, "adaptive": True})
    W, WD, b = unpack(res.x)
    W, WD = _round(W, 4), _round(WD, 4)
    b = float(_round(np.array(b), 3))
    r, k = evaluate(W, WD, b)
    if keep_B:
        b = _scalar_B(config)
    return DampedDesign((float(mu_T[0]), float(mu_T[1])), W, WD, b, r, k)


def centred_sweep(config: Config, lam2: float, base: dict[str, Any], *,
                  keep_B: bool = False) -> list[SweepPoint]:  # fmt: skip
    """:func:`centred_design` linearised at the final centre and at the midpoint of the path
    (first to last waypoint centre), ν and Δ certified by :func:`synthesize` (Γ and ν held),
    the step from :func:`stable_step`, nominal runs batched by step (:func:`_simulate_points`).
    Rows as :func:`target_sweep`'s; ``[]`` for the ramp estimator or more than
    :data:`SETTLE_MAX_AGENTS` agents.  ``keep_B`` (``--fix B``): every design keeps the
    configured ``gains.B`` and none is written."""

    def gains_B(b: float) -> dict[str, Any]:
        return {} if keep_B else {"gains.B": b}

    if config.estimator.kind == "ramp" or config.n > SETTLE_MAX_AGENTS:
        return []
    mu_f = np.asarray(config.reference.waypoints[-1].mu, dtype=float)
    mu_0 = np.asarray(config.reference.waypoints[0].mu, dtype=float)
    cents = [tuple(mu_f)]
    if np.linalg.norm(mu_f - mu_0) > 1e-9:
        cents.append(tuple(0.5 * (mu_f + mu_0)))
    cands: list[tuple[dict[str, Any], Config, str, float, float, float]] = []
    for mu_T in cents:
        d = centred_design(config, lam2, mu_T, keep_B=keep_B)
        doc = _with(base, {"gains.Gamma": d.Gamma.tolist(), "gains.nu": d.nu, **gains_B(d.B)})
        try:
            cfg = config_from_dict(doc, source=config.source)
        except ConfigError:
            continue
        syn = synthesize(cfg, lam2, fix=("Gamma", "nu"))
        if syn.status != "pass":
            continue
        doc = _with(doc, {"gains.Delta": syn.Delta.tolist()})
        cand = _candidate(doc, config)
        if cand is not None:
            cands.append((cand[0], cand[1], d.label(), syn.nu, cand[2], cand[3]))
    if config.estimator.kind == "pi" and float(config.estimator.gamma) != 0.0:
        return _simulate_points(config, cands)  # Psi_P's derivation needs gamma = 0
    for mu_T in cents:  # Psi weighted by P = Gamma: Delta = 0 is certified for every Gamma
        d = centred_design(config, lam2, mu_T, weight_gamma=True, keep_B=keep_B)
        doc = _with(base, {"gains.Gamma": d.Gamma.tolist(), **gains_B(d.B), "gains.P": "Gamma",
                           "gains.Delta": 0.0})  # fmt: skip
        designs: list[tuple[dict[str, Any], str]] = [(doc, d.label())]
        if mu_T == cents[0]:  # at the target: damped by Delta so that the start does not implode
            dd = damped_design(config, lam2, mu_T, start=d, keep_B=keep_B)
            designs.append((_with(base, {"gains.Gamma": dd.Gamma.tolist(), **gains_B(dd.B),
                                         "gains.P": "Gamma", "gains.Delta": dd.Delta.tolist()}),
                            dd.label()))  # fmt: skip
        for doc, label in designs:
            try:
                cand = _candidate(doc, config)
            except ConfigError:
                continue
            if cand is not None:
                cands.append((cand[0], cand[1], label, float(config.gains.nu), cand[2], cand[3]))
    return _simulate_points(config, cands)


def _settle_note(config: Config) -> str:
    sm = settling_mode(config)
    return "" if sm is None else f"; why, in numbers: {sm.sentence()}"


def _parse_fix(text: str | None) -> tuple[str, ...]:
    if not text:
        return ()
    out = []
    for k in text.split(","):
        k = k.strip().removeprefix("gains.")
        if k not in FIXABLE:
            raise ConfigError("--fix", f"expected keys from {', '.join(FIXABLE)}, got {k!r}")
        out.append(k)
    return tuple(out)


def cli_main(args: Any) -> int:
    """``hyswarm tune CONFIG --out NEW.toml [--objective ...] [--fix KEYS] [--quick] [--budget S]``."""
    import sys

    from ._io import atomic_write_text

    config = load_config(args.config)
    fix = _parse_fix(getattr(args, "fix", None))
    if args.objective not in ("min-gain", "max-margin"):
        raise ConfigError("--objective", f"expected min-gain or max-margin, got {args.objective!r}")
    budget = float(getattr(args, "budget", DEFAULT_BUDGET_S))
    if not (math.isfinite(budget) and budget > 0):
        raise ConfigError("--budget", f"expected a positive number of seconds, got {budget!r}")
    out = Path(args.out)
    if out.resolve() == Path(args.config).resolve():
        raise ConfigError("--out", f"output {args.out!r} would overwrite the config")
    if out.exists() and out.is_dir():
        raise ConfigError("--out", f"{args.out!r} is a directory")

    def say(s: str) -> None:
        print(s, flush=True)

    res = tune(config, objective=args.objective, fix=fix, quick=bool(args.quick),
               budget_s=budget, say=say)  # fmt: skip
    if res.status == "pass" and res.doc is not None:
        changed = [d["key"] for d in _toml.key_diff(res.base_raw, res.doc)]
        header = (f"Tuned by `hyswarm tune {args.config}` ({args.objective}); changed: "
                  f"{', '.join(changed) or 'nothing'}.\nhyswarm validate passes this file.")  # fmt: skip
        atomic_write_text(out, _toml.dumps(res.doc, header=header))
        print(res.diff(), end="")
        print(f"tune: pass, written to {args.out}")
    else:
        if res.doc is not None:
            print(res.diff(), end="")
        why = "; ".join(f"{cid}" for cid, _ in res.blocking) or "see above"
        print(f"tune: {res.status} ({'no passing gain set found' if res.status == 'fail' else 'inconclusive'}; "
              f"blocking: {why}); {args.out} not written", file=sys.stderr)  # fmt: skip
    return res.exit_code
