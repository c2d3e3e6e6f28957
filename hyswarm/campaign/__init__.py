"""Campaigns: Monte-Carlo / property-based trials on Dask, falsification, SQLite, replay.

``hyswarm campaign CONFIG --trials N [--workers K | --scheduler ADDRESS] [--db PATH]
[--seed S] [--resume] [--falsify] [--json PATH] [--no-progress]`` draws ``N`` trials
(topology, gains, initial conditions) from the ranges of the config's ``[campaign]``
section (keys: :mod:`hyswarm.campaign.spec`), runs each through the simulator
(:func:`hyswarm.simulate.simulate`) and the per-trial checks
(:func:`hyswarm.simulate.trace_checks`), and records every trial in SQLite
(:mod:`hyswarm.campaign.db`).  Trial ``i`` is a pure function of ``(seed, i)``.
Failing trials are shrunk (:mod:`hyswarm.campaign.shrink`); ``--falsify`` adds a
differential-evolution search for violations (:mod:`hyswarm.campaign.falsify`).

``hyswarm replay DB TRIAL_ID [--report PATH.html] [--json PATH] [--toml PATH]`` reruns a
stored trial, checks that every stored figure is reproduced bit for bit, and writes the
trial's checks (``--json``), report (``--report``, via :mod:`hyswarm.report`) and scenario
file (``--toml``, :mod:`hyswarm.campaign.scenario`: ``hyswarm validate`` accepts it and
fails the same check).

Exit codes: 0 every trial passed, 1 a trial (or the search) found a violation,
2 bad input, 3 inconclusive trials and no failure, or a replay that did not
reproduce its stored figures exactly.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._io import write_json
from .._progress import enabled as progress_enabled
from ..errors import ConfigError
from ..verdict import EXIT_CODES, Check, Result
from .db import CampaignDB
from .run import CampaignResult, dask_client, run_campaign
from .spec import CampaignSpec, build_config, draw_trial, parse_spec
from .trials import evaluate

__all__ = [
    "CampaignDB",
    "CampaignResult",
    "CampaignSpec",
    "Replay",
    "build_config",
    "cli_main",
    "dask_client",
    "draw_trial",
    "evaluate",
    "parse_spec",
    "replay",
    "replay_main",
    "run_campaign",
    "verdict_line",
]


def cli_main(args: Any) -> int:
    """``hyswarm campaign``: run, print a summary, write ``--json``; return the exit code."""
    from ..config import load_config

    config = load_config(args.config)
    if config.campaign is None:
        raise ConfigError("campaign", f"{args.config!r} has no [campaign] section")
    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", f"expected a positive integer, got {args.workers}")
    res = run_campaign(
        config,
        trials=args.trials,
        db=args.db,
        seed=args.seed,
        workers=args.workers,
        scheduler=args.scheduler,
        resume=args.resume,
        falsify=args.falsify,
        progress=not args.no_progress and progress_enabled(json=args.json),
    )
    result = res.result()
    c = res.counts
    print(
        f"campaign {res.campaign_id} in {res.db}: {res.trials} trials — {c.get('pass', 0)} pass, "
        f"{c.get('fail', 0)} fail, {c.get('inconclusive', 0)} inconclusive; "
        f"{res.ran} run now at {res.trials_per_s:.2f} trials/s on {res.workers} "
        f"worker{'s' if res.workers != 1 else ''} (steady state, {res.wall_s:.2f} s; start-up "
        f"{res.startup_s:.2f} s apart"
        + (f"; {res.trials_per_cpu_s:.1f} trials per worker CPU-second" if res.trials_per_cpu_s
           else "")  # fmt: skip
        + ")"
    )
    if res.first_error:
        print(f"  first trial error: {res.first_error}", file=sys.stderr)
    for cx in res.counterexamples:
        if cx.get("shrunk_id") is not None:
            print(
                f"  counterexample: trial {cx['trial_id']} shrunk to trial {cx['shrunk_id']} "
                f"(n {cx['n'][0]} -> {cx['n'][1]}, {cx['topology'][1]}, fails {cx['failed']}); "
                f"hyswarm replay {res.db} {cx['shrunk_id']}"
            )
    if res.falsification is not None:
        fz = res.falsification
        print(f"  falsification: {result.checks[-1].detail}")
        if fz.get("random_first_failure") is not None:
            print(f"  random sampling: first failing trial was number {fz['random_first_failure']}")
    if args.json:
        write_json(args.json, result.to_dict())
    print(verdict_line(result))
    return result.exit_code


def verdict_line(result: Result) -> str:
    """The campaign's last line: ``FAIL: ...`` / ``PASS: ...`` / ``INCONCLUSIVE: ...`` and why."""
    parts = [f"{c.id} {c.status}" + (f" ({c.detail})" if c.status != "pass" else "")
             for c in result.checks]  # fmt: skip
    return f"{result.verdict.upper()}: " + "; ".join(parts)


@dataclass(frozen=True)
class Replay:
    """A replayed trial: the stored row, the fresh record, and whether they agree exactly."""

    trial_id: int
    kind: str
    campaign_id: int
    stored: dict[str, Any]
    record: dict[str, Any]
    differences: tuple[str, ...]

    @property
    def reproduced(self) -> bool:
        return not self.differences


def replay(db: str | Path, trial_id: int, *, keep_trace: bool = False) -> Replay:
    """Rerun stored trial ``trial_id`` and compare outcome, failed checks and figures exactly."""
    if not Path(db).is_file():
        raise ConfigError("db", f"no campaign database at {str(db)!r}")
    with CampaignDB(db) as store:
        row = store.trial(trial_id)
        camp = store.campaign(int(row["campaign_id"]))
    base_raw = json.loads(camp["base_json"])
    params = json.loads(row["params_json"])
    checks = (base_raw.get("campaign") or {}).get("checks")
    rec = evaluate(base_raw, params, checks=checks, keep_trace=keep_trace)
    stored = {
        "outcome": row["outcome"],
        "failed": json.loads(row["failed"]),
        "figures": json.loads(row["figures_json"]),
        "params": params,
    }
    diffs = []
    if rec["outcome"] != stored["outcome"]:
        diffs.append(f"outcome {stored['outcome']} -> {rec['outcome']}")
    if rec.get("failed", []) != stored["failed"]:
        diffs.append(f"failed checks {stored['failed']} -> {rec.get('failed')}")
    for key in sorted(set(stored["figures"]) | set(rec["figures"])):
        a, b = stored["figures"].get(key), rec["figures"].get(key)
        if json.dumps(a) != json.dumps(b):  # exact: repr of the floats
            diffs.append(f"{key}: stored {a!r}, replayed {b!r}")
    return Replay(
        int(row["id"]), str(row["kind"]), int(row["campaign_id"]), stored, rec, tuple(diffs)
    )


def replay_main(args: Any) -> int:
    """``hyswarm replay DB TRIAL_ID``: rerun, compare bit for bit, write --json/--report/--toml."""
    toml_text = None
    if getattr(args, "toml", None):  # built (trial looked up) before the rerun, written after
        from .scenario import trial_toml

        toml_text = trial_toml(args.db, args.trial_id)
    rp = replay(args.db, args.trial_id, keep_trace=bool(args.report))
    rec = rp.record
    checks = [Check(**c) for c in rec.get("checks", [])]
    checks.append(
        Check(
            "replay-identical",
            "replay reproduces the stored outcome and figures bit for bit",
            "pass" if rp.reproduced else "inconclusive",
            None,
            "identical" if rp.reproduced else "; ".join(rp.differences),
        )
    )
    meta = {
        "trial_id": rp.trial_id,
        "kind": rp.kind,
        "campaign_id": rp.campaign_id,
        "outcome": rec["outcome"],
        "failed": rec.get("failed", []),
        "figures": rec["figures"],
        "params": rec["params"],
        "error": rec.get("error"),
    }
    result = Result(tuple(checks), meta)
    state = (
        "reproduced bit for bit"
        if rp.reproduced
        else "NOT reproduced: " + "; ".join(rp.differences)
    )
    print(
        f"trial {rp.trial_id} ({rp.kind}, campaign {rp.campaign_id}): {rec['outcome']}"
        f"{' ' + str(rec.get('failed')) if rec.get('failed') else ''}; {state}"
    )
    if args.json:
        write_json(args.json, result.to_dict())
    if args.report:
        from ..report import write_report

        write_report(result, rec.get("trace"), html=args.report)
    if toml_text is not None:
        from .._io import atomic_write_text

        atomic_write_text(args.toml, toml_text)
        print(f"scenario written to {args.toml}: hyswarm validate {args.toml}")
    if rec.get("error"):
        print(f"hyswarm: trial error: {rec['error']}", file=sys.stderr)
    if not rp.reproduced:
        return EXIT_CODES["inconclusive"]
    return EXIT_CODES[rec["outcome"]]
