r"""A batch of simulations from perturbed initial conditions (seeds recorded).

Run ``k`` uses seed ``settings.seed + k``; positions move by a Gaussian scaled to the
start spacing, velocities by a small Gaussian.  All runs are integrated as one state by
:func:`hyswarm.simulate.simulate_batch` (no process pool: the batch is vectorised);
each contributes its checks and summary.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config
from ..verdict import Check

if TYPE_CHECKING:  # pragma: no cover
    from . import Settings

__all__ = [
    "perturb_horizon",
    "perturbation_check",
    "perturbed_initial_conditions",
    "perturbed_runs",
]


def perturbed_initial_conditions(
    config: Config, k: int, settings: Settings
) -> tuple[np.ndarray, np.ndarray, int]:
    """Initial positions and velocities of perturbed run ``k`` and its seed.

    Positions move by a Gaussian of standard deviation ``position_sigma`` times the minimum
    start spacing (redrawn, up to 100 times, if two agents come closer than half that
    spacing or an agent lands in an obstacle); velocities by ``velocity_sigma``.
    """
    from scipy.spatial import cKDTree

    seed = settings.seed + k
    rng = np.random.default_rng(seed)
    p0 = np.asarray(config.swarm.p0)
    d, _ = cKDTree(p0).query(p0, k=2)
    spacing = float(d[:, 1].min())
    obstacles = config.avoidance.obstacles if config.avoidance else ()
    floor = max(
        0.5 * spacing,
        config.swarm.min_separation,
        config.avoidance.safety_radius if config.avoidance else 0.0,
    )
    for _ in range(100):
        p = p0 + rng.normal(0.0, settings.position_sigma * spacing, size=p0.shape)
        dd, _ = cKDTree(p).query(p, k=2)
        inside = any(bool(np.any(ob.contains(p))) for ob in obstacles)
        if dd[:, 1].min() >= min(floor, spacing) and not inside:
            break
    else:
        p = p0.copy()
    v = np.asarray(config.swarm.v0) + rng.normal(0.0, settings.velocity_sigma, size=p0.shape)
    return p, v, seed


def perturb_horizon(config: Config, settings: Settings) -> float:
    """End time of the perturbed runs: ``settings.perturb_t_end`` capped at ``sim.t_end``.

    ``perturb_t_end = 0`` (the quick default) means: the end of the first constant-f*
    interval or a quarter of the run, whichever is later.
    """
    te = config.sim.t_end
    if settings.perturb_t_end is None:
        return te
    if settings.perturb_t_end == 0:
        first = config.reference.constant_intervals(te)[0][1]
        return float(min(te, max(first, 0.25 * te)))
    return float(min(te, settings.perturb_t_end))


def perturbed_runs(
    config: Config, settings: Settings, ks: Sequence[int] | None = None
) -> list[dict[str, Any]]:
    """The perturbed starts ``ks`` (default all ``settings.perturbations``) integrated as one
    batch (:func:`hyswarm.simulate.simulate_batch`); one record per run.

    A run of a batch is its solo run bit for bit and start ``k`` depends on ``k`` only, so the
    records of ``ks`` split into parts (run in different processes) are those of the whole.
    """
    from ..simulate import simulate_batch
    from ..trace import trace_checks

    ks = list(range(settings.perturbations)) if ks is None else list(ks)
    K = len(ks)
    if K <= 0:
        return []
    starts = [perturbed_initial_conditions(config, k, settings) for k in ks]
    horizon = perturb_horizon(config, settings)
    t0 = time.perf_counter()
    traces = simulate_batch(
        config,
        p0=np.stack([s[0] for s in starts]),
        v0=np.stack([s[1] for s in starts]),
        t_end=horizon,
        max_step=settings.max_step,
        progress=False,
        check_halving=settings.check_halving,
    )
    wall = (time.perf_counter() - t0) / K
    runs = []
    for j, (k, tr) in enumerate(zip(ks, traces, strict=True)):
        checks = trace_checks(tr, config)
        if horizon < config.sim.t_end:  # a shortened run says nothing about the final target
            checks = [c for c in checks if c.id not in ("sim.final-xi", "sim.target-reached")]
        summ = tr.summary()
        runs.append({
            "k": k,
            "seed": starts[j][2],
            # no admissible draw in 100: the run kept the nominal positions (velocities perturbed)
            "nominal_positions": bool(np.array_equal(starts[j][0], config.swarm.p0)),
            "wall_s": wall,
            "checks": [(c.id, c.status, c.margin, c.detail) for c in checks if c.status != "info"],
            "Xi": summ.get("Xi"),
            "min_distance": summ.get("min_distance"),
        })  # fmt: skip
    return runs


def perturbation_check(
    config: Config, settings: Settings, runs: Sequence[dict[str, Any]] | None = None
) -> tuple[Check, list[dict[str, Any]]]:
    """Simulate ``settings.perturbations`` perturbed starts as one batch; fail if any run fails a
    trace check.  ``runs``: the records of :func:`perturbed_runs`, when already computed."""
    runs = perturbed_runs(config, settings) if runs is None else sorted(runs, key=lambda r: r["k"])
    worst: dict[str, tuple[str, float | None, str, int]] = {}
    rank = {"pass": 0, "inconclusive": 1, "fail": 2}
    for r in runs:
        for cid, st, m, det in r["checks"]:
            cur = worst.get(cid)
            mm = m if m is not None else math.inf
            if (
                cur is None
                or rank[st] > rank[cur[0]]
                or (rank[st] == rank[cur[0]] and mm < (cur[1] if cur[1] is not None else math.inf))
            ):
                worst[cid] = (st, m, det, r["seed"])
    statuses = [w[0] for w in worst.values()]
    status = (
        "fail" if "fail" in statuses else ("inconclusive" if "inconclusive" in statuses else "pass")
    )
    bad = [f"{cid} {w[0]} (seed {w[3]}: {w[2]})" for cid, w in worst.items() if w[0] != "pass"]
    # the margin field is one quantity in one unit: the worst run's margin of the one check that
    # decides the status; when several checks at that status carry margins (metres, Psi rates,
    # radians), their minimum would mix units, so the field is null and each is in data
    deciding = [cid for cid, w in worst.items() if w[0] == status and w[1] is not None]
    margin = worst[deciding[0]][1] if len(deciding) == 1 else None
    seeds = [r["seed"] for r in runs]
    horizon = perturb_horizon(config, settings)
    span = f"to t = {horizon:g} s" + (
        " (final Xi not judged)" if horizon < config.sim.t_end else ""
    )
    kept = [r["seed"] for r in runs if r["nominal_positions"]]
    caveat = (
        f" ({len(kept)} of {len(runs)} starts kept the nominal positions, velocities only "
        f"perturbed: no admissible draw in 100; seeds {kept[:5]})"
        if kept
        else ""
    )
    detail = (
        f"{len(runs)} perturbed starts {span}, seeds {seeds[0]}..{seeds[-1]}: every trace check passes"
        if status == "pass"
        else f"{len(runs)} perturbed starts: "
        + "; ".join(bad[:3])
        + (" ..." if len(bad) > 3 else "")
    ) + caveat
    chk = Check(
        id="perturbed.batch",
        title="trace checks on perturbed initial conditions",
        status=status,  # type: ignore[arg-type]
        margin=float(margin) if margin is not None else None,
        detail=detail,
        data={
            "seeds": seeds,
            "runs": runs,
            "position_sigma": settings.position_sigma,
            "velocity_sigma": settings.velocity_sigma,
            "nominal_position_seeds": kept,
            "margins": {
                cid: {"status": w[0], "margin": w[1], "seed": w[3]} for cid, w in worst.items()
            },
            "margin_of": deciding[0] if len(deciding) == 1 else None,
        },  # fmt: skip
        evidence="simulation",
    )
    return chk, runs
