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
FIGURES = {"xi", "psi", "shape", "distance", "paths", "spectrum", "poles", "margins"}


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
    # verdict, advice box, gain set, check table, figures: in that order
    order = ['id="verdict"', 'id="summary"', 'id="advice"', 'id="gains"', 'id="checks"', "<figure"]
    pos = [html.index(k) for k in order]
    assert pos == sorted(pos)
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
    # table cells: pipes escaped so the row keeps its 6 columns
    row = next(line for line in text.splitlines() if line.startswith("| ") and "user.evil" in line)
    assert len(re.findall(r"(?<!\\)\|", row)) == 7
    assert text.index("## What failed and what to change") < text.index("## Gain set under test")
    assert text.index("## Gain set under test") < text.index("## Checks")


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


def _statuses_in_table(html: str, table: str = "checks") -> list[str]:
    body = html[html.index(f'<table id="{table}">') :]
    body = body[: body.index("</table>")]
    return re.findall(r'<tr class="r-[a-z]+" data-status="([a-z]+)"', body)


def test_advice_links_to_its_check_row(written: tuple) -> None:
    html = written[0].read_text()
    box = html[html.index('id="advice"') : html.index("</section>")]
    links = re.findall(r'<a href="#([^"]+)">', box)
    assert links and all(html.count(f'id="{a}"') == 1 for a in links)
    assert all(html.index(f'id="{a}"') > html.index('<table id="checks">') for a in links)


def test_failures_come_first(written: tuple, case: tuple) -> None:
    """The evil check fails but is appended after passing ones: the table must lift it."""
    result, _ = case
    assert [c.status for c in result.checks].index("fail") > [
        c.status for c in result.checks
    ].index("pass")
    st = _statuses_in_table(written[0].read_text())
    assert st.index("fail") < st.index("pass")
    order = {"fail": 0, "inconclusive": 1, "pass": 2, "info": 3}
    assert [order[s] for s in st] == sorted(order[s] for s in st)
    assert len(st) == len(result.checks)


def test_summary_evidence_advice_and_gains(written: tuple, case: tuple) -> None:
    result, _ = case
    html = written[0].read_text()
    summary = re.search(r'<p class="summary" id="summary">([^<]*)</p>', html)
    assert summary is not None and summary.group(1) == result.summary_line()
    # evidence column: every row shows its check's evidence
    rows = re.findall(r'data-status="[a-z]+"(?: id="[^"]+")?><td class="s-[a-z]+">[a-z]+</td>'
                      r'<td class="evidence">([a-z-]+)</td><td><code>([^<]+)</code>', html)  # fmt: skip
    ev = {c.id: c.evidence for c in result.checks}
    assert len(rows) >= len(result.checks) and all(ev[i] == e for e, i in rows if i in ev)
    # one advice entry per check that did not pass, failures first
    box = html[html.index('id="advice"') : html.index("</section>")]
    listed = re.findall(r'<li data-check="([^"]+)">', box)
    bad = [c for c in result.checks if c.status in ("fail", "inconclusive")]
    assert sorted(listed) == sorted(html_escape(c.id) for c in bad)
    assert "change: " in box
    gains = html[html.index('id="gains"') :]
    gains = gains[: gains.index("</table>")]
    for key, value in (("gains.B", "2"), ("gains.Gamma", "2"), ("sim.max_step", "0.01"),
                       ("avoidance.k_brake", "0.5"), ("estimator.kind", "'pi', gamma = 0")):  # fmt: skip
        assert re.search(rf"<code>{re.escape(key)}</code></td><td>[^<]*</td><td><code>"
                         rf"{re.escape(html_escape(value))}</code>", gains), key  # fmt: skip


def html_escape(s: str) -> str:
    import html as _h

    return _h.escape(s, quote=True)


def test_passing_report_says_nothing_to_change(tmp_path: Path) -> None:
    ok = Result((Check("a", "fine", "pass", 1.0, "ok", {}, "exact"),))
    write_report(ok, None, html=tmp_path / "ok.html")
    html = (tmp_path / "ok.html").read_text()
    assert "Nothing: every check passed." in html and "<li data-check" not in html
    assert "1 pass (1 proofs)" in html


def test_report_of_a_simulate_trace_shows_its_checks(tmp_path: Path) -> None:
    """`hyswarm simulate --out` stores its checks; `hyswarm report TRACE.npz` shows them."""
    toml = tmp_path / "s.toml"
    toml.write_text(
        'name = "tiny"\n[swarm]\nn = 3\ninitial = { kind = "explicit", positions = '
        "[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]] }\n"
        '[network]\ntopology = "complete"\n[estimator]\nkind = "pi"\n'
        "[gains]\nB = 2.0\nDelta = 0.0\nGamma = 2.0\nnu = 1.0\n"
        "[reference]\nwaypoints = [{ t = 0.0, mu = [0.5, 0.5], a1 = 0.2, a2 = 0.2, theta = 0.0 }]\n"
        "[sim]\nt_end = 1.0\nmax_step = 0.01\n"
    )
    out = tmp_path / "t.npz"
    assert main(["simulate", str(toml), "--out", str(out), "--no-progress"]) in (0, 1, 3)
    assert main(["report", str(out), "--html", str(tmp_path / "t.html")]) == 0
    html = (tmp_path / "t.html").read_text()
    assert "NO VERDICT" not in html
    from hyswarm.config import load_config
    from hyswarm.trace import Trace

    expect = trace_checks(Trace.load(out), load_config(toml))  # what simulate computed
    table = html[html.index('<table id="checks">') :]
    ids = re.findall(r'<td class="evidence">[a-z-]+</td><td><code>([^<]+)</code>', table)
    assert sorted(ids) == sorted(c.id for c in expect) and len(ids) >= 7
    assert _statuses_in_table(html).count("pass") == sum(c.status == "pass" for c in expect)
    assert 'id="gains"' in html and "<code>gains.Gamma</code>" in html


def test_requirements_read_from_check_data() -> None:
    from hyswarm.report.figures import requirements

    checks = [
        {"id": "sim.collision", "status": "fail",
         "data": {"distance": 0.01, "t": 3.5, "first_contact_t": 3.4, "who": [0, 1]}},
        {"id": "sim.clearance", "status": "fail", "data": {"collision_times": [1.0, 2.0]}},
        {"id": "sim.psi-decrease", "status": "fail", "data": {"interval": [2.0, 2.5], "rise": 0.4}},
        {"id": "sim.target", "status": "fail",
         "data": {"tolerances": {"centre_m": 0.1, "axes_rel": 0.05, "theta_rad": 0.2}}},
    ]  # fmt: skip
    r = requirements(checks, {"safety_radius": 0.05})
    assert r == {"safety_radius": 0.05, "collision_times": [3.4, 3.5], "collision_min": (3.5, 0.01),
                 "clearance_times": [1.0, 2.0],
                 "psi_interval": (2.0, 2.5), "psi_rise": 0.4, "centre_tol": 0.1,
                 "axes_rtol": 0.05, "theta_tol": 0.2}  # fmt: skip
    # a passing Psi check draws no failing interval, a passing collision check no collision
    # time (its "t" is the closest approach); missing or odd keys draw nothing
    checks[2]["status"] = "pass"
    checks[0]["status"] = "pass"
    assert "collision_times" not in requirements(checks, {})
    assert requirements(checks, {})["collision_min"] == (3.5, 0.01)
    odd = [{"id": "sim.collision", "data": {"t_min": "soon"}}, {"id": "sim.target", "data": 3}]
    assert "psi_interval" not in requirements(checks, {})
    assert requirements(odd, {}) == {}


def test_margins_split_by_unit_and_keep_zero() -> None:
    from hyswarm.report.figures import fig_margins, margin_groups, margin_unit

    checks = [
        {"id": "gains.Delta", "status": "pass", "margin": 0.0},
        {"id": "sim.collision", "status": "fail", "margin": -0.02},
        {"id": "deploy.sample_period", "status": "pass", "margin": 0.004},
        {"id": "sim.final-xi", "status": "pass", "margin": None},
        {"id": "avoidance.gains", "status": "pass", "margin": 0.75},  # mixed units: not drawn
    ]
    g = margin_groups(checks)
    assert {u: [c["id"] for c in rows] for u, rows in g.items()} == {
        "m": ["sim.collision"], "s": ["deploy.sample_period"], "eig": ["gains.Delta"]
    }  # fmt: skip
    assert margin_unit({"id": "x", "data": {"margin_unit": "s"}}) == "s"
    assert margin_unit({"id": "avoidance.gains"}) is None
    fig = fig_margins(checks)
    assert fig is not None and fig[2].startswith(b"\x89PNG")
    assert fig_margins([checks[-1]]) is None


def test_figures_survive_odd_check_data(case: tuple) -> None:
    from hyswarm.report.figures import render_all

    _, tr = case
    odd = [
        {"id": "sim.psi-decrease", "status": "fail", "margin": "x", "data": {"interval": [1]}},
        {"id": "sim.collision", "status": "fail", "margin": None, "data": {"times": [None, "a"]}},
        {"id": "sim.target", "status": "fail", "data": {"tol": {"theta": "wide"}}},
    ]
    figs = render_all(trace=tr, checks=odd, meta={"obstacles": [], "safety_radius": None})
    assert {f[0] for f in figs} == {"psi", "distance", "shape", "xi", "paths"}
