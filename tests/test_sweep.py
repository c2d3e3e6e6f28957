"""hyswarm sweep: grids of config values on Dask, verdicts and margins, HTML report."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import pytest

from hyswarm import _toml
from hyswarm.cli import main
from hyswarm.config import config_from_dict
from hyswarm.errors import ConfigError
from hyswarm.sweep import figures, parse_vary, point_doc, render

TINY = {
    "name": "tiny",
    "swarm": {"n": 4, "initial": {"kind": "random", "box": [-2.0, 2.0], "seed": 3,
                                  "min_separation": 0.5}},
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi"},
    "gains": {"B": 2.0, "Delta": 0.0, "Gamma": [3.0, 3.0, 2.0, 2.0, 2.0], "nu": 1.0},
    "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0,
                                 "theta": 0.0}]},
    "sim": {"t_end": 6.0, "max_step": 0.02},
}  # fmt: skip


def test_parse_vary_and_point_doc() -> None:
    ax = parse_vary("gains.Delta=0:20:11")
    assert ax.key == "gains.Delta" and ax.index is None and len(ax.values) == 11
    assert ax.values[0] == 0.0 and ax.values[-1] == 20.0 and ax.values[1] == 2.0
    assert parse_vary("gains.nu=2:9:1").values == (2.0,)
    g = parse_vary("gains.Gamma[0]=1:3:3")
    doc = point_doc(TINY, [ax, g], [4.0, 2.5])
    assert doc["gains"]["Delta"] == 4.0 and doc["gains"]["Gamma"] == [2.5, 3.0, 2.0, 2.0, 2.0]
    assert TINY["gains"]["Delta"] == 0.0  # the base document is not touched
    cfg = config_from_dict(doc)  # a scalar Delta expands to 4 I5 for every agent
    assert cfg.gains.Delta.shape == (4, 5, 5) and cfg.gains.Delta[2, 3, 3] == 4.0
    with pytest.raises(ConfigError, match="--vary"):
        point_doc(TINY, [parse_vary("gains.B[1]=1:2:2")], [1.0])  # B is a scalar here


@pytest.mark.parametrize(
    "text", ["gains.Delta", "gains.Delta=0:1", "gains.Delta=a:1:2", "gains.Delta=0:1:0",
             "gains.Delta=0:inf:3", "=0:1:2"],
)  # fmt: skip
def test_bad_vary_is_bad_input(text: str) -> None:
    with pytest.raises(ConfigError, match="--vary"):
        parse_vary(text)


def test_cli_sweep_line_finds_the_psi_boundary(tmp_path: Path, capsys) -> None:
    """Gamma_mu = 3 != 1 + nu = 2: Delta_mu >= (1^2) / (4 (1+nu) lambda2) = 1/32 is needed;
    the certificate passes at Delta = 0.1 and 1 and fails at 0 (a counterexample)."""
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(_toml.dumps(TINY))
    html, js = tmp_path / "s.html", tmp_path / "s.json"
    rc = main(["sweep", str(cfg), "--vary", "gains.Delta=0:1:3", "--mode", "certificates",
               "--workers", "1", "--report", str(html), "--json", str(js)])  # fmt: skip
    assert rc == 0
    doc = json.loads(js.read_text())
    assert doc["keys"] == ["gains.Delta"] and doc["values"] == [[0.0, 0.5, 1.0]]
    status = [r["status"] for r in doc["checks"]]
    assert status == ["fail", "pass", "pass"]
    psi = [next(c for c in p["checks"] if c["id"] == "gains.psi_decrease") for p in doc["points"]]
    assert psi[0]["status"] == "fail" and psi[0]["margin"] < 0
    assert psi[1]["margin"] > 0 and psi[2]["margin"] > psi[1]["margin"]  # more Delta, more room
    assert doc["checks"][0]["margin"] == psi[0]["margin"] and "gains.psi_decrease" in doc["checks"][0]["detail"]
    page = html.read_text()
    imgs = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(imgs) >= 2 and all(base64.b64decode(b)[:8] == b"\x89PNG\r\n\x1a\n" for b in imgs)
    assert "http://" not in page and "https://" not in page
    assert "point[gains.Delta=0]" in capsys.readouterr().out
    # every point failing: exit 1
    assert main(["sweep", str(cfg), "--vary", "gains.Gamma[0]=4:6:2", "--mode", "certificates",
                 "--workers", "1"]) == 1  # fmt: skip


def test_heat_map_figures_from_a_document() -> None:
    """A 2-D grid draws a verdict map and a margin map (no Dask needed for the drawing)."""
    pts = []
    for d in (0.0, 1.0):
        for g in (2.0, 3.0, 4.0):
            ok = d > 0 or g == 2.0
            pts.append({"values": {"gains.Delta": d, "gains.Gamma": g},
                        "verdict": "pass" if ok else "fail",
                        "checks": [{"id": "gains.psi_decrease", "status": "pass" if ok else "fail",
                                    "margin": 0.5 if ok else -100.0}]})  # fmt: skip
    doc = {"keys": ["gains.Delta", "gains.Gamma"], "values": [[0.0, 1.0], [2.0, 3.0, 4.0]],
           "points": pts, "mode": "certificates", "verdict": "pass", "config": None,
           "checks": [{"id": "p", "title": "p", "status": p["verdict"], "margin": None,
                       "detail": ""} for p in pts]}  # fmt: skip
    figs = figures(doc)
    assert [f[0] for f in figs] == ["verdict", "margin-gains.psi_decrease"]
    assert "<img" in render(doc)


def test_bad_grid_value_is_bad_input_before_any_work(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(_toml.dumps(TINY))
    out = tmp_path / "s.json"
    rc = main(["sweep", str(cfg), "--vary", "gains.nu=-1:1:3", "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "gains.nu" in err and "grid point" in err and not out.exists()
    assert main(["sweep", str(cfg), "--vary", "a.b=0:1:2", "--vary", "c.d=0:1:2",
                 "--vary", "e.f=0:1:2"]) == 2  # fmt: skip
