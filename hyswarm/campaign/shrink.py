"""Shrinking counterexamples: fewer agents, sparser graphs, rounder numbers, while still failing.

A candidate is *accepted* when its trial fails at least one of the checks the
original failed (so shrinking never drifts into a different failure).
Candidates come in order of preference — halve the swarm, drop one agent, go
from complete to cycle to path or drop one edge of an explicit graph (kept
connected), round each number to 0, 1 then 2 decimals — and are evaluated in
parallel batches; the first accepted candidate of a batch (in that order)
replaces the current trial and generation restarts, until no candidate is
accepted or the simulation budget is spent (greedy, like Hypothesis' shrinker).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from .. import graphs
from . import trials as _trials
from .db import CampaignDB
from .spec import CampaignSpec

__all__ = ["candidates", "shrink", "shrink_failures"]

_ROUNDED = ("B", "Gamma", "Delta", "nu", "gamma", "k_gyro", "k_brake", "radius", "v0", "p0")


def _subset(params: Mapping[str, Any], keep: Sequence[int]) -> dict[str, Any] | None:
    """The trial restricted to agents ``keep`` (explicit edges induced and relabelled)."""
    keep = list(keep)
    if len(keep) < 2:
        return None
    out = copy.deepcopy(dict(params))
    out["n"] = len(keep)
    out["p0"] = [params["p0"][i] for i in keep]
    out["v0"] = [params["v0"][i] for i in keep]
    if params.get("edges") is not None:
        relabel = {old: new for new, old in enumerate(keep)}
        e = [[relabel[i], relabel[j]] for i, j in params["edges"] if i in relabel and j in relabel]
        if not e or not graphs.is_connected(graphs.laplacian(np.array(e), n=len(keep))):
            return None
        out["edges"] = e
    return out


def _round(x: Any, digits: int) -> Any:
    return (np.round(np.asarray(x, dtype=float), digits) + 0.0).tolist()  # + 0.0: no -0.0


def candidates(params: Mapping[str, Any]) -> Iterator[dict[str, Any]]:
    """Simpler variants of ``params``, most preferred first."""
    n = int(params["n"])
    if n >= 4:
        for keep in (range(n // 2), range(n - n // 2, n)):
            c = _subset(params, keep)
            if c is not None:
                yield c
    if n >= 3:
        for drop in sorted({n - 1, 0, n // 2}):
            c = _subset(params, [i for i in range(n) if i != drop])
            if c is not None:
                yield c
    topo = params["topology"]
    if topo in ("complete", "star", "cycle") and n >= 3:
        for simpler in {"complete": ("cycle", "path"), "star": ("path",), "cycle": ("path",)}[topo]:
            yield {**copy.deepcopy(dict(params)), "topology": simpler, "edges": None}
    if params.get("edges") is not None and len(params["edges"]) > n - 1:
        for k in range(len(params["edges"]) - 1, -1, -1):
            e = [list(x) for j, x in enumerate(params["edges"]) if j != k]
            if graphs.is_connected(graphs.laplacian(np.array(e), n=n)):
                yield {**copy.deepcopy(dict(params)), "edges": e}
                break
    for key in _ROUNDED:
        val = params.get(key)
        if val is None:
            continue
        tried: list[Any] = []
        for digits in (0, 1, 2):  # coarsest first; an invalid one (e.g. B = 0) is skipped
            r = _round(val, digits)
            if r not in tried and not np.array_equal(np.asarray(r), np.asarray(val)):
                tried.append(r)
                yield {**copy.deepcopy(dict(params)), key: r}


def _still_fails(rec: Mapping[str, Any], failed: set[str]) -> bool:
    return rec["outcome"] == "fail" and bool(failed & set(rec.get("failed", [])))


def shrink(
    base_raw: Mapping[str, Any],
    params: Mapping[str, Any],
    failed: Sequence[str],
    *,
    checks: Sequence[str] | None,
    mapper: Any,
    budget: int = 40,
    batch: int = 4,
) -> tuple[dict[str, Any], dict[str, Any] | None, int, int]:
    """Greedy shrink of a failing trial.

    Returns ``(params, record, evaluations, accepted_steps)``; ``record`` is
    ``None`` when no simpler failing trial was found (``params`` unchanged).
    """
    cur = dict(params)
    target = set(failed)
    best: dict[str, Any] | None = None
    spent = steps = 0
    seen = {json.dumps(cur, sort_keys=True)}
    while spent < budget:
        cands = []
        for c in candidates(cur):
            key = json.dumps(c, sort_keys=True)
            if key not in seen:
                seen.add(key)
                cands.append(c)
        if not cands:
            break
        accepted = False
        for k in range(0, len(cands), batch):
            chunk = cands[k : k + min(batch, budget - spent)]
            if not chunk:
                break
            recs = mapper(_trials.evaluate_task, [(base_raw, c, checks) for c in chunk])
            spent += len(chunk)
            hit = next((r for r in recs if _still_fails(r, target)), None)
            if hit is not None:
                cur, best, accepted = dict(hit["params"]), hit, True
                steps += 1
                break
            if spent >= budget:
                break
        if not accepted:
            break
    return cur, best, spent, steps


def shrink_failures(
    store: CampaignDB, cid: int, spec: CampaignSpec, base_raw: Mapping[str, Any], mapper: Any
) -> list[dict[str, Any]]:
    """Shrink up to ``spec.shrink`` failing trials of campaign ``cid`` (skipping those done)."""
    rows = [r for r in store.trials(cid) if r["outcome"] == "fail" and r["kind"] != "shrunk"]
    shrunk = {int(r["parent_id"]): r for r in store.trials(cid, kind="shrunk")}
    out: list[dict[str, Any]] = []
    for row in sorted(rows, key=lambda r: int(r["id"]))[: spec.shrink]:
        tid = int(row["id"])
        params = json.loads(row["params_json"])
        if tid not in shrunk:
            _, rec, spent, steps = shrink(
                base_raw,
                params,
                json.loads(row["failed"]),
                checks=spec.checks,
                mapper=mapper,
                budget=spec.shrink_budget,
            )
            if rec is None:  # nothing simpler fails: the trial is its own minimal example
                out.append({"trial_id": tid, "shrunk_id": None, "evaluations": spent})
                continue
            rec = {**rec, "shrink": {"steps": steps, "evaluations": spent}}
            store.insert_trial(cid, "shrunk", tid, int(row["seed"]), rec, parent_id=tid)
            shrunk = {int(r["parent_id"]): r for r in store.trials(cid, kind="shrunk")}
        s = shrunk[tid]
        sp = json.loads(s["params_json"])
        out.append(
            {
                "trial_id": tid,
                "shrunk_id": int(s["id"]),
                "n": [int(params["n"]), int(sp["n"])],
                "topology": [params["topology"], sp["topology"]],
                "failed": json.loads(s["failed"]),
            }
        )
    return out
