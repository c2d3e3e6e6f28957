"""hyswarm compare: both validations side by side and the key-level diff."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hyswarm import _toml
from hyswarm.cli import main
from hyswarm.compare import compare_results, format_comparison
from hyswarm.verdict import Check, Result

TINY = {
    "name": "tiny",
    "swarm": {"n": 4, "initial": {"kind": "random", "box": [-2.0, 2.0], "seed": 3,
                                  "min_separation": 0.5}},
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi"},
    "gains": {"B": 2.0, "Delta": 0.0, "Gamma": 2.0, "nu": 1.0},
    "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0,
                                 "theta": 0.0}]},
    "sim": {"t_end": 6.0, "max_step": 0.02},
}  # fmt: skip


def _write(tmp: Path, name: str, gains: dict) -> Path:
    doc = json.loads(json.dumps(TINY))
    doc["gains"].update(gains)
    p = tmp / name
    p.write_text(_toml.dumps(doc))
    return p


def test_rows_pair_checks_and_flag_changes() -> None:
    a = Result((Check("x", "X", "pass", 1.0, "ok"), Check("only_a", "A", "fail", -1.0, "bad")))
    b = Result((Check("x", "X", "fail", -2.0, "bad"), Check("only_b", "B", "pass", None, "ok")))
    doc = compare_results(a, b, {"g": {"B": 1.0}}, {"g": {"B": 2.0}})
    rows = {r["id"]: r for r in doc["checks"]}
    assert [r["id"] for r in doc["checks"]] == ["x", "only_a", "only_b"]
    assert rows["x"]["a"]["margin"] == 1.0 and rows["x"]["margin"] == -2.0
    assert rows["x"]["changed"] and rows["only_a"]["changed"] and rows["only_b"]["changed"]
    assert rows["only_a"]["b"] is None and rows["only_a"]["status"] is None
    assert doc["verdict"] == "fail" and doc["a"]["verdict"] == "fail"
    assert doc["diff"] == [{"key": "g.B", "a": 1.0, "b": 2.0, "change": "changed"}]
    # an unchanged status is not flagged, even with a different margin
    c = Result((Check("x", "X", "pass", 5.0, "ok"),))
    doc2 = compare_results(Result((Check("x", "X", "pass", 1.0, "ok"),)), c, {}, {})
    assert not doc2["checks"][0]["changed"]
    assert "nothing: the documents are identical" in format_comparison(doc2)


def test_cli_compare_side_by_side(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = _write(tmp_path, "good.toml", {})
    bad = _write(tmp_path, "bad.toml", {"B": 0.1, "Gamma": 0.2})
    out = tmp_path / "cmp.json"
    # B (the candidate) fails: exit 1
    assert main(["compare", str(good), str(bad), "--quick", "--json", str(out)]) == 1
    text = capsys.readouterr().out
    assert "gains.B: 2.0 -> 0.1" in text and "gains.Gamma: 2.0 -> 0.2" in text
    doc = json.loads(out.read_text())
    assert doc["verdict"] == "fail" and doc["a"]["verdict"] == "pass"
    psi = next(r for r in doc["checks"] if r["id"] == "gains.psi_decrease")
    assert psi["a"]["status"] == "pass" and psi["status"] == "fail"
    assert psi["a"]["margin"] > 0 > psi["margin"] and psi["changed"]
    assert {d["key"] for d in doc["diff"]} == {"gains.B", "gains.Gamma"}
    # the line of the changed check carries both sides
    line = next(ln for ln in text.splitlines() if ln.startswith("gains.psi_decrease"))
    assert "pass [" in line and "fail [" in line and "changed" in line
    # swapped: the candidate passes, exit 0
    assert main(["compare", str(bad), str(good), "--quick"]) == 0


def test_cli_compare_bad_input_names_field(tmp_path: Path, capsys) -> None:
    good = _write(tmp_path, "good.toml", {})
    broken = _write(tmp_path, "broken.toml", {"Gamma": -1.0})
    out = tmp_path / "cmp.json"
    assert main(["compare", str(good), str(broken), "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert "gains.Gamma" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    assert main(["compare", str(good), str(good), "--json", str(good)]) == 2
