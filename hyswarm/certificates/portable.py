"""``validate --rigorous`` and ``validate --certificates DIR``: proofs only, written to files.

:func:`rigorous` turns every certificate pass whose evidence is not ``exact`` or
``interval`` into ``inconclusive``; :func:`write_certificates` writes one portable file
(:mod:`hyswarm.rigorous.certificate`) per proved certificate, re-checkable with
``hyswarm verify-certificate FILE``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..rigorous.certificate import FORMAT, config_sha256, dump
from ..verdict import PROOF_EVIDENCE, Check

__all__ = ["certificate_payloads", "rigorous", "write_certificates"]


def rigorous(checks: Iterable[Check], certificate_ids: Sequence[str]) -> list[Check]:
    """Certificate passes (ids in ``certificate_ids``) without exact/interval evidence -> inconclusive."""
    ids = set(certificate_ids)
    out = []
    for c in checks:
        if c.id in ids and c.status == "pass" and c.evidence not in PROOF_EVIDENCE:
            c = replace(
                c,
                status="inconclusive",
                detail=f"--rigorous: the pass rests on {c.evidence} evidence, not a proof; "
                + c.detail,
            )
        out.append(c)
    return out


def certificate_payloads(check: Check) -> list[dict[str, Any]]:
    """The portable certificate payloads a proved check carries (``data.certificate(s)``)."""
    if not check.is_proof:
        return []
    one = check.data.get("certificate")
    many = check.data.get("certificates") or []
    return [p for p in ([one] if one else []) + list(many) if isinstance(p, dict)]


def _gains(config: Any) -> dict[str, Any]:
    g = config.gains
    return {k: np.asarray(getattr(g, k)).tolist() for k in ("B", "Delta", "Gamma")} | {
        "nu": float(g.nu)
    }


def write_certificates(checks: Iterable[Check], config: Any, directory: str | Path) -> list[Path]:
    """Write one JSON file per proved certificate into ``directory``; returns the paths."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    cfg = {
        "name": getattr(config, "name", None),
        "source": str(getattr(config, "source", "")),
        "sha256": config_sha256(getattr(config, "raw", None)),
        "gains": _gains(config),
    }
    paths = []
    for c in checks:
        for k, payload in enumerate(certificate_payloads(c)):
            safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", c.id).strip("_")
            name = f"{safe}.json" if k == 0 else f"{safe}.{k}.json"
            cert = {"format": FORMAT, "check": c.id, "evidence": c.evidence, "config": cfg,
                    **payload}  # fmt: skip
            p = d / name
            dump(cert, p)
            paths.append(p)
    return paths
