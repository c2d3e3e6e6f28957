"""``--json -`` is standard output in every subcommand: pure JSON there, the table on stderr."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hyswarm._io import json_to_stdout, write_json

ROOT = Path(__file__).resolve().parents[1]

TINY = """
name = "tiny"
[swarm]
n = 4
initial = { kind = "explicit", positions = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]] }
[network]
topology = "complete"
[estimator]
kind = "pi"
gamma = 0.0
[gains]
B = 2.0
Delta = 0.0
Gamma = 2.0
nu = 1.0
[reference]
waypoints = [{ t = 0.0, mu = [0.5, 0.5], a1 = 0.25, a2 = 0.25, theta = 0.0 }]
[sim]
t_end = 3.0
max_step = 0.01
"""


def test_write_json_dash_is_stdout_and_the_text_goes_to_stderr(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with json_to_stdout("-"):
        print("human table")
        write_json("-", {"verdict": "pass", "x": float("nan")})
    out, err = capsys.readouterr()
    assert json.loads(out) == {"verdict": "pass", "x": None} and err == "human table\n"
    assert list(tmp_path.iterdir()) == []  # no file named '-'
    with json_to_stdout(str(tmp_path / "r.json")):  # a file: nothing redirected
        print("table")
    assert capsys.readouterr().out == "table\n"


@pytest.mark.parametrize(
    "argv",
    [
        ["validate", "{cfg}", "--quick", "--json", "-"],
        ["check", "{cfg}", "--json", "-"],
        ["prove", "--only", "eq22.skew", "--json", "-"],
        ["simulate", "{cfg}", "--json", "-", "--no-progress"],
    ],
    ids=["validate", "check", "prove", "simulate"],
)
def test_json_dash_through_a_real_process(tmp_path: Path, argv: list[str]) -> None:
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "hyswarm", *[a.format(cfg=cfg) for a in argv]],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)  # fmt: skip
    assert proc.returncode in (0, 1, 3), proc.stderr
    doc = json.loads(proc.stdout)  # stdout is pure JSON
    assert isinstance(doc, dict) and doc
    assert "Traceback" not in proc.stderr and proc.stderr.strip()  # the human text is here
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]  # no file named '-'


@pytest.mark.parametrize("option", ["--markdown", "--report"])
def test_dash_is_stdout_for_json_only(tmp_path: Path, option: str, monkeypatch) -> None:
    """Found by review: ``--markdown -`` wrote a file named '-' (and a folder '-_files')."""
    from hyswarm.cli import main

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    monkeypatch.chdir(tmp_path)
    assert main(["validate", str(cfg), "--quick", "--json", "-", option, "-"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]  # nothing written
