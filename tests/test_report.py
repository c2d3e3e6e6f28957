"""Tests of hyswarm.report: self-contained HTML, Markdown beside PNGs, escaping, the CLI."""

from __future__ import annotations

import base64
import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest

from hyswarm._io import write_json
from hyswarm.cli import main
from hyswarm.config import config_from_dict
from hyswarm.report import load_result, write_report
from hyswarm.report.figures import mode_intervals
from hyswarm.report.markdown import md_escape
from hyswarm.simulate import simulate
from hyswarm.trace import trace_checks
from hyswarm.validate import Settings, report_meta
from hyswarm.validate.checks import initial_laplacian
from hyswarm.verdict import Check, Result

EVIL = '<script>alert("x")</script> & <img src=x onerror=alert(1)>'

RAW = {
    "name": EVIL,
    "description": "a | pipe and *stars* <b>bold</b>",
    "swarm": {
        "n": 4,
        "initial": {
            "kind": "explicit",
            "positions": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
        },
    },  # fmt: skip
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi", "gamma": 0.0},
    "gains": {"B": 2.0, "Delta": 0.0, "Gamma": 2.0, "nu": 1.0},
    "avoidance": {
        "r_s": 1.0,
        "alpha_s_deg": 60.0,
        "k_gyro": 1.0,
        "k_brake": 0.5,
        "agents_as_obstacles": False,
        "safety_radius": 0.05,
        "obstacles": [{"kind": "circle", "center": [2.5, 0.5], "radius": 0.4}],
    },  # fmt: skip
    "reference": {
        "waypoints": [{"t": 0.0, "mu": [3.5, 0.5], "a1": 0.25, "a2": 0.25, "theta": 0.0}]
    },
    "sim": {"t_end": 1.5, "max_step": 0.01},
}
FIGURES = {"xi", "psi", "moments", "distance", "paths", "spectrum", "poles", "margins"}


@pytest.fixture(scope="module")
def case() -> tuple[Result, object]:
    cfg = config_from_dict(copy.deepcopy(RAW), source=f"/tmp/{EVIL}.toml")
    tr = simulate(cfg, check_halving=False)
    checks = list(trace_checks(tr, cfg))
    checks.append(Check("user.evil", EVIL, "fail", -1.5, f"detail with {EVIL}", {}))
    checks.append(Check("cert.example", "a certificate", "pass", 0.25, "re-checked", {}))
    meta = report_meta(cfg, Settings(), initial_laplacian(cfg))
    meta["certificate_ids"] = ["cert.example"]
    return Result(tuple(checks), meta), tr


@pytest.fixture(scope="module")
def written(case: tuple, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[Path]]:
    """One rendering, both formats (rendering the figures is the slow part)."""
    result, tr = case
    d = tmp_path_factory.mktemp("report")
    html, md = d / "r.html", d / "sub dir" / "r.md"
    return html, md, write_report(result, tr, html=html, markdown=md)


def _images(html: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([^"]+)"', html)]


def test_html_is_self_contained_escaped_and_ordered(written: tuple) -> None:
    html = written[0].read_text()
    assert "<script" not in html.lower()  # neither ours (none) nor the user's
    assert "onerror=alert" not in html.replace("onerror=alert(1)&gt;", "")  # only escaped forms
    assert html.count("&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt;") >= 3  # title, h1, table
    assert not re.search(r"(src|href)=\"(https?:)?//", html)
    assert "http://" not in html and "https://" not in html
    imgs = _images(html)
    assert {m for m in re.findall(r'<figure id="fig-([a-z]+)"', html)} == FIGURES
    assert len(imgs) == len(FIGURES)
    assert all(b.startswith(b"\x89PNG\r\n\x1a\n") and len(b) > 2000 for b in imgs)
    # verdict first, then the check table, then the figures
    assert html.index('id="verdict"') < html.index('id="checks"') < html.index("<figure")
    assert ">FAIL<" in html  # the evil check fails, so the verdict is fail
    assert 'id="certificates"' in html and "cert.example" in html


def test_markdown_beside_its_images(written: tuple) -> None:
    md, files = written[1], written[2]
    text = md.read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == len(FIGURES)
    for link in links:
        f = md.parent / link.replace("%20", " ")
        assert f.exists() and f.read_bytes().startswith(b"\x89PNG")
        assert f in files
    assert "<script>" not in text and "&lt;script&gt;" in text
    assert "**Verdict: FAIL**" in text
    # table cells: pipes escaped so the row keeps its 5 columns
    row = next(line for line in text.splitlines() if "user.evil" in line)
    assert len(re.findall(r"(?<!\\)\|", row)) == 6


def test_md_escape_keeps_table_cells_intact() -> None:
    assert md_escape("a|b\nc") == "a\\|b c"
    assert md_escape("<x>") == "&lt;x&gt;"


def test_report_cli_from_json_and_from_trace(case: tuple, tmp_path: Path) -> None:
    result, tr = case
    tr.save(tmp_path / "res.trace.npz")
    d = result.to_dict()
    d["meta"]["trace"] = "res.trace.npz"
    write_json(tmp_path / "res.json", d)
    loaded, trace = load_result(tmp_path / "res.json")
    assert loaded is not None and loaded["verdict"] == "fail" and trace is not None
    np.testing.assert_array_equal(trace.psi, tr.psi)
    assert main(["report", str(tmp_path / "res.json"), "--html", str(tmp_path / "a.html")]) == 0
    assert 'id="fig-psi"' in (tmp_path / "a.html").read_text()
    # a bare trace: trace figures, no verdict; default output name beside the input
    assert main(["report", str(tmp_path / "res.trace.npz")]) == 0
    html = (tmp_path / "res.trace.html").read_text()
    assert "NO VERDICT" in html and 'id="fig-paths"' in html and 'id="checks"' not in html


def test_report_cli_bad_input_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path / "missing.json")]) == 2
    (tmp_path / "x.json").write_text(json.dumps({"hello": 1}))
    assert main(["report", str(tmp_path / "x.json")]) == 2
    (tmp_path / "y.json").write_text("{not json")
    assert main(["report", str(tmp_path / "y.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("hyswarm: error: result") for line in err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json", "y.json"]


def test_mode_intervals() -> None:
    t = np.arange(8.0)
    mode = np.zeros((8, 3), dtype=np.int8)
    mode[2:4, 0] = 1
    mode[3, 1] = 2
    mode[6:, 2] = 1
    assert mode_intervals(t, mode) == [(2.0, 3.0, 2), (6.0, 7.0, 1)]
    assert mode_intervals(t, np.zeros((8, 3))) == []
