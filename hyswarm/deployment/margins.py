r"""Sample-period and delay margins of the linearised closed loop (:mod:`.linear`).

Sample period
    The largest :math:`T^*` such that the one-period map :func:`~.linear.sampled_matrix` has
    spectral radius :math:`< 1` for every :math:`T \in (0, T^*)`: a geometric scan in
    :math:`T` (ratio :data:`SCAN_RATIO`) from far below the fastest continuous mode to the
    first :math:`T` with :math:`\rho \ge 1`, then :func:`hyswarm.solver.illinois` on that
    bracket to :data:`BISECT_RTOL`.  The scan is sampled (a window of instability narrower
    than one scan step could be missed), so the evidence is ``sampled``; the bracket is reported.

Delays (continuous control)
    With one delay the characteristic function factors as
    :math:`\det(sI - A_0)\det(I - e^{-s\tau}G(s))` (:meth:`~.linear.Linearisation.actuation_loop`,
    :meth:`~.linear.Linearisation.comm_loop`).  A root crosses the imaginary axis at
    :math:`s = i\omega` iff :math:`G(i\omega)` has an eigenvalue :math:`\mu` with
    :math:`|\mu| = 1` (the magnitude condition :math:`|P(i\omega)| = |Q(i\omega)|` of the
    scalar case) and then :math:`\omega\tau \equiv \arg\mu \pmod{2\pi}` (the phase
    condition).  Crossing frequencies lie below a bound :math:`\omega_{max}` on which
    :math:`\|G(i\omega)\| < 1` is proved by norm inequalities (:func:`_omega_bound_*`); below it
    the sorted eigenvalue moduli are sampled on a log grid (:data:`PER_DECADE` a decade),
    subdivided where a modulus approaches 1 without crossing, and the crossings that can hold
    the smallest delay are refined by Illinois (:func:`_unit_crossings`).  The delay margin is
    the smallest :math:`\tau > 0` over all crossings (the delay-free loop being Hurwitz, the
    first crossing is where stability is lost), ``inf`` when there is no crossing; evidence
    ``sampled``.  For the communication delay the margin is infinite by a theorem (:mod:`.audit`,
    ``comm_delay_independent``, evidence ``exact``) whose bound :func:`comm_theorem_bound`
    (``n`` 5×5 problems per frequency) is evaluated as a corroboration; where it is not below
    1 the loop itself is scanned.

    Cost (CPU, one equilibrium, 1 BLAS thread): about 0.1 s per margin at n = 20 (was 1–3 s
    with a 4,000-point scan); agreement with the dense scan 1e-12 relative (tested).

Delays (sampled control)
    With ``control_period > 0`` the delays are part of the one-period map: the actuation-delay
    margin is the largest delay whose augmented map has :math:`\rho < 1` (scan + Illinois in
    :math:`\tau`), the communication-delay margin the largest whole number of periods
    (messages are used at the receiver's samples).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..solver import illinois
from .linear import Linearisation, sampled_matrix

__all__ = [
    "BISECT_RTOL",
    "SCAN_RATIO",
    "DelayMargin",
    "PeriodMargin",
    "actuation_delay_margin",
    "comm_delay_margin",
    "comm_theorem_bound",
    "sample_period_margin",
    "spectral_radius",
]

Array = NDArray[np.float64]

SCAN_RATIO = 1.25
"""Geometric step of the period / delay scans (each bracket is then refined by Illinois)."""
BISECT_RTOL = 1e-6
"""Relative width to which a stability boundary is refined."""
PER_DECADE = 16
"""Log-spaced frequencies per decade of the crossing scan (refined where a modulus nears 1)."""
NEAR_DEPTH = 3
"""Levels of local subdivision where a modulus approaches 1 without crossing (16x each)."""
SAMPLED_DIM_MAX = 1000
"""Largest augmented one-period map (delays held in registers) the sampled margins build
(7n states plus the registers; n = 80 without delays is 560)."""


def spectral_radius(M: Array) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


@dataclass(frozen=True)
class PeriodMargin:
    """The sample-period bound ``bound`` (s) with the bracket ``(lo, hi)`` it was refined in."""

    bound: float
    lo: float
    hi: float
    rho_lo: float
    rho_hi: float
    scanned: int
    data: dict[str, Any] = field(default_factory=dict)


def _first_loss(
    f: Any, start: float, stop: float, *, ratio: float = SCAN_RATIO
) -> tuple[float, float, float, float, int]:
    """Scan ``x = start * ratio^k`` until ``f(x) >= 1``, then narrow the last bracket with
    :func:`hyswarm.solver.illinois` on ``1 - f`` in ``log x`` to :data:`BISECT_RTOL`; return
    ``(lo, hi, f_lo, f_hi, evaluations)`` (``lo`` stable, ``hi`` not)."""
    x_prev, f_prev = 0.0, 0.0
    x = start
    k = 0
    while x <= stop:
        fx = f(x)
        k += 1
        if not fx < 1.0:
            if x_prev == 0.0:  # lost at the first point: nothing below was scanned
                return 0.0, x, math.nan, fx, k
            lo, hi, flo, fhi, calls = _refine_loss(f, x_prev, x, f_prev, fx)
            return lo, hi, flo, fhi, k + calls
        x_prev, f_prev = x, fx
        x *= ratio
    return x_prev, math.inf, f_prev, math.nan, k


def _refine_loss(
    f: Any, lo: float, hi: float, f_lo: float, f_hi: float
) -> tuple[float, float, float, float, int]:
    """Narrow ``f(lo) < 1 <= f(hi)`` by Illinois on ``1 - f`` in ``log x``."""
    seen: dict[float, float] = {lo: f_lo, hi: f_hi}

    def g(u: Array) -> tuple[Array, tuple[NDArray[Any], ...]]:
        r = []
        for ui in u:
            x = float(math.exp(ui))
            if x not in seen:
                seen[x] = f(x)
            r.append(seen[x])
        return 1.0 - np.array(r), ()

    ua, ub, _, _ = illinois(g, np.array([math.log(lo)]), np.array([math.log(hi)]),
                            np.array([1.0 - f_lo]), np.array([min(1.0 - f_hi, 0.0)]),
                            BISECT_RTOL * 0.5)  # fmt: skip
    a, b = math.exp(float(ua[0])), math.exp(float(ub[0]))
    for x in (a, b):
        if x not in seen:
            seen[x] = f(x)
    return a, b, seen[a], seen[b], len(seen) - 2


def _safe_period(lin: Linearisation) -> float:
    r"""A period far inside the stable range: :math:`\min_k 2|\mathrm{Re}\,\lambda_k|/|\lambda_k|^2`."""
    ev = lin.spectrum()
    return float(np.min(2.0 * np.abs(ev.real) / np.maximum(np.abs(ev) ** 2, 1e-300)))


def sample_period_margin(
    lin: Linearisation, *, act_delay: float = 0.0, comm_delay: float = 0.0, t_max: float = 1e3,
    ratio: float = SCAN_RATIO,
) -> PeriodMargin:
    """Largest period with a stable one-period map, with the given delays included.

    A communication delay is ``ceil(comm_delay / T)`` periods at period ``T`` (as simulated).
    """

    def rho(T: float) -> float:
        m = int(math.ceil(comm_delay / T - 1e-9)) if comm_delay > 0 else 0
        return spectral_radius(sampled_matrix(lin, T, act_delay=act_delay, comm_steps=m))

    n = lin.n
    room = SAMPLED_DIM_MAX - lin.per_agent * n - 4 * n - 5 * n
    delays = act_delay * 2 * n + comm_delay * 5 * n
    t_dim = 0.0 if delays == 0 else (delays / room if room > 0 else math.inf)
    safe = _safe_period(lin)
    start = max(0.01 * safe, t_dim)
    data: dict[str, Any] = {"scan_start": start, "scan_ratio": ratio}
    if start > 0.01 * safe:  # the delays' registers bound the shortest period
        data["periods_below_start_not_scanned"] = True
        if not rho(start) < 1.0:
            return PeriodMargin(0.0, 0.0, start, math.nan, rho(start), 1, data)
    lo, hi, flo, fhi, k = _first_loss(rho, start, t_max, ratio=ratio)
    return PeriodMargin(lo, lo, hi, flo, fhi, k, data)


@dataclass(frozen=True)
class DelayMargin:
    """A delay bound ``bound`` (s; ``inf`` when no crossing) with its crossing frequencies."""

    bound: float
    omega: float | None
    crossings: list[dict[str, float]]
    omega_max: float
    evidence: str
    data: dict[str, Any] = field(default_factory=dict)


def _sorted_logmod(loop: Any, w: Array) -> tuple[Array, NDArray[np.complex128]]:
    """Eigenvalues of ``loop(w)`` sorted by log-modulus: ``(log|mu|, mu)``, each ``(W, k)``."""
    parts = []
    for c0 in range(0, len(w), 64):
        parts.append(np.linalg.eigvals(loop(w[c0 : c0 + 64])))
    mu = np.concatenate(parts) if parts else np.zeros((0, 0), dtype=complex)
    with np.errstate(divide="ignore"):
        lm = np.log(np.abs(mu))
    order = np.argsort(lm, axis=1)
    return np.take_along_axis(lm, order, axis=1), np.take_along_axis(mu, order, axis=1)


def _brackets(w: Array, lm: Array, mu: NDArray[np.complex128]) -> tuple[list[Any], list[int]]:
    """Sign changes of each sorted log-modulus between grid neighbours (crossings), and the
    grid points where a modulus comes close to 1 without crossing (to subdivide).

    "Close" is relative to how fast that modulus moves: the point's distance from 1 (in
    log-modulus) is below twice the branch's change to either neighbour, so a dip through 1
    and back between samples would need the branch to bend more sharply than it is seen to."""
    out = []
    sa, sb = np.sign(lm[:-1]), np.sign(lm[1:])
    for i, j in zip(*np.nonzero(sa != sb), strict=True):
        out.append((float(w[i]), float(w[i + 1]), int(j), float(sa[i, j] or 1.0),
                    complex(mu[i, j]), complex(mu[i + 1, j])))  # fmt: skip
    near: list[int] = []
    if len(w) >= 3:
        # every branch on its own (found by review: judging only the modulus closest to 1
        # let a mode hovering near 1 hide another branch's dip through it)
        dist = np.abs(lm)
        change = sa != sb  # (W-1, k)
        d = dist[1:-1]
        local_min = (d <= dist[:-2]) & (d <= dist[2:])
        bracketed = change[:-1] | change[1:]  # a crossing of this branch, bracketed
        step = np.maximum(np.abs(lm[2:] - lm[1:-1]), np.abs(lm[1:-1] - lm[:-2]))
        hit = local_min & ~bracketed & (d < 2.0 * step + 1e-9)
        near = (np.flatnonzero(np.any(hit, axis=1)) + 1).tolist()
    return out, near


def _unit_crossings(
    loop: Any, omega_lo: float, omega_hi: float, per_decade: int = PER_DECADE
) -> tuple[list[dict[str, float]], dict[str, Any]]:
    r"""Frequencies in ``[omega_lo, omega_hi]`` where an eigenvalue of ``loop(ω)`` has modulus 1.

    The sorted log-moduli of the eigenvalues (each a continuous function of :math:`\omega`)
    are sampled on a log grid of ``per_decade`` points per decade; where one comes close to 1
    without changing sign (:func:`_brackets`) the neighbourhood is subdivided 16-fold, up to
    :data:`NEAR_DEPTH` times.  Every sign change is a crossing.  Its delay
    :math:`\tau = \arg\mu/\omega` is first estimated from the bracket's ends; the brackets that
    can hold the smallest delay are narrowed by :func:`hyswarm.solver.illinois` (all at once,
    in :math:`\log\omega`, to a relative width of ``1e-12``), the others are reported with
    their estimate (``refined = 0``).  Evidence: sampled.
    """
    decades = math.log10(omega_hi / omega_lo)
    w = np.geomspace(omega_lo, omega_hi, max(int(math.ceil(decades * per_decade)) + 1, 8))
    lm, mu = _sorted_logmod(loop, w)
    evals = len(w)
    brackets, near = _brackets(w, lm, mu)
    work = [(float(w[i - 1]), float(w[i + 1]), 1) for i in near] if NEAR_DEPTH > 0 else []
    subdivided = 0
    while work:
        a, b, depth = work.pop()
        subdivided += 1
        wf = np.geomspace(a, b, 17)
        wf[0], wf[-1] = a, b
        lf, mf = _sorted_logmod(loop, wf)
        evals += len(wf)
        br, nr = _brackets(wf, lf, mf)
        # the subdivision sees every sign change inside [a, b] at a finer resolution
        brackets = [x for x in brackets if not (a <= x[0] and x[1] <= b)] + br
        if depth < NEAR_DEPTH:
            work += [(float(wf[i - 1]), float(wf[i + 1]), depth + 1) for i in nr]
    data: dict[str, Any] = {"grid_points": int(len(w)), "per_decade": per_decade,
                            "subdivided": subdivided}  # fmt: skip
    if not brackets:
        data["evaluations"] = evals
        return [], data
    two_pi = 2.0 * math.pi
    est = []  # (tau lower, tau upper, tau estimate) from the bracket's ends
    for a, b, _j, _s, ma, mb in brackets:
        pa = math.atan2(ma.imag, ma.real) % two_pi
        dp = (math.atan2(mb.imag, mb.real) - math.atan2(ma.imag, ma.real) + math.pi) % two_pi - math.pi
        lo_p, hi_p = pa + min(dp, 0.0), pa + max(dp, 0.0)
        if abs(dp) > 1.0 or lo_p < 0.0 or hi_p >= two_pi:  # the phase may wrap: keep it
            est.append((0.0, math.inf, (pa + 0.5 * dp) % two_pi / math.sqrt(a * b)))
        else:
            est.append((lo_p / b, hi_p / a, (pa + 0.5 * dp) / math.sqrt(a * b)))
    best_hi = min(e[1] for e in est)
    pick = [k for k, e in enumerate(est) if e[0] <= 1.1 * best_hi]
    sel = [brackets[k] for k in pick]
    jj = np.array([x[2] for x in sel], dtype=np.int64)
    sg = np.array([x[3] for x in sel])
    calls = [0]

    def branch(u: Array) -> tuple[Array, tuple[NDArray[Any], ...]]:
        calls[0] += len(u)
        lmu, _ = _sorted_logmod(loop, np.exp(u))
        return sg * lmu[np.arange(len(u)), jj], ()

    fa = sg * np.log(np.abs(np.array([x[4] for x in sel])))
    ua, ub, _, _ = illinois(branch, np.log([x[0] for x in sel]), np.log([x[1] for x in sel]),
                            fa, np.zeros_like(fa), 1e-12)  # fmt: skip
    oms = np.exp(0.5 * (ua + ub))
    lmf, muf = _sorted_logmod(loop, oms)
    evals += calls[0] + len(oms)
    out: list[dict[str, float]] = []
    for om, lm_row, mu_row in zip(oms, lmf, muf, strict=True):
        # every eigenvalue on the unit circle here (in a symmetric swarm several cross at once)
        on = np.abs(lm_row) <= max(1e-7, 10.0 * float(np.min(np.abs(lm_row))))
        ph = np.angle(mu_row[on]) % two_pi
        k = int(np.argmin(ph))
        out.append({"omega": float(om), "modulus": float(np.exp(lm_row[on][k])), "phase": float(ph[k]),
                    "tau": float(ph[k]) / float(om), "refined": 1.0})  # fmt: skip
    for k, e in enumerate(est):
        if k not in pick:
            a, b = brackets[k][0], brackets[k][1]
            om = math.sqrt(a * b)
            out.append({"omega": om, "modulus": 1.0, "phase": e[2] * om, "tau": e[2], "refined": 0.0,
                        "omega_lo": a, "omega_hi": b, "tau_lo": e[0]})  # fmt: skip
    out.sort(key=lambda c: c["omega"])
    data["evaluations"] = evals
    data["refined"] = len(pick)
    return out, data


def _norms(lin: Linearisation) -> tuple[float, float, float, float]:
    kv = float(np.max(np.linalg.norm(lin.Kv, 2, axis=(1, 2))))
    kx = float(np.max(np.linalg.norm(lin.Kx, 2, axis=(1, 2))))
    j = float(np.max(np.linalg.norm(lin.J, 2, axis=(1, 2))))
    a = float(np.linalg.norm(lin.adj, 2)) if lin.adj.size else 0.0
    return kv, kx, j, a


def _h_norm(lin: Linearisation) -> float:
    return float(np.max(np.linalg.norm(lin.H, 2, axis=(1, 2)))) if lin.H is not None else 0.0


def _omega_bound_actuation(lin: Linearisation) -> float:
    r""":math:`\|G_a(i\omega)\| \le k_v/\omega + (k_x j + h)/\omega^2 < 1` above this.

    (:meth:`~.linear.Linearisation.actuation_loop`: :math:`\|(i\omega + \gamma + L)^{-1}\|
    \le 1/|i\omega + \gamma|`, so the estimator path is at most :math:`k_xj/\omega^2`;
    :math:`h = \max_i\|H_i\|`, 0 when unbiased.)
    """
    kv, kx, j, _ = _norms(lin)
    c = kx * j + _h_norm(lin)
    w = 0.5 * (kv + math.sqrt(kv * kv + 4.0 * c)) * (1 + 1e-9)
    # (14): |q_k(iw)| >= (1 + l)w^2 - a^2 l >= w^2 for w >= alpha, the same bound from there
    return max(w, float(lin.alpha)) if lin.alpha is not None else w


OMEGA_DOUBLINGS = 4000
"""Growth steps (x1.25) of the comm-delay frequency bound's search before it gives up (~1e388
times its start: past float range, so a finite bound is always found first)."""


def _omega_bound_comm(lin: Linearisation) -> float:
    r"""Above this, :math:`\|G_c(i\omega)\| \le a/(\omega - (\omega + \gamma)k_xj/(\omega^2
    - k_v\omega - h)) < 1`.

    :math:`\sigma_{min}(H_i^{-1}) \ge |i\omega + \gamma + d_i| - |i\omega + \gamma|\,j\,k_x
    \|M_i^{-1}\|` and :math:`\|M_i(i\omega)^{-1}\| \le 1/(\omega^2 - k_v\omega - h)`.  With
    :math:`\gamma = h = 0` it is the root of :math:`\omega - k_xj/(\omega - k_v) = a`; otherwise
    found by doubling, at a point beyond which the bound only decreases
    (:math:`\omega^2 + 2\gamma\omega + h \ge k_v\gamma`, the derivative's sign).
    """
    kv, kx, j, a = _norms(lin)
    c = kx * j
    w0 = 0.5 * ((a + kv) + math.sqrt((a - kv) ** 2 + 4.0 * c)) * (1 + 1e-9) + 1e-12
    g, h = lin.gamma, _h_norm(lin)
    if g == 0.0 and h == 0.0:
        return w0

    def ok(w: float) -> bool:
        den = w * w - kv * w - h
        return (den > 0 and w - (w + g) * c / den > a * (1 + 1e-9)
                and w * w + 2 * g * w + h >= kv * g)  # fmt: skip

    if not all(math.isfinite(x) for x in (kv, kx, j, a, g, h)):
        raise ValueError("comm-delay frequency bound: a non-finite gain norm")
    w = max(w0, 1e-12)
    for _ in range(OMEGA_DOUBLINGS):
        if ok(w):
            return w
        w *= 1.25
    raise ValueError(f"comm-delay frequency bound: not found below {w:.3g} rad/s")


def _delay_margin(loop: Any, omega_max: float, per_decade: int) -> DelayMargin:
    lo = omega_max * 1e-6
    cr, data = _unit_crossings(loop, lo, omega_max, per_decade)
    G0 = loop(np.array([lo]))[0]
    data["omega_scan"] = [lo, omega_max]
    data["low_frequency_all_outside"] = bool(np.all(np.abs(np.linalg.eigvals(G0)) > 1.0))
    if not cr:
        return DelayMargin(math.inf, None, [], omega_max, "sampled", data)
    best = min(cr, key=lambda c: c["tau"])
    return DelayMargin(best["tau"], best["omega"], cr, omega_max, "sampled", data)


def actuation_delay_margin(
    lin: Linearisation, *, period: float = 0.0, per_decade: int = PER_DECADE,
    ratio: float = SCAN_RATIO,
) -> DelayMargin:
    """Largest actuation delay with every mode stable (continuous or sampled control)."""
    if period > 0:
        def rho(tau: float) -> float:
            return spectral_radius(sampled_matrix(lin, period, act_delay=tau))

        n = lin.n
        tau_max = period * max((SAMPLED_DIM_MAX - lin.per_agent * n) // (2 * n) - 1, 0)
        if not rho(0.0) < 1.0:
            return DelayMargin(0.0, None, [], math.nan, "sampled", {"rho_at_zero": rho(0.0)})
        lo, hi, flo, fhi, k = _first_loss(rho, period * 0.05, tau_max, ratio=ratio)
        data = {"bracket": [lo, hi], "rho": [flo, fhi], "period": period, "tau_scanned": tau_max,
                "evaluations": k}  # fmt: skip
        if math.isinf(hi):  # no loss up to the largest delay the map can hold: a lower bound
            data["lower_bound_only"] = True
        return DelayMargin(lo, None, [], math.nan, "sampled", data)
    return _delay_margin(lin.actuation_loop, _omega_bound_actuation(lin), per_decade)


def comm_theorem_bound(lin: Linearisation, omega: Array) -> Array:
    r"""The bound of ``deployment.audit.comm_delay_independent`` on :math:`\rho(G_c(i\omega))`.

    :math:`\|D^{-1/2}AD^{-1/2}\|\,\max_i d_i\,\|\Gamma^{1/2}H_i(i\omega)\Gamma^{-1/2}\|`, per
    frequency: ``n`` 5×5 problems per frequency instead of one ``5n×5n`` eigenproblem.  The
    theorem says it is below 1 for every :math:`\omega > 0`; evaluating it corroborates the
    proof numerically on this loop (and catches a premise the config validation missed).
    """
    if lin.Gamma is None:
        raise ValueError("the linearisation carries no Gamma")
    gw, gq = np.linalg.eigh(np.asarray(lin.Gamma, dtype=float))
    gh = (gq * np.sqrt(gw)) @ gq.T
    s = 1j * np.asarray(omega, dtype=float)
    inner = np.linalg.solve(s[:, None, None, None] * np.eye(2) + lin.Kv[None],
                            np.swapaxes(lin.J, 1, 2)[None].astype(complex))  # (W, n, 2, 5)
    Mi = (s[:, None] + lin.deg[None, :])[:, :, None, None] * np.eye(5) + (
        gh @ lin.J[None] @ inner @ gh
    )  # Gamma^1/2 H_i^-1 Gamma^-1/2 = (s + d_i) I + Gamma^1/2 J_i (s + Kv_i)^-1 J_i^T Gamma^1/2
    smin = np.linalg.svd(Mi, compute_uv=False)[..., -1]  # (W, n)
    with np.errstate(divide="ignore"):
        dh = np.max(lin.deg[None, :] / smin, axis=1)
    r = 1.0 / np.sqrt(np.maximum(lin.deg, 1e-300))
    nrm = float(np.max(np.abs(np.linalg.eigvalsh(r[:, None] * lin.adj * r[None, :]))))
    return np.asarray(nrm * dh)


def comm_delay_margin(
    lin: Linearisation, *, period: float = 0.0, per_decade: int = PER_DECADE
) -> DelayMargin:
    """Largest communication delay with every mode stable (continuous or sampled control).

    Continuous control, every agent with a neighbour: infinite by the theorem
    ``deployment.audit.comm_delay_independent`` (evidence exact), corroborated by
    :func:`comm_theorem_bound` on a log grid; otherwise the crossing-frequency scan.
    """
    if period > 0:
        n = lin.n
        m_max = max((SAMPLED_DIM_MAX - lin.per_agent * n) // (5 * n), 0)
        last_stable = -1
        for m in range(m_max + 1):
            if spectral_radius(sampled_matrix(lin, period, comm_steps=m)) < 1.0:
                last_stable = m
            else:
                break
        else:  # stable up to the largest delay the map can hold: a lower bound
            return DelayMargin(m_max * period, None, [], math.nan, "sampled",
                               {"periods_stable": m_max, "period": period,
                                "lower_bound_only": True})  # fmt: skip
        # a delay d is simulated as ceil(d/T) periods: stable for d <= last_stable * T
        return DelayMargin(max(last_stable, 0) * period, None, [], math.nan, "sampled",
                           {"periods_stable": last_stable, "period": period})  # fmt: skip
    omega_max = _omega_bound_comm(lin)
    # the theorem is for the unbiased loop (gamma = 0, or (13)); with gamma > 0: the scan
    if lin.Gamma is not None and lin.n > 1 and float(np.min(lin.deg)) > 0 and not lin.with_p:
        w = np.geomspace(omega_max * 1e-6, omega_max, 6 * per_decade + 1)
        b = comm_theorem_bound(lin, w)
        worst = float(np.max(b))
        data = {"theorem": "deployment.audit.comm_delay_independent",
                "omega_scan": [float(w[0]), float(w[-1])],
                "corroboration_points": int(w.size), "corroboration_max": worst}  # fmt: skip
        # the bound tends to 1 as w -> 0 (the consensus mode); 1 + 1e-9 is round-off of a
        # quantity of scale 1, anything above contradicts the theorem
        if worst <= 1.0 + 1e-9:
            return DelayMargin(math.inf, None, [], omega_max, "exact", data)
        data["corroboration_failed"] = True  # numerical trouble: scan the loop itself
        scanned = _delay_margin(lin.comm_loop, omega_max, per_decade)
        return dataclasses.replace(scanned, data={**scanned.data, **data})
    return _delay_margin(lin.comm_loop, omega_max, per_decade)
