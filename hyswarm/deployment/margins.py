r"""Sample-period and delay margins of the linearised closed loop (:mod:`.linear`).

Sample period
    The largest :math:`T^*` such that the one-period map :func:`~.linear.sampled_matrix` has
    spectral radius :math:`< 1` for every :math:`T \in (0, T^*)`: a geometric scan in
    :math:`T` (ratio :data:`SCAN_RATIO`) from far below the fastest continuous mode to the
    first :math:`T` with :math:`\rho \ge 1`, then bisection of that bracket to
    :data:`BISECT_RTOL`.  The scan is sampled (a window of instability narrower than one scan
    step could be missed), so the evidence is ``sampled``; the bracket is reported.

Delays (continuous control)
    With one delay the characteristic function factors as
    :math:`\det(sI - A_0)\det(I - e^{-s\tau}G(s))` (:meth:`~.linear.Linearisation.actuation_loop`,
    :meth:`~.linear.Linearisation.comm_loop`).  A root crosses the imaginary axis at
    :math:`s = i\omega` iff :math:`G(i\omega)` has an eigenvalue :math:`\mu` with
    :math:`|\mu| = 1` (the magnitude condition :math:`|P(i\omega)| = |Q(i\omega)|` of the
    scalar case) and then :math:`\omega\tau \equiv \arg\mu \pmod{2\pi}` (the phase
    condition).  Crossing frequencies lie below a bound :math:`\omega_{max}` on which
    :math:`\|G(i\omega)\| < 1` is proved by norm inequalities (:func:`_omega_bound_*`); below it
    the eigenvalue moduli are scanned on a log grid and every crossing is refined by bisection.
    The delay margin is the smallest :math:`\tau > 0` over all crossings (the delay-free loop
    being Hurwitz, the first crossing is where stability is lost), ``inf`` when there is no
    crossing — the claim "stable for every delay" then rests on the scan (evidence
    ``sampled``); for the communication delay it is a theorem (:mod:`.audit`,
    ``comm_delay_independent``), and the check says so with evidence ``exact``.

Delays (sampled control)
    With ``control_period > 0`` the delays are part of the one-period map: the actuation-delay
    margin is the largest delay whose augmented map has :math:`\rho < 1` (scan + bisection in
    :math:`\tau`), the communication-delay margin the largest whole number of periods
    (messages are used at the receiver's samples).
"""

from __future__ import annotations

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
    "sample_period_margin",
    "spectral_radius",
]

Array = NDArray[np.float64]

SCAN_RATIO = 1.03
"""Geometric step of the period / delay scans."""
BISECT_RTOL = 1e-6
"""Relative width to which a stability boundary is bisected."""
OMEGA_GRID = 4000
"""Log-spaced frequencies per decade span of the crossing scan (over the whole range)."""
SAMPLED_DIM_MAX = 500
"""Largest augmented one-period map (delays held in registers) the sampled margins build."""


def spectral_radius(M: Array) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


@dataclass(frozen=True)
class PeriodMargin:
    """The sample-period bound ``bound`` (s) with the bracket ``(lo, hi)`` it was bisected in."""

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
    """Scan ``x = start * ratio^k`` until ``f(x) >= 1``; bisect; return ``(lo, hi, f_lo, f_hi, k)``."""
    x_prev, f_prev = 0.0, 0.0
    x = start
    k = 0
    while x <= stop:
        fx = f(x)
        k += 1
        if not fx < 1.0:
            lo, hi, flo, fhi = x_prev, x, f_prev, fx
            while hi - lo > BISECT_RTOL * hi:
                mid = 0.5 * (lo + hi)
                fm = f(mid)
                if fm < 1.0:
                    lo, flo = mid, fm
                else:
                    hi, fhi = mid, fm
                k += 1
            return lo, hi, flo, fhi, k
        x_prev, f_prev = x, fx
        x *= ratio
    return x_prev, math.inf, f_prev, math.nan, k


def _safe_period(lin: Linearisation) -> float:
    r"""A period far inside the stable range: :math:`\min_k 2|\mathrm{Re}\,\lambda_k|/|\lambda_k|^2`."""
    ev = np.linalg.eigvals(lin.continuous())
    return float(np.min(2.0 * np.abs(ev.real) / np.maximum(np.abs(ev) ** 2, 1e-300)))


def sample_period_margin(
    lin: Linearisation, *, act_delay: float = 0.0, comm_delay: float = 0.0, t_max: float = 1e3
) -> PeriodMargin:
    """Largest period with a stable one-period map, with the given delays included.

    A communication delay is ``ceil(comm_delay / T)`` periods at period ``T`` (as simulated).
    """

    def rho(T: float) -> float:
        m = int(math.ceil(comm_delay / T - 1e-9)) if comm_delay > 0 else 0
        return spectral_radius(sampled_matrix(lin, T, act_delay=act_delay, comm_steps=m))

    n = lin.n
    room = SAMPLED_DIM_MAX - 7 * n - 4 * n - 5 * n
    t_dim = (act_delay * 2 * n + comm_delay * 5 * n) / room if room > 0 else math.inf
    start = max(0.01 * _safe_period(lin), t_dim)
    data: dict[str, Any] = {"scan_start": start, "scan_ratio": SCAN_RATIO}
    if start > 0.01 * _safe_period(lin):  # the delays' registers bound the shortest period
        data["periods_below_start_not_scanned"] = True
        if not rho(start) < 1.0:
            return PeriodMargin(0.0, 0.0, start, math.nan, rho(start), 1, data)
    lo, hi, flo, fhi, k = _first_loss(rho, start, t_max)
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


def _unit_crossings(loop: Any, omega_lo: float, omega_hi: float, points: int) -> list[dict[str, float]]:
    """Frequencies in ``[omega_lo, omega_hi]`` where an eigenvalue of ``loop(ω)`` has modulus 1."""
    w = np.geomspace(omega_lo, omega_hi, points)
    out: list[dict[str, float]] = []
    chunk = 64
    mods = []
    for c0 in range(0, len(w), chunk):
        G = loop(w[c0 : c0 + chunk])
        mods.append(np.sort(np.abs(np.linalg.eigvals(G)), axis=1))
    m = np.concatenate(mods)  # (W, k) sorted moduli
    count = np.sum(m > 1.0, axis=1)
    # the distance of the closest modulus to 1 (for crossings in and out within one step)
    dist = np.min(np.abs(np.log(m)), axis=1)
    cand = set(np.flatnonzero(count[1:] != count[:-1]).tolist())
    loc_min = np.flatnonzero((dist[1:-1] <= dist[:-2]) & (dist[1:-1] <= dist[2:]) & (dist[1:-1] < 0.05))
    cand |= {int(i) for i in loc_min}
    cand |= {int(i) - 1 for i in loc_min if i > 0}

    def g_at(om: Array) -> tuple[Array, Array]:
        mu = np.linalg.eigvals(loop(np.asarray(om, dtype=float)))
        return mu, np.log(np.abs(mu))

    # every sign change of a branch (eigenvalues paired by sorted log-modulus, a continuous
    # function of omega) between neighbouring grid points is a crossing: all are located at
    # once by the package's root-finder, in log(omega) to a relative width of 1e-12
    brackets: list[tuple[float, float, int, float]] = []
    for i in sorted(cand):
        a, b = float(w[i]), float(w[i + 1])
        la, lb = (np.sort(x) for x in g_at(np.array([a, b]))[1])
        for j in np.flatnonzero(np.sign(la) != np.sign(lb)):
            brackets.append((a, b, int(j), float(np.sign(la[j]) or 1.0)))
    if brackets:
        lo_, hi_, jj, sg = (np.array(c) for c in zip(*brackets, strict=True))
        jj = jj.astype(np.int64)

        def branch(u: Array) -> tuple[Array, tuple[NDArray[Any], ...]]:
            lm = np.sort(g_at(np.exp(u))[1], axis=1)
            return sg * lm[np.arange(len(u)), jj], ()

        ua, ub = np.log(lo_), np.log(hi_)
        fa, _ = branch(ua)
        fb, _ = branch(ub)
        ua, ub, _, _ = illinois(branch, ua, ub, fa, np.minimum(fb, 0.0), 1e-12)
        oms = np.exp(0.5 * (ua + ub))
        mus, lms = g_at(oms)
        for om, mu, lm in zip(oms, mus, lms, strict=True):
            k = int(np.argmin(np.abs(lm)))
            phase = float(np.angle(mu[k])) % (2 * math.pi)
            out.append({"omega": float(om), "modulus": float(abs(mu[k])), "phase": phase,
                        "tau": phase / float(om)})  # fmt: skip
    # dedupe (a crossing found from two candidate intervals)
    out.sort(key=lambda c: c["omega"])
    uniq: list[dict[str, float]] = []
    for c in out:
        if not uniq or abs(c["omega"] - uniq[-1]["omega"]) > 1e-9 * c["omega"] or abs(
            c["tau"] - uniq[-1]["tau"]
        ) > 1e-9 * max(c["tau"], 1e-300):
            uniq.append(c)
    return uniq


def _norms(lin: Linearisation) -> tuple[float, float, float, float]:
    kv = float(np.max(np.linalg.norm(lin.Kv, 2, axis=(1, 2))))
    kx = float(np.max(np.linalg.norm(lin.Kx, 2, axis=(1, 2))))
    j = float(np.max(np.linalg.norm(lin.J, 2, axis=(1, 2))))
    a = float(np.linalg.norm(lin.adj, 2)) if lin.adj.size else 0.0
    return kv, kx, j, a


def _omega_bound_actuation(lin: Linearisation) -> float:
    r""":math:`\|G_a(i\omega)\| \le (k_v + k_x j/\omega)/\omega < 1` for :math:`\omega` above this."""
    kv, kx, j, _ = _norms(lin)
    return 0.5 * (kv + math.sqrt(kv * kv + 4.0 * kx * j)) * (1 + 1e-9)


def _omega_bound_comm(lin: Linearisation) -> float:
    r"""Above this, :math:`\|G_c(i\omega)\| \le a/(\omega - k_xj/(\omega - k_v)) < 1`."""
    kv, kx, j, a = _norms(lin)
    c = kx * j
    return 0.5 * ((a + kv) + math.sqrt((a - kv) ** 2 + 4.0 * c)) * (1 + 1e-9) + 1e-12


def _delay_margin(loop: Any, omega_max: float, points: int) -> DelayMargin:
    lo = omega_max * 1e-6
    cr = _unit_crossings(loop, lo, omega_max, points)
    G0 = loop(np.array([lo]))[0]
    low_all_outside = bool(np.all(np.abs(np.linalg.eigvals(G0)) > 1.0))
    data = {"omega_scan": [lo, omega_max], "omega_points": points,
            "low_frequency_all_outside": low_all_outside}  # fmt: skip
    if not cr:
        return DelayMargin(math.inf, None, [], omega_max, "sampled", data)
    best = min(cr, key=lambda c: c["tau"])
    return DelayMargin(best["tau"], best["omega"], cr, omega_max, "sampled", data)


def actuation_delay_margin(
    lin: Linearisation, *, period: float = 0.0, points: int = OMEGA_GRID
) -> DelayMargin:
    """Largest actuation delay with every mode stable (continuous or sampled control)."""
    if period > 0:
        def rho(tau: float) -> float:
            return spectral_radius(sampled_matrix(lin, period, act_delay=tau))

        n = lin.n
        tau_max = period * max((SAMPLED_DIM_MAX - 7 * n) // (2 * n) - 1, 0)
        if not rho(0.0) < 1.0:
            return DelayMargin(0.0, None, [], math.nan, "sampled", {"rho_at_zero": rho(0.0)})
        lo, hi, flo, fhi, k = _first_loss(rho, period * 0.05, tau_max, ratio=SCAN_RATIO)
        data = {"bracket": [lo, hi], "rho": [flo, fhi], "period": period, "tau_scanned": tau_max}
        if math.isinf(hi):  # no loss up to the largest delay the map can hold: a lower bound
            data["lower_bound_only"] = True
        return DelayMargin(lo, None, [], math.nan, "sampled", data)
    return _delay_margin(lin.actuation_loop, _omega_bound_actuation(lin), points)


def comm_delay_margin(
    lin: Linearisation, *, period: float = 0.0, points: int = OMEGA_GRID
) -> DelayMargin:
    """Largest communication delay with every mode stable (continuous or sampled control)."""
    if period > 0:
        n = lin.n
        m_max = max((SAMPLED_DIM_MAX - 7 * n) // (5 * n), 0)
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
    return _delay_margin(lin.comm_loop, _omega_bound_comm(lin), points)
