"""Campaign trials as scenario files (``replay --toml``) and the campaign topologies in scenarios."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hyswarm import _toml, graphs
from hyswarm.campaign import spec as sp
from hyswarm.cli import main
from hyswarm.config import config_from_dict, load_config
from hyswarm.errors import ConfigError

# B = 0.1, Gamma = 0.2 far from (1 + nu) I, Delta = 0: Psi rises (tests/test_campaign.py)
FAILING: dict[str, Any] = {
    "name": "failing",
    "swarm": {"n": 4},
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi"},
    "gains": {"B": 0.1, "Gamma": 0.2, "nu": 1.0},
    "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 0.0], "a1": 2.0, "a2": 2.0, "theta": 0.0}]},
    "sim": {"t_end": 0.8, "max_step": 0.02},
    "campaign": {
        "n": 5,
        "topology": ["tree", "erdos_renyi"],
        "box": [-3.0, 3.0],
        "min_separation": 0.5,
        "t_end": 0.8,
        "max_step": 0.02,
        "checks": ["sim.psi-decrease"],
        "shrink": 0,
    },
}


def test_replay_toml_validates_and_fails_the_same_check(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "camp.toml"
    cfg.write_text(_toml.dumps(FAILING))
    db = tmp_path / "c.sqlite"
    rc = main(["campaign", str(cfg), "--trials", "2", "--workers", "1", "--db", str(db),
               "--no-progress"])  # fmt: skip
    assert rc == 1
    capsys.readouterr()
    topologies = set()
    for tid in (1, 2):
        out = tmp_path / f"trial{tid}.toml"
        assert main(["replay", str(db), str(tid), "--toml", str(out)]) == 1
        text = out.read_text()
        doc = tomllib.loads(text)
        assert "campaign" not in doc and doc["network"]["topology"] == "explicit"
        head = text.split("[", 1)[0]
        topo = next(t for t in ("tree", "erdos_renyi") if f"Campaign topology: {t}" in head)
        topologies.add(topo)
        assert "failed checks: sim.psi-decrease" in head
        # the file validates (exit 1 = a verdict, not bad input) and fails the same check
        res = tmp_path / f"v{tid}.json"
        assert main(["validate", str(out), "--quick", "--json", str(res)]) == 1
        checks = {c["id"]: c for c in json.loads(res.read_text())["checks"]}
        assert checks["sim.psi-decrease"]["status"] == "fail"
        # the scenario is the trial: same start, bit for bit, and a tree is a tree
        c = load_config(out)
        stored = sp.build_config(json.loads(cfg_json(cfg)), stored_params(db, tid))
        np.testing.assert_array_equal(c.swarm.p0, stored.swarm.p0)
        np.testing.assert_array_equal(c.network.edges, stored.network.edges)
        if topo == "tree":
            assert len(c.network.edges) == c.n - 1
    assert topologies  # at least one random topology was exported
    # a missing trial is bad input (exit 2) and writes nothing
    missing = tmp_path / "none.toml"
    assert main(["replay", str(db), "99", "--toml", str(missing)]) == 2
    assert not missing.exists()


def cfg_json(path: Path) -> str:
    return json.dumps(load_config(path).raw)


def stored_params(db: Path, tid: int) -> dict[str, Any]:
    from hyswarm.campaign import CampaignDB

    with CampaignDB(db) as store:
        return json.loads(store.trial(tid)["params_json"])


# --------------------------------------------------------------------------- scenario topologies


def _doc(network: dict[str, Any], n: int = 9) -> dict[str, Any]:
    doc = copy.deepcopy(FAILING)
    doc.pop("campaign")
    doc["swarm"] = {"n": n, "initial": {"kind": "random", "box": [-5.0, 5.0], "seed": 1}}
    doc["network"] = network
    return doc


def test_every_campaign_topology_is_a_scenario_topology() -> None:
    for topo in sp.TOPOLOGIES:
        net: dict[str, Any] = {"topology": topo}
        if topo == "radius":
            net["radius"] = 20.0
        c = config_from_dict(_doc(net))
        assert c.network.topology == topo


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_seeded_random_topologies_are_connected_and_reproducible(seed: int) -> None:
    tree = config_from_dict(_doc({"topology": "tree", "seed": seed})).network.edges
    assert tree is not None and len(tree) == 8
    assert graphs.is_connected(graphs.laplacian(tree, n=9))
    again = config_from_dict(_doc({"topology": "tree", "seed": seed})).network.edges
    np.testing.assert_array_equal(tree, again)
    er = config_from_dict(
        _doc({"topology": "erdos_renyi", "seed": seed, "edge_probability": 0.5})
    ).network.edges
    assert er is not None and graphs.is_connected(graphs.laplacian(er, n=9))
    assert {tuple(e) for e in tree} <= {tuple(e) for e in er}  # the same tree, plus pairs
    full = config_from_dict(_doc({"topology": "erdos_renyi", "seed": seed, "edge_probability": 1.0}))
    assert len(full.network.edges) == 36  # p = 1: every pair
    zero = config_from_dict(_doc({"topology": "erdos_renyi", "seed": seed, "edge_probability": 0.0}))
    np.testing.assert_array_equal(zero.network.edges, tree)  # p = 0: the tree alone


def test_scenario_draw_matches_campaign_draw() -> None:
    """Same generator, same order of draws as hyswarm.campaign.spec.draw_discrete."""
    from hyswarm.testing import random_graph_edges

    rng = np.random.default_rng(5)
    e1 = random_graph_edges("erdos_renyi", 9, rng, 0.25)
    e2 = config_from_dict(
        _doc({"topology": "erdos_renyi", "seed": 5, "edge_probability": 0.25})
    ).network.edges
    np.testing.assert_array_equal(e1, e2)


@pytest.mark.parametrize(
    ("network", "field"),
    [
        ({"topology": "tree", "seed": -1}, "network.seed"),
        ({"topology": "tree", "seed": 1.5}, "network.seed"),
        ({"topology": "erdos_renyi", "edge_probability": 1.5}, "network.edge_probability"),
        ({"topology": "erdos_renyi", "edge_probability": -0.1}, "network.edge_probability"),
        ({"topology": "tree", "edge_probability": 0.3}, "network.edge_probability"),
        ({"topology": "complete", "seed": 1}, "network.seed"),
        ({"topology": "tree", "edges": [[0, 1]]}, "network.edges"),
        ({"topology": "tree", "radius": 2.0}, "network.radius"),
    ],
    ids=lambda x: json.dumps(x) if isinstance(x, dict) else x,
)
def test_bad_random_topology_keys_name_the_field(network: dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        config_from_dict(_doc(network))
