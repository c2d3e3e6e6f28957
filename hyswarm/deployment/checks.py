r"""The ``deployment.*`` checks of ``hyswarm validate``: margins, saturation region, simulation.

Every config gets the margin rows (``[deployment]`` absent is the same as every value at zero):

=============================  ================================================================
``deployment.linearisation``   the equilibrium the margins are taken about, and whether the
                               delay-free loop is Hurwitz there (info)
``deployment.sample_period``   bound :math:`T^*` (s) on ``control_period``; margin
                               :math:`T^* - T`
``deployment.actuation_delay`` bound on ``actuation_delay``; margin = bound − value
``deployment.comm_delay``      bound on ``comm_delay`` (its upper end); ``inf`` = none found
``deployment.saturation``      a level set :math:`\Psi \le c` on which :math:`|u_i| \le`
                               ``accel_max``, in m/s and metres
=============================  ================================================================

A row whose value is zero (or ``accel_max = inf``) is ``info``: there is nothing to bound, the
bound is reported.  Otherwise ``pass`` when the value is below its bound by more than
:data:`BOUNDARY_RTOL` of the bound, ``fail`` when above by more, ``inconclusive`` in between
(the bound is taken about one equilibrium of a manifold of them and found by a scan).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import moments
from ..verdict import Check, Status
from . import margins as mg
from .config import Deployment
from .linear import Linearisation, linearise

__all__ = [
    "BOUNDARY_RTOL",
    "MARGIN_MAX_N",
    "deployment_of",
    "margin_checks",
    "saturation_region",
    "sim_checks",
    "validate_checks",
]

BOUNDARY_RTOL = 0.02
"""A value within this fraction of its bound is inconclusive (neither side is certain)."""
MARGIN_MAX_N = 40
"""Up to this many agents the margins are taken at both equilibria (:func:`_equilibria`)."""
MARGIN_ONE_EQ_MAX_N = 80
"""Up to this many agents at one equilibrium (the idealised run's last sample when it settled,
else the affine image of the start): dense 7n-state eigenproblems, about 6 s CPU at n = 80."""
MARGIN_COST_80 = 6.0
"""CPU seconds of the margins at n = 80 (one equilibrium, measured): the cost quoted above."""
SAMPLED_DIM_MAX = mg.SAMPLED_DIM_MAX
Array = NDArray[np.float64]


def deployment_of(config: Any) -> Deployment:
    d = getattr(config, "deployment", None)
    return d if d is not None else Deployment()


def _supported(config: Any) -> str | None:
    return None


RAMP_UNDEFINED = (
    "(14) with {what} is not defined: a digital or delayed agent would need its neighbours' "
    "accelerations, (I+L)x'' = -2 alpha L x' - alpha^2 L x + z'' (the config refuses {key} > 0 "
    "with estimator.kind = 'ramp'); per Laplacian mode the estimator with delayed neighbours "
    "has the neutral quasi-polynomial P + Q e^(-s tau), P = (1+d)s^2 + 2 alpha d s + "
    "alpha^2 d, Q = -(d - lambda)(s + alpha)^2 (hyswarm.deployment.quasi, sympy)"
)


def _ramp_row(row: tuple[str, str, str, float], what: str) -> Check:
    cid, title, key, value = row
    return Check(cid, title, "info", None, f"{key} = {value:g} s; " + RAMP_UNDEFINED.format(
        what=what, key=key), {"value": value, "defined": False}, "exact")  # fmt: skip


def _status(value: float, bound: float, *, zero_is_info: bool = True) -> Status:
    if zero_is_info and value == 0.0:
        return "info"
    if math.isinf(bound):
        return "pass"
    if value < bound * (1 - BOUNDARY_RTOL):
        return "pass"
    if value > bound * (1 + BOUNDARY_RTOL):
        return "fail"
    return "inconclusive"


def _fmt(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.6g}"


OP_SAMPLES = 720
"""Angles at which :func:`saturation_region`'s joint bound samples the circle |p| = R."""


def saturation_region(config: Any, accel_max: float) -> dict[str, Any]:
    r"""The largest :math:`c` with :math:`|u_i| \le a_{max}` for every agent on :math:`\{\Psi \le c\}`.

    On the level set :math:`\sum_i|v_i|^2 + n\Xi + (1+\nu)\sum_i|e_i|^2 \le c`, so for each agent
    :math:`|v_i|^2 + (1+\nu)|e_i|^2 + n\Xi \le c`; :math:`|f - f^*| \le \delta = \sqrt{c/(n\gamma_{min})}`
    and :math:`|\Gamma(f - f^*)| \le \sqrt{\gamma_{max}\Xi}`.  Positions: with
    :math:`\sum_{j \ne i}(p_j - \mu) = -(p_i - \mu)`, Cauchy–Schwarz gives
    :math:`|p_i - \mu|^2 \le (n-1)\lambda_{max}(C)` (tight: the others' scatter
    :math:`nC - \frac{n}{n-1}dd^T` must be PSD), with
    :math:`\lambda_{max}(C) \le \min(\lambda_{max}(C^*) + (\sqrt2 + 2|\mu^*| + \delta)\delta,
    \mathrm{tr}\,C^* + (\sqrt2 + 2|\mu^*|)\delta)`,
    :math:`|\mu| \le |\mu^*| + \delta`, so :math:`|p_i| \le R`.  With
    :math:`D\phi(p)^T = [I_2, P(p)^T]`, :math:`\|P(p)\| \le 2|p|`, every
    :math:`\|D\phi(p_i)^T M\| \le \min(\|M_{\mu}\| + 2R\|M_{2}\|,\ \sqrt{1+4R^2}\,\|M\|)`
    (centre rows, second-moment rows; :math:`\|D\phi(p)\|^2 \le 1 + 4|p|^2`).
    Law (16): :math:`|u_i| \le a|v_i| + b|e_i| + d\sqrt\Xi` with
    :math:`a = \|B_i\| + (\|\Delta_{i,\mu}^{1/2}\| + 2R\|\Delta_{i,2}^{1/2}\|)^2`,
    :math:`b = \|\Gamma_\mu\| + 2R\|\Gamma_2\|`,
    :math:`d = \|\Gamma^{1/2}_\mu\| + 2R\|\Gamma^{1/2}_2\|`, whose largest value under the
    constraint is :math:`\sqrt c\,\sqrt{a^2 + b^2/(1+\nu) + d^2/n}` (Cauchy–Schwarz), or
    jointly :math:`\sqrt c\,(\max_{|p| \le R}\|M(p)\| + 4R^2\|\Delta_{22}\|)` with
    :math:`M(p) = [B_i + D\phi^T\Delta_i D\phi - P^T\Delta_{22}P,\ D\phi(p)^T\Gamma/\sqrt{1+\nu},
    \ D\phi(p)^T\Gamma^{1/2}/\sqrt n]` affine in :math:`p` (:math:`D\phi^T = [I, P^T]`; its norm is convex, so the maximum over the disc is on the circle
    :math:`|p| = R`: :data:`OP_SAMPLES` angles plus the Lipschitz remainder between them),
    whichever is smaller — increasing in :math:`c`; the largest admissible :math:`c` is found
    by bisection.  The joint bound is what Cauchy–Schwarz loses when the velocity, estimate
    and centre terms do not all align (formation_pass: 1.5x larger c; with
    :math:`\Gamma \propto I` the two agree).
    """
    g = config.gains
    n = config.n
    f_star = np.asarray(config.reference.waypoints[-1].f, dtype=float)
    G = np.asarray(g.Gamma, dtype=float)
    gw = np.linalg.eigvalsh(G)
    gmin = float(gw[0])
    b_ = float(np.max(np.linalg.norm(np.asarray(g.B), 2, axis=(1, 2))))
    nu = float(g.nu)
    mu_s = float(np.hypot(f_star[0], f_star[1]))
    tr_s = float(np.trace(moments.covariance(f_star)))

    def split(M: Any) -> tuple[float, float]:
        """Norms of the centre rows and the second-moment rows of ``M`` (``(..., 5, k)``)."""
        M = np.asarray(M, dtype=float)
        return (float(np.max(np.linalg.norm(M[..., 0:2, :], 2, axis=(-2, -1)))),
                float(np.max(np.linalg.norm(M[..., 2:5, :], 2, axis=(-2, -1)))))  # fmt: skip

    def sqrt_psd(M: Any) -> Any:
        w, q = np.linalg.eigh(np.asarray(M, dtype=float))
        return (q * np.sqrt(np.maximum(w, 0.0))[..., None, :]) @ np.swapaxes(q, -1, -2)

    # D phi(p)^T = [I_2, P(p)^T] with |P(p)| <= 2|p|: |Dphi^T M| <= |M_centre| + 2|p| |M_second|
    g_top, g_bot = split(G)
    h_top, h_bot = split(sqrt_psd(G))
    d_top, d_bot = split(sqrt_psd(np.asarray(g.Delta)))
    g_nrm = float(gw[-1])
    d_nrm = math.sqrt(max(float(np.max(np.linalg.eigvalsh(np.asarray(g.Delta, dtype=float)))), 0.0))

    lam_s = float(np.linalg.eigvalsh(moments.covariance(f_star))[-1])
    # the joint bound: for one agent u = -M(p) w - Q(p) v with w = (v, sqrt(1+nu) e, sqrt(n)
    # Gamma^1/2 (f - f*)) (|w|^2 <= c), M(p) = [B_i + Dphi^T Delta_i Dphi - Q(p), Dphi^T Gamma
    # / sqrt(1+nu), Dphi^T Gamma^1/2 / sqrt(n)] affine in p (Dphi^T = [I, P(p)^T], P linear in
    # p, |P(p)| <= 2|p|) and Q(p) = P^T Delta_bb P (the one quadratic part, |Q| <= 4 R^2
    # |Delta_bb|): |M(p)| is convex in p, so its largest value on |p| <= R is on the circle
    # |p| = R, sampled at OP_SAMPLES angles; between samples it moves at most L R dtheta / 2,
    # L = sqrt(16 |Delta_tb|^2 + 4 |Gamma_2|^2/(1+nu) + 4 |Gamma^1/2_2|^2/n)
    Bm = np.asarray(g.B, dtype=float).reshape(-1, 2, 2)
    Dm = np.asarray(g.Delta, dtype=float).reshape(-1, 5, 5)
    BD = np.unique(np.concatenate([Bm.reshape(len(Bm), -1),
                                   np.broadcast_to(Dm.reshape(len(Dm), -1), (len(Bm), 25))],
                                  axis=1), axis=0)  # distinct (B_i, Delta_i)  # fmt: skip
    Bu, Du = BD[:, :4].reshape(-1, 2, 2), BD[:, 4:].reshape(-1, 5, 5)
    Du_aff = Du.copy()
    Du_aff[:, 2:5, 2:5] = 0.0  # Delta_tt, Delta_tb, Delta_bt: affine in p through P
    tb = float(np.max(np.linalg.norm(Du[:, 0:2, 2:5], 2, axis=(1, 2))))
    bb = float(np.max(np.linalg.norm(Du[:, 2:5, 2:5], 2, axis=(1, 2))))
    Gh = sqrt_psd(G)
    lip = math.sqrt(16.0 * tb**2 + 4.0 * g_bot**2 / (1.0 + nu) + 4.0 * h_bot**2 / n)
    step = 2.0 * math.pi / OP_SAMPLES
    th0 = np.arange(OP_SAMPLES, dtype=np.float64) * step

    def norms(R: float, th: Array) -> Array:
        """Largest |M(p)| over the distinct agents at p = R (cos th, sin th)."""
        J = moments.dphi(R * np.stack([np.cos(th), np.sin(th)], axis=1))  # (S, 5, 2)
        JT = np.swapaxes(J, 1, 2)
        rest = np.concatenate([JT @ G / math.sqrt(1.0 + nu), JT @ Gh / math.sqrt(n)], axis=2)
        first = Bu[:, None] + JT[None] @ Du_aff[:, None] @ J[None]  # (U, S, 2, 2)
        M = np.concatenate([first, np.broadcast_to(rest[None], (len(Bu),) + rest.shape)], axis=3)
        return np.asarray(np.max(np.linalg.norm(M, 2, axis=(-2, -1)), axis=0))

    def op_bound(R: float) -> float:
        # every angle is within step/2 of a sample: |M| <= value + L R step / 2 there; the
        # samples whose neighbourhood could exceed the largest value are refined 16x once
        val = norms(R, th0)
        slack = lip * R * 0.5 * step
        near = np.flatnonzero(val + slack > val.max())
        fine = np.asarray((th0[near][:, None] + step * (np.arange(16) - 7.5)[None, :] / 16.0).ravel(),
                          dtype=np.float64)
        top = max(float(val.max()), float(norms(R, fine).max()) + slack / 16.0)
        # a relative 1e-9 for the norms' round-off (scale: top), and the quadratic part of Delta
        return top * (1.0 + 1e-9) + 4.0 * R * R * bb

    def parts(c: float) -> tuple[float, float, float]:
        df = math.sqrt(c / (n * gmin))
        tr = max(tr_s + (math.sqrt(2.0) + 2.0 * mu_s) * df, 0.0)
        # one agent's offset: (q - mu)^T C^-1 (q - mu) <= n - 1 (the others' scatter is PSD),
        # so |q - mu|^2 <= (n - 1) lambda_max(C) <= (n - 1) tr C, with
        # lambda_max(C) <= lambda_max(C*) + sqrt(2) df + (2|mu*| + df) df (C = M2 - mu mu^T)
        lmax = min(lam_s + (math.sqrt(2.0) + 2.0 * mu_s + df) * df, tr)
        R = mu_s + df + math.sqrt((n - 1) * max(lmax, 0.0))
        j = math.sqrt(1.0 + 4.0 * R * R)  # |Dphi(p)| <= sqrt(1 + 4|p|^2): the other bound
        a = b_ + min(d_top + 2.0 * R * d_bot, j * d_nrm) ** 2  # |B_i| + |Dphi^T Delta Dphi|
        b = min(g_top + 2.0 * R * g_bot, j * g_nrm)  # |Dphi^T Gamma|, times |e_i|
        d = min(h_top + 2.0 * R * h_bot, j * math.sqrt(g_nrm))  # |Dphi^T Gamma^1/2|, sqrt(Xi)
        k = math.sqrt(a * a + b * b / (1.0 + nu) + d * d / n)
        k = min(k, op_bound(R))
        return math.sqrt(c) * k, df, R

    lo, hi = 0.0, 1.0
    while parts(hi)[0] <= accel_max and hi < 1e300:
        lo, hi = hi, hi * 4.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if parts(mid)[0] <= accel_max:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    c = lo
    u, df, R = parts(c)
    return {"c": c, "speed_max": math.sqrt(c), "centre_error_max": df, "radius_max": R,
            "estimate_error_max": math.sqrt(c / (1.0 + nu)), "u_bound": u,
            "accel_max": accel_max}  # fmt: skip


def saturation_witness(config: Any, accel_max: float, *, starts: int = 6,
                       seed: int = 0) -> dict[str, Any]:
    r"""A state on which agent 0's command reaches ``accel_max`` with Ψ as small as found.

    The upper side of :func:`saturation_region`'s gap: the provable level :math:`c` is a lower
    bound of :math:`c^* = \inf\{\Psi : |u_i| \ge a_{max}\}`, and this state's Ψ an upper
    bound of it (``sampled``: a local search, not a proof).  For positions ``p`` the cheapest
    agent-0 velocity and estimate error are exact: with :math:`w = (v_0, \sqrt{1+\nu}\,e_0)`,
    :math:`u_0 = Mw + g` (:math:`g = -D\phi_0^T\Gamma(f - f^*)`), the least :math:`|w|^2`
    reaching :math:`u_0 = y`, :math:`|y| = a_{max}`, is :math:`(y - g)^T(MM^T)^{-1}(y - g)`,
    minimised over the direction of :math:`y` (a 720-point circle); the positions: agent 0
    on the boundary of the ellipse where one agent can be with :math:`f = f^*` exactly (360
    directions, the others on the covariance's axes), and Nelder–Mead from ``starts`` scaled
    and perturbed copies of the target configuration.  Other agents rest on their estimates (their terms
    of Ψ are 0).  Returns the state (``p``, ``v``, ``x``) and its Ψ, recomputed by
    :func:`hyswarm.controller.psi` and :func:`hyswarm.controller.control_law` independently
    of the search.
    """
    import scipy.optimize

    from .. import controller
    from .linear import target_configuration

    g = config.gains
    n = config.n
    G = np.asarray(g.Gamma, dtype=float)
    nu = float(g.nu)
    B0 = np.asarray(g.B)[0]
    D0 = np.asarray(g.Delta)[0]
    f_star = np.asarray(config.reference.waypoints[-1].f, dtype=float)
    th = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
    Y = accel_max * np.stack([np.cos(th), np.sin(th)], axis=1)

    def inner(p: Array) -> tuple[float, Array]:
        J0 = moments.dphi(p[:1])[0]
        f = moments.swarm_moments(p)
        M = np.hstack([-(B0 + J0.T @ D0 @ J0), -(J0.T @ G) / math.sqrt(1.0 + nu)])
        gg = -J0.T @ G @ (f - f_star)
        W = np.linalg.solve(M @ M.T, (Y - gg).T)  # (2, 720)
        r2 = np.einsum("ij,ji->i", Y - gg, W)
        k = int(np.argmin(r2))
        w = M.T @ W[:, k]
        return float(r2[k]) if np.linalg.norm(gg) < accel_max else 0.0, w

    def objective(z: Array) -> float:
        p = z.reshape(n, 2)
        f = moments.swarm_moments(p)
        xi = float((f - f_star) @ G @ (f - f_star))
        return n * xi + inner(p)[0]

    rng = np.random.default_rng(seed)
    p_t = target_configuration(config)
    mu = f_star[:2]
    best: tuple[float, Array] | None = None
    # configurations with f = f* exactly and agent 0 on the boundary of where one agent can
    # be, (q - mu)^T C*^-1 (q - mu) = n - 1 (the others on C*'s axes: the scatter left over,
    # n C* - n/(n-1) d d^T, is PSD of rank <= 1 there); the command grows with |q|
    C = moments.covariance(f_star)
    cw, cq = np.linalg.eigh(C)
    if n >= 6 and cw[0] > 0:
        root = (cq * np.sqrt(cw)) @ cq.T
        for ang in np.linspace(0.0, 2 * np.pi, 360, endpoint=False):
            d = math.sqrt(n - 1) * root @ np.array([math.cos(ang), math.sin(ang)])
            S = n * C - n / (n - 1) * np.outer(d, d)
            sw, sq = np.linalg.eigh(S)
            sw = np.maximum(sw, 0.0)
            pts = np.zeros((n - 1, 2))
            for k in range(2):
                a = math.sqrt(sw[k] / 2.0)
                pts[2 * k] = a * sq[:, k]
                pts[2 * k + 1] = -a * sq[:, k]
            p = np.vstack([mu + d, mu - d / (n - 1) + pts])
            val = objective(p.ravel())
            if best is None or val < best[0]:
                best = (val, p.ravel())
    for k in range(starts):
        scale = 1.0 + 0.5 * k / max(starts - 1, 1)
        z0 = (mu + scale * (p_t - mu) + 0.05 * rng.standard_normal(p_t.shape)).ravel()
        res = scipy.optimize.minimize(objective, z0, method="Nelder-Mead",
                                      options={"maxiter": 4000, "xatol": 1e-9, "fatol": 1e-12})  # fmt: skip
        if best is None or res.fun < best[0]:
            best = (float(res.fun), res.x)
    assert best is not None
    p = best[1].reshape(n, 2)
    _, w = inner(p)
    v = np.zeros((n, 2))
    v[0] = w[:2]
    x = np.tile(moments.swarm_moments(p), (n, 1))
    x[0] += w[2:] / math.sqrt(1.0 + nu)
    psi = float(controller.psi(v, x, moments.swarm_moments(p), f_star, G, nu))
    u = controller.control_law(p, v, x, f_star, g.B, G, g.Delta)
    return {"psi": psi, "u0": float(np.hypot(*u[0])), "p": p, "v": v, "x": x,
            "speed": float(np.hypot(*v[0])), "evidence": "sampled"}


def _psi0(config: Any) -> float:
    from .. import controller

    p0 = np.asarray(config.swarm.p0, dtype=float)
    v0 = np.asarray(config.swarm.v0, dtype=float)
    f = moments.swarm_moments(p0)
    est = config.estimator
    x0 = np.asarray(est.w0) + moments.phi(p0) if est.kind == "pi" else moments.phi(p0)
    fs = np.asarray(config.reference.f_star(0.0), dtype=float)
    return float(controller.psi(v0, x0, f, fs, config.gains.Gamma, config.gains.nu,
                                controller.gains_weight(config.gains)))


def saturation_check(config: Any, dep: Deployment, *, psi_decreases: bool | None) -> Check:
    cid, title = "deployment.saturation", "actuator saturation stays inactive (level set of Psi)"
    if math.isinf(dep.accel_max):
        return Check(cid, title, "info", None, "accel_max = inf: no saturation",
                     evidence="exact")  # fmt: skip
    reg = saturation_region(config, dep.accel_max)
    psi0 = _psi0(config)
    constant = len(config.reference.constant_intervals(config.sim.t_end)) == 1 and (
        config.reference.constant_intervals(config.sim.t_end)[0][0] == 0.0
    )
    where = (f"|u_i| <= {dep.accel_max:g} m/s^2 on Psi <= {reg['c']:.4g}: every |v_i| <= "
             f"{reg['speed_max']:.4g} m/s, |mu - mu*| <= {reg['centre_error_max']:.4g} m, "
             f"|p_i| <= {reg['radius_max']:.4g} m")  # fmt: skip
    data = {**reg, "psi0": psi0, "reference_constant": constant, "psi_decreases": psi_decreases}
    # found by review: the level set bounds law (16) only, and Psi's decrease is the ideal
    # loop's; avoidance commands and a sampled / delayed / lossy / noisy loop are not covered
    ideal = (dep.control_period == 0 and dep.actuation_delay == 0 and dep.comm_delay_max == 0
             and dep.packet_loss == 0 and dep.position_noise == 0)  # fmt: skip
    if constant and psi_decreases and psi0 <= reg["c"] and config.avoidance is None and ideal:
        return Check(cid, title, "pass", reg["c"] - psi0,
                     f"{where}; Psi(0) = {psi0:.4g} <= c and Psi cannot rise (gains.psi_decrease, "
                     "constant f*): the limit is never reached", data, "floating-point")  # fmt: skip
    why = []
    if not constant:
        why.append("f* moves (Psi may rise during ramps)")
    if not psi_decreases:
        why.append("Psi-decrease is not certified for these gains")
    if psi0 > reg["c"]:
        why.append(f"Psi(0) = {psi0:.4g} starts outside the set")
    if config.avoidance is not None:
        why.append("avoidance adds (k_gyro, k_brake)|v_i|/d to the command, not bounded on the set")
    if not ideal:
        why.append("sampling, delays, loss or noise: Psi's decrease is proved for the ideal loop only")
    return Check(cid, title, "info", None,
                 f"{where}; not invariant here: {'; '.join(why)} (the simulation shows what the "
                 "saturated loop does)", data, "floating-point")  # fmt: skip


SETTLE_RTOL = 1e-3
"""The idealised run has *settled* (its last sample is an equilibrium to linearise about) when,
with ``gamma = 0``, its final centre and covariance match the target's within
``SETTLE_RTOL * ell`` and ``SETTLE_RTOL * ell**2`` (``ell = sqrt(a1* + a2*)``, metres: the
target formation's RMS radius), and its final speed is slow (:data:`SETTLE_DRIFT`).  Both are
relative to ``ell``, so the same run written in millimetres or kilometres is judged as in
metres (the former thresholds, final ``Xi <= 1e-6 max(|f*|, 1)**2`` and speed ``<= 1e-3 m/s``,
were absolute)."""
SETTLE_DRIFT = 1e-2
"""Settled speed: at its final speed the swarm would move at most ``SETTLE_DRIFT * ell``
over the run's duration (speed ``<= SETTLE_DRIFT * ell / t_end``; 8e-4 m/s for formation_pass)."""


def settled(config: Any, trace: Any) -> bool:
    """Whether the idealised run's last sample is an equilibrium (:data:`SETTLE_RTOL`)."""
    if trace is None or trace.meta.get("status") != "completed" or not trace.t.size:
        return False
    f_star = np.asarray(config.reference.waypoints[-1].f, dtype=float)
    ell = math.sqrt(max(float(np.trace(moments.covariance(f_star))), 0.0))
    v_end = float(np.max(np.hypot(trace.v[-1][:, 0], trace.v[-1][:, 1])))
    if not v_end * float(trace.t[-1]) <= SETTLE_DRIFT * ell:
        return False
    if config.estimator.kind == "pi" and float(config.estimator.gamma) > 0:
        return True  # the equilibrium is biased (f != f* there); Newton starts from the run's end
    f = np.asarray(trace.f[-1], dtype=float)
    d_mu = float(np.hypot(*(f[:2] - f_star[:2])))
    d_c = float(np.max(np.abs(moments.covariance(f) - moments.covariance(f_star))))
    return d_mu <= SETTLE_RTOL * ell and d_c <= SETTLE_RTOL * ell**2


def _equilibria(config: Any, trace: Any) -> list[tuple[str, Any]]:
    """The equilibria the margins are taken about: the idealised run's end, if it
    :func:`settled`, and the affine image of the start (:func:`~.linear.target_configuration`)."""
    out: list[tuple[str, Any]] = []
    if settled(config, trace):
        out.append(("the idealised run's last sample", np.asarray(trace.p[-1])))
    try:
        from .linear import target_configuration

        out.append(("the affine image of the start", target_configuration(config)))
    except ValueError:
        pass
    return out


def _linearisations(config: Any, trace: Any) -> tuple[list[tuple[str, Linearisation]], Check]:
    cid, title = "deployment.linearisation", "linearisation about the target (margins' model)"
    why = _supported(config)
    if why is not None:
        return [], Check(cid, title, "info", None, f"margins not computed: {why}",
                         evidence="exact")  # fmt: skip
    if config.n > MARGIN_ONE_EQ_MAX_N:
        cost = MARGIN_COST_80 * (config.n / 80.0) ** 3
        return [], Check(cid, title, "info", None,
                         f"margins not computed: n = {config.n} > {MARGIN_ONE_EQ_MAX_N} (dense "
                         f"{7 * config.n}-state eigenproblems, about {cost:.0f} s CPU); every "
                         "nonzero control_period or delay is inconclusive", evidence="exact")  # fmt: skip
    eqs = _equilibria(config, trace)
    if config.n > MARGIN_MAX_N and len(eqs) > 1:
        eqs = eqs[:1]  # one equilibrium above MARGIN_MAX_N agents (cost)
    if not eqs:
        return [], Check(cid, title, "info", None, "margins not computed: no equilibrium (the "
                         "start is collinear and the idealised run did not settle)",
                         evidence="exact")  # fmt: skip
    lins: list[tuple[str, Linearisation]] = []
    rows = []
    worst = -math.inf
    biased = config.estimator.kind == "pi" and float(config.estimator.gamma) > 0
    failed: list[str] = []
    for label, p in eqs:
        try:
            lin = linearise(config, p)
        except ValueError as exc:  # the biased equilibrium was not found from this start
            failed.append(f"{label}: {exc}")
            continue
        ev = lin.spectrum()  # (14): its conserved mean-tracking error left out
        rmax = float(np.max(ev.real))
        scale = float(np.max(np.abs(ev)))
        worst = max(worst, rmax)
        row = {"at": label, "p_eq": lin.p_eq.tolist(), "rightmost_real": rmax,
               "fastest": scale, "hurwitz": bool(rmax < -1e-9 * scale)}
        if lin.x_bias is not None:
            d = np.hypot(*(lin.p_eq[:, None, :] - lin.p_eq[None, :, :]).transpose(2, 0, 1))
            d[np.arange(config.n), np.arange(config.n)] = np.inf
            row.update(bias_max=float(np.max(np.abs(lin.x_bias))), closest_pair=float(d.min()))
        rows.append(row)  # fmt: skip
        if rmax < -1e-9 * scale:
            lins.append((label, lin))
    if not rows:
        return [], Check(cid, title, "info", None, "margins not computed: "
                         + "; ".join(failed), {"failed": failed}, "floating-point")  # fmt: skip
    n_states = lins[0][1].per_agent * config.n if lins else (9 if biased else 7) * config.n
    coords = "(v, x, x')" if config.estimator.kind == "ramp" else ("(p, v, x)" if biased else "(v, x)")
    about = "f(p) = f*, v = 0, x_i = f*"
    if biased:
        about = (f"the biased equilibrium of (17) with gamma = {float(config.estimator.gamma):g} "
                 "(v = 0, (gamma I + L) x = gamma phi(p), Dphi_i^T Gamma (x_i - f*) = 0: the "
                 "estimates carry the forgetting's steady bias, largest |x_i - f*| = "
                 f"{max(r['bias_max'] for r in rows):.3g}, closest pair of agents "
                 f"{min(r['closest_pair'] for r in rows):.3g} m), linearised in (p, v, x)")  # fmt: skip
    detail = (f"about {about} at {' and '.join(r['at'] for r in rows)}: "
              f"{n_states} states {coords}, rightmost eigenvalue real part {worst:.4g} 1/s; the "
              "equilibria form a manifold and the margins vary along it: "
              + ("each bound is the smaller of the two" if len(rows) > 1 else
                 f"one equilibrium only (n > {MARGIN_MAX_N}: cost)"))  # fmt: skip
    if len(lins) < len(rows):
        detail += " — not Hurwitz at some equilibrium: every margin is 0"
        lins = []
    return lins, Check(cid, title, "info", worst, detail, {"equilibria": rows, "failed": failed},
                       "floating-point")  # fmt: skip


def margin_checks(config: Any, trace: Any = None, *, psi_decreases: bool | None = None) -> list[Check]:
    """Every ``deployment.*`` margin row for ``config`` (see the module docstring).

    ``trace``: the idealised run, whose last sample (if settled) is one of the equilibria.
    """
    dep = deployment_of(config)
    lins, lin_check = _linearisations(config, trace)
    out = [lin_check]
    T, ta, tc = dep.control_period, dep.actuation_delay, dep.comm_delay_max
    rows = (
        ("deployment.sample_period", "sample-period margin (zero-order hold)", "control_period", T),
        ("deployment.actuation_delay", "actuation-delay margin", "actuation_delay", ta),
        ("deployment.comm_delay", "communication-delay margin", "comm_delay", tc),
    )
    if not lins:
        unstable = "not Hurwitz" in lin_check.detail
        for cid, title, key, value in rows:
            if unstable:
                st: Status = "info" if value == 0 else "fail"
                out.append(Check(cid, title, st, -value, f"{key} = {value:g} s; bound 0 s: the "
                                 "delay-free loop is not Hurwitz at the target",
                                 {"bound": 0.0, "value": value}, "floating-point"))  # fmt: skip
            else:
                st = "info" if value == 0 else "inconclusive"
                out.append(Check(cid, title, st, None, f"{key} = {value:g} s; "
                                 f"{lin_check.detail}", {"value": value}, "exact"))  # fmt: skip
        out.append(saturation_check(config, dep, psi_decreases=psi_decreases))
        return out
    if lins[0][1].ramp:  # (14): the actuation delay only (continuous control)
        out.append(_ramp_row(rows[0], "a sampled controller"))
        ams = [(lab, mg.actuation_delay_margin(lin)) for lab, lin in lins]
        # confirmed (tests/test_deployment_quasi.py): a Chebyshev discretisation of the delay
        # equation's generator puts its rightmost root on the axis at the bound, and the
        # simulation from a small perturbation of the equilibrium settles at 0.9x, grows at 1.1x
        out.append(_delay_check(rows[1], ta, ams, 0.0))
        out.append(_ramp_row(rows[2], "delayed messages"))
        out.append(saturation_check(config, dep, psi_decreases=psi_decreases))
        return out
    n = config.n
    # sample period, with the configured delays inside the one-period map
    dim = lins[0][1].per_agent * n
    if T > 0:
        m = math.ceil(tc / T - 1e-9) if tc > 0 else 0
        dim += (math.ceil(ta / T) + 1) * 2 * n + m * 5 * n
    if dim <= SAMPLED_DIM_MAX:
        pms = [(lab, mg.sample_period_margin(lin, act_delay=ta, comm_delay=tc)) for lab, lin in lins]
        lab, pm = min(pms, key=lambda x: x[1].bound)
        st = _status(T, pm.bound)
        with_d = f" with actuation_delay {ta:g} s and comm_delay {tc:g} s" if (ta or tc) else ""
        if pm.data.get("periods_below_start_not_scanned"):
            with_d += f" (periods scanned from {pm.data['scan_start']:.3g} s)"
        out.append(Check(
            rows[0][0], rows[0][1], st, pm.bound - T,
            f"control_period = {T:g} s; the zero-order-hold loop{with_d} is stable for periods "
            f"below {_fmt(pm.bound)} s at {lab} (spectral radius {pm.rho_lo:.9f} at the bound, "
            f"{pm.rho_hi:.9f} at {_fmt(pm.hi)} s)",
            {"bound": pm.bound, "value": T, "at": lab, "bracket": [pm.lo, pm.hi],
             "rho": [pm.rho_lo, pm.rho_hi], "evaluations": pm.scanned,
             "bounds": {lb: x.bound for lb, x in pms}, **pm.data}, "sampled"))  # fmt: skip
    else:
        out.append(Check(rows[0][0], rows[0][1], "inconclusive", None,
                         f"the one-period map with these delays would have {dim} states "
                         f"(> {SAMPLED_DIM_MAX}); not computed", {"value": T}, "exact"))  # fmt: skip
    ams = [(lab, mg.actuation_delay_margin(lin, period=T)) for lab, lin in lins]
    out.append(_delay_check(rows[1], ta, ams, T))
    cms = [(lab, mg.comm_delay_margin(lin, period=T)) for lab, lin in lins]
    row = _delay_check(rows[2], tc, cms, T)
    if T == 0 and all(m.evidence == "exact" for _, m in cms):
        worst = max(float(m.data["corroboration_max"]) for _, m in cms)
        row = dataclasses.replace(
            row, evidence="exact",
            detail=f"comm_delay = {tc:g} s; stable for every constant delay (proved: each "
            "agent's own loop is positive real, so rho(G_c(iw)) <= |D^-1/2 A D^-1/2| "
            "* max_i d_i |H_i(iw)| < 1 for w > 0 — deployment.audit.comm_delay_independent; "
            f"that bound evaluated on {cms[0][1].data['corroboration_points']} frequencies up "
            f"to {row.data['omega_max']:.4g} rad/s is at most {worst:.6f})",
        )  # fmt: skip
    elif T == 0 and any(m.data.get("corroboration_failed") for _, m in cms):
        row = dataclasses.replace(row, status="inconclusive", detail=row.detail + (
            " — the bound of deployment.audit.comm_delay_independent evaluates >= 1 here, "
            "contradicting the theorem (numerical trouble)"))  # fmt: skip
    out.append(row)
    out.append(saturation_check(config, dep, psi_decreases=psi_decreases))
    return out


def _delay_check(
    row: tuple[str, str, str, float], value: float, ms: list[tuple[str, mg.DelayMargin]], T: float
) -> Check:
    cid, title, key, _ = row
    lab, m = min(ms, key=lambda x: x[1].bound)
    st = _status(value, m.bound)
    lower = bool(m.data.get("lower_bound_only"))
    if lower and st == "fail":  # beyond what the map could hold: not decided
        st = "inconclusive"
    data: dict[str, Any] = {"bound": m.bound, "infinite": math.isinf(m.bound), "value": value,
                            "at": lab, "bounds": {lb: x.bound for lb, x in ms},
                            "omega_max": m.omega_max, "crossings": m.crossings[:20], **m.data}  # fmt: skip
    if T > 0:
        how = f"with control_period {T:g} s (one-period map with the delay held in registers)"
        if lower:
            how += "; a lower bound: no loss of stability up to the longest delay scanned"
    elif math.isinf(m.bound):
        how = (f"no crossing frequency: no eigenvalue of the loop G(i w) reaches modulus 1 on "
               f"(0, {m.omega_max:.4g}] rad/s (scanned), and |G(i w)| < 1 above (proved): stable "
               "for every constant delay")  # fmt: skip
    else:
        how = (f"first crossing at w = {m.omega:.6g} rad/s ({len(m.crossings)} crossing "
               f"frequencies below {m.omega_max:.4g} rad/s)")  # fmt: skip
    margin = math.inf if math.isinf(m.bound) else m.bound - value
    return Check(cid, title, st, None if math.isinf(margin) else margin,
                 f"{key} = {value:g} s; every mode stays stable for delays below "
                 f"{_fmt(m.bound)} s at {lab}: {how}", data, "sampled")  # fmt: skip


def sim_checks(config: Any, trace: Any) -> list[Check]:
    """Rows of the deployment simulation: it ran to the end, finite; where it settles; the
    estimate error over time (series in ``data``); collisions and obstacle clearance, judged
    between samples too (``sim.collision`` and ``sim.clearance`` of :mod:`hyswarm.safety`)."""

    dep = deployment_of(config)
    m = {**trace.meta, **dict(trace.deployment or {})}
    out: list[Check] = []
    done = m.get("status") == "completed"
    radio = m.get("radio_period", m.get("period"))  # the message period (continuous: sensing)
    out.append(Check("deployment.sim.finite", "deployment simulation ran to the end, finite",
                     "pass" if done else "fail", None,
                     (f"t = {float(trace.t[-1]):.6g} s reached, period {radio:g} s, "
                      f"{m.get('messages_lost', 0)} of {m.get('messages_sent', 0)} messages lost")
                     if done else f"{m.get('status')}: {m.get('message')}", {}, "simulation"))  # fmt: skip
    err = m.get("estimate_error", {})
    ts = np.asarray(err.get("t", []))
    emax = np.asarray(err.get("max", []))
    emean = np.asarray(err.get("mean", []))
    keep = np.unique(np.linspace(0, max(ts.size - 1, 0), min(ts.size, 400)).round().astype(int))
    f = trace.f
    mean_x = trace.x.mean(axis=1)
    drift = np.linalg.norm(mean_x - f, axis=1)
    out.append(Check("deployment.sim.estimate-error", "estimate error over time (deployment)",
                     "info", None,
                     f"max_i |x_i - f| at the end {emax[-1]:.4g}, largest {np.nanmax(emax):.4g}; "
                     f"|mean_i x_i - f| (the mean tracking of (17)) at the end {drift[-1]:.4g}"
                     if ts.size else "no samples",
                     {"t": ts[keep].tolist(), "max": emax[keep].tolist(), "mean": emean[keep].tolist(),
                      "mean_drift": drift[keep].tolist(), "packet_loss": dep.packet_loss},
                     "simulation"))  # fmt: skip
    xi_end = float(trace.xi[-1])
    vmax = float(np.max(np.hypot(trace.v[-1][:, 0], trace.v[-1][:, 1])))
    from ..trace import trace_checks

    tchecks = {c.id: c for c in trace_checks(trace, config)}
    target = tchecks.get("sim.target-reached")
    if not done:
        st: Status = "fail"
        why = "the run stopped"
    elif target is None:
        st, why = "inconclusive", "no target check"
    else:
        st, why = target.status, target.detail
    out.append(Check("deployment.sim.settles", "the deployed loop settles at the target (shape space)",
                     st, None if target is None else target.margin,
                     f"{why}; final Xi = {xi_end:.4g}, largest speed at the end {vmax:.4g} m/s",
                     {"xi": [float(trace.t[-1]), xi_end]}, "simulation"))  # fmt: skip
    # found by review: the samples alone passed a pair that met inside a step; the row is
    # sim.collision's judgement (hyswarm.safety: the distance between samples too)
    col = tchecks["sim.collision"]
    out.append(Check("deployment.sim.collision", "no collision in the deployment simulation",
                     col.status, col.margin, col.detail, dict(col.data or {}), col.evidence))  # fmt: skip
    cl = tchecks["sim.clearance"]  # obstacles were not judged at all
    out.append(Check("deployment.sim.clearance", "no obstacle collision in the deployment simulation",
                     cl.status, cl.margin, cl.detail, dict(cl.data or {}), cl.evidence))  # fmt: skip
    return out


def validate_checks(config: Any, checks: list[Any], trace: Any = None, *,
                    max_step: float | None = None) -> list[Check]:  # fmt: skip
    """The ``deployment.*`` rows of ``hyswarm validate`` (hook in :mod:`hyswarm.validate`).

    Margins for every config (about the idealised ``trace``'s end and the affine image of the
    start); with a non-idealised ``[deployment]`` section also the deployment simulation.
    """
    from .audit import audit_rows

    psi = next((c.status == "pass" for c in checks if c.id == "gains.psi_decrease"), None)
    out = margin_checks(config, trace, psi_decreases=psi)
    out += audit_rows(config, {c.id: c for c in out})
    dep = deployment_of(config)
    if not dep.trivial:
        from ..simulate import simulate

        try:
            tr = simulate(config, max_step=max_step, check_halving=False)
            out += sim_checks(config, tr)
        except Exception as exc:  # a failing simulator is a finding, never a pass
            out.append(Check("deployment.sim.finite", "deployment simulation", "inconclusive",
                             None, f"the deployment simulation failed: {type(exc).__name__}: {exc}",
                             {}, "simulation"))  # fmt: skip
    return out
