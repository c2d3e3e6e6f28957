r"""Reference realisability: every waypoint's :math:`f^*` is the moment vector of some swarm.

A moment vector :math:`f = [\mu_x, \mu_y, M_{2x}, M_{xy}, M_{2y}]` (order of (2)) is
realisable by a swarm of :math:`n \ge 3` agents iff its implied covariance

.. math:: C(f) = \begin{bmatrix} M_{2x} - \mu_x^2 & M_{xy} - \mu_x\mu_y \\
          M_{xy} - \mu_x\mu_y & M_{2y} - \mu_y^2 \end{bmatrix} \succeq 0

(necessity: :math:`C` is an average of outer products; sufficiency: place agents
symmetrically along the principal axes).  The certificate is the 2x2 SDP
``maximise s subject to C - s I >> 0`` whose optimum is :math:`\lambda_{min}(C)`,
re-checked by numpy ``eigvalsh``.  Realisable with margin ``s > tol`` is ``pass``;
a witness :math:`v` with :math:`v^TCv < -tol` (recomputed) is ``fail``; a covariance
that is singular to within ``tol`` (all agents on a line, ``a2 = 0``) is
``inconclusive``: realisable only by a degenerate formation, with no margin.

Between waypoints the configuration interpolates the *shape* variables linearly
and maps them through (9); since :math:`a_1, a_2 \ge 0` is preserved by linear
interpolation, realisability at the waypoints implies realisability along the whole
reference (the covariance of (9) has eigenvalues :math:`a_1, a_2`).
"""

from __future__ import annotations

from typing import Any

import cvxpy as cp
import numpy as np
from numpy.typing import ArrayLike

from ..verdict import Check
from ._sdp import make_check, solve

__all__ = ["REALISABILITY_TOL", "covariance_of", "realisability_check", "waypoints_checks"]

REALISABILITY_TOL = 1e-9
"""Margins within ``tol`` times the scale of ``C``'s round-off (``max |C|`` and the second
moments ``M2x, Mxy, M2y`` it is computed from) of zero are degenerate (inconclusive)."""


def covariance_of(f: ArrayLike) -> np.ndarray:
    """Covariance (2, 2) implied by moments ``f`` (5,); uses :func:`hyswarm.moments.covariance`."""
    from ..moments import covariance

    return np.asarray(covariance(np.asarray(f, dtype=float)), dtype=float)


def realisability_check(
    f: ArrayLike,
    *,
    id: str = "reference.realisable",
    label: str = "f*",
    tol: float = REALISABILITY_TOL,
) -> Check:
    """LMI certificate that ``f`` is realisable (covariance PSD), with its margin."""
    c = covariance_of(f)
    c = 0.5 * (c + c.T)
    # the scale of the round-off in C = [M2x - mu_x^2, ...]: the second moments it cancels
    scale = float(np.max(np.abs(np.concatenate([c.ravel(), np.asarray(f, dtype=float)[2:5]]))))
    s = cp.Variable()
    info = solve(cp.Problem(cp.Maximize(s), [c - s * np.eye(2) >> 0]))
    w, v = np.linalg.eigh(c)
    lam_min = float(w[0])
    title = f"{label} realisable: covariance >= 0 (LMI, margin = lambda_min)"
    data: dict[str, Any] = {"covariance": c, "solver": info, "lambda_min": lam_min}
    if lam_min < -tol * scale:
        witness = v[:, 0]
        q = float(witness @ c @ witness)
        return make_check(
            id,
            title,
            "fail",
            lam_min,
            f"{label} is not realisable: v^T C v = {q:.3e} < 0 for v = {np.round(witness, 6).tolist()}",
            witness=witness,
            **data,
        )
    from dataclasses import replace

    from .rigorous_checks import covariance_exact

    sign, cert = covariance_exact(f)
    # a covariance singular to round-off (agents on a line, a2 = 0) stays inconclusive below:
    # its exact sign is that of the rounding of f*, not of the shape the user asked for
    if sign == "pd" and cert is not None and lam_min > tol * scale:
        data["certificate"] = cert
        chk = make_check(
            id,
            title,
            "pass",
            lam_min,
            f"{label} realisable: covariance positive definite, proved by exact LDL^T; "
            f"lambda_min(C) = {lam_min:.6g}",
            **data,
        )
        return replace(chk, evidence="exact")
    agree = info.ok and info.value is not None and abs(info.value - lam_min) <= 1e-6 * scale
    if lam_min > tol * scale and agree:
        return make_check(
            id,
            title,
            "pass",
            lam_min,
            f"{label} realisable, lambda_min(C) = {lam_min:.6g} (solver {info.value:.6g})",
            **data,
        )
    why = "degenerate (singular) covariance" if agree else f"solver {info.status}"
    return make_check(
        id, title, "inconclusive", lam_min, f"{label}: {why}, lambda_min(C) = {lam_min:.3e}", **data
    )


def waypoints_checks(reference: Any, *, tol: float = REALISABILITY_TOL) -> list[Check]:
    """One realisability check per waypoint of a :class:`~hyswarm.config.Reference`."""
    out = []
    for k, wp in enumerate(reference.waypoints):
        out.append(
            realisability_check(
                wp.f, id=f"reference.realisable[{k}]", label=f"waypoint {k} (t={wp.t:g})", tol=tol
            )
        )
    return out
