r"""Tracking class of the estimator against the reference, and its predicted steady error.

Every estimator of the paper is linear in its input :math:`z_i = \phi(p_i)` and decouples
into Laplacian modes :math:`L = \sum_k \lambda_k P_k`; the mean mode (:math:`\lambda_1 = 0`)
is tracked exactly (given :math:`\sum_i w_i(0) = 0`), the error lives on the modes
:math:`k \ge 2`.  Locally in time the input is :math:`z(t) \approx z + \dot z\tau +
\tfrac12\ddot z\tau^2`; the steady estimation error :math:`e = x - \mathbf 1 f` is then

* dynamic consensus (13), and (17) with :math:`\gamma = 0` (the same dynamics
  :math:`\dot x = -Lx + \dot z`): :math:`H_{ez,k} = s/(s+\lambda_k)`, a ramp leaves
  :math:`e = L^+ \dot z_\perp`, i.e. :math:`c_k/\lambda_k` per mode (type 1);
* (17) with :math:`\gamma > 0`: :math:`H_{xz,k} = (s+\gamma)/(s+\gamma+\lambda_k)`, so
  :math:`e = \gamma(\gamma I+L)^{-1} z_\perp + (\gamma I+L)^{-1}L(\gamma I+L)^{-1}\dot z_\perp`:
  a bias :math:`\gamma/(\gamma+\lambda_k)` of every static mode of :math:`z` (which, since
  :math:`z = \phi(p)`, grows with the distance of the swarm from the origin), and a ramp
  error that grows without bound (type 0);
* ramp-tracking consensus (14): zero error on ramps; a parabola leaves
  :math:`e = L^+\ddot z_\perp/\alpha^2` (type 2).

The check evaluates :math:`e` at the end of every segment where :math:`f^*` moves and at
the end of the run, with the positions and velocities of the simulated trace (so the
input slopes :math:`\dot z_i = D\phi(p_i)\dot p_i` are those the swarm actually produces),
and compares its RMS over agents with ``tol`` times the reference's spread
:math:`a_1 + a_2` (translation-invariant, the units of the second moments).  Ramps are
normal in the paper's scenarios; what fails a gain set is an error that is large compared
with the formation itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import graphs, moments
from ..config import Config
from ..verdict import Check
from .checks import make

__all__ = ["TRACKING_CLASS", "steady_error", "tracking_check", "estimator_poles"]

Array = NDArray[np.float64]

EIG_RTOL = 1e-12
r"""A Laplacian eigenvalue at most this fraction of :math:`\lambda_{max}(L)` (the scale of the
computed spectrum: a symmetric eigensolver's error is about :math:`n u \lambda_{max}`) is a
consensus mode, dropped from the poles and the modal table.  Relative, so a graph whose weights
are 1e-10 keeps its modes and one whose weights are 1e10 loses its zero mode (computed as
about 1e-6); the graph's connectivity is decided on its edge set, not by this filter."""


def _modes(lam: Array) -> NDArray[np.bool_]:
    """The eigenvalues ``lam`` that are not consensus modes (:data:`EIG_RTOL`)."""
    scale = float(np.max(np.abs(lam))) if lam.size else 0.0
    return np.asarray(lam > EIG_RTOL * scale)

TRACKING_CLASS = {
    "dynamic": "type 1: zero error on steps, c/lambda_k on ramps",
    "pi0": "type 1 (gamma = 0 makes (17) equal to (13)): zero error on steps, c/lambda_k on ramps",
    "pi": "type 0: bias gamma/(gamma+lambda_k) on steps, unbounded error on ramps",
    "ramp": "type 2: zero error on steps and ramps, c/(alpha^2 lambda_k) on parabolas",
}


def _class_key(kind: str, gamma: float) -> str:
    return "pi0" if kind == "pi" and gamma == 0.0 else kind


def _perp(z: Array) -> Array:
    return z - z.mean(axis=0, keepdims=True)


def _solve(A: Array, b: Array) -> Array:
    return np.asarray(np.linalg.solve(A, b))


def steady_error(
    kind: str,
    L: Any,
    z: Array,
    zdot: Array,
    zddot: Array | None = None,
    *,
    gamma: float = 0.0,
    alpha: float = 1.0,
) -> Array:
    r"""Predicted steady estimation error ``(n, 5)`` for a locally polynomial input.

    Parameters
    ----------
    kind : {"dynamic", "pi", "ramp"}
        Estimator (13), (17) or (14).
    L : array_like or sparse, shape (n, n)
        Laplacian of a connected graph.
    z, zdot, zddot : ndarray, shape (n, 5)
        Input :math:`\phi(p_i)` and its first and second time derivatives.
    gamma, alpha : float, keyword-only
        Forgetting factor of (17), gain of (14).

    Returns
    -------
    ndarray, shape (n, 5)
        The error :math:`x_i - f` the estimator settles to (see the module docstring).
    """
    Ld = L.toarray() if hasattr(L, "toarray") else np.asarray(L, dtype=float)
    n = Ld.shape[0]
    # L^+ b for b orthogonal to 1: (L + 11^T/n)^-1 b, the rank-one term acts on the mean only
    Lg = Ld + np.ones((n, n)) / n
    if kind == "dynamic" or (kind == "pi" and gamma == 0.0):
        return _perp(_solve(Lg, _perp(zdot)))
    if kind == "pi":
        G = gamma * np.eye(n) + Ld
        return _perp(gamma * _solve(G, _perp(z)) + _solve(G, Ld @ _solve(G, _perp(zdot))))
    if kind == "ramp":
        if zddot is None:
            return np.zeros_like(z)
        return _perp(_solve(Lg, _perp(zddot))) / alpha**2
    raise ValueError(f"kind: expected dynamic, pi or ramp, got {kind!r}")


def estimator_poles(
    kind: str, eigenvalues: Any, *, gamma: float = 0.0, alpha: float = 1.0
) -> Array:
    """Poles ``(m, 2)`` (real, imaginary) of the error dynamics of every mode with lambda > 0."""
    lam = np.asarray(eigenvalues, dtype=float)
    lam = lam[_modes(lam)]
    if kind == "dynamic" or (kind == "pi" and gamma == 0.0):
        s = -lam.astype(complex)
    elif kind == "pi":
        s = -(gamma + lam).astype(complex)
    else:  # (1 + lam) s^2 + 2 alpha lam s + alpha^2 lam = 0
        a, b, c = 1.0 + lam, 2.0 * alpha * lam, alpha**2 * lam
        disc = np.sqrt((b * b - 4 * a * c).astype(complex))
        s = np.concatenate([(-b + disc) / (2 * a), (-b - disc) / (2 * a)])
    return np.stack([s.real, s.imag], axis=-1)


def _laplacian_at(config: Config, p: Array) -> Any:
    if config.network.topology == "radius":
        assert config.network.radius is not None
        return graphs.laplacian(graphs.radius_edges(p, config.network.radius), n=config.n)
    return graphs.laplacian(config.network.edges, n=config.n)


def _moving_segments(config: Config) -> list[tuple[float, float]]:
    wps = config.reference.waypoints
    t_end = config.sim.t_end
    out = []
    for a, b in zip(wps[:-1], wps[1:], strict=True):
        same = np.array_equal(a.mu, b.mu) and a.a1 == b.a1 and a.a2 == b.a2 and a.theta == b.theta
        if not same and a.t < t_end:
            out.append((float(a.t), float(min(b.t, t_end))))
    return out


def _state_at(trace: Any, t: float) -> tuple[Array, Array, Array, int]:
    """Positions, velocities and accelerations (finite difference) at the last sample <= t."""
    tt = np.asarray(trace.t)
    k = int(np.clip(np.searchsorted(tt, t, side="right") - 1, 1, len(tt) - 2))
    p = np.asarray(trace.p[k])
    v = np.asarray(trace.v[k])
    a = (np.asarray(trace.v[k + 1]) - np.asarray(trace.v[k - 1])) / (tt[k + 1] - tt[k - 1])
    return p, v, a, k


def _rigid_state(config: Config, t: float) -> tuple[Array, Array, Array]:
    """No trace: the start formation translated with the reference's centre (rigid motion)."""
    ref = config.reference
    h = 1e-3
    mu = ref.shape_at(t)[:2]
    mu_dot = (ref.shape_at(t) - ref.shape_at(t - h))[:2] / h
    q = np.asarray(config.swarm.p0) - np.asarray(config.swarm.p0).mean(axis=0)
    return q + mu, np.broadcast_to(mu_dot, q.shape).copy(), np.zeros_like(q)


def _modal(L: Any, zdot: Array, top: int = 5) -> list[dict[str, float]]:
    """Per-mode ramp slope |c_k| and steady error |c_k|/lambda_k, the largest ``top`` ones."""
    Ld = L.toarray() if hasattr(L, "toarray") else np.asarray(L)
    if Ld.shape[0] > 500:
        return []
    lam, U = np.linalg.eigh(Ld)
    c = U.T @ _perp(zdot)  # (n, 5): mode coefficients
    rows = []
    live = _modes(lam)
    for k in range(1, lam.size):
        ck = float(np.linalg.norm(c[k]))
        if live[k]:
            rows.append(
                {"k": k + 1, "lambda": float(lam[k]), "c": ck, "c_over_lambda": ck / lam[k]}
            )
    rows.sort(key=lambda r: -r["c_over_lambda"])
    return rows[:top]


def _tracked_class(config: Config, trace: Any | None) -> str:
    """Highest polynomial input class tracked with zero error (:func:`hyswarm.consensus_tf.tracking_class`)."""
    from ..consensus_tf import tracking_class

    p = np.asarray(trace.p[0]) if trace is not None else np.asarray(config.swarm.p0)
    est = config.estimator
    res = tracking_class(_laplacian_at(config, p), est.kind, alpha=est.alpha, gamma=est.gamma,
                         method="closed")  # fmt: skip
    return str(res.tracked)


def _spread(config: Config, t: float) -> float:
    r"""The scale of the error [m²]: the reference's :math:`a_1 + a_2` at ``t``; for a point
    target (0) the largest :math:`a_1 + a_2` of any waypoint, else the start formation's
    :math:`\operatorname{tr}\Sigma_0` (0 only if every agent starts at one point)."""
    shape = config.reference.shape_at(t)
    spread = float(shape[2] + shape[3])
    if spread > 0:
        return spread
    spread = max(float(w.a1 + w.a2) for w in config.reference.waypoints)
    if spread > 0:
        return spread
    p0 = np.asarray(config.swarm.p0, dtype=float)
    return float(np.sum(np.var(p0, axis=0)))


def tracking_check(config: Config, trace: Any | None, *, tol: float = 0.1) -> Check:
    """Predicted steady estimation error of this estimator on this reference vs ``tol``.

    ``fail`` when the predicted RMS error exceeds ``tol * (a1 + a2)`` at some evaluation
    time, or when the graph is disconnected there; the margin is ``tol - rel_error``.
    """
    est = config.estimator
    key = _class_key(est.kind, est.gamma)
    title = "estimator tracking class vs reference (steady error per Laplacian mode)"
    ramps = _moving_segments(config)
    # (evaluation time, time of the target whose size is the scale, label)
    times = [(b - 1e-9, b, f"end of ramp [{a:g}, {b:g}]") for a, b in ramps]
    times.append((config.sim.t_end, config.sim.t_end, "end of run"))
    rows = []
    for t, t_size, label in times:
        static = label == "end of run"
        if trace is not None:
            p, v, acc, k = _state_at(trace, t)
            measured = float(
                np.sqrt(np.mean(np.sum((np.asarray(trace.x[k]) - np.asarray(trace.f[k])) ** 2, -1)))
            )
        else:
            p, v, acc = _rigid_state(config, t)
            measured = None
        if static:  # the reference is held after the last waypoint: steady state is at rest
            v, acc = np.zeros_like(v), np.zeros_like(acc)
        L = _laplacian_at(config, p)
        lam2 = float(graphs.lambda2(L))  # exactly 0.0 iff disconnected (edge set)
        spread = _spread(config, t_size)
        row: dict[str, Any] = {"t": t, "where": label, "lambda2": lam2, "spread": spread,
                               "measured_rms": measured}  # fmt: skip
        if lam2 == 0.0:
            row.update(rel=np.inf, predicted_rms=np.inf)
            rows.append(row)
            continue
        z = moments.phi(p)
        J = moments.dphi(p)  # (n, 5, 2)
        zdot = np.einsum("nij,nj->ni", J, v)
        zddot = np.einsum("nij,nj->ni", J, acc) + moments.hessian_terms(v)
        e = steady_error(est.kind, L, z, zdot, zddot, gamma=est.gamma, alpha=est.alpha)
        rms = float(np.sqrt(np.mean(np.sum(e * e, axis=-1))))
        rel = rms / spread if spread > 0 else (0.0 if rms == 0 else np.inf)
        row.update(predicted_rms=rms, rel=rel, modes=_modal(L, zdot))
        rows.append(row)
    worst = max(rows, key=lambda r: r["rel"])
    tracked = _tracked_class(config, trace)
    rel = float(worst["rel"])
    ok = rel <= tol
    ramp_text = "ramps on " + ", ".join(f"[{a:g}, {b:g}]" for a, b in ramps) if ramps else "no ramp"
    if worst["lambda2"] == 0.0:
        detail = f"graph disconnected at t = {worst['t']:.3g}: the estimates cannot reach consensus"
    else:
        meas = worst["measured_rms"]
        detail = (
            f"{est.kind} estimator ({TRACKING_CLASS[key].split(':')[0]}; tracks {tracked} inputs "
            "exactly), reference with "
            f"{ramp_text}: predicted steady error RMS {worst['predicted_rms']:.3g} at "
            f"{worst['where']} = {100 * rel:.2g}% of a1+a2 = {worst['spread']:.3g} (tol {100 * tol:g}%)"
            + ("" if meas is None else f"; simulated {meas:.3g}")
        )
    return make(
        "estimator.tracking",
        title,
        ok,
        float(tol - rel) if np.isfinite(rel) else None,
        detail,
        tracking_class=TRACKING_CLASS[key],
        tracked=tracked,
        evaluations=rows,
        tol=tol,
    )
