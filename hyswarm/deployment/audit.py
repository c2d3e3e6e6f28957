r"""The paper's claims under delay, sampling and saturation (the paper assumes none).

Each obligation is decided here and shown by ``hyswarm validate`` as an ``info`` row
``deployment.audit.*`` (``data.obligation`` is ``proved | refuted | conditional``, with the
condition or the counterexample); the margin and simulation rows bear the verdict.

``consensus_delay``
    Consensus with the agent's own value current and its neighbours' delayed,
    :math:`\dot x_i = -\sum_j a_{ij}(x_i(t) - x_j(t-\tau))`, is stable for every constant
    delay (apart from the consensus mode :math:`s = 0`).  **Proved** for every graph: for
    :math:`\mathrm{Re}\,s \ge 0`, :math:`s \ne 0`, :math:`|s + d_i| > d_i = \sum_j a_{ij} \ge
    |\sum_j a_{ij}e^{-s\tau}|`, so :math:`sI + D - Ae^{-s\tau}` is strictly diagonally dominant,
    hence nonsingular.  Per Laplacian mode of a :math:`d`-regular graph the magnitude condition
    :math:`|i\omega + d|^2 = (d - \lambda)^2` is :math:`\omega^2 = \lambda(\lambda - 2d)`, which
    sympy shows has no nonzero real root for :math:`0 < \lambda \le 2d` (decided exactly).
``comm_delay_independent``
    The linearised loop (16) + (17) (:math:`\gamma = 0`) or (13) is stable for every constant
    communication delay.  **Proved** (row text): each agent's own loop is positive real in the
    :math:`\Gamma^{1/2}`-weighted norm, so :math:`d_i\|H_i(i\omega)\| < 1` for
    :math:`\omega > 0`, and the normalised adjacency has norm :math:`\le 1`.
``mean_tracking``
    (17) tracks the mean (:math:`\sum_i w_i` invariant).  **Refuted** with delayed or lost
    messages: :math:`\frac{d}{dt}\sum_i w_i = -\sum_j d_j\,(x_j(t) - x_j(t-\tau))` (sympy, exact),
    non-zero while the estimates move; counterexample: the simulated drift of
    :math:`|\mathrm{mean}_i\,x_i - f|`.
``psi_sampled`` / ``psi_delay``
    (19) :math:`\dot\Psi \le 0`.  Under a zero-order hold or an actuation delay the loop is a
    different system; Ψ is not a Lyapunov function of it.  **Conditional**: stability
    (not monotone Ψ) holds iff every mode of the linearisation is stable, i.e. the period /
    delay is below its margin (``deployment.sample_period`` / ``deployment.actuation_delay``);
    above it the one-period map has spectral radius > 1 (counterexample).
``psi_saturation``
    (19) with :math:`|u_i| \le a_{max}`.  **Conditional**: on the level set
    :math:`\{\Psi \le c\}` of ``deployment.saturation`` the limit is never reached, the loop is
    the unsaturated one and (19) holds there whenever it holds without saturation.
"""

from __future__ import annotations

import hashlib
import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Any

from ..verdict import Check

__all__ = [
    "audit_rows",
    "consensus_delay_proof",
    "derive_consensus_delay_proof",
    "derive_mean_drift_identity",
    "mean_drift_identity",
]


def _disk_cached(name: str, compute: Any) -> dict[str, Any]:
    """``compute()``, cached on disk beside :func:`hyswarm.validate.audit.cached_audit`'s
    (keyed by a hash of this file: a changed derivation is recomputed).  The derivations are
    facts about the model, not about a config; the cache saves sympy's import and solve
    (about 0.5 s) on every ``validate``."""
    from .._io import write_json
    from ..validate.audit import _cache_dir

    key = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:20]
    path = _cache_dir() / f"deployment-{name}-{key}.json"
    try:
        return dict(json.loads(path.read_text(encoding="utf-8")), cached=True)
    except (OSError, ValueError):
        pass
    out = compute()
    try:
        write_json(path, out)
    except OSError:  # a read-only home is not an error: the cache is an optimisation
        pass
    return dict(out)


@lru_cache(maxsize=1)
def consensus_delay_proof() -> dict[str, Any]:
    """:func:`derive_consensus_delay_proof`, cached on disk."""
    return _disk_cached("consensus-delay", derive_consensus_delay_proof)


@lru_cache(maxsize=1)
def mean_drift_identity() -> dict[str, Any]:
    """:func:`derive_mean_drift_identity`, cached on disk."""
    return _disk_cached("mean-drift", derive_mean_drift_identity)


def derive_consensus_delay_proof() -> dict[str, Any]:
    """Exact: ``omega^2 = lambda (lambda - 2 d)`` has no real root ``omega != 0`` for
    ``0 < lambda <= 2 d`` (write ``lambda = 2 d u``, ``u in (0, 1]``)."""
    import sympy as sp

    w, d, lam, u = sp.symbols("omega d lambda u", real=True)
    P = sp.I * w + d  # P(i w) of the per-mode quasi-polynomial (s + d) - (d - lambda) e^{-s tau}
    Q = -(d - lam)
    mag = sp.expand(sp.expand(P * sp.conjugate(P)) - Q**2)  # |P|^2 - |Q|^2
    rhs = sp.solve(sp.Eq(mag, 0), w**2)  # omega^2 = lambda (lambda - 2 d)
    scaled = sp.factor(sp.expand(rhs[0].subs(lam, 2 * d * u) / d**2))  # 4 u (u - 1)
    pos = sp.solve_univariate_inequality(scaled > 0, u, relational=False)
    ok = len(rhs) == 1 and pos.intersect(sp.Interval.Lopen(0, 1)) == sp.S.EmptySet
    return {"magnitude": str(mag), "omega_squared": [str(r) for r in rhs],
            "scaled": str(scaled), "positive_on": str(pos), "proved": bool(ok)}  # fmt: skip


def derive_mean_drift_identity() -> dict[str, Any]:
    """Exact on a path of three agents: ``d/dt sum_i w_i = -sum_j d_j (x_j(t) - x_j(t - tau))``."""
    import sympy as sp

    x = sp.symbols("x0:3")
    xd = sp.symbols("xd0:3")  # x_j(t - tau)
    a = [[0, 1, 0], [1, 0, 1], [0, 1, 0]]
    wdot = [-sum(a[i][j] * (x[i] - xd[j]) for j in range(3)) for i in range(3)]
    deg = [sum(r) for r in a]
    claim = -sum(deg[j] * (x[j] - xd[j]) for j in range(3))
    return {"identity_holds": bool(sp.simplify(sum(wdot) - claim) == 0),
            "sum_wdot": str(sp.expand(sum(wdot)))}  # fmt: skip


def _row(key: str, claim: str, status: str, condition: str | None, detail: str,
         evidence: str, data: dict[str, Any] | None = None) -> Check:  # fmt: skip
    return Check(f"deployment.audit.{key}", claim, "info", None,
                 f"{status}: {detail}" + (f" Condition: {condition}" if condition else ""),
                 {"obligation": status, "condition": condition, **(data or {})},
                 evidence)  # type: ignore[arg-type]  # fmt: skip


def audit_rows(config: Any, rows: dict[str, Check]) -> list[Check]:
    """The ``deployment.audit.*`` rows, using this config's margin rows ``rows`` by id."""
    dep = getattr(config, "deployment", None)
    out = []
    pr = consensus_delay_proof()
    out.append(_row(
        "consensus_delay",
        "consensus with current own value and delayed neighbours is stable for every delay",
        "proved" if pr["proved"] else "unknown", None,
        "for Re s >= 0, s != 0, sI + D - A e^{-s tau} is strictly diagonally dominant "
        "(|s + d_i| > d_i); per mode of a d-regular graph |P(iw)|^2 = |Q(iw)|^2 reads "
        f"{pr['omega_squared'][0] if pr['omega_squared'] else '?'} = omega^2 <= 0 for "
        "0 < lambda <= 2d (sympy): no crossing frequency.", "exact", {"sympy": pr},
    ))  # fmt: skip
    out.append(_row(
        "comm_delay_independent",
        "the loop (16) + (17) (gamma = 0) or (13), linearised at the target, is stable for every "
        "constant communication delay (own value current)",
        "proved", "every agent has a neighbour; B_i + B_i^T > 0, Gamma > 0, Delta_i >= 0 (the "
        "config's validation)",
        "det(sI - A0 - e^{-s tau} A1) = det(sI - A0) det(I - e^{-s tau} (A x I5) H(s)). In the "
        "Gamma^1/2-weighted norm H_i(iw)^-1 = (d_i + iw) I + Gamma^1/2 J_i (iw + K^v_i)^-1 J_i^T "
        "Gamma^1/2, whose Hermitian part is >= d_i I (K^v_i has a positive-definite symmetric "
        "part, so (iw + K^v_i)^-1 is positive real); for w > 0, |<y, H_i^-1 y>| > d_i |y|^2 "
        "(if J_i^T y = 0 the imaginary part is w|y|^2), so d_i |H_i(iw)| < 1. The normalised "
        "adjacency has norm <= 1, hence rho(G_c(iw)) < 1: no crossing frequency. Checked "
        "numerically on random gain sets and graphs in the tests; with a symmetric part of K^v "
        "that is not positive definite the bound fails.", "exact",
    ))  # fmt: skip
    est = config.estimator
    if est.kind == "pi" and float(est.gamma) > 0:
        cr = rows.get("deployment.comm_delay")
        b = cr.data.get("bound") if cr is not None and cr.data else None
        finite = isinstance(b, float) and math.isfinite(b)
        crossing = next((c for c in (cr.data.get("crossings") or []) if c.get("tau") == b), None) if finite and cr is not None else None
        out.append(_row(
            "comm_delay_gamma",
            "the theorem above extends to (17) with gamma > 0 (linearised at its biased "
            "equilibrium): stable for every constant communication delay",
            "refuted" if finite else "unknown", None,
            (f"counterexample: this config (gamma = {float(est.gamma):g}) loses stability at a "
             f"communication delay of {b:.6g} s"
             + (f" (crossing frequency {crossing['omega']:.6g} rad/s)" if crossing else "")
             + ": with gamma > 0 the position feedback H_i of the bias and the gamma J dp term "
             "break the positive-real own loop the proof needs (deployment.comm_delay)")
            if finite else
            ("no crossing frequency found for these gains (deployment.comm_delay, sampled "
             "scan); the proof does not cover gamma > 0 (other gains have finite margins: "
             "tests/test_deployment_gamma.py)"),
            "sampled", {"bound": b},
        ))  # fmt: skip
    mi = mean_drift_identity()
    relied = dep is not None and (dep.comm_delay_max > 0 or dep.packet_loss > 0)
    out.append(_row(
        "mean_tracking",
        "(17) tracks the mean of the moments (sum of w invariant) with delayed or lost messages",
        "refuted", None,
        "d/dt sum_i w_i = -sum_j d_j (x_j(t) - x_j(t - tau)) (sympy: "
        f"{'identity holds' if mi['identity_holds'] else 'identity FAILED'}), non-zero while "
        "estimates move; a lost message breaks the symmetry a_ij = a_ji of one exchange the same "
        "way. " + ("This config relies on it: deployment.sim.estimate-error shows the drift "
                   "|mean x - f| and deployment.sim.settles judges the outcome." if relied else
                   "Not relied on here (no delay, no loss)."),
        "exact", {"sympy": mi, "relied_on": relied},
    ))  # fmt: skip
    for key, rid, what in (("psi_sampled", "deployment.sample_period", "control_period"),
                           ("psi_delay", "deployment.actuation_delay", "actuation_delay")):
        r = rows.get(rid)
        bound = r.data.get("bound") if r is not None else None
        cond = (f"{what} < {bound:.6g} s (every mode of the linearisation stable; Psi itself "
                "need not decrease)" if isinstance(bound, float) and math.isfinite(bound)
                else f"{what} below the margin of {rid}")  # fmt: skip
        out.append(_row(
            key, f"(19) Psi non-increasing under {what.replace('_', ' ')}", "conditional", cond,
            f"with {what} > 0 the loop is a sampled/delayed system; above the bound its "
            "one-period map (or characteristic equation) has a root outside the stability "
            "region: a growing solution, the counterexample to (19).", "sampled",
        ))  # fmt: skip
    sat = rows.get("deployment.saturation")
    c = sat.data.get("c") if sat is not None else None
    out.append(_row(
        "psi_saturation", "(19) Psi non-increasing with saturated commands", "conditional",
        (f"Psi <= {c:.4g} (deployment.saturation: the limit is never reached)" if c is not None
         else "accel_max = inf (no saturation)"),
        "inside the level set the saturated loop is the unsaturated one, so (19) holds there "
        "exactly when it holds without saturation (gains.psi_decrease).", "floating-point",
    ))  # fmt: skip
    return out
