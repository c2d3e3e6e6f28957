r"""The gain set under test, as plain data a report shows and the advice reasons on.

:func:`gain_set` turns a :class:`~hyswarm.config.Config` into a JSON-ready dict
(``B``, ``Delta``, ``Gamma``, ``nu``, the estimator, the avoidance gains, ``max_step``,
the optional ``[deployment]`` section).  Per-agent matrices are grouped by value:
``[{"agents": "all", "value": ...}]`` or one entry per distinct value with the agent
indices.  A value is written compactly: a scalar when it is a multiple of the
identity, the diagonal when it is diagonal, the full matrix otherwise (the forms the
config accepts, so a row can be pasted back into the TOML).

:func:`rk4_stable_step` bounds the step of the integrator with the engine's bound on the
closed loop's fastest linear rate (:func:`hyswarm.stiffness.rate_bound`: the damping
:math:`B_i + D\phi(p_i)^T\Delta_i D\phi(p_i)` of law (16), the Γ coupling through Dφ, the
estimator) over the positions visited.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..solver import RK4_REAL_STABILITY

__all__ = [
    "RK4_REAL_STABILITY",
    "compact",
    "format_value",
    "formation_points",
    "gain_set",
    "rk4_stable_step",
]


_GROUP_RTOL = 1e-12
"""Two agents' gains are grouped when equal up to this fraction of the gain's size."""


def compact(m: ArrayLike) -> float | list[float] | list[list[float]]:
    """A square matrix as the config writes it: scalar (× I), diagonal list, or full matrix."""
    a = np.asarray(m, dtype=float)
    if a.ndim == 0:
        return float(a)
    scale = float(np.max(np.abs(a))) if a.size else 0.0
    off = a - np.diag(np.diag(a))
    if np.all(np.abs(off) <= _GROUP_RTOL * max(scale, 1e-300)):
        d = np.diag(a)
        if np.all(np.abs(d - d[0]) <= _GROUP_RTOL * max(scale, 1e-300)):
            return float(d[0])
        return [float(x) for x in d]
    return [[float(x) for x in row] for row in a]


def _groups(per_agent: NDArray[np.float64]) -> list[dict[str, Any]]:
    """Per-agent matrices ``(n, k, k)`` grouped by value, in order of first agent."""
    n = per_agent.shape[0]
    scale = max(float(np.max(np.abs(per_agent))) if per_agent.size else 0.0, 1e-300)
    flat = per_agent.reshape(n, -1)
    label = np.full(n, -1)
    groups: list[dict[str, Any]] = []
    for i in range(n):  # configuration data, not a hot path: n groups at most
        if label[i] >= 0:
            continue
        same = np.all(np.abs(flat - flat[i]) <= _GROUP_RTOL * scale, axis=1) & (label < 0)
        label[same] = len(groups)
        idx = np.flatnonzero(same)
        groups.append(
            {
                "agents": "all" if idx.size == n else [int(j) for j in idx],
                "value": compact(per_agent[i]),
            }
        )
    return groups


def gain_set(config: Any) -> dict[str, Any]:
    """The gain set of ``config`` (see the module docstring), JSON-ready."""
    g = config.gains
    est = config.estimator
    out: dict[str, Any] = {
        "B": _groups(np.asarray(g.B, dtype=float)),
        "Delta": _groups(np.asarray(g.Delta, dtype=float)),
        "Gamma": compact(g.Gamma),
        "nu": float(g.nu),
        # Psi's weight of the estimation error: "Gamma", a written matrix, or None ((1+nu)I)
        "P": "Gamma" if g.P_is_gamma else (None if g.P is None else compact(g.P)),
        "estimator": {"kind": est.kind, "gamma": float(est.gamma), "alpha": float(est.alpha)},
        "avoidance": None,
        "max_step": float(config.sim.max_step),
        "t_end": float(config.sim.t_end),
        "n": int(config.n),
        "topology": str(config.network.topology),
        "radius": None if config.network.radius is None else float(config.network.radius),
        "last_waypoint_t": float(config.reference.waypoints[-1].t),
        "formation_points": formation_points(config).tolist(),
    }
    av = config.avoidance
    if av is not None:
        out["avoidance"] = {
            "r_s": float(av.r_s),
            "alpha_s_deg": math.degrees(av.alpha_s),
            "k_gyro": float(av.k_gyro),
            "k_brake": float(av.k_brake),
            "agents_as_obstacles": bool(av.agents_as_obstacles),
            "safety_radius": float(av.safety_radius),
            "hysteresis_r": float(av.hysteresis_r),
            "hysteresis_deg": math.degrees(av.hysteresis_alpha),
        }
    raw = getattr(config, "raw", None) or {}
    dep = raw.get("deployment") if isinstance(raw, Mapping) else None
    if isinstance(dep, Mapping):
        out["deployment"] = dict(dep)
    return out


def formation_points(config: Any) -> NDArray[np.float64]:
    """Where the swarm should be: the start positions and the spanning-rectangle corners (8)
    of every waypoint, ``(m, 2)`` [m].  The advice bounds the integrator's step over these
    (and over the finite part of a trace near them)."""
    from .. import moments

    pts = [np.asarray(config.swarm.p0, dtype=float).reshape(-1, 2)]
    for w in config.reference.waypoints:
        pts.append(moments.spanning_rectangle(w.mu, w.theta, w.a1, w.a2, config.n))
    return np.concatenate(pts, axis=0)


def format_value(v: Any, digits: int = 4) -> str:
    """A compact gain value as TOML-like text: ``4``, ``[40, 40, 0.05]``, ``[[1, 0], [0, 1]]``."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return f"{float(v):.{digits}g}"
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{k} = {format_value(x, digits)}" for k, x in v.items()) + " }"
    if isinstance(v, Sequence):
        return "[" + ", ".join(format_value(x, digits) for x in v) + "]"
    return str(v)


def _as_square(v: Any, k: int) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        return float(a) * np.eye(k)
    if a.ndim == 1:
        return np.diag(a)
    return a


def rk4_stable_step(B: Any, Delta: Any, positions: ArrayLike, gains: Mapping[str, Any]) -> float:
    r"""Largest RK4 step stable at ``positions`` (at rest on target), from the one bound on
    the closed loop's fastest rate, :func:`hyswarm.stiffness.rate_bound` (module docstring).

    ``B`` and ``Delta`` are compact values (the caller picks the group); Γ, the estimator
    and ``n`` (:math:`\lambda_{max}(L) \le n`, unit weights) come from the gain set
    ``gains`` (:func:`gain_set`).  Avoidance off, as at the formation.
    """
    from .. import stiffness

    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1)]
    est = gains.get("estimator") or {}
    rate = stiffness.rate_bound(
        p, _as_square(B, 2), _as_square(gains.get("Gamma", 0.0), 5), _as_square(Delta, 5),
        kind=str(est.get("kind", "pi")), gamma=float(est.get("gamma", 0.0)),
        alpha=float(est.get("alpha", 0.0)), lam_max=float(gains.get("n", 0)),
    )  # fmt: skip
    return float(stiffness.stable_step(rate[0]))
