"""A stored campaign trial as a scenario file (``hyswarm replay DB ID --toml OUT.toml``).

The trial's scenario is :func:`hyswarm.campaign.spec.build_config` of the campaign's base
document and the trial's stored parameters, the same document the trial ran: explicit
start positions and velocities (floats written with their shortest round-tripping repr,
so they read back bit for bit), the trial's graph, gains and ``sim`` values, and no
``[campaign]`` section.  ``tree`` and ``erdos_renyi`` trials draw their graph from the
campaign's random stream, so the file lists its edges (``topology = "explicit"``) and
the header names the campaign topology.  ``hyswarm validate OUT.toml`` runs the same
simulation and trace checks and so fails the same check (tested).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .._toml import dumps
from ..errors import ConfigError
from .db import CampaignDB
from .spec import build_config

__all__ = ["trial_scenario", "trial_toml"]


def trial_scenario(db: str | Path, trial_id: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(document, info)`` of stored trial ``trial_id``: the scenario and what the header says.

    Raises :class:`~hyswarm.errors.ConfigError` for a missing database or trial.
    """
    if not Path(db).is_file():
        raise ConfigError("db", f"no campaign database at {str(db)!r}")
    with CampaignDB(db) as store:
        row = store.trial(trial_id)
        camp = store.campaign(int(row["campaign_id"]))
    base_raw = json.loads(camp["base_json"])
    params = json.loads(row["params_json"])
    config = build_config(base_raw, params)
    doc = json.loads(json.dumps(dict(config.raw)))  # plain JSON types, a private copy
    name = str(doc.get("name", camp["name"]))
    doc["name"] = f"{name}_trial{int(row['id'])}"
    info = {
        "db": str(db),
        "trial_id": int(row["id"]),
        "kind": str(row["kind"]),
        "campaign_id": int(row["campaign_id"]),
        "trial_index": int(row["trial_index"]),
        "seed": int(row["seed"]),
        "outcome": str(row["outcome"]),
        "failed": json.loads(row["failed"]),
        "topology": str(params["topology"]),
    }
    return doc, info


def trial_toml(db: str | Path, trial_id: int) -> str:
    """The TOML text of :func:`trial_scenario`, with a header saying where it came from."""
    doc, info = trial_scenario(db, trial_id)
    failed = ", ".join(info["failed"]) or "none"
    header = (
        f"Campaign trial {info['trial_id']} ({info['kind']}, index {info['trial_index']}, "
        f"seed {info['seed']}) of campaign {info['campaign_id']} in {info['db']}, "
        f"written by `hyswarm replay {info['db']} {info['trial_id']} --toml`.\n"
        f"Stored outcome: {info['outcome']}; failed checks: {failed}.\n"
        f"Campaign topology: {info['topology']}"
        + (
            " (drawn from the campaign's random stream; its edges are listed explicitly)."
            if info["topology"] in ("tree", "erdos_renyi")
            else "."
        )
        + f"\n`hyswarm validate` on this file runs the same simulation and checks "
        f"({'it fails ' + failed if info['failed'] else 'no check failed in the trial'})."
    )
    return dumps(doc, header=header)
