"""Section 3 - moment statistics: orientation (6), spanning rectangle (8), identities (9)-(12).

Runs the proof obligations of section3 of the hyswarm audit (`hyswarm prove --only section3`), prints
each claim with its derivation steps and verdict, and writes the certificate
`section3_moments.json` + `section3_moments.tex` into `--out` (default `proofs/certificates/`).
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

TITLE = (
    "Section 3 - moment statistics: orientation (6), spanning rectangle (8), identities (9)-(12)"
)

if __name__ == "__main__":
    raise SystemExit(
        proof_script_main("section3", "section3_moments", TITLE, HERE / "certificates")
    )
