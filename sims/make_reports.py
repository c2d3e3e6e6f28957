"""Regenerate the example reports under reports/: ``python sims/make_reports.py [--quick] [NAME ...]``.

For every scenario below this runs ``hyswarm validate SCENARIO --json reports/NAME.json
--report reports/NAME.html --markdown reports/NAME.md`` (the trace is saved beside the
JSON as ``reports/NAME.trace.npz``) and prints the verdict and the wall time.  A verdict
of ``fail`` is a finding, not an error of this script: it exits 0 once every report is
written.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {  # paths relative to the repository root (the script runs from there)
    "paper_fig4_7": Path("sims/paper_fig4_7.toml"),
    "paper_fig4_7_certified": Path("sims/paper_fig4_7_certified.toml"),
    "formation_pass": Path("sims/formation_pass.toml"),
    "paper_fig1_2": Path("sims/paper_fig1_2.toml"),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help=f"subset of {sorted(SCENARIOS)}")
    ap.add_argument("--quick", action="store_true", help="hyswarm validate --quick")
    ap.add_argument("--out", default="reports", help="output folder (relative to the repository)")
    args = ap.parse_args(argv)
    os.chdir(ROOT)  # file names in the reports stay relative to the repository
    from hyswarm.validate import cli_main

    names = args.names or [n for n, p in SCENARIOS.items() if p.exists()]
    out = Path(args.out)
    for name in names:
        if name not in SCENARIOS:
            ap.error(f"unknown scenario {name!r}; expected one of {sorted(SCENARIOS)}")
        t0 = time.perf_counter()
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
