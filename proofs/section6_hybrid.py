"""Section 6 - gyroscopic avoidance and the common Lyapunov function (20)-(24).

Runs the proof obligations of section6 of the hyswarm audit (`hyswarm prove --only section6`), prints
each claim with its derivation steps and verdict, and writes the certificate
`section6_hybrid.json` + `section6_hybrid.tex` into `--out` (default `proofs/certificates/`).
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
try:
    import hyswarm  # noqa: F401
except ImportError:  # running from a checkout without `pip install -e .`
    sys.path.insert(0, str(HERE.parent))

from hyswarm.symbolic.audit import proof_script_main  # noqa: E402

TITLE = "Section 6 - gyroscopic avoidance and the common Lyapunov function (20)-(24)"

if __name__ == "__main__":
    raise SystemExit(proof_script_main("section6", "section6_hybrid", TITLE, HERE / "certificates"))
