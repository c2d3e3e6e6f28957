"""Section 4 and (17) - consensus estimators: transfer functions, stability, steady errors.

Runs the proof obligations of section4 of the hyswarm audit (`hyswarm prove --only section4`), prints
each claim with its derivation steps and verdict, and writes the certificate
`section4_consensus.json` + `section4_consensus.tex` into `--out` (default `proofs/certificates/`).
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

TITLE = "Section 4 and (17) - consensus estimators: transfer functions, stability, steady errors"

if __name__ == "__main__":
    raise SystemExit(
        proof_script_main("section4", "section4_consensus", TITLE, HERE / "certificates")
    )
