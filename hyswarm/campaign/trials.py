"""Running one trial: scenario -> simulation -> per-trial checks -> a JSON-ready record.

These functions run on Dask workers; they never raise for a trial that goes
wrong (a simulation error is an ``inconclusive`` record carrying the message),
so one bad trial cannot stop a campaign.

The record's ``figures`` are deterministic functions of the trial parameters
(no wall time): :func:`hyswarm.campaign.replay` compares them exactly.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..verdict import Check, combine
from . import spec as _spec

__all__ = [
    "evaluate",
    "evaluate_task",
    "random_trial",
    "trial_with_u",
    "objective_value",
    "FIGURES",
]

FIGURES = (
    "Xi",
    "min_distance",
    "min_clearance",
    "psi_increase_max",
    "psi_rate_max",
    "switches",
    "lambda2_min",
)
"""Figures stored per trial.  ``psi_rate_max`` is the largest relative rate
``(dΨ/dt) / Ψ`` between samples on the intervals where f* is constant: negative
when Ψ decreases everywhere, positive where it rises, and free of Ψ's scale — a
smooth target for the falsification search (``psi_increase_max`` is 0 on every
passing trial)."""


def _single_thread() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def _psi_figures(t: np.ndarray, psi: np.ndarray, intervals: list[tuple[float, float]]) -> dict:
    """Largest increase and largest relative rate of Ψ over the constant-f* intervals."""
    inc = -math.inf
    rate = -math.inf
    for a, b in intervals:
        m = (t >= a) & (t <= b)
        if m.sum() < 2:
            continue
        s = psi[m]
        inc = max(inc, float(np.max(s - np.minimum.accumulate(s))))
        scale = np.maximum(np.abs(s[:-1]), 1e-12)
        rate = max(rate, float(np.max(np.diff(s) / np.diff(t[m]) / scale)))
    return {
        "psi_increase_max": inc if math.isfinite(inc) else 0.0,
        "psi_rate_max": rate if math.isfinite(rate) else None,
    }


def _run_simulator(config: Any) -> tuple[dict[str, Any], list[Check], Any]:
    from ..simulate import simulate, trace_checks

    trace = simulate(config, progress=False, check_halving=True)
    checks = list(trace_checks(trace, config))
    summary = trace.summary()
    figs = _psi_figures(
        np.asarray(trace.t),
        np.asarray(trace.psi),
        config.reference.constant_intervals(config.sim.t_end),
    )
    figures = {
        "Xi": summary.get("Xi"),
        "min_distance": summary.get("min_distance"),
        "min_clearance": summary.get("min_clearance"),
        "psi_increase_max": summary.get("psi_increase_max"),
        "psi_rate_max": figs["psi_rate_max"],
        "switches": summary.get("switches"),
        "lambda2_min": summary.get("lambda2_min"),
    }
    return figures, checks, trace


def _run_reference(config: Any) -> tuple[dict[str, Any], list[Check], Any]:
    """Interim engine while :mod:`hyswarm.simulate` is absent: RK4 of the Normal-mode loop.

    Law (16) with the PI estimator (17) (``x_i = w_i + phi(p_i)``,
    ``w' = -gamma w - L x``), fixed step ``sim.max_step``, no avoidance; the
    radius graph is rebuilt at every step.
    """
    from .. import controller, graphs, moments

    n, dt = config.n, config.sim.max_step
    steps = max(1, int(math.ceil(config.sim.t_end / dt)))
    dt = config.sim.t_end / steps
    g, est = config.gains, config.estimator
    fixed = None
    if config.network.edges is not None:
        fixed = graphs.laplacian(np.asarray(config.network.edges), n=n)

    def lap(p: np.ndarray) -> Any:
        if fixed is not None:
            return fixed
        return graphs.laplacian(graphs.radius_edges(p, config.network.radius), n=n)

    def rhs(t: float, p: np.ndarray, v: np.ndarray, w: np.ndarray) -> tuple:
        x = w + moments.phi(p)
        a = controller.control_law(p, v, x, config.reference.f_star(t), g.B, g.Gamma, g.Delta)
        return v, a, -est.gamma * w - lap(p) @ x

    p, v, w = np.array(config.swarm.p0), np.array(config.swarm.v0), np.array(est.w0)
    t_grid = np.linspace(0.0, config.sim.t_end, steps + 1)
    psi = np.empty(steps + 1)
    dmin = np.empty(steps + 1)
    from scipy.spatial.distance import pdist

    for k, t in enumerate(t_grid):
        f = moments.swarm_moments(p)
        psi[k] = controller.psi(v, w + moments.phi(p), f, config.reference.f_star(t), g.Gamma, g.nu)
        dmin[k] = pdist(p).min()
        if k == steps:
            break
        k1 = rhs(t, p, v, w)
        k2 = rhs(t + dt / 2, *(s + dt / 2 * d for s, d in zip((p, v, w), k1, strict=True)))
        k3 = rhs(t + dt / 2, *(s + dt / 2 * d for s, d in zip((p, v, w), k2, strict=True)))
        k4 = rhs(t + dt, *(s + dt * d for s, d in zip((p, v, w), k3, strict=True)))
        p, v, w = (
            s + dt / 6 * (a + 2 * b + 2 * c + d)
            for s, a, b, c, d in zip((p, v, w), k1, k2, k3, k4, strict=True)
        )
    f_end = moments.swarm_moments(p)
    figs = _psi_figures(t_grid, psi, config.reference.constant_intervals(config.sim.t_end))
    tol = 1e-9 * (1.0 + abs(psi[0]))
    finite = bool(np.all(np.isfinite(psi)))
    safety = config.avoidance.safety_radius if config.avoidance else 0.0
    checks = [
        Check(
            "psi-decrease",
            "Psi non-increasing where f* is constant (18)-(19)",
            "fail" if figs["psi_increase_max"] > tol else "pass",
            -figs["psi_increase_max"],
            f"largest increase {figs['psi_increase_max']:.3g}",
        ),
        Check(
            "collisions",
            "minimum inter-agent distance above the safety radius",
            "fail" if float(dmin.min()) <= safety else "pass",
            float(dmin.min()) - safety,
            f"min distance {float(dmin.min()):.3g}",
        ),
        Check("nonfinite", "states stay finite", "pass" if finite else "fail", None, ""),
    ]
    figures = {
        "Xi": float(controller.xi(f_end, config.reference.f_star(config.sim.t_end), g.Gamma)),
        "min_distance": float(dmin.min()),
        "min_clearance": math.inf,
        "switches": 0,
        "lambda2_min": None,
        **figs,
    }
    return figures, checks, None


def _engine() -> Any:
    try:
        from ..simulate import simulate, trace_checks  # noqa: F401
    except ImportError:
        return _run_reference
    return _run_simulator


def evaluate(
    base_raw: Mapping[str, Any],
    params: Mapping[str, Any],
    *,
    checks: Sequence[str] | None = None,
    keep_trace: bool = False,
) -> dict[str, Any]:
    """Run the trial ``params`` on the base document ``base_raw``; return its record.

    Record keys: ``outcome`` (pass | fail | inconclusive), ``failed`` (ids of the
    deciding checks that failed), ``figures``, ``checks`` (dicts), ``error``
    (``None`` or a message), ``wall_s``, ``params``; with ``keep_trace`` also
    ``trace`` (the simulator's Trace, not JSON) and ``config``.
    """
    _single_thread()
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"params": dict(params), "error": None, "figures": {}, "checks": []}
    try:
        config = _spec.build_config(base_raw, params)
        figures, cks, trace = _engine()(config)
    except ConfigError as exc:
        rec.update(outcome="inconclusive", failed=[], error=f"invalid trial: {exc}")
    except Exception as exc:  # a simulator failure is a finding about this trial, not a crash
        rec.update(outcome="inconclusive", failed=[], error=f"{type(exc).__name__}: {exc}")
    else:
        deciding = [c for c in cks if checks is None or c.id in checks]
        rec["outcome"] = combine(c.status for c in deciding) if deciding else "inconclusive"
        rec["failed"] = sorted(c.id for c in deciding if c.status == "fail")
        rec["figures"] = {k: _plain(figures.get(k)) for k in FIGURES}
        rec["checks"] = [c.to_dict() for c in cks]
        if keep_trace:
            rec.update(trace=trace, config=config, check_objects=cks)
    rec["wall_s"] = time.perf_counter() - t0
    return rec


def evaluate_task(
    base_raw: Mapping[str, Any], params: Mapping[str, Any], checks: Sequence[str] | None
) -> dict[str, Any]:
    """:func:`evaluate` with positional arguments (a Dask task)."""
    return evaluate(base_raw, params, checks=checks)


def _plain(x: Any) -> Any:
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x)
    return x


def random_trial(
    base_raw: Mapping[str, Any], spec_dict: Mapping[str, Any], seed: int, index: int
) -> dict[str, Any]:
    """Draw trial ``index`` of the campaign ``seed`` and evaluate it (a Dask task)."""
    from ..config import config_from_dict

    base = config_from_dict(base_raw)
    spec = _spec.parse_spec(spec_dict, base)
    _, _, params = _spec.draw_trial(spec, base, seed, index)
    rec = evaluate(base_raw, params, checks=spec.checks)
    rec["index"] = index
    return rec


def trial_with_u(
    base_raw: Mapping[str, Any],
    spec_dict: Mapping[str, Any],
    disc_dict: Mapping[str, Any],
    u: Sequence[float],
) -> dict[str, Any]:
    """Evaluate the trial with discrete part ``disc_dict`` and unit vector ``u`` (a Dask task)."""
    from ..config import config_from_dict

    base = config_from_dict(base_raw)
    spec = _spec.parse_spec(spec_dict, base)
    params = _spec.decode(spec, base, _spec.Discrete.from_dict(disc_dict), np.asarray(u))
    return evaluate(base_raw, params, checks=spec.checks)


def objective_value(rec: Mapping[str, Any], objective: str) -> float:
    """The value the falsification search minimises (lower = closer to a violation).

    ``psi``: ``-psi_rate_max``; ``min_distance``, ``clearance``: the distance itself.
    A trial without the figure (an error) scores ``+inf``.
    """
    f = rec.get("figures") or {}
    key = {"psi": "psi_rate_max", "min_distance": "min_distance", "clearance": "min_clearance"}[
        objective
    ]
    val = f.get(key)
    if val is None or not math.isfinite(float(val)):
        return math.inf
    return -float(val) if objective == "psi" else float(val)
