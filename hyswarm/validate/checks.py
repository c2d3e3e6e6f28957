r"""Structural, reference and graph checks of ``hyswarm validate``.

Configuration loading already rejects invalid gains; these checks report the
*margins* of the conditions the paper's analysis needs (B_i + B_i^T > 0 and
(19); Gamma > 0 (15); Delta_i >= 0 (16); nu > 0 (18); gamma >= 0 (17); alpha > 0
(14); braking and gyroscopic gains (20)), the realisability of the reference and
the connectivity of the communication graph (section 4 assumes it connected).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import graphs, moments
from ..config import Config
from ..verdict import Check

__all__ = [
    "LAMBDA2_RTOL",
    "graph_check",
    "initial_laplacian",
    "make",
    "realisability_check",
    "structural_checks",
]

LAMBDA2_RTOL = 1e-12
"""A connected graph (decided on its edge set) whose lambda2 is below this fraction of its
weight scale (the largest edge weight) is *inconclusive*: its slowest consensus mode is 10^12
times slower than an edge, e.g. a bridge of weight 1e-12.  Relative, so a path of 10^5 unit
edges (lambda2 = 2(1 - cos(pi/n)) = 9.9e-10) is connected, not 'that slow'."""


def _weight_scale(L: Any) -> float:
    """The largest edge weight of the Laplacian ``L`` (0 without edges)."""
    import scipy.sparse as sp

    a = sp.coo_array(L)
    w = -a.data[(a.row != a.col) & (a.data < 0)]
    return float(w.max()) if w.size else 0.0


# ----------------------------------------------------------------------------- structural


def make(
    id: str,
    title: str,
    ok: bool | None,
    margin: float | None,
    detail: str,
    evidence: str = "floating-point",
    **data: Any,
) -> Check:
    status = "inconclusive" if ok is None else ("pass" if ok else "fail")
    return Check(id=id, title=title, status=status, margin=margin, detail=detail, data=data,  # type: ignore[arg-type]
                 evidence=evidence)  # type: ignore[arg-type]  # fmt: skip


def _exactly_definite(mats: np.ndarray, *, strict: bool, symmetrise: bool = False) -> bool:
    """Every distinct matrix of the stack ``mats`` (..., k, k) is PSD (PD if ``strict``),
    decided by exact rational LDL^T of the decimals the config wrote (round-off cannot move it).
    ``symmetrise`` decides it for ``M + M^T`` (formed exactly)."""
    from ..rigorous.definite import definite

    return definite(mats, strict=strict, symmetrise=symmetrise)


def structural_checks(config: Config) -> list[Check]:
    """Margins of the gain conditions of (16)-(21) for this gain set.

    Loading already rejects a violation; here each condition reports how much room it has.
    """
    g = config.gains
    out: list[Check] = []
    sym = g.B + np.swapaxes(g.B, -1, -2)
    eb = np.linalg.eigvalsh(sym).min(axis=-1)
    a = int(np.argmin(eb))
    out.append(
        make(
            "gains.B",
            "B_i + B_i^T positive definite (19)",
            _exactly_definite(np.asarray(g.B), strict=True, symmetrise=True),
            float(eb.min()),
            f"min eigenvalue of B_i + B_i^T over agents = {eb.min():.4g} (agent {a}); "
            "definiteness decided by exact LDL^T",
            "exact",
        )
    )
    eg = float(np.linalg.eigvalsh(g.Gamma).min())
    out.append(
        make(
            "gains.Gamma",
            "Gamma symmetric positive definite (15)",
            _exactly_definite(np.asarray(g.Gamma), strict=True, symmetrise=True),
            eg,
            f"min eigenvalue of Gamma = {eg:.4g}; Gamma = (1+nu)I would cancel the cross term of dPsi/dt"
            if eg > 0
            else f"Gamma has eigenvalue {eg:.4g} <= 0",
            "exact",
        )
    )
    ed = float(np.linalg.eigvalsh(g.Delta).min())
    dmax = float(np.abs(g.Delta).max())
    out.append(
        make(
            "gains.Delta",
            "Delta_i symmetric positive semidefinite (16)",
            _exactly_definite(np.asarray(g.Delta), strict=False, symmetrise=True),
            ed,
            "Delta = 0: the second damping term of (16) is off (as in the paper's simulations)"
            if dmax == 0.0
            else f"min eigenvalue of Delta_i over agents = {ed:.4g}",
            "exact",
        )
    )
    out.append(
        make(
            "gains.nu", "nu > 0 (18)", g.nu > 0, float(g.nu), f"nu = {g.nu:g} in Psi = V + (1+nu)U",
            "exact",
        )
    )
    est = config.estimator
    if est.kind == "pi":
        out.append(
            make(
                "estimator.gains",
                "forgetting factor gamma >= 0 (17)",
                est.gamma >= 0,
                float(est.gamma),
                f"gamma = {est.gamma:g}"
                + (
                    ""
                    if est.gamma == 0
                    else " > 0: estimates carry a bias (see estimator.tracking)"
                ),
            )
        )
    elif est.kind == "ramp":
        out.append(
            make(
                "estimator.gains",
                "ramp-tracking gain alpha > 0 (14)",
                est.alpha > 0,
                float(est.alpha),
                f"alpha = {est.alpha:g}",
            )
        )
    av = config.avoidance
    if av is None:
        out.append(
            make("avoidance.gains", "braking and gyroscopic gains (20)", True, None,
                 "no [avoidance] section: modes TLB/TRB never entered")
        )  # fmt: skip
    else:
        ok = av.k_brake > 0 and av.k_gyro >= 0 and av.r_s > av.safety_radius
        out.append(
            make(
                "avoidance.gains",
                "braking D = (k_b/d)I > 0, gyroscopic S = sigma (k_g/d)J skew (20), shell r_s > safety",
                ok,
                float(min(av.k_brake, av.r_s - av.safety_radius)),
                f"k_brake = {av.k_brake:g}, k_gyro = {av.k_gyro:g}, r_s = {av.r_s:g}, "
                f"alpha_s = {math.degrees(av.alpha_s):g} deg, safety radius = {av.safety_radius:g}",
            )
        )
    return out


def realisability_check(config: Config, *, samples: int = 401) -> Check:
    """Every waypoint realisable, decided exactly; the smallest covariance eigenvalue reported.

    A waypoint given as raw moments ``f``: exact LDL^T of its covariance from the decimals
    written (:func:`~hyswarm.certificates.rigorous_checks.covariance_exact`).  A waypoint given
    by shape: (9) is :math:`R(\theta)\\,\\mathrm{diag}(a_1, a_2)R(\theta)^T`, PSD iff
    :math:`a_1, a_2 \\ge 0` (exact comparisons).  Between waypoints the reference interpolates
    the shape variables, so :math:`a_1(t), a_2(t)` are convex combinations of non-negative
    values: realisable at every ``t``.  The floating-point margin (sampled along the reference)
    is reported, never compared with a tolerance.
    """
    from collections.abc import Mapping

    from ..certificates.rigorous_checks import covariance_exact

    wps = config.reference.waypoints
    raw = getattr(config, "raw", None) or {}
    ref = raw.get("reference") if isinstance(raw, Mapping) else None
    raw_wps = ref.get("waypoints", []) if isinstance(ref, Mapping) else []
    kinds = []
    for k, w in enumerate(wps):
        if k < len(raw_wps) and isinstance(raw_wps[k], Mapping) and "f" in raw_wps[k]:
            kinds.append(covariance_exact(w.f, decimal=True)[0])
        elif w.a1 >= 0 and w.a2 >= 0:
            kinds.append("pd" if w.a1 > 0 and w.a2 > 0 else "psd")
        else:
            kinds.append("not_psd")
    m_wp = np.array([float(moments.realisability_margin(w.f)) for w in wps])
    t = np.linspace(0.0, max(config.sim.t_end, wps[-1].t), samples)
    m_t = np.asarray(moments.realisability_margin(config.reference.f_star(t)))
    bad = [k for k, s in enumerate(kinds) if s == "not_psd"]
    k = bad[0] if bad else int(np.argmin(m_wp))
    margin = float(min(m_wp.min(), m_t.min()))
    return make(
        "reference.realisable",
        "every waypoint realisable: covariance of f* positive semidefinite",
        not bad,
        margin,
        (f"waypoint {k} at t={wps[k].t:g} is not realisable: its covariance is not PSD (exact "
         f"LDL^T; smallest eigenvalue {m_wp[k]:.4g})" if bad else
         f"min covariance eigenvalue {margin:.4g} (waypoint {k} at t={wps[k].t:g}: {m_wp[k]:.4g})")
        + ("; degenerate (collinear) target" if "psd" in kinds and not bad else ""),
        evidence="exact",
        waypoint_margins=m_wp,
        waypoint_kinds=kinds,
    )  # fmt: skip


def initial_laplacian(config: Config) -> Any:
    """Laplacian of the communication graph at ``t = 0`` (radius graphs from ``p0``)."""
    n = config.n
    if config.network.topology == "radius":
        assert config.network.radius is not None
        return graphs.laplacian(graphs.radius_edges(config.swarm.p0, config.network.radius), n=n)
    return graphs.laplacian(config.network.edges, n=n)


def graph_check(config: Config, L: Any) -> Check:
    """Connectivity and :math:`\\lambda_2` of the graph at the start (section 4 assumes connected)."""
    lam2 = float(graphs.lambda2(L))
    connected = bool(graphs.is_connected(L))
    net = config.network
    what = net.topology + (f" (radius {net.radius:g})" if net.radius is not None else "")
    # connectivity is decided on the edge set; a lambda2 of a connected graph below
    # LAMBDA2_RTOL of the weight scale (a near-cut, e.g. a bridge of weight 1e-12) is not
    # "disconnected": inconclusive
    floor = LAMBDA2_RTOL * _weight_scale(L)
    ok = (lam2 > floor or None) if connected else False
    return make(
        "graph.initial",
        "communication graph connected at t = 0 (lambda2 > 0)",
        ok,
        lam2,
        f"{what}: lambda2 = {lam2:.4g}"
        + ("" if connected else ", graph DISCONNECTED: estimates cannot reach consensus")
        + (
            f", connected (edge set) but lambda2 below {LAMBDA2_RTOL:g} x the largest edge "
            f"weight ({floor:.3g}): consensus is that slow"
            if ok is None
            else ""
        ),
    )
