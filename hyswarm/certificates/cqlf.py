r"""Common quadratic Lyapunov functions (CQLF) for families of linear systems.

For a finite family :math:`\{A_i\}` of Hurwitz matrices a CQLF is
:math:`V(x) = x^TPx` with :math:`P \succ 0` and :math:`A_i^TP + PA_i \prec 0` for all
:math:`i`; it proves exponential stability under **arbitrary** switching.  It is
sufficient, not necessary, so the verdict logic is:

* CQLF found and re-checked in numpy -> ``pass``;
* some :math:`A_i` is not Hurwitz, or a periodic switching sequence whose monodromy
  matrix :math:`e^{A_j\tau_2}e^{A_i\tau_1}` has spectral radius :math:`> 1` is exhibited
  (recomputed with ``scipy.linalg.expm``) -> ``fail``;
* otherwise -> ``inconclusive`` — even when the dual SDP *proves* that no CQLF exists
  (:func:`no_cqlf_certificate`), because the switched system may still be stable
  (the classical pair of :data:`LIBERZON_PAIR`; see :func:`planar_worst_case_growth`).

The SDP (:func:`common_lyapunov`) is normalised so that its margin is scale-free:
maximise :math:`t` s.t. :math:`P \succeq tI`, :math:`-(A_i^TP + PA_i) \succeq tI`,
:math:`\mathrm{tr}\,P = d`.  The theorem of alternatives for this strict LMI: no
CQLF exists iff there are :math:`R_i \succeq 0`, not all zero, with
:math:`\sum_i (A_iR_i + R_iA_i^T) \succeq 0` (if both existed,
:math:`0 \le \langle P, \sum_i A_iR_i + R_iA_i^T\rangle = \sum_i \mathrm{tr}((A_i^TP+PA_i)R_i) < 0`).

This module also holds the linearised N / TLB / TRB closed loops of one agent
(:func:`avoidance_mode_systems`, section 6, (21)) used by ``hyswarm check``.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from ..verdict import Check, Status
from ._sdp import EPS, SolveInfo, make_check, solve, sym

__all__ = [
    "LIBERZON_PAIR",
    "UNSTABLE_SWITCHING_PAIR",
    "CQLFResult",
    "SwitchingCounterexample",
    "avoidance_mode_systems",
    "common_lyapunov",
    "cqlf_check",
    "find_unstable_switching",
    "lyapunov_margin",
    "no_cqlf_certificate",
    "planar_worst_case_growth",
]

Array = NDArray[np.float64]

LIBERZON_PAIR = (
    np.array([[-1.0, -1.0], [1.0, -1.0]]),
    np.array([[-1.0, -10.0], [0.1, -1.0]]),
)
"""Two Hurwitz matrices (eigenvalues -1 +- i) with no CQLF whose switched system is
nevertheless exponentially stable under arbitrary switching (D. Liberzon,
*Switching in Systems and Control*, 2003, sec. 2.1; verified in the tests by the dual
certificate and :func:`planar_worst_case_growth`)."""

UNSTABLE_SWITCHING_PAIR = (
    np.array([[-0.1, -1.0], [2.0, -0.1]]),
    np.array([[-0.1, -2.0], [1.0, -0.1]]),
)
"""Two Hurwitz matrices for which a periodic switching sequence diverges (ibid.)."""


def _as_family(As: Sequence[ArrayLike]) -> list[Array]:
    fam = [np.asarray(a, dtype=float) for a in As]
    if not fam:
        raise ValueError("As: expected at least one system matrix")
    d = fam[0].shape
    for k, a in enumerate(fam):
        if a.ndim != 2 or a.shape != d or d[0] != d[1]:
            raise ValueError(f"As[{k}]: expected square matrices of one shape {d}, got {a.shape}")
    return fam


def _balancing(fam: list[Array]) -> Array:
    """Power-of-two diagonal ``D`` balancing ``sum_k |A_k|`` (``scipy.linalg.matrix_balance``)."""
    tot = np.sum([np.abs(a) for a in fam], axis=0)
    try:
        _, (scale, _) = sla.matrix_balance(tot, permute=False, separate=True)
    except (ValueError, np.linalg.LinAlgError):  # pragma: no cover - degenerate input
        return np.ones(tot.shape[0])
    scale = np.asarray(scale, dtype=float)
    return scale if np.all(np.isfinite(scale)) and np.all(scale > 0) else np.ones(tot.shape[0])


def lyapunov_margin(P: ArrayLike, As: Sequence[ArrayLike]) -> float:
    r"""Numpy re-check: :math:`\min(\lambda_{min}(\hat P), \min_i \lambda_{min}(-(A_i^T\hat P + \hat PA_i)))`.

    :math:`\hat P = P/\|P\|_2` (symmetrised), so the margin does not depend on the
    scaling of :math:`P`.  Positive iff ``P`` is a strict CQLF.
    """
    p = sym(P)
    nrm = float(np.linalg.norm(p, 2))
    if not np.isfinite(nrm) or nrm == 0:
        return float("-inf")
    p = p / nrm
    margins = [float(np.linalg.eigvalsh(p)[0])]
    for a in _as_family(As):
        margins.append(float(np.linalg.eigvalsh(-sym(a.T @ p + p @ a))[0]))
    return min(margins)


@dataclass(frozen=True)
class SwitchingCounterexample:
    """A periodic switching sequence ``A_i`` for ``tau_i`` then ``A_j`` for ``tau_j`` that diverges.

    ``rho`` is the spectral radius of the monodromy matrix
    :math:`e^{A_j\tau_j}e^{A_i\tau_i}` recomputed with ``scipy.linalg.expm``; ``> 1`` means
    :math:`|x(k(\tau_i+\tau_j))|` grows without bound from its leading eigenvector.
    """

    i: int
    j: int
    tau_i: float
    tau_j: float
    rho: float

    @property
    def growth_rate(self) -> float:
        return float(np.log(self.rho) / (self.tau_i + self.tau_j))

    def to_dict(self) -> dict[str, Any]:
        return {
            "i": self.i,
            "j": self.j,
            "tau_i": self.tau_i,
            "tau_j": self.tau_j,
            "rho": self.rho,
            "growth_rate": self.growth_rate,
        }


def find_unstable_switching(
    As: Sequence[ArrayLike],
    *,
    taus: ArrayLike | None = None,
    tol: float = 1e-9,
) -> SwitchingCounterexample | None:
    r"""Search periodic two-mode switching sequences for one that diverges.

    For every unordered pair of modes and every dwell-time pair on the grid ``taus``
    (default 40 log-spaced values in ``[0.01, 10]`` scaled by the slowest mode's time
    constant), compute :math:`\rho(e^{A_j\tau_j}e^{A_i\tau_i})`; return the sequence of
    largest growth rate if some :math:`\rho > 1 + tol`, else ``None``.  ``None`` is not a
    proof of stability.
    """
    fam = _as_family(As)
    if taus is None:
        rates = [np.max(np.abs(np.linalg.eigvals(a))) for a in fam]
        scale = 1.0 / max(min(rates), 1e-12)
        grid = np.logspace(-2, 1, 40) * min(scale, 1e3)
    else:
        grid = np.asarray(taus, dtype=float)
    exps = [np.stack([sla.expm(a * tau) for tau in grid]) for a in fam]
    best: SwitchingCounterexample | None = None
    for i, j in itertools.combinations(range(len(fam)), 2):
        prod = exps[j][None, :, :, :] @ exps[i][:, None, :, :]  # [ti, tj]
        rho = np.max(np.abs(np.linalg.eigvals(prod)), axis=-1)
        rate = np.log(np.maximum(rho, 1e-300)) / (grid[:, None] + grid[None, :])
        k = np.unravel_index(int(np.argmax(rate)), rate.shape)
        if rho[k] > 1.0 + tol:
            ti, tj = float(grid[k[0]]), float(grid[k[1]])
            mono = sla.expm(fam[j] * tj) @ sla.expm(fam[i] * ti)  # independent recomputation
            r = float(np.max(np.abs(np.linalg.eigvals(mono))))
            if r > 1.0 + tol:
                cand = SwitchingCounterexample(i, j, ti, tj, r)
                if best is None or cand.growth_rate > best.growth_rate:
                    best = cand
    return best


@dataclass(frozen=True)
class CQLFResult:
    """Outcome of :func:`common_lyapunov`.

    ``P``: the returned Lyapunov matrix (trace-normalised) or ``None``; ``t``: solver
    optimum; ``margin``: numpy re-check :func:`lyapunov_margin`; ``status`` the verdict
    (see module docstring); ``no_cqlf_margin``: re-checked margin of the dual
    certificate that no CQLF exists (``> 0`` proves it), when computed;
    ``counterexample``: an unstable switching sequence; ``unstable_mode``: index of a
    non-Hurwitz member.
    """

    status: Status
    P: Array | None
    t: float | None
    margin: float | None
    info: SolveInfo
    no_cqlf_margin: float | None = None
    counterexample: SwitchingCounterexample | None = None
    unstable_mode: int | None = None
    max_real_part: float | None = None
    reason: str = ""


def common_lyapunov(
    As: Sequence[ArrayLike],
    *,
    eps: float = EPS,
    search_counterexample: bool = True,
    dual: bool = True,
) -> CQLFResult:
    """Find a CQLF for ``As`` (SDP + numpy re-check); classify as pass / fail / inconclusive.

    Parameters
    ----------
    As : sequence of (d, d) arrays
        The vertex systems.
    eps : float, keyword-only
        Required re-checked margin (``P >> eps I`` and ``A^T P + P A << -eps I`` with
        ``tr P = d`` and the family divided by ``sigma = max_k max |A_k|``, so the margin is
        relative and the verdict does not change when time is rescaled) for a ``pass``.
    search_counterexample, dual : bool, keyword-only
        When no CQLF is certified: search for an unstable periodic switching sequence
        (-> ``fail``), and compute the dual certificate that no CQLF exists.
    """
    fam_in = _as_family(As)
    # scale-free: with D a power-of-two diagonal balancing Sum |A_k| (an exact similarity)
    # and sigma the largest entry, V = y^T P y is a CQLF of {D^-1 A_k D / sigma} iff
    # x^T D^-1 P D^-1 x is one of {A_k}.  Rescaling time (A_k -> c T A_k T^-1 for the
    # position/velocity systems) then leaves the problem the solver sees unchanged up to
    # powers of two, so the verdict does not depend on the units.
    dscale = _balancing(fam_in)
    bal = [a * dscale[None, :] / dscale[:, None] for a in fam_in]
    sigma = max(float(np.max(np.abs(a))) for a in bal) or 1.0
    fam = [a / sigma for a in bal]
    d = fam[0].shape[0]
    p = cp.Variable((d, d), symmetric=True)
    t = cp.Variable()
    eye = np.eye(d)
    cons = [p - t * eye >> 0, cp.trace(p) == d]
    cons += [-(a.T @ p + p @ a) - t * eye >> 0 for a in fam]
    info = solve(cp.Problem(cp.Maximize(t), cons))
    pb = None if p.value is None else sym(p.value)
    margin = None if pb is None else lyapunov_margin(pb, fam)
    pv = None if pb is None else pb / dscale[:, None] / dscale[None, :]  # D^-1 P D^-1
    tv = None if t.value is None else float(t.value)
    if info.ok and margin is not None and margin >= eps:
        return CQLFResult("pass", pv, tv, margin, info, reason="CQLF found and re-checked")
    maxre = [float(np.max(np.linalg.eigvals(a).real)) for a in fam_in]
    worst = int(np.argmax(maxre))
    if maxre[worst] > 0:
        return CQLFResult(
            "fail",
            pv,
            tv,
            margin,
            info,
            unstable_mode=worst,
            max_real_part=maxre[worst],
            reason=f"mode {worst} is unstable (eigenvalue real part {maxre[worst]:.3g} > 0)",
        )
    cex = find_unstable_switching(fam_in) if search_counterexample and len(fam) > 1 else None
    if cex is not None:
        return CQLFResult(
            "fail",
            pv,
            tv,
            margin,
            info,
            counterexample=cex,
            max_real_part=maxre[worst],
            reason=(
                f"switching A{cex.i} for {cex.tau_i:.3g}s then A{cex.j} for {cex.tau_j:.3g}s "
                f"diverges: spectral radius {cex.rho:.4f} > 1 per period (the worst growth is "
                f"at least this: the best of a dwell-time grid, a finer grid can find more)"
            ),
        )
    dm = no_cqlf_certificate(fam)[1] if dual else None
    if dm is not None and dm > eps:
        why = "no CQLF exists (dual certificate); stability under switching not decided"
    elif maxre[worst] == 0:
        why = f"mode {worst} is only marginally stable"
    else:
        why = f"no CQLF certified (solver {info.status}, re-checked margin {margin})"
    return CQLFResult(
        "inconclusive",
        pv,
        tv,
        margin,
        info,
        no_cqlf_margin=dm,
        max_real_part=maxre[worst],
        reason=why,
    )


def no_cqlf_certificate(As: Sequence[ArrayLike]) -> tuple[list[Array] | None, float | None]:
    r"""Dual certificate that no CQLF exists: :math:`R_i \succeq 0`, :math:`\sum\mathrm{tr}R_i = 1`,
    :math:`\sum_i (A_iR_i + R_iA_i^T) \succeq sI` with maximal :math:`s`.

    Returns ``(R, margin)`` where ``R`` are the returned matrices projected onto the
    PSD cone and renormalised in numpy, and ``margin`` is the recomputed
    :math:`\lambda_{min}(\sum_i A_iR_i + R_iA_i^T)`; ``margin > 0`` proves that no CQLF exists.
    """
    fam = _as_family(As)
    d = fam[0].shape[0]
    rs = [cp.Variable((d, d), symmetric=True) for _ in fam]
    s = cp.Variable()
    r0 = sum(a @ r + r @ a.T for a, r in zip(fam, rs, strict=True))
    cons = [r >> 0 for r in rs]
    cons += [sum(cp.trace(r) for r in rs) == 1, r0 - s * np.eye(d) >> 0]
    info = solve(cp.Problem(cp.Maximize(s), cons))
    if not info.ok or any(r.value is None for r in rs):
        return None, None
    proj = []
    for r in rs:
        w, v = np.linalg.eigh(sym(np.asarray(r.value, dtype=float)))
        proj.append((v * np.clip(w, 0.0, None)) @ v.T)
    total = sum(float(np.trace(r)) for r in proj)
    if total <= 0:
        return None, None
    proj = [r / total for r in proj]
    m = sum(a @ r + r @ a.T for a, r in zip(fam, proj, strict=True))
    return proj, float(np.linalg.eigvalsh(sym(m))[0])


def planar_worst_case_growth(As: Sequence[ArrayLike], *, samples: int = 20001) -> float | None:
    r"""Worst-case logarithmic growth of :math:`|x|` per revolution for planar switched systems.

    If every :math:`A_i` (2x2) rotates the plane strictly in the same sense
    (:math:`\mathrm{sym}(RA_i) \succ 0` with :math:`R = [[0,1],[-1,0]]`, i.e.
    :math:`\dot\theta > 0`), then along any switching signal
    :math:`d\ln r/d\theta = g_{\sigma}(\theta) \le \max_i g_i(\theta)` with
    :math:`g_i(\theta) = u^TA_iu / u^TRA_iu`, :math:`u = (\cos\theta, \sin\theta)`, and
    :math:`\theta` grows at a rate bounded below.  Hence
    :math:`G = \int_0^{2\pi}\max_i g_i\,d\theta < 0` proves exponential stability under
    arbitrary switching (a non-quadratic argument; equality is attained by the
    worst-case switching law, so :math:`G > 0` means some switching diverges).
    Returns ``G`` (trapezoid rule on ``samples`` points over a half-turn, the
    integrand having period :math:`\pi`), or ``None`` when the rotation condition fails.
    """
    fam = _as_family(As)
    if fam[0].shape != (2, 2):
        raise ValueError("planar_worst_case_growth: expected 2x2 systems")
    rot = np.array([[0.0, 1.0], [-1.0, 0.0]])
    signs = [np.linalg.eigvalsh(sym(rot @ a)) for a in fam]
    if all(w[0] > 0 for w in signs):
        sense = 1.0
    elif all(w[-1] < 0 for w in signs):
        sense = -1.0
    else:
        return None
    th = np.linspace(0.0, np.pi, samples)
    u = np.stack([np.cos(th), np.sin(th)])
    g = [
        np.einsum("ik,ij,jk->k", u, a, u) / (sense * np.einsum("ik,ij,jk->k", u, rot @ a, u))
        for a in fam
    ]
    return float(2.0 * np.trapezoid(np.max(np.stack(g), axis=0), th))


def cqlf_check(
    As: Sequence[ArrayLike],
    *,
    id: str,
    title: str,
    eps: float = EPS,
    labels: Sequence[str] | None = None,
) -> Check:
    """:func:`common_lyapunov` as a :class:`~hyswarm.verdict.Check` (margin = re-checked margin)."""
    res = common_lyapunov(As, eps=eps)
    data: dict[str, Any] = {"solver": res.info, "t_sdp": res.t, "reason": res.reason}
    if labels is not None:
        data["modes"] = list(labels)
    if res.P is not None:
        data["P"] = res.P
    if res.counterexample is not None:
        data["counterexample"] = res.counterexample.to_dict()
    if res.no_cqlf_margin is not None:
        data["no_cqlf_margin"] = res.no_cqlf_margin
    if res.unstable_mode is not None:
        data["unstable_mode"] = res.unstable_mode
    margin = res.margin
    if res.status == "fail" and res.max_real_part is not None and res.unstable_mode is not None:
        margin = -res.max_real_part
    elif res.status == "fail" and res.counterexample is not None:
        margin = -res.counterexample.growth_rate
    return make_check(id, title, res.status, margin, res.reason, **data)


# --------------------------------------------------------------------------- avoidance modes


def avoidance_mode_systems(
    B: ArrayLike,
    K: ArrayLike,
    *,
    k_gyro: float,
    k_brake: float,
    d_min: float,
    r_s: float,
    damping: ArrayLike | None = None,
) -> tuple[list[Array], list[str]]:
    r"""Vertex systems of the linearised N / TLB / TRB closed loops of one agent (21).

    State :math:`(\delta p, v)` (position error, velocity).  With stiffness
    :math:`K` (the linearised gradient term of (16),
    :math:`D\phi^T\Gamma D\phi` at the target point), damping
    :math:`C = B + D\phi^T\Delta D\phi` and the avoidance terms frozen at distance
    :math:`d`: :math:`S = \sigma (k_g/d) J` (:math:`J = [[0,-1],[1,0]]`, :math:`\sigma = +1`
    left / :math:`-1` right) and :math:`D = (k_b/d) I`,

    .. math:: A_{mode}(d) = \begin{bmatrix} 0 & I \\ -K & -(C + D - S)\end{bmatrix}.

    :math:`A` is affine in :math:`\rho = 1/d`; the N mode is :math:`\rho = 0`.  Hence a
    common :math:`P` at the vertices ``N, TLB(d_min), TRB(d_min)`` covers, by convexity
    of the Lyapunov inequality in :math:`A`, every TLB/TRB loop frozen at any
    :math:`d \ge d_{min}` (the vertices at ``r_s`` are included for the record).
    Not covered: the time variation of :math:`d` itself, the nonlinearity of the
    gradient term away from the target point, and :math:`d < d_{min}` (where the
    braking term is unbounded, as the paper requires).
    """
    b = np.asarray(B, dtype=float)
    k = np.asarray(K, dtype=float)
    c = b + (np.zeros((2, 2)) if damping is None else np.asarray(damping, dtype=float))
    if not (0 < d_min <= r_s):
        raise ValueError(f"d_min, r_s: expected 0 < d_min <= r_s, got d_min={d_min}, r_s={r_s}")
    jm = np.array([[0.0, -1.0], [1.0, 0.0]])
    z = np.zeros((2, 2))
    eye = np.eye(2)

    def closed(extra: Array) -> Array:
        return np.block([[z, eye], [-k, -(c + extra)]])

    systems = [closed(z)]
    labels = ["N"]
    for d in (d_min, r_s):
        for name, sigma in (("TLB", 1.0), ("TRB", -1.0)):
            s_mat = sigma * (k_gyro / d) * jm
            d_mat = (k_brake / d) * eye
            systems.append(closed(d_mat - s_mat))
            labels.append(f"{name}(d={d:g})")
    return systems, labels
