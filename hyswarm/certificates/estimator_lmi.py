r"""Consensus estimators (13), (14), (17): per-mode Lyapunov LMIs, H-infinity and steady errors,
and a Kronecker-form CQLF over switching topologies.

Per-mode realisations
---------------------
For an undirected graph :math:`L = \sum_k \lambda_k P_k`, every estimator decouples
into one small LTI system per Laplacian mode.  The estimation error lives on the
modes :math:`k \ge 2` (:math:`\lambda_k > 0`); its homogeneous dynamics are

* dynamic consensus (13) :math:`\dot x = -Lx + \dot z`: :math:`A(\lambda) = [-\lambda]`,
  :math:`H_{ez}(s) = s/(s+\lambda)`;
* ramp-tracking (14) :math:`(I+L)\ddot x = -2\alpha L\dot x - \alpha^2 Lx + \ddot z`,
  state :math:`(x, \dot x)`: :math:`A = \begin{bmatrix}0 & 1\\ -\alpha^2\kappa & -2\alpha\kappa\end{bmatrix}`,
  :math:`\kappa = \lambda/(1+\lambda)`;
  :math:`H_{ez}(s) = s^2/((1+\lambda)s^2 + 2\alpha\lambda s + \alpha^2\lambda)` (as printed in section 4);
* PI with forgetting factor (17), state :math:`w`: :math:`A(\lambda) = [-(\gamma+\lambda)]`,
  :math:`H_{ez}(s) = (s+\gamma)/(s+\gamma+\lambda)` (static bias :math:`\gamma/(\gamma+\lambda)`).

Closed forms cross-checked against python-control (``control.norm(sys, p='inf')``,
``control.dcgain``): :math:`\|s/(s+\lambda)\|_\infty = 1`, ramp error :math:`1/\lambda`;
for (14) :math:`\|H\|_\infty = 1/(2\sqrt\lambda)` if :math:`\lambda < 1`, else
:math:`1/(1+\lambda)` (a second-order high-pass with :math:`\zeta^2 = \lambda/(1+\lambda)`),
ramp error :math:`0`, parabola (:math:`z = t^2/2`) error :math:`1/(\alpha^2\lambda)`;
for (17) :math:`\|H\|_\infty = 1`, step bias :math:`\gamma/(\gamma+\lambda)`, ramp error
:math:`1/\lambda` when :math:`\gamma = 0` and unbounded when :math:`\gamma > 0`.

Switching topologies (Kronecker CQLF)
-------------------------------------
Stacking agents, each estimator's error state is :math:`X \in \mathbb R^{d}\otimes\mathbb R^n` with
:math:`\dot X = (A_0\otimes I + A_1\otimes K)X`, :math:`K = L` for (13)/(17) and
:math:`K = (I+L)^{-1}L` for (14) (so the realisation is affine in :math:`\kappa`, not in
:math:`\lambda`, for (14)).  :math:`K` is symmetric, commutes with nothing in particular, and
:math:`\mathbf 1^\perp` is invariant for *every* :math:`L`.  For :math:`V = X^T(P\otimes I)X`,

.. math:: (P\otimes I)\mathcal A + \mathcal A^T(P\otimes I)
   = (PA_0 + A_0^TP)\otimes I + (PA_1 + A_1^TP)\otimes K.

Writing :math:`K = U\,\mathrm{diag}(\kappa_i)U^T` (any orthonormal eigenvectors) and
applying the congruence :math:`I\otimes U` turns this into
:math:`\mathrm{blockdiag}_i\,[PA(\kappa_i) + A(\kappa_i)^TP]`.  So it is negative definite
on :math:`\mathbb R^d\otimes\mathbf 1^\perp` iff the per-mode Lyapunov inequality holds at every
eigenvalue :math:`\kappa_i` of :math:`K|_{\mathbf 1^\perp}`; being affine in :math:`\kappa`, it suffices
that it holds at the two ends of the interval.  Conclusion (:func:`switching_topology_check`):
one :math:`2\times2` (or :math:`1\times1`) LMI at the vertices proves
:math:`\dot V \le -c V` along **every** piecewise-constant switching among **all** undirected
graphs — commuting or not, any :math:`n` — whose non-zero Laplacian eigenvalues lie in
:math:`[\lambda_{lo}, \lambda_{hi}]` (i.e. connected at all times), the state being continuous at
switches.  For every connected graph on :math:`n` nodes,
:math:`2(1-\cos(\pi/n)) \le \lambda_2` (path graph, Fiedler) and :math:`\lambda_{max} \le n`
(complete graph): :func:`universal_interval`.  Because the complete graph has *every* vector of
:math:`\mathbf 1^\perp` as an eigenvector, a divergent switching between the two vertex mode systems
is realised exactly by switching the network between the path and the complete graph: a fail.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..verdict import Check, Status, combine
from ._sdp import EPS, make_check
from .cqlf import common_lyapunov

__all__ = [
    "ESTIMATOR_KINDS",
    "ModeFigures",
    "kron_parts",
    "mode_figures",
    "mode_matrix",
    "per_mode_checks",
    "switching_topology_check",
    "universal_interval",
]

Array = NDArray[np.float64]
ESTIMATOR_KINDS = ("dynamic", "ramp", "pi")
MAX_MODES = 32
"""Above this many distinct non-zero eigenvalues, modes are covered by the interval LMI."""


def _kappa(kind: str, lam: float) -> float:
    return lam / (1.0 + lam) if kind == "ramp" else lam


def kron_parts(kind: str, *, alpha: float = 1.0, gamma: float = 0.0) -> tuple[Array, Array]:
    r"""``(A0, A1)`` with per-mode error dynamics :math:`A(\kappa) = A_0 + \kappa A_1`.

    :math:`\kappa = \lambda` for ``dynamic`` (13) and ``pi`` (17);
    :math:`\kappa = \lambda/(1+\lambda)` for ``ramp`` (14).
    """
    if kind == "dynamic":
        return np.zeros((1, 1)), -np.ones((1, 1))
    if kind == "pi":
        return -float(gamma) * np.ones((1, 1)), -np.ones((1, 1))
    if kind == "ramp":
        a0 = np.array([[0.0, 1.0], [0.0, 0.0]])
        a1 = np.array([[0.0, 0.0], [-(float(alpha) ** 2), -2.0 * float(alpha)]])
        return a0, a1
    raise ValueError(f"kind: expected one of {ESTIMATOR_KINDS}, got {kind!r}")


def mode_matrix(kind: str, lam: float, *, alpha: float = 1.0, gamma: float = 0.0) -> Array:
    """Homogeneous error dynamics of the Laplacian mode with eigenvalue ``lam``."""
    a0, a1 = kron_parts(kind, alpha=alpha, gamma=gamma)
    return a0 + _kappa(kind, lam) * a1


@dataclass(frozen=True)
class ModeFigures:
    """H-infinity norm and steady-state errors of one mode's error transfer function.

    ``*_control`` from python-control, ``*_closed`` from the closed forms of the
    module docstring; ``steady`` maps an input (``step``, ``ramp``, ``parabola``)
    to the steady error per unit input (``inf`` when unbounded).
    """

    lam: float
    hinf_control: float
    hinf_closed: float
    steady_control: dict[str, float]
    steady_closed: dict[str, float]

    @property
    def agree(self) -> bool:
        if not np.isclose(self.hinf_control, self.hinf_closed, rtol=1e-5, atol=1e-9):
            return False
        for k, v in self.steady_closed.items():
            c = self.steady_control[k]
            if np.isinf(v) != np.isinf(c):
                return False
            if not np.isinf(v) and not np.isclose(c, v, rtol=1e-6, atol=1e-9):
                return False
        return True


def _transfer(kind: str, lam: float, alpha: float, gamma: float) -> Any:
    import control

    s = control.tf("s")
    if kind == "dynamic":
        return s / (s + lam)
    if kind == "ramp":
        return s**2 / ((1 + lam) * s**2 + 2 * alpha * lam * s + alpha**2 * lam)
    return (s + gamma) / (s + gamma + lam)


def _closed_forms(
    kind: str, lam: float, alpha: float, gamma: float
) -> tuple[float, dict[str, float]]:
    inf = float("inf")
    if kind == "dynamic":
        return 1.0, {"step": 0.0, "ramp": 1.0 / lam, "parabola": inf}
    if kind == "ramp":
        hinf = 1.0 / (2.0 * np.sqrt(lam)) if lam < 1 else 1.0 / (1.0 + lam)
        return hinf, {"step": 0.0, "ramp": 0.0, "parabola": 1.0 / (alpha**2 * lam)}
    step = gamma / (gamma + lam)
    return 1.0, {"step": step, "ramp": 1.0 / lam if gamma == 0 else inf, "parabola": inf}


def _steady_control(h: Any) -> dict[str, float]:
    """Final-value theorem via python-control: e_ss = lim_{s->0} s H(s) / s^{k+1}."""
    import control

    s = control.tf("s")
    out = {}
    for name, k in (("step", 0), ("ramp", 1), ("parabola", 2)):
        g = control.minreal(h / s**k, verbose=False) if k else h
        poles = np.asarray(control.poles(g))
        if np.any(np.abs(poles) < 1e-9):
            out[name] = float("inf")
        else:
            out[name] = float(np.real(control.dcgain(g)))
    return out


def mode_figures(kind: str, lam: float, *, alpha: float = 1.0, gamma: float = 0.0) -> ModeFigures:
    """python-control figures for one mode, with the closed forms beside them."""
    import control

    h = _transfer(kind, lam, alpha, gamma)
    hinf = float(control.norm(control.ss(h), p="inf"))
    hc, sc = _closed_forms(kind, lam, alpha, gamma)
    return ModeFigures(float(lam), hinf, hc, _steady_control(h), sc)


def _distinct(values: Array, *, rtol: float = 1e-9) -> Array:
    v = np.sort(np.asarray(values, dtype=float))
    if v.size == 0:
        return v
    keep = np.concatenate([[True], np.diff(v) > rtol * np.maximum(1.0, np.abs(v[1:]))])
    return v[keep]


def _mode_lyapunov_equation(a: Array, eps: float) -> Any:
    """One mode's Lyapunov certificate without an SDP: :math:`A^TP + PA = -I`, re-checked.

    ``scipy.linalg.solve_continuous_lyapunov``; the verdict is the numpy margin
    :func:`~.cqlf.lyapunov_margin` of the returned ``P`` (``pass`` if ``>= eps``), ``fail``
    when ``A`` has an eigenvalue with positive real part.
    """
    import scipy.linalg as sla

    from ._sdp import SolveInfo
    from .cqlf import CQLFResult, lyapunov_margin

    info = SolveInfo("lyapunov_equation", None, 0.0)
    maxre = float(np.max(np.linalg.eigvals(a).real))
    if maxre > 0:
        return CQLFResult("fail", None, None, None, info, reason=f"unstable mode ({maxre:.3g})")
    p = sla.solve_continuous_lyapunov(a.T, -np.eye(a.shape[0]))
    margin = lyapunov_margin(p, [a]) if np.all(np.isfinite(p)) else float("-inf")
    status: Status = "pass" if margin >= eps else "inconclusive"
    why = "Lyapunov equation solved and re-checked" if status == "pass" else "margin below eps"
    return CQLFResult(status, p, None, margin, info, reason=why)


def per_mode_checks(
    kind: str,
    eigenvalues: Array,
    *,
    alpha: float = 1.0,
    gamma: float = 0.0,
    eps: float = EPS,
    max_modes: int = MAX_MODES,
    interval: bool = False,
    id_prefix: str = "estimator",
    connected: bool | None = None,
) -> list[Check]:
    """Lyapunov LMI per non-zero Laplacian mode + H-infinity / steady-error figures.

    ``eigenvalues``: the Laplacian spectrum (zeros are the mean mode and skipped;
    a second zero means a disconnected graph and the error mode is not stable).
    ``interval=True`` says the values are only bounds (smallest non-zero and largest
    eigenvalue): every mode in between is then covered by one common P at the two ends,
    which is exact because the realisations are affine in kappa (monotone in lambda).
    ``connected`` (decided combinatorially by the caller) overrides the float test for zero
    eigenvalues: ``True`` means exactly one zero mode whatever the rounding of the others.
    Returns two checks: ``{id_prefix}.modes_lyapunov`` and ``{id_prefix}.modes_hinf``.
    """
    lam = np.asarray(eigenvalues, dtype=float)
    scale = max(1.0, float(np.max(np.abs(lam)))) if lam.size else 1.0
    if connected is None:
        zero = np.abs(lam) <= 1e-9 * scale
    else:
        # connectivity decided on the edge set: exactly one zero (the mean mode) if
        # connected; a tiny positive lambda2 is a slow mode, not a missing edge
        order = np.argsort(lam)
        zero = np.zeros(lam.shape, dtype=bool)
        zero[order[: 1 if connected else max(2, int(np.sum(np.abs(lam) <= 1e-9 * scale)))]] = True
    extra_zero = int(zero.sum()) - 1
    modes = _distinct(lam[~zero])
    checks: list[Check] = []
    title = f"estimator ({kind}) error modes: Lyapunov LMI per Laplacian mode"
    if extra_zero > 0 and not (kind == "pi" and gamma > 0):
        checks.append(
            make_check(
                f"{id_prefix}.modes_lyapunov",
                title,
                "fail",
                0.0,
                f"graph disconnected: {extra_zero + 1} zero eigenvalues, the error on the extra "
                f"zero mode(s) is not driven to zero",
            )
        )
        return checks
    if modes.size > max_modes or (interval and modes.size > 1):
        ends = np.array([modes[0], modes[-1]])
        # the graph is fixed: its modes never switch, so a switching counterexample between
        # the ends proves nothing here -- a missing common P is only a reason to look closer
        common = common_lyapunov(
            [mode_matrix(kind, float(m), alpha=alpha, gamma=gamma) for m in ends],
            eps=eps,
            search_counterexample=False,
            dual=False,
        )
        if common.status != "inconclusive" or interval:
            modes = ends
            covered = "interval [lambda2, lambda_max] by a common P at its ends (affine in kappa)"
            if common.status == "inconclusive":
                covered += "; no common P, and only bounds on the spectrum are known"
            results = [common]
        else:
            covered = (
                f"{modes.size} distinct mode(s), one Lyapunov equation each "
                "(no common P over [lambda2, lambda_max]; not needed on a fixed graph)"
            )
            results = [
                _mode_lyapunov_equation(mode_matrix(kind, float(m), alpha=alpha, gamma=gamma), eps)
                for m in modes
            ]
    else:
        covered = f"{modes.size} distinct mode(s), one LMI each"
        results = [
            common_lyapunov(
                [mode_matrix(kind, float(m), alpha=alpha, gamma=gamma)],
                eps=eps,
                search_counterexample=False,
                dual=False,
            )
            for m in modes
        ]
    statuses = [r.status for r in results]
    margins = [r.margin if r.margin is not None else float("-inf") for r in results]
    status = combine(statuses)
    worst = int(np.argmin(margins)) if margins else 0
    checks.append(
        make_check(
            f"{id_prefix}.modes_lyapunov",
            title,
            status,
            min(margins) if margins else None,
            f"{covered}; worst re-checked margin {min(margins):.3g} ({results[worst].reason})",
            eigenvalues=modes,
            margins=margins,
            statuses=statuses,
        )
    )
    figs = [mode_figures(kind, float(m), alpha=alpha, gamma=gamma) for m in modes]
    agree = all(f.agree for f in figs)
    hinf = max(f.hinf_control for f in figs) if figs else None
    worst_f = (
        {k: max(f.steady_control[k] for f in figs) for k in ("step", "ramp", "parabola")}
        if figs
        else {}
    )
    checks.append(
        make_check(
            f"{id_prefix}.modes_hinf",
            f"estimator ({kind}) H-infinity norm and steady errors (python-control vs closed form)",
            "pass" if agree and figs else "inconclusive",
            None,
            f"max ||H_ez,k||_inf = {hinf:.4g}; worst steady error per unit step/ramp/parabola "
            f"{worst_f.get('step', 0):.3g}/{worst_f.get('ramp', 0):.3g}/{worst_f.get('parabola', 0):.3g}; "
            f"python-control and closed forms {'agree' if agree else 'DISAGREE'}",
            modes=[
                {
                    "lam": f.lam,
                    "hinf": f.hinf_control,
                    "hinf_closed": f.hinf_closed,
                    "steady": f.steady_control,
                    "steady_closed": f.steady_closed,
                }
                for f in figs
            ],
        )
    )
    return checks


def universal_interval(n: int) -> tuple[float, float]:
    r"""Non-zero Laplacian spectrum of every connected graph on ``n`` nodes lies in
    :math:`[2(1-\cos(\pi/n)), n]` (ends attained by the path and the complete graph)."""
    if n < 2:
        raise ValueError(f"n: need at least 2 agents, got {n}")
    return 2.0 * (1.0 - np.cos(np.pi / n)), float(n)


def switching_topology_check(
    kind: str,
    lam_lo: float,
    lam_hi: float,
    *,
    alpha: float = 1.0,
    gamma: float = 0.0,
    eps: float = EPS,
    realisable_by: str | None = None,
    id: str = "estimator.switching_cqlf",
) -> Check:
    r"""Kronecker CQLF :math:`P\otimes I` for the estimator over all graphs with spectrum in
    :math:`[\lambda_{lo}, \lambda_{hi}]` (see module docstring for exactly what it covers).

    A divergent periodic switching between the two vertex mode systems is reported as
    ``fail``; ``realisable_by`` says how it is realised by graphs (e.g. ``"path <-> complete"``
    when the interval is :func:`universal_interval`); without it, such a sequence is only
    a mode-level counterexample and the verdict stays ``inconclusive``.
    """
    if not (0 < lam_lo <= lam_hi):
        raise ValueError(f"lam_lo, lam_hi: expected 0 < lam_lo <= lam_hi, got {lam_lo}, {lam_hi}")
    a_lo = mode_matrix(kind, lam_lo, alpha=alpha, gamma=gamma)
    a_hi = mode_matrix(kind, lam_hi, alpha=alpha, gamma=gamma)
    res = common_lyapunov([a_lo, a_hi], eps=eps)
    status = res.status
    detail = res.reason
    data: dict[str, Any] = {
        "lam_lo": lam_lo,
        "lam_hi": lam_hi,
        "kappa_lo": _kappa(kind, lam_lo),
        "kappa_hi": _kappa(kind, lam_hi),
        "solver": res.info,
    }
    if res.P is not None:
        data["P"] = res.P
    margin = res.margin
    if res.counterexample is not None:
        cex = res.counterexample
        names = ("lambda_lo", "lambda_hi")
        data["counterexample"] = {**cex.to_dict(), "modes": [names[cex.i], names[cex.j]]}
        margin = -cex.growth_rate
        if realisable_by is None:
            status = "inconclusive"
            detail = f"mode-level divergent switching (not shown realisable by graphs): {detail}"
        else:
            data["counterexample"]["graphs"] = realisable_by
            detail = f"{detail}; realised by switching the network {realisable_by}"
        if kind == "ramp":
            # A(kappa) = [[0, 1], [-a^2 k, -2 a k]] = T (a A_1(kappa)) T^-1, T = diag(1, a)
            detail += (
                f"; for other alpha the same growth per period holds only with the dwell "
                f"times scaled by {alpha:g}/alpha (A is similar to alpha A_1)"
            )
    if res.no_cqlf_margin is not None:
        data["no_cqlf_margin"] = res.no_cqlf_margin
    evidence = "floating-point"
    if status == "pass" and res.P is not None:
        from .rigorous_checks import lyapunov_exact

        # the allowance (1e-12 |A|) also covers the last-ulp rounding of the interval ends
        proved, cert = lyapunov_exact(res.P, [a_lo, a_hi])
        if proved:
            evidence = "interval"
            data["certificate"] = cert
            detail += "; P re-proved in exact rationals at both ends (allowance 1e-12 |A|)"
    chk = make_check(
        id,
        f"estimator ({kind}) under switching topologies: CQLF P (x) I over spectrum "
        f"[{lam_lo:.4g}, {lam_hi:.4g}]",
        status,
        margin,
        detail,
        **data,
    )
    return replace(chk, evidence=evidence)  # type: ignore[arg-type]
