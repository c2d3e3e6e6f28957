"""Section 5 - control law (16) and the decrease claim (19) for Psi (18).

Runs the proof obligations of section5 of the hyswarm audit (`hyswarm prove --only section5`), prints
each claim with its derivation steps and verdict, and writes the certificate
`section5_lyapunov.json` + `section5_lyapunov.tex` into `--out` (default `proofs/certificates/`).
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

TITLE = "Section 5 - control law (16) and the decrease claim (19) for Psi (18)"

if __name__ == "__main__":
    raise SystemExit(
        proof_script_main("section5", "section5_lyapunov", TITLE, HERE / "certificates")
    )
