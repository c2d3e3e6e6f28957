"""Falsification: search the trial space for a violation instead of sampling it.

The search holds a trial's discrete part (``n``, topology, edges, grid order)
and moves its unit vector ``u`` (gains, initial conditions; the blocks of
:func:`hyswarm.campaign.spec.blocks`, optionally restricted by
``campaign.falsify_vary``) to minimise :func:`~hyswarm.campaign.trials.objective_value`:
``-max dΨ/dt`` on constant-``f*`` intervals (``objective = "psi"``), the minimum
inter-agent distance or the obstacle clearance.  Minimising a continuous margin
climbs towards a violating corner that random sampling hits only by chance.

Methods: ``"de"`` — :func:`scipy.optimize.differential_evolution`
(vectorised: one population is one parallel batch of simulations on Dask,
Latin-hypercube initial population seeded with the template trial's ``u``);
``"random"`` — uniform sampling of the same ``u`` space, the baseline.  Both
stop at the first violating simulation (a trial whose outcome is ``fail``) and
report how many simulations that took.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..config import Config
from . import spec as _spec
from . import trials as _trials
from .db import CampaignDB

__all__ = ["falsify_campaign", "search"]


class _Stop(Exception):
    pass


def search(
    base_raw: Mapping[str, Any],
    spec_dict: Mapping[str, Any],
    spec: _spec.CampaignSpec,
    disc: _spec.Discrete,
    *,
    mapper: Any,
    method: str = "de",
    budget: int | None = None,
    seed: int = 0,
    x0: Sequence[float] | np.ndarray | None = None,
    batch: int = 8,
    on_batch: Callable[[int], Any] | None = None,
) -> dict[str, Any]:
    """Search ``u`` for a violation; returns the search record (JSON-ready).

    Keys: ``method``, ``objective``, ``evaluations``, ``first_violation`` (the
    1-based number of the first violating simulation, or ``None``),
    ``best_objective``, ``dimensions``, and ``violation`` (the violating record).
    ``on_batch(k)`` is called after each batch of ``k`` simulations (the progress display).
    """
    layout = _spec.blocks(spec, disc)
    d_full = sum(s for _, s in layout)
    vary = spec.falsify_vary
    mask = np.zeros(d_full, dtype=bool)
    k = 0
    for name, size in layout:
        mask[k : k + size] = vary is None or name in vary
        k += size
    if not mask.any():
        from ..errors import ConfigError

        raise ConfigError(
            "campaign.falsify_vary",
            f"no searchable block among {vary!r}; blocks of this trial: {[b for b, _ in layout]}",
        )
    start = np.full(d_full, 0.5) if x0 is None else np.asarray(x0, dtype=float)
    budget = spec.falsify_budget if budget is None else budget
    hist: list[float] = []
    state: dict[str, Any] = {"first": None, "violation": None, "best": math.inf}
    disc_dict = disc.to_dict()

    def run(U: np.ndarray) -> np.ndarray:
        U = np.atleast_2d(U)[: max(0, budget - len(hist))]
        full = np.repeat(start[None], len(U), axis=0)
        full[:, mask] = U
        recs = mapper(
            _trials.trial_with_u, [(base_raw, spec_dict, disc_dict, row.tolist()) for row in full]
        )
        if on_batch is not None:
            on_batch(len(recs))
        vals = []
        for rec in recs:
            v = _trials.objective_value(rec, spec.objective)
            hist.append(v)
            vals.append(v)
            state["best"] = min(state["best"], v)
            if rec["outcome"] == "fail" and state["first"] is None:
                state["first"] = len(hist)
                state["violation"] = rec
        if state["first"] is not None or len(hist) >= budget:
            raise _Stop
        return np.asarray(vals)

    dims = int(mask.sum())
    try:
        if method == "de":
            from scipy.optimize import differential_evolution

            differential_evolution(
                lambda X: run(np.asarray(X).T),
                bounds=[(0.0, 1.0)] * dims,
                popsize=spec.falsify_popsize,
                maxiter=10**6,
                tol=0.0,
                atol=0.0,
                seed=seed,
                polish=False,
                init="latinhypercube",
                x0=start[mask],
                vectorized=True,
                updating="deferred",
            )
        elif method == "random":
            rng = np.random.default_rng([int(seed), 0x5EED])
            while True:
                run(rng.random((batch, dims)))
        else:
            raise ValueError(f"method: expected 'de' or 'random', got {method!r}")
    except _Stop:
        pass
    return {
        "method": method,
        "objective": spec.objective,
        "dimensions": dims,
        "evaluations": len(hist),
        "first_violation": state["first"],
        "best_objective": state["best"] if math.isfinite(state["best"]) else None,
        "violation": state["violation"],
    }


def falsify_campaign(
    store: CampaignDB,
    cid: int,
    spec: _spec.CampaignSpec,
    config: Config,
    seed: int,
    mapper: Any,
    *,
    on_batch: Callable[[int], Any] | None = None,
) -> dict[str, Any]:
    """Run the DE search from the campaign's random trial closest to a violation; store it."""
    rows = store.trials(cid, kind="random")
    scored = [
        (_trials.objective_value({"figures": json.loads(r["figures_json"])}, spec.objective), r)
        for r in rows
    ]
    template = min(scored, key=lambda s: s[0])[1] if scored else None
    index = int(template["trial_index"]) if template is not None else 0
    disc, u, _ = _spec.draw_trial(spec, config, seed, index)
    res = search(
        dict(config.raw),
        dict(config.campaign or {}),
        spec,
        disc,
        mapper=mapper,
        method="de",
        seed=seed,
        x0=u,
        on_batch=on_batch,
    )
    res["template_trial_index"] = index
    first_random = next(
        (
            k + 1
            for k, r in enumerate(sorted(rows, key=lambda r: r["trial_index"]))
            if r["outcome"] == "fail"
        ),
        None,
    )
    res["random_first_failure"] = first_random
    viol = res.pop("violation")
    if viol is not None:
        k = store.next_index(cid, "falsify")
        res["trial_id"] = store.insert_trial(cid, "falsify", k, seed, viol)
    store.add_search(cid, "de", res)
    return res
