"""LMI/SDP certificates, each re-checked in numpy independently of the solver (``hyswarm check``).

Modules (one concept each):

* :mod:`._sdp` — solve with cvxpy + Clarabel, re-check eigenvalues, classify;
* :mod:`.spectral` — :math:`\\lambda_2(L) \\ge t` (direct SDP, disagreement-subspace SDP, and a
  structured sparse-inertia path for large graphs) and :math:`\\lambda_{max}(L) \\le t`;
* :mod:`.realisability` — every waypoint's :math:`f^*` has a PSD covariance;
* :mod:`.estimator_lmi` — per-mode Lyapunov LMIs, H-infinity / steady errors of (13), (14),
  (17), and the Kronecker CQLF over switching topologies;
* :mod:`.cqlf` — common quadratic Lyapunov functions, dual no-CQLF certificates,
  divergent switching sequences, the linearised N/TLB/TRB loops of (21);
* :mod:`.gain_condition` — the Ψ-decrease condition behind (19) and the smallest Δ.

Entry points: :func:`run_checks` (``config -> list[Check]``) and :func:`cli_main`.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from typing import Any

import numpy as np

from ..verdict import Check, Result, combine
from ._sdp import EPS, RECHECK_TOL, make_check
from .cqlf import avoidance_mode_systems, common_lyapunov, cqlf_check
from .estimator_lmi import per_mode_checks, switching_topology_check, universal_interval
from .gain_condition import gain_condition, gain_condition_check, minimal_delta
from .realisability import realisability_check, waypoints_checks
from .rigorous_checks import lyapunov_exact
from .spectral import (
    certify_lambda2,
    certify_lambda_max,
    lambda2_check,
    lambda_max_check,
    ldl_inertia,
)

__all__ = [
    "EPS",
    "RECHECK_TOL",
    "certify_lambda2",
    "certify_lambda_max",
    "cli_main",
    "common_lyapunov",
    "cqlf_check",
    "format_table",
    "gain_condition",
    "gain_condition_check",
    "lambda2_check",
    "lambda_max_check",
    "ldl_inertia",
    "minimal_delta",
    "per_mode_checks",
    "realisability_check",
    "run_checks",
    "switching_topology_check",
]

DENSE_SPECTRUM_MAX = 500
"""Up to this many agents the per-mode LMIs use the exact (dense) spectrum."""

RADIUS_SWITCHING_NOTE = (
    "path <-> complete (both are radius graphs: agents on a line spaced 0.9*radius, or "
    "all within a disc of diameter < radius)"
)


def _initial_laplacian(config: Any) -> Any:
    from ..graphs import laplacian, radius_edges

    net = config.network
    p0 = np.asarray(config.swarm.p0, dtype=float)
    n = int(config.swarm.n)
    edges = net.edges if net.edges is not None else radius_edges(p0, float(net.radius))
    return laplacian(np.asarray(edges).reshape(-1, 2), n=n)


def _target_points(config: Any) -> np.ndarray:
    """The final waypoint's centre and its 1-sigma axis points (5, 2)."""
    wp = config.reference.waypoints[-1]
    mu = np.asarray(wp.mu, dtype=float)
    th = float(wp.theta)
    r = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    a1, a2 = np.sqrt(max(float(wp.a1), 0.0)), np.sqrt(max(float(wp.a2), 0.0))
    offs = np.array([[0.0, 0.0], [a1, 0.0], [-a1, 0.0], [0.0, a2], [0.0, -a2]])
    return mu + offs @ r.T


def _dphi(p: np.ndarray) -> np.ndarray:
    from ..moments import dphi

    return np.asarray(dphi(p), dtype=float)


def avoidance_families(config: Any) -> tuple[float, list[tuple[int, int, Any, list[Any], list[str]]]]:
    """``d_min`` and, per distinct ``(B_i, Delta_i)`` and target point, the vertex systems of
    :func:`avoidance_checks` (``(i, k, p, systems, labels)``); also what
    ``verify-certificate --config`` compares a ``lyapunov`` certificate's ``A_k`` with."""
    av = config.avoidance
    g = np.asarray(config.gains.Gamma, dtype=float)
    d_min = float(av.safety_radius) or 0.5 * float(config.swarm.min_separation) or 0.1 * av.r_s
    d_min = min(d_min, float(av.r_s))
    bs = np.asarray(config.gains.B, dtype=float)
    ds = np.asarray(config.gains.Delta, dtype=float)
    # distinct (B_i, Delta_i) pairs
    flat = np.concatenate([bs.reshape(len(bs), -1), ds.reshape(len(ds), -1)], axis=1)
    _, idx = np.unique(flat, axis=0, return_index=True)
    pts = _target_points(config)
    fams = []
    for i in np.sort(idx):
        for k, p in enumerate(pts):
            dp = _dphi(p[None])[0]
            systems, labels = avoidance_mode_systems(
                bs[i],
                dp.T @ g @ dp,
                k_gyro=av.k_gyro,
                k_brake=av.k_brake,
                d_min=d_min,
                r_s=av.r_s,
                damping=dp.T @ ds[i] @ dp,
            )
            fams.append((int(i), k, p, systems, labels))
    return d_min, fams


def avoidance_checks(config: Any, *, eps: float = EPS) -> list[Check]:
    """CQLF across the linearised N/TLB/TRB loops at the target formation's sample points.

    Stiffness :math:`K = D\\phi(p)^T\\Gamma D\\phi(p)` (the gradient term of (16) with the
    estimator state ``w`` frozen, so :math:`\\partial x_i/\\partial p_i = D\\phi(p_i)`), damping
    :math:`B_i + D\\phi^T\\Delta_iD\\phi`, avoidance frozen at :math:`d \\in [d_{min}, r_s]` with
    :math:`d_{min}` the safety radius (or half the minimum separation, or :math:`r_s/10`).
    A grid over positions is evidence, not a proof between the sampled points.
    """
    av = config.avoidance
    d_min, families = avoidance_families(config)
    out = []
    results = []
    certs: list[Any] = []
    all_proved = True
    for i, k, p, systems, labels in families:
        res = cqlf_check(systems, id="avoidance.cqlf", title="", eps=eps, labels=labels)
        proved = False
        if res.status == "pass" and "P" in res.data:
            proved, cert = lyapunov_exact(res.data["P"], systems)
            if proved:
                certs.append(cert)
        results.append((int(i), k, p, res))
        all_proved = all_proved and proved
    statuses = [r.status for *_, r in results]
    status = combine(statuses)
    margins = [r.margin for *_, r in results if r.margin is not None]
    worst = min(results, key=lambda x: x[3].margin if x[3].margin is not None else -np.inf)
    out.append(
        make_check(
            "avoidance.cqlf",
            "CQLF across linearised N/TLB/TRB loops (21) at the target formation",
            status,
            min(margins) if margins else None,
            f"{len(results)} point(s) x distinct gains, d in [{d_min:g}, {av.r_s:g}]; worst: agent "
            f"gains #{worst[0]} at p={np.round(worst[2], 3).tolist()}: {worst[3].detail}",
            d_min=d_min,
            r_s=av.r_s,
            points=[
                {"agent": i, "p": p, "status": r.status, "margin": r.margin, "detail": r.detail}
                for i, _, p, r in results
            ],
        )
    )
    if status == "pass" and all_proved:
        out[-1].data["certificates"] = certs
        out[-1] = replace(
            out[-1],
            evidence="interval",
            detail=out[-1].detail + "; every P re-proved in exact rationals (allowance "
            "1e-12 |A| for the floating-point construction of A); the claim is about the "
            "listed points, not between them",
        )
    return out


def _connected(lap: Any) -> bool:
    from ..graphs import is_connected

    return bool(lap.shape[0] <= 1 or is_connected(lap))


def _lam2_premise(config: Any, c2: Check) -> tuple[float, str]:
    r"""The :math:`\lambda_2` lower bound every claim of :func:`run_checks` rests on, and its
    evidence: the initial graph's proved bound (``spectral.lambda2``), or for a radius network
    Fiedler's :math:`2(1-\cos(\pi/n))`, the bound of every connected graph on ``n`` agents
    (the graph changes as agents move; a rational verified in ball arithmetic, rounded down),
    the premise ``verify-certificate --config`` accepts for it.  ``0.0`` when unproved."""
    lam2 = float(c2.data["t"]) if c2.status == "pass" else 0.0
    if config.network.topology != "radius" or lam2 <= 0:
        return lam2, c2.evidence
    from ..rigorous.bounds import path_lambda2_lower

    q = path_lambda2_lower(int(config.swarm.n))
    f = float(q)
    return (f if f <= q else float(np.nextafter(f, 0.0))), "interval"


def _mode_evidence(
    checks: list[Check], kind: str, est: Any, c2: Check, lam2_lower: float
) -> list[Check]:
    r"""Evidence of the per-mode checks: an exact argument when lambda2 > 0 is proved.

    Every error mode has :math:`\lambda \ge \lambda_2 > 0` and its realisation is Hurwitz
    for **every** :math:`\lambda > 0`: :math:`-\lambda` (13), :math:`-(\gamma+\lambda)`
    with :math:`\gamma \ge 0` (17), and for (14) the 2x2 companion matrix with trace
    :math:`-2\alpha\kappa < 0` and determinant :math:`\alpha^2\kappa > 0`,
    :math:`\kappa = \lambda/(1+\lambda) > 0`, :math:`\alpha > 0`.  So with a proved
    :math:`\lambda_2` bound the Lyapunov pass is a proof (the solver's P is not needed); its
    certificate states the premise ``lam2_lower`` (:func:`_lam2_premise`).
    The H-infinity / steady-error figures do not bear on the verdict: ``info``.
    """
    out = []
    hurwitz = c2.is_proof and float(c2.data.get("t", 0.0)) > 0 and est.gamma >= 0
    if kind == "ramp":
        hurwitz = hurwitz and est.alpha > 0
    for c in checks:
        if c.id.endswith("modes_lyapunov") and c.status == "pass" and hurwitz:
            from fractions import Fraction

            from ..rigorous.exact import decimal_fraction

            c = replace(
                c,
                evidence=c2.evidence,
                detail=c.detail + "; proved for every lambda > 0 (closed-form Hurwitz test) "
                "given the proved lambda2 bound",
            )
            c.data["certificate"] = {
                "kind": "estimator_modes",
                "claim": "every error mode lambda >= lam2_lower of the estimator is Hurwitz",
                "data": {
                    "estimator": kind,
                    "alpha": str(decimal_fraction(est.alpha)),
                    "gamma": str(decimal_fraction(est.gamma)),
                    "lam2_lower": str(Fraction(lam2_lower)),
                },
            }
        elif c.id.endswith("modes_hinf") and c.status == "pass":
            c = replace(c, status="info", detail=c.detail + " (figures; not a verdict)")
        out.append(c)
    return out


def run_checks(config: Any, *, eps: float = EPS) -> list[Check]:
    """Every certificate that applies to ``config`` (see ``hyswarm check``)."""
    checks: list[Check] = []
    n = int(config.swarm.n)
    lap = _initial_laplacian(config)
    c2 = lambda2_check(lap, id="spectral.lambda2")
    checks.append(c2)
    checks.append(lambda_max_check(lap, float(certify_lambda_max(lap).t), id="spectral.lambda_max"))
    lam2_lower = float(c2.data["t"]) if c2.status == "pass" else 0.0
    lam2_claim, lam2_ev = _lam2_premise(config, c2)
    checks.extend(waypoints_checks(config.reference))

    est = config.estimator
    kind = est.kind if est.kind in ("pi", "dynamic", "ramp") else "pi"
    if n <= DENSE_SPECTRUM_MAX:
        eig = np.linalg.eigvalsh(lap.toarray())
        from ..graphs import is_connected, lambda2_lower_bound

        if n > 1 and is_connected(lap):
            # connectivity is decided on the edge set, never by the sign of a float eigenvalue:
            # a near-cut's lambda2 below round-off is raised to its proved lower bound
            eig = np.concatenate([[0.0], np.maximum(eig[1:], lambda2_lower_bound(lap))])
    else:
        from ..graphs import is_connected

        top = certify_lambda_max(lap).t
        lo = lam2_lower
        if lo <= 0 and is_connected(lap):
            # lambda2 not certified, but connectivity is exact: every connected graph on n
            # nodes has lambda2 >= that of the path (an uncertified bound is not "disconnected")
            lo = universal_interval(n)[0]
        eig = np.array([0.0, lo, top]) if lo > 0 else np.array([0.0, 0.0, top])
    checks.extend(
        _mode_evidence(
            per_mode_checks(
                kind,
                eig,
                alpha=est.alpha,
                gamma=est.gamma,
                eps=eps,
                interval=n > DENSE_SPECTRUM_MAX,
                connected=_connected(lap),
            ),
            kind,
            est,
            c2,
            lam2_claim,
        )
    )
    if kind == "pi" and est.gamma == 0.0:
        w0 = np.asarray(est.w0, dtype=float)
        drift = float(np.max(np.abs(w0.sum(axis=0)))) / n
        checks.append(
            make_check(
                "estimator.mean_mode",
                "PI estimator (17), gamma = 0: sum_i w_i(0) = 0 so the mean estimate equals f",
                "pass" if drift == 0.0 else "fail",
                None if drift == 0.0 else -drift,
                "sum of w(0) is zero"
                if drift == 0.0
                else f"mean estimate is offset by mean(w0) forever (max |component| {drift:.3g})",
            )
        )
        checks[-1] = replace(checks[-1], evidence="exact")  # an exact sum and comparison
    if config.network.topology == "radius":
        lo, hi = universal_interval(n)
        sw = switching_topology_check(
            kind,
            lo,
            hi,
            alpha=est.alpha,
            gamma=est.gamma,
            eps=eps,
            realisable_by=RADIUS_SWITCHING_NOTE,
        )
        sw.data["interval_choice"] = (
            "[2(1-cos(pi/n)), n]: the non-zero Laplacian spectrum of every connected graph on "
            "n agents (ends attained by the path and the complete graph), since a radius "
            "network may pass through any of them"
        )
        checks.append(sw)
    if config.avoidance is not None:
        checks.extend(avoidance_checks(config, eps=eps))
    g = config.gains
    if kind == "ramp":
        checks.append(
            make_check(
                "gains.psi_decrease",
                "Psi-decrease (19)",
                "inconclusive",
                None,
                "(19) is derived for estimator (17)/(13); not applicable to the ramp estimator (14)",
            )
        )
    else:
        checks.append(
            gain_condition_check(
                g.Delta,
                g.Gamma,
                lam2_claim,
                nu=float(g.nu),
                p=config.swarm.p0,
                L=lap,
                B=g.B,
                gamma=est.gamma if kind == "pi" else 0.0,
                lam2_evidence=lam2_ev,
                P=None if (g.P is None and not g.P_is_gamma) else g.psi_weight,
                psi_name=g.psi_name,
                note=(
                    "radius network: lambda2 bound 2(1-cos(pi/n)) of every connected graph on "
                    "n agents (the graph changes as agents move); valid while it stays connected"
                    if config.network.topology == "radius"
                    else ""
                ),
            )
        )
    return checks


def format_table(checks: list[Check]) -> str:
    """Plain-text table: id, status, margin, detail (truncated)."""
    rows = [("check", "status", "evidence", "margin", "detail")]
    for c in checks:
        m = "-" if c.margin is None else f"{c.margin:.3g}"
        d = c.detail if len(c.detail) <= 90 else c.detail[:87] + "..."
        rows.append((c.id, c.status, c.evidence, m, d))
    w = [max(len(r[k]) for r in rows) for k in range(4)]
    lines = [
        f"{r[0]:<{w[0]}}  {r[1]:<{w[1]}}  {r[2]:<{w[2]}}  {r[3]:>{w[3]}}  {r[4]}" for r in rows
    ]
    return "\n".join(lines)


def cli_main(args: Any) -> int:
    """``hyswarm check CONFIG [--json PATH]``: run :func:`run_checks`, print, write JSON."""
    from .. import load_config
    from .._io import write_json

    config = load_config(args.config)
    checks = run_checks(config)
    result = Result(tuple(checks), meta={"config": str(args.config), "command": "check"})
    print(format_table(checks))
    print(f"verdict: {result.verdict}")
    sys.stdout.flush()
    if getattr(args, "json", None):
        write_json(args.json, result.to_dict())
    return result.exit_code
