"""Regenerate the example reports under reports/: ``python sims/make_reports.py [--quick] [NAME ...]``.

For every scenario below this runs ``hyswarm validate SCENARIO --json reports/NAME.json
--report reports/NAME.html --markdown reports/NAME.md`` (the trace is saved beside the
JSON as ``reports/NAME.trace.npz``) and prints the verdict and the wall time.  A verdict
of ``fail`` is a finding, not an error of this script: it exits 0 once every report is
written.  Then it screenshots a failing and a passing report in headless Chromium
(``reports/screenshots/report_failing.png`` and ``report_passing.png``, the first
1280 x 2400 CSS pixels of the page).

``--redraw`` skips the validation and redraws the HTML and Markdown from the JSON and
trace already in reports/ (what ``hyswarm report reports/NAME.json`` does), for a change
of the report's layout only.  ``--no-screenshots`` skips Chromium.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {  # paths relative to the repository root (the script runs from there)
    "paper_fig4_7": Path("sims/paper_fig4_7.toml"),
    "paper_fig4_7_certified": Path("sims/paper_fig4_7_certified.toml"),
    "formation_pass": Path("sims/formation_pass.toml"),
    "paper_fig1_2": Path("sims/paper_fig1_2.toml"),
    "deployment": Path("sims/examples/deployment.toml"),
}
SCREENSHOTS = {"report_failing": "paper_fig4_7", "report_passing": "formation_pass"}
"""Screenshot file stem -> the scenario whose HTML report it shows."""
SHOT_SIZE = (1280, 2400)


def screenshot(html: Path, png: Path, size: tuple[int, int] = SHOT_SIZE) -> bool:
    """Headless-Chromium screenshot of the top of ``html``; False when Chromium is missing."""
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        print(f"   (no chromium: {png} not written)", flush=True)
        return False
    png.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
             "--no-first-run", "--disable-extensions", f"--user-data-dir={profile}",
             f"--window-size={size[0]},{size[1]}", f"--screenshot={png.resolve()}",
             html.resolve().as_uri()],
            check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120,
        )  # fmt: skip
    return png.exists()


def redraw(name: str, out: Path) -> str:
    """Redraw ``out/NAME.html`` and ``.md`` from ``out/NAME.json`` and its trace."""
    from hyswarm.report import load_result, write_report

    result, trace = load_result(out / f"{name}.json")
    write_report(result, trace, html=out / f"{name}.html", markdown=out / f"{name}.md")
    return str((result or {}).get("verdict"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help=f"subset of {sorted(SCENARIOS)}")
    ap.add_argument("--quick", action="store_true", help="hyswarm validate --quick")
    ap.add_argument("--out", default="reports", help="output folder (relative to the repository)")
    ap.add_argument("--redraw", action="store_true", help="redraw from the JSON, do not validate")
    ap.add_argument("--no-screenshots", action="store_true", help="do not run Chromium")
    args = ap.parse_args(argv)
    os.chdir(ROOT)  # file names in the reports stay relative to the repository
    from hyswarm.validate import cli_main

    names = args.names or [n for n, p in SCENARIOS.items() if p.exists()]
    out = Path(args.out)
    for name in names:
        if name not in SCENARIOS:
            ap.error(f"unknown scenario {name!r}; expected one of {sorted(SCENARIOS)}")
        t0 = time.perf_counter()
        if args.redraw:
            verdict = redraw(name, out)
        else:
            code = cli_main(
                SimpleNamespace(
                    config=str(SCENARIOS[name]),
                    json=str(out / f"{name}.json"),
                    report=str(out / f"{name}.html"),
                    markdown=str(out / f"{name}.md"),
                    quick=args.quick,
                )
            )
            verdict = {0: "pass", 1: "fail", 3: "inconclusive"}.get(code, f"exit {code}")
        print(f"== {name}: {verdict} ({time.perf_counter() - t0:.1f} s)", flush=True)
    if not args.no_screenshots:
        for stem, name in SCREENSHOTS.items():
            html = out / f"{name}.html"
            if html.exists() and screenshot(html, out / "screenshots" / f"{stem}.png"):
                print(f"== screenshot of {html}: {out / 'screenshots' / (stem + '.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
