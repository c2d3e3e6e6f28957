"""The minimal TOML writer: every shipped scenario round-trips through tomllib."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hyswarm import _toml
from hyswarm.config import config_from_dict

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = sorted(REPO.glob("sims/**/*.toml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_shipped_scenarios_round_trip(path: Path) -> None:
    doc = tomllib.loads(path.read_text())
    back = tomllib.loads(_toml.dumps(doc))
    assert back == doc
    assert _toml.key_diff(doc, back) == []


def test_awkward_values_round_trip() -> None:
    doc = {
        "name": 'quote " backslash \\ tab \t newline \n del \x7f',
        "x": 1,
        "sec": {
            "flag": False,
            "big": 1e300,
            "tiny": 5e-324,
            "neg": -0.0,
            "inf": math.inf,
            "ninf": -math.inf,
            "nested": {"a": [1.5, [2.0, 3.0]], "weird key": "v"},
            "rows": [{"kind": "circle", "center": [1.0, 2.0], "radius": 0.5}, {"kind": "x"}],
        },
    }
    back = tomllib.loads(_toml.dumps(doc, header="line one\nline two"))
    assert back["sec"]["neg"] == 0.0 and math.copysign(1, back["sec"]["neg"]) < 0
    assert back == doc
    nan = tomllib.loads(_toml.dumps({"v": math.nan}))["v"]
    assert math.isnan(nan)


def test_numpy_values_are_written_as_plain_toml() -> None:
    back = tomllib.loads(_toml.dumps({"g": {"Delta": np.diag([1.0, 2.0]), "n": np.int64(3)}}))
    assert back == {"g": {"Delta": [[1.0, 0.0], [0.0, 2.0]], "n": 3}}


def test_unwritable_value_is_refused() -> None:
    with pytest.raises(TypeError, match="cannot write"):
        _toml.dumps({"a": {"b": object()}})


def test_key_diff_and_flatten() -> None:
    a = {"gains": {"B": 2.0, "Delta": 0.0}, "reference": {"waypoints": [{"t": 0.0}, {"t": 3.0}]}}
    b = {"gains": {"B": 2, "Gamma": 1.0}, "reference": {"waypoints": [{"t": 0.0}, {"t": 4.0}]}}
    diff = {d["key"]: d for d in _toml.key_diff(a, b)}
    assert set(diff) == {"gains.Delta", "gains.Gamma", "reference.waypoints[1].t"}
    assert diff["gains.Delta"]["change"] == "removed" and diff["gains.Delta"]["b"] is None
    assert diff["gains.Gamma"]["change"] == "added"
    assert (diff["reference.waypoints[1].t"]["a"], diff["reference.waypoints[1].t"]["b"]) == (3, 4)


def test_written_config_loads_identically() -> None:
    doc = tomllib.loads((REPO / "sims/paper_fig4_7.toml").read_text())
    a = config_from_dict(doc)
    b = config_from_dict(tomllib.loads(_toml.dumps(doc)))
    np.testing.assert_array_equal(a.swarm.p0, b.swarm.p0)
    np.testing.assert_array_equal(a.gains.Gamma, b.gains.Gamma)
