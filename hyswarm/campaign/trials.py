"""Running one trial: scenario -> simulation -> per-trial checks -> a JSON-ready record.

The engine is :func:`hyswarm.simulate.simulate` (with ``check_halving=True``, so
a Ψ rise is a ``fail`` only if it survives halving the step) followed by
:func:`hyswarm.simulate.trace_checks`; the trial's outcome combines the checks
named in ``campaign.checks`` (all of them by default).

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
    "evaluate_batch",
    "evaluate_task",
    "random_trial",
    "random_trials",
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
r"""Figures stored per trial.  ``psi_rate_max`` is the largest normalised rate

.. math:: r = \max_k \frac{(\Psi_{k+1} - \Psi_k)/(t_{k+1} - t_k)}
              {\bar q_k},\qquad q = \sum_i |v_i|^2 + \sum_i |e_i|^2,

over consecutive samples on the intervals where f* is constant (``\bar q_k`` the
mean of ``q`` at both ends).  ``\dot\Psi`` is quadratic in ``(v, e)`` (18)-(19), so
``r`` has no scale: negative when Ψ decreases everywhere, positive where it
rises, and it does not drift to 0 as the swarm settles (``dΨ/dt`` and ``q``
vanish together) — a margin the falsification search can climb
(``psi_increase_max`` is 0 on every passing trial)."""


def _single_thread() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def _psi_rate_max(trace: Any, intervals: list[tuple[float, float]]) -> float | None:
    """``psi_rate_max`` of a trace (see :data:`FIGURES`); ``None`` without two samples."""
    t = np.asarray(trace.t)
    v = np.asarray(trace.v)
    e = np.asarray(trace.x) - np.asarray(trace.f)[:, None, :]
    q = np.sum(v * v, axis=(1, 2)) + np.sum(e * e, axis=(1, 2))
    psi = np.asarray(trace.psi)
    best = -math.inf
    for a, b in intervals:
        m = np.flatnonzero((t >= a) & (t <= b))
        m = m[np.diff(t[m], prepend=-math.inf) > 0]  # event times may repeat a sample time
        if m.size < 2:
            continue
        qm = np.maximum(0.5 * (q[m[:-1]] + q[m[1:]]), 1e-300)
        best = max(best, float(np.max(np.diff(psi[m]) / np.diff(t[m]) / qm)))
    return best if math.isfinite(best) else None


def _figures(config: Any, trace: Any) -> tuple[dict[str, Any], list[Check]]:
    from ..simulate import trace_checks

    checks = list(trace_checks(trace, config))
    summary = trace.summary()
    figures = {
        "Xi": summary.get("Xi"),
        "min_distance": summary.get("min_distance"),
        "min_clearance": summary.get("min_clearance"),
        "psi_increase_max": summary.get("psi_increase_max"),
        "psi_rate_max": _psi_rate_max(trace, config.reference.constant_intervals(config.sim.t_end)),
        "switches": summary.get("switches"),
        "lambda2_min": summary.get("lambda2_min"),
    }
    return figures, checks


def _run_simulator(config: Any) -> tuple[dict[str, Any], list[Check], Any]:
    from ..simulate import simulate

    trace = simulate(config, progress=False, check_halving=True)
    figures, checks = _figures(config, trace)
    return figures, checks, trace


def _record(rec: dict[str, Any], figures: dict[str, Any], cks: list[Check],
            checks: Sequence[str] | None) -> None:  # fmt: skip
    deciding = [c for c in cks if checks is None or c.id in checks]
    rec["outcome"] = combine(c.status for c in deciding) if deciding else "inconclusive"
    rec["failed"] = sorted(c.id for c in deciding if c.status == "fail")
    rec["figures"] = {k: _plain(figures.get(k)) for k in FIGURES}
    rec["checks"] = [c.to_dict() for c in cks]
    unknown = sorted(set(checks or ()) - {c.id for c in cks})
    if unknown:
        rec["outcome"] = "inconclusive"
        rec["error"] = (
            f"campaign.checks: no check named {', '.join(map(repr, unknown))} in this trial; "
            f"its checks are {', '.join(c.id for c in cks)}"
        )


def _batch_key(config: Any) -> tuple[Any, ...]:
    """Trials with equal keys integrate as one batch (:func:`hyswarm.simulate.simulate_batch`)."""
    net = config.network
    return (config.n, config.estimator.kind, net.topology == "radius",
            net.radius if net.topology == "radius" else None, repr(config.avoidance),
            config.sim.t_end, config.sim.max_step, repr(config.sim))  # fmt: skip


def evaluate_batch(
    base_raw: Mapping[str, Any],
    params_list: Sequence[Mapping[str, Any]],
    *,
    checks: Sequence[str] | None = None,
    base: Any = None,
) -> list[dict[str, Any]]:
    """:func:`evaluate` of several trials, those of equal shape integrated as one batch.

    ``base``: ``config_from_dict(base_raw)`` if the caller has it (built here otherwise); the
    trials' configs are built from it, validating only the sections a trial changes.

    Each record equals the one :func:`evaluate` gives for its trial alone (a run of a batch
    is its solo run bit for bit; ``wall_s`` is the group's wall time shared out), so a stored
    trial replays exactly.  A group whose batch cannot be built falls back to single trials.
    """
    from ..config import config_from_dict
    from ..simulate import simulate_batch

    _single_thread()
    if base is None:
        base = config_from_dict(base_raw)
    recs: list[dict[str, Any]] = []
    groups: dict[tuple[Any, ...], list[tuple[int, Any]]] = {}
    for i, params in enumerate(params_list):
        rec: dict[str, Any] = {"params": dict(params), "error": None, "figures": {}, "checks": []}
        recs.append(rec)
        try:
            config = _spec.build_config(base_raw, params, base)
        except ConfigError as exc:
            rec.update(outcome="inconclusive", failed=[], error=f"invalid trial: {exc}", wall_s=0.0)
            continue
        groups.setdefault(_batch_key(config), []).append((i, config))
    for members in groups.values():
        t0 = time.perf_counter()
        cfgs = [c for _, c in members]
        try:
            traces = simulate_batch(cfgs, progress=False, check_halving=True)
        except Exception:  # one bad trial must not take its group down: run them alone
            for i, _ in members:
                recs[i] = evaluate(base_raw, params_list[i], checks=checks)
            continue
        share = (time.perf_counter() - t0) / len(members)
        for (i, config), trace in zip(members, traces, strict=True):
            t1 = time.perf_counter()
            try:
                figures, cks = _figures(config, trace)
            except Exception as exc:  # a finding about this trial, not a crash
                recs[i].update(outcome="inconclusive", failed=[],
                               error=f"{type(exc).__name__}: {exc}")  # fmt: skip
            else:
                _record(recs[i], figures, cks, checks)
            recs[i]["wall_s"] = share + time.perf_counter() - t1
    return recs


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
        figures, cks, trace = _run_simulator(config)
    except ConfigError as exc:
        rec.update(outcome="inconclusive", failed=[], error=f"invalid trial: {exc}")
    except Exception as exc:  # a simulator failure is a finding about this trial, not a crash
        rec.update(outcome="inconclusive", failed=[], error=f"{type(exc).__name__}: {exc}")
    else:
        _record(rec, figures, cks, checks)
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


def random_trials(
    base_raw: Mapping[str, Any], spec_dict: Mapping[str, Any], seed: int, indices: Sequence[int]
) -> list[dict[str, Any]]:
    """Draw and evaluate the trials ``indices`` of the campaign ``seed`` as batches (a Dask
    task carrying several trials: :func:`evaluate_batch`)."""
    from ..config import config_from_dict

    base = config_from_dict(base_raw)
    spec = _spec.parse_spec(spec_dict, base)
    params = [_spec.draw_trial(spec, base, seed, i)[2] for i in indices]
    recs = evaluate_batch(base_raw, params, checks=spec.checks, base=base)
    for i, rec in zip(indices, recs, strict=True):
        rec["index"] = i
    return recs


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
