r"""Has the formation been reached?  The final target judged in shape space, in physical units.

The simulated swarm's moments ``f`` and the final waypoint are both mapped to shape
variables in the canonical form of :func:`hyswarm.moments.shape_from_moments`
(``a1 >= a2``, ``θ ∈ (-π/2, π/2]``; a target written as ``(θ + π/2, a2, a1)`` is the
same formation), and compared component by component:

* centre error :math:`|\mu - \mu^*|`, metres, against ``sim.target_center_tol``;
* :math:`|a_1 - a_1^*|/a_1^*` and :math:`|a_2 - a_2^*|/a_2^*` against ``sim.target_axes_rtol``;
* orientation error :math:`|\theta - \theta^*|` modulo π, radians, against
  ``sim.target_theta_tol``, judged only when the target is anisotropic beyond the axes
  tolerance, :math:`(a_1^* - a_2^*)/(a_1^* + a_2^*) > ` ``target_axes_rtol`` (otherwise θ is
  undefined up to what the axes tolerance already admits).

This replaces the judgement "final Ξ <= 0.05" on raw moments, which is neither in the
user's units nor scale-free: Ξ scales with Γ, and raw second moments are
:math:`\mu^2 + \sigma^2`, so far from the origin a small Ξ hides a large shape error
(:func:`moment_conditioning` gives the number).

The check is empirical (evidence ``simulation``): Ψ's decrease (19) gives
:math:`v \to 0`, :math:`E \to 0` and :math:`\nabla\Xi \to 0`, not :math:`f \to f^*`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import moments
from .verdict import Check, Status

__all__ = [
    "AXIS_SCALE_FLOOR",
    "ShapeError",
    "Tolerances",
    "moment_conditioning",
    "moment_conditioning_check",
    "shape_errors",
    "target_check",
]

Array = NDArray[np.float64]

AXIS_SCALE_FLOOR = 1e-3
"""A target axis below ``AXIS_SCALE_FLOOR * (a1* + a2*)`` (a nearly collinear target) is
compared relative to that floor instead of to itself."""


@dataclass(frozen=True)
class Tolerances:
    """Shape-space target tolerances (the ``sim.target_*`` config keys)."""

    center: float = 0.1
    """Centre error, metres."""
    axes_rtol: float = 0.05
    """a1, a2 errors relative to the target's a1, a2."""
    theta: float = 0.05
    """Orientation error modulo π, radians."""

    @classmethod
    def from_config(cls, config: Any) -> Tolerances:
        s = config.sim
        return cls(s.target_center_tol, s.target_axes_rtol, s.target_theta_tol)

    def to_dict(self) -> dict[str, float]:
        return {"center_m": self.center, "axes_rtol": self.axes_rtol, "theta_rad": self.theta}


@dataclass(frozen=True)
class ShapeError:
    """Shape-space errors of moments ``f`` (any leading shape) against one target."""

    center: Array
    """Centre error, metres."""
    a1: Array
    """Relative error of a1."""
    a2: Array
    """Relative error of a2."""
    theta: Array
    """Orientation error modulo π, radians (``nan`` where not judged)."""
    theta_judged: bool
    """Whether the target is anisotropic enough for θ to be defined (module docstring)."""

    def within(self, tol: Tolerances) -> NDArray[np.bool_]:
        ok = (self.center <= tol.center) & (self.a1 <= tol.axes_rtol) & (self.a2 <= tol.axes_rtol)
        if self.theta_judged:
            ok &= self.theta <= tol.theta
        return np.asarray(ok)

    def slack(self, tol: Tolerances) -> Array:
        """Smallest normalised slack ``1 - error/tolerance`` over the judged components."""
        s = np.minimum(np.minimum(1 - self.center / tol.center, 1 - self.a1 / tol.axes_rtol),
                       1 - self.a2 / tol.axes_rtol)  # fmt: skip
        if self.theta_judged:
            s = np.minimum(s, 1 - self.theta / tol.theta)
        return np.asarray(s)


def _canonical(mu: ArrayLike, theta: float, a1: float, a2: float) -> tuple[Array, float, float, float]:
    f = moments.moments_from_shape(np.asarray(mu, dtype=float), theta, a1, a2)
    m, th, b1, b2 = moments.shape_from_moments(f)
    return m, float(th), float(b1), float(b2)


def shape_errors(
    f: ArrayLike,
    mu: ArrayLike,
    theta: float,
    a1: float,
    a2: float,
    *,
    axes_rtol: float,
    axis_floor: float = 0.0,
) -> ShapeError:
    """Errors of moments ``f (..., 5)`` against the target shape ``(mu, theta, a1, a2)``.

    Both are taken to the canonical form first, so that ``(θ + π/2, a2, a1)`` and
    ``(θ + π, a1, a2)`` describe the same target.  An axis error is relative to
    ``max(a*, AXIS_SCALE_FLOOR (a1* + a2*), axis_floor)``: ``axis_floor`` (m², e.g. the
    square of the centre tolerance) keeps a point target (``a1* = a2* = 0``) judgeable.
    """
    m_t, th_t, a1_t, a2_t = _canonical(mu, theta, a1, a2)
    m, th, b1, b2 = moments.shape_from_moments(np.asarray(f, dtype=float))
    floor = max(AXIS_SCALE_FLOOR * (a1_t + a2_t), axis_floor)
    if floor <= 0.0:
        raise ValueError("shape_errors: a point target (a1 = a2 = 0) needs axis_floor > 0")
    center = np.hypot(m[..., 0] - m_t[0], m[..., 1] - m_t[1])
    e1 = np.abs(b1 - a1_t) / max(a1_t, floor)
    e2 = np.abs(b2 - a2_t) / max(a2_t, floor)
    judged = (a1_t - a2_t) > axes_rtol * (a1_t + a2_t)
    d = np.mod(np.asarray(th) - th_t + 0.5 * np.pi, np.pi) - 0.5 * np.pi
    if not judged and a1_t != a2_t:
        # theta unjudged, yet the target is anisotropic: the axes must also hold in the
        # target's own frame (a near-isotropic target turned by pi/2 has its axes swapped)
        c, s2 = np.cos(d) ** 2, np.sin(d) ** 2
        e1 = np.maximum(e1, np.abs(b1 * c + b2 * s2 - a1_t) / max(a1_t, floor))
        e2 = np.maximum(e2, np.abs(b1 * s2 + b2 * c - a2_t) / max(a2_t, floor))
    eth = np.abs(d) if judged else np.full(np.shape(th), np.nan)
    return ShapeError(np.asarray(center), np.asarray(e1), np.asarray(e2), np.asarray(eth), judged)


def moment_conditioning(mu: ArrayLike) -> float:
    r"""Condition number of the Jacobian of ``(μ, covariance) -> raw moments`` at centre ``mu``.

    :math:`f = [\mu_x, \mu_y, C_{xx} + \mu_x^2, C_{xy} + \mu_x\mu_y, C_{yy} + \mu_y^2]`,
    so the Jacobian is :math:`[[I_2, 0], [J_\mu, I_3]]` with
    :math:`J_\mu = [[2\mu_x, 0], [\mu_y, \mu_x], [0, 2\mu_y]]`; its condition number is 1
    at the origin and grows like :math:`|\mu|^2`.
    """
    J = _jacobian(mu)
    return float(np.linalg.cond(J))


def _jacobian(mu: ArrayLike) -> Array:
    mx, my = (float(u) for u in np.asarray(mu, dtype=float))
    J = np.eye(5)
    J[2:, :2] = [[2 * mx, 0.0], [my, mx], [0.0, 2 * my]]
    return J


def target_check(
    t: ArrayLike, f: ArrayLike, config: Any, *, settle_time: float = 5.0
) -> Check:
    """``sim.target-reached``: the formation at the end of the run against the final waypoint.

    Inconclusive when the run ends less than ``settle_time`` after the last waypoint or
    with non-finite moments.  The data carry the target, the final shape, the errors,
    the tolerances (``Tolerances.to_dict``) and ``within_since`` (the start of the
    final stretch of samples inside every tolerance, ``None`` if the last is outside).
    """
    t = np.asarray(t, dtype=float)
    f = np.asarray(f, dtype=float)
    tol = Tolerances.from_config(config)
    wp = config.reference.waypoints[-1]
    # a point target is judged on axes in units of the centre tolerance squared (m^2)
    err = shape_errors(f, wp.mu, wp.theta, wp.a1, wp.a2, axes_rtol=tol.axes_rtol,
                       axis_floor=tol.center**2)  # fmt: skip
    m_t, th_t, a1_t, a2_t = _canonical(wp.mu, wp.theta, wp.a1, wp.a2)
    title = "formation reached at the end of the run (empirical)"
    t_final = float(t[-1])
    fin = f[-1]
    mu, th, a1, a2 = moments.shape_from_moments(fin)
    data: dict[str, Any] = {
        "target": {"mu": m_t.tolist(), "theta": th_t, "a1": a1_t, "a2": a2_t},
        "final": {"t": t_final, "mu": np.asarray(mu).tolist(), "theta": float(th),
                  "a1": float(a1), "a2": float(a2)},
        "errors": {"center_m": float(err.center[-1]), "a1_rel": float(err.a1[-1]),
                   "a2_rel": float(err.a2[-1]),
                   "theta_rad": float(err.theta[-1]) if err.theta_judged else None},
        "tolerances": tol.to_dict(),
        "theta_judged": err.theta_judged,
        "settle_time": settle_time,
    }  # fmt: skip
    note = ("empirical: Psi's decrease gives grad Xi -> 0, not f -> f*; this is what the "
            "simulated run reached")  # fmt: skip
    if not np.all(np.isfinite(fin)):
        return Check("sim.target-reached", title, "inconclusive", None,
                     f"final moments not finite at t = {t_final:.6g}", data, "simulation")  # fmt: skip
    parts = [f"centre error {err.center[-1]:.3g} m (tol {tol.center:g} m)",
             f"a1 {float(a1):.4g} vs {a1_t:.4g} ({100 * err.a1[-1]:.3g}%, tol {100 * tol.axes_rtol:g}%)",
             f"a2 {float(a2):.4g} vs {a2_t:.4g} ({100 * err.a2[-1]:.3g}%)"]  # fmt: skip
    if err.theta_judged:
        parts.append(f"theta error {err.theta[-1]:.3g} rad (tol {tol.theta:g} rad)")
    else:
        parts.append("theta not judged (target a1 = a2 within the axes tolerance)"
                     + ("; axes errors taken in the target's frame" if a1_t != a2_t else ""))
    ok = err.within(tol)
    since = None
    if ok[-1]:
        out = np.flatnonzero(~ok)
        since = float(t[out[-1] + 1]) if out.size else float(t[0])
    data["within_since"] = since
    margin = float(err.slack(tol)[-1])
    last_move = config.reference.waypoints[-1].t
    if t_final - last_move < settle_time:
        return Check("sim.target-reached", title, "inconclusive", margin,
                     f"run ends at t = {t_final:.6g} s, less than {settle_time:g} s after the "
                     f"reference settles (t = {last_move:g} s); " + "; ".join(parts),
                     data, "simulation")  # fmt: skip
    status: Status = "pass" if ok[-1] else "fail"
    head = (f"within tolerance since t = {since:.4g} s: " if since is not None
            else f"not reached at t = {t_final:.6g} s: ")  # fmt: skip
    return Check("sim.target-reached", title, status, margin,
                 head + "; ".join(parts) + f" ({note})", data, "simulation")  # fmt: skip


def moment_conditioning_check(f_final: ArrayLike, config: Any, *, xi_tol: float) -> Check:
    r"""Audit finding (``info``): raw moments are ill-conditioned away from the origin.

    Gives the condition number of the ``(μ, covariance) -> moments`` Jacobian at the final
    centre and at the origin, and the largest shape error (in ``(μ, C)`` coordinates, the
    Euclidean norm) that a final ``Ξ <= xi_tol`` admits with this Γ:
    :math:`\sqrt{\Xi_{tol} / \lambda_{min}(J^T \Gamma J)}`.
    """
    f_final = np.asarray(f_final, dtype=float)
    mu = f_final[:2] if np.all(np.isfinite(f_final[:2])) else np.zeros(2)
    J = _jacobian(mu)
    G = np.asarray(config.gains.Gamma, dtype=float)
    lam = float(np.linalg.eigvalsh(J.T @ G @ J)[0])
    hidden = math.sqrt(xi_tol / lam) if lam > 0 else math.inf
    cond = float(np.linalg.cond(J))
    data = {"condition_number": cond, "condition_number_origin": 1.0,
            "center": mu.tolist(), "xi_tol": xi_tol, "hidden_shape_error": hidden}  # fmt: skip
    return Check("sim.moment-conditioning", "raw moments are ill-conditioned away from the origin",
                 "info", None,
                 f"audit finding: the Jacobian of (mu, covariance) -> raw moments has condition "
                 f"number {cond:.4g} at the final centre ({mu[0]:.3g}, {mu[1]:.3g}) m (1 at the "
                 f"origin); with this Gamma a final Xi <= {xi_tol:g} admits a shape error up to "
                 f"{hidden:.3g} (norm in mu [m] and covariance [m^2]), which is why the target "
                 "is judged in shape space (sim.target-reached)", data, "floating-point")  # fmt: skip
