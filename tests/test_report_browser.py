"""Open the HTML report in headless Chromium: no console errors, every figure loads, screenshot.

Chromium is driven through the DevTools protocol over ``--remote-debugging-pipe``
(file descriptors 3 and 4, NUL-terminated JSON): python stdlib only.  ``bash .ci/run``
installs Chromium from the system packages.  Set ``HYSWARM_SCREENSHOT_DIR`` to keep the
screenshot.
"""

from __future__ import annotations

import base64
import copy
import json
import os
import select
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

from hyswarm.config import config_from_dict
from hyswarm.report import write_report
from hyswarm.simulate import simulate
from hyswarm.trace import trace_checks
from hyswarm.validate import Settings, report_meta
from hyswarm.validate.checks import initial_laplacian, structural_checks
from hyswarm.verdict import Check, Result

from .test_report import EVIL, FIGURES, RAW

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or "/usr/bin/chromium"
TIMEOUT_S = 60.0


class DevTools:
    """A minimal DevTools-protocol client over Chromium's debugging pipe."""

    def __init__(self, profile: Path) -> None:
        r_in, self._w = os.pipe()  # we write commands -> chromium's fd 3
        self._r, w_out = os.pipe()  # chromium's fd 4 -> we read

        def _fds() -> None:
            os.dup2(r_in, 3)
            os.dup2(w_out, 4)

        self.proc = subprocess.Popen(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", "--disable-extensions", "--mute-audio",
             f"--user-data-dir={profile}", "--remote-debugging-pipe", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            preexec_fn=_fds, pass_fds=(3, 4),
        )  # fmt: skip
        os.close(r_in)
        os.close(w_out)
        self._buf = b""
        self._id = 0
        self.events: list[dict[str, Any]] = []

    def _read_message(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from chromium")
            ready, _, _ = select.select([self._r], [], [], left)
            if ready:
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    raise RuntimeError("chromium closed the debugging pipe")
                self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return dict(json.loads(msg))

    def call(self, method: str, session: str | None = None, **params: Any) -> dict[str, Any]:
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + TIMEOUT_S
        while True:
            m = self._read_message(deadline)
            if m.get("id") == self._id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return dict(m.get("result", {}))
            self.events.append(m)

    def wait_event(self, name: str) -> dict[str, Any]:
        for m in self.events:
            if m.get("method") == name:
                return m
        deadline = time.monotonic() + TIMEOUT_S
        while True:
            m = self._read_message(deadline)
            self.events.append(m)
            if m.get("method") == name:
                return m

    def close(self) -> None:
        try:
            self.call("Browser.close")
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._w)
        os.close(self._r)


def _console_errors(events: list[dict[str, Any]]) -> list[str]:
    out = []
    for m in events:
        meth, p = m.get("method"), m.get("params", {})
        if meth == "Runtime.exceptionThrown":
            out.append(json.dumps(p.get("exceptionDetails", {}))[:300])
        elif meth == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append(json.dumps(p.get("args", []))[:300])
        elif meth == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            out.append(str(p["entry"].get("text", ""))[:300])
    return out


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cfg = config_from_dict(copy.deepcopy(RAW))
    tr = simulate(cfg, check_halving=False)
    checks = structural_checks(cfg) + list(trace_checks(tr, cfg))
    checks.append(Check("user.evil", EVIL, "fail", -1.0, EVIL, {}))
    meta = report_meta(cfg, Settings(), initial_laplacian(cfg))
    out = tmp_path_factory.mktemp("browser") / "report.html"
    write_report(Result(tuple(checks), meta), tr, html=out)
    return out


def test_report_renders_in_headless_chromium(report: Path, tmp_path: Path) -> None:
    assert Path(CHROMIUM).exists(), "headless Chromium is required: `bash .ci/run` installs it"
    dt = DevTools(tmp_path / "profile")
    try:
        target = dt.call("Target.createTarget", url="about:blank")["targetId"]
        sid = dt.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for dom in ("Runtime.enable", "Log.enable", "Page.enable"):
            dt.call(dom, sid)
        dt.call("Emulation.setDeviceMetricsOverride", sid, width=1280, height=900,
                deviceScaleFactor=1, mobile=False)  # fmt: skip
        dt.call("Page.navigate", sid, url=report.as_uri())
        dt.wait_event("Page.loadEventFired")
        probe = (
            "JSON.stringify({n: document.images.length, "
            "loaded: Array.from(document.images).filter(i => i.complete && i.naturalWidth > 0)"
            ".length, verdict: document.getElementById('verdict').textContent, "
            "scripts: document.scripts.length, "
            "title: document.title, rows: document.querySelectorAll('#checks tbody tr').length, "
            "statuses: Array.from(document.querySelectorAll('#checks tbody tr'))"
            ".map(r => r.dataset.status), "
            "advice: document.querySelectorAll('#advice li').length, "
            "body: document.querySelector('h1').getBoundingClientRect().width, "
            "widths: Array.from(document.images).map(i => i.getBoundingClientRect().width), "
            "natural: Array.from(document.images).map(i => i.naturalWidth), "
            "external: Array.from(document.querySelectorAll('[src],[href]'))"
            ".map(e => e.getAttribute('src') || e.getAttribute('href'))"
            ".filter(u => !u.startsWith('data:') && !u.startsWith('#')).length})"
        )
        res = dt.call("Runtime.evaluate", sid, expression=probe, returnByValue=True)
        info = json.loads(res["result"]["value"])
        metrics = dt.call("Page.getLayoutMetrics", sid)
        size = metrics.get("cssContentSize") or metrics["contentSize"]
        shot = dt.call("Page.captureScreenshot", sid, format="png", captureBeyondViewport=True,
                       clip={"x": 0, "y": 0, "width": size["width"],
                             "height": min(size["height"], 6000), "scale": 1})  # fmt: skip
        time.sleep(0.2)  # let late console messages arrive
        dt.call("Runtime.evaluate", sid, expression="1", returnByValue=True)
    finally:
        dt.close()
    png = base64.b64decode(shot["data"])
    dest = tmp_path / "report.png"
    dest.write_bytes(png)
    if os.environ.get("HYSWARM_SCREENSHOT_DIR"):
        Path(os.environ["HYSWARM_SCREENSHOT_DIR"]).mkdir(parents=True, exist_ok=True)
        shutil.copy(dest, Path(os.environ["HYSWARM_SCREENSHOT_DIR"]) / "report.png")
    assert _console_errors(dt.events) == []
    assert info["n"] == len(FIGURES)  # every figure, margins included
    assert info["loaded"] == info["n"]
    assert info["verdict"] == "FAIL" and info["scripts"] == 0
    assert "<script>" in info["title"]  # the escaped name renders as text
    assert info["rows"] >= 10
    # the first failing check is shown before the first passing one, and every failure
    # before every pass
    st = info["statuses"]
    assert "fail" in st and "pass" in st and st.index("fail") < st.index("pass")
    assert max(i for i, s in enumerate(st) if s == "fail") < min(
        i for i, s in enumerate(st) if s == "pass"
    )
    assert info["advice"] == sum(s in ("fail", "inconclusive") for s in st)
    # full-width figures: each image spans the text column (h1 width) and is not upscaled much
    assert all(w >= 0.98 * info["body"] for w in info["widths"]), info["widths"]
    assert all(n >= 0.9 * info["body"] for n in info["natural"]), info["natural"]
    assert info["external"] == 0
    assert png.startswith(b"\x89PNG") and len(png) > 50_000


def test_make_reports_redraws_and_screenshots(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`python sims/make_reports.py --redraw` redraws from JSON and screenshots both reports."""
    import importlib.util

    from hyswarm._io import write_json

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("make_reports", root / "sims" / "make_reports.py")
    assert spec is not None and spec.loader is not None
    mr = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mr)
    cfg = config_from_dict(copy.deepcopy(RAW))
    tr = simulate(cfg, check_halving=False)
    meta = report_meta(cfg, Settings(), initial_laplacian(cfg))
    tr.save(tmp_path / "t.trace.npz")
    good = Result((Check("a", "fine", "pass", 1.0, "ok", {}, "exact"),), dict(meta))
    bad = Result(tuple(trace_checks(tr, cfg)) + (Check("b", "bad", "fail", -1.0, "no"),),
                 dict(meta))  # fmt: skip
    for name, res in ((mr.SCREENSHOTS["report_failing"], bad),
                      (mr.SCREENSHOTS["report_passing"], good)):  # fmt: skip
        d = res.to_dict()
        d["meta"]["trace"] = "t.trace.npz"
        write_json(tmp_path / f"{name}.json", d)
    monkeypatch.chdir(tmp_path)
    assert mr.main(["--redraw", "--out", str(tmp_path), *mr.SCREENSHOTS.values()]) == 0
    for stem, name in mr.SCREENSHOTS.items():
        html = (tmp_path / f"{name}.html").read_text()
        assert ('id="verdict">FAIL<' in html) == (stem == "report_failing")
        png = (tmp_path / "screenshots" / f"{stem}.png").read_bytes()
        assert png.startswith(b"\x89PNG") and len(png) > 20_000
        width = int.from_bytes(png[16:20], "big")
        assert width == mr.SHOT_SIZE[0]
