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
    out = {k: np.asarray(getattr(g, k)).tolist() for k in ("B", "Delta", "Gamma")} | {
        "nu": float(g.nu)
    }
    if getattr(g, "P_is_gamma", False):
        out["P"] = "Gamma"
    elif getattr(g, "P", None) is not None:
        out["P"] = np.asarray(g.P).tolist()
    return out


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
    radius_n = int(config.n) if config.network.topology == "radius" else None
    for c in checks:
        for k, payload in enumerate(certificate_payloads(c)):
            payload = _with_fiedler_premise(payload, radius_n)
            safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", c.id).strip("_")
            name = f"{safe}.json" if k == 0 else f"{safe}.{k}.json"
            cert = {"format": FORMAT, "check": c.id, "evidence": c.evidence, "config": cfg,
                    **payload}  # fmt: skip
            p = d / name
            dump(cert, p)
            paths.append(p)
    return paths


def _with_fiedler_premise(payload: dict[str, Any], radius_n: int | None) -> dict[str, Any]:
    """A radius network's λ2 premise, written so the verifier re-checks it without the config:
    ``data.lam2_premise = {"fiedler_n": n}`` when ``lam2_lower`` is at most Fiedler's bound
    (:func:`hyswarm.rigorous.bounds.path_lambda2_lower`), the bound the claim rests on."""
    from fractions import Fraction

    from ..rigorous.bounds import path_lambda2_lower

    d = payload.get("data")
    if radius_n is None or payload.get("kind") not in ("psi_decrease", "estimator_modes"):
        return payload
    if not isinstance(d, dict) or Fraction(str(d.get("lam2_lower"))) > path_lambda2_lower(radius_n):
        return payload
    return {**payload, "data": {**d, "lam2_premise": {"fiedler_n": radius_n}}}


def check_bound(cert: dict[str, Any], config_path: str | Path) -> None:
    """The certificate's data are the numbers of the config at ``config_path``.

    The SHA-256 in the file is written by whoever wrote the file; it binds nothing by itself.
    So the subject of each claim is recomputed from the config (as ``validate`` builds it) and
    compared exactly: Γ, ν and every Δ_i (``psi_decrease``), the initial graph's Laplacian
    (``lambda2``, ``lambda_max``), the waypoint's moments (``covariance``), the estimator's
    kind, α and γ (``estimator_modes``), the avoidance loops' vertex systems (``lyapunov``).  Raises :class:`CertificateError` naming the entry.
    """
    from .. import load_config
    from ..errors import ConfigError
    from ..rigorous.certificate import CertificateError, CertificateReadError
    from ..rigorous.exact import decimal_fraction, fraction, matrix
    from . import _initial_laplacian
    from .spectral import integer_laplacian

    try:
        cfg = load_config(config_path)
    except ConfigError as exc:
        raise CertificateReadError(f"config {str(config_path)!r}: {exc}") from exc
    kind, d = cert.get("kind"), cert.get("data")
    if not isinstance(d, dict):
        return  # malformed: verify() rejects it ("data: missing")

    def q(x: Any) -> Any:
        try:
            return fraction(x)
        except (TypeError, ValueError, ZeroDivisionError):
            return None

    def qm(a: Any) -> Any:
        try:
            return [[fraction(x) for x in r] for r in a]
        except (TypeError, ValueError, ZeroDivisionError):
            return None

    if kind in ("psi_decrease", "estimator_modes"):
        prem = d.get("lam2_premise")
        if prem is not None and (cfg.network.topology != "radius"
                                 or not isinstance(prem, dict)
                                 or prem.get("fiedler_n") != int(cfg.swarm.n)):  # fmt: skip
            raise CertificateError(
                f"data.lam2_premise: {prem!r} is not Fiedler's bound for the "
                f"{cfg.network.topology} network of {cfg.swarm.n} agents of {config_path}"
            )
        _check_lam2_premise(cfg, q(d.get("lam2_lower")), config_path)
    if kind == "psi_decrease":
        g = cfg.gains
        if qm(d.get("Gamma")) != matrix(np.asarray(g.Gamma), decimal=True):
            raise CertificateError(f"data.Gamma: is not gains.Gamma of {config_path}")
        if q(d.get("nu")) != decimal_fraction(g.nu):
            raise CertificateError(f"data.nu: is not gains.nu of {config_path}")
        weighted = g.P is not None or g.P_is_gamma
        if (d.get("P") is not None) != weighted or (
            weighted and qm(d.get("P")) != matrix(np.asarray(g.psi_weight), decimal=True)
        ):
            raise CertificateError(f"data.P: is not the weight gains.P of Psi in {config_path}")
        have = [qm(m) for m in d.get("Delta") or []]
        for i, m in enumerate(np.asarray(g.Delta)):
            if matrix(m, decimal=True) not in have:
                raise CertificateError(
                    f"data.Delta: gains.Delta of agent {i} in {config_path} is not among them"
                )
    elif kind in ("lambda2", "lambda_max"):
        if qm(d.get("L")) != integer_laplacian(_initial_laplacian(cfg)):
            raise CertificateError(
                f"data.L: is not the Laplacian of the initial graph of {config_path}"
            )
    elif kind == "covariance":
        f = [q(x) for x in d.get("f") or []]
        wps = cfg.reference.waypoints
        m = re.search(r"\[(\d+)\]$", str(cert.get("check", "")))
        cand = [wps[int(m.group(1))]] if m and int(m.group(1)) < len(wps) else list(wps)
        if not any(f == [fraction(x) for x in np.asarray(w.f, dtype=float)] for w in cand):
            raise CertificateError(f"data.f: is not a waypoint's moments f* of {config_path}")
    elif kind == "lyapunov":
        from . import avoidance_families
        from .estimator_lmi import mode_matrix, universal_interval

        have_a = [qm(a) for a in d.get("A") or []]
        if str(cert.get("check", "")).startswith("avoidance."):
            fams = [s for *_, s, _ in avoidance_families(cfg)[1]] if cfg.avoidance else []
        else:  # the estimator's P (x) I switching certificate over [lam_lo, lam_hi]
            est = cfg.estimator
            k = est.kind if est.kind in ("pi", "dynamic", "ramp") else "pi"
            fams = [[mode_matrix(k, lam, alpha=est.alpha, gamma=est.gamma)
                     for lam in universal_interval(int(cfg.swarm.n))]]  # fmt: skip
        if not any(have_a == [matrix(np.asarray(a)) for a in systems] for systems in fams):
            raise CertificateError(
                f"data.A: is not a family of linearised N/TLB/TRB loops of {config_path}"
            )
    elif kind == "estimator_modes":
        est = cfg.estimator
        k = est.kind if est.kind in ("pi", "dynamic", "ramp") else "pi"
        if d.get("estimator") != k:
            raise CertificateError(f"data.estimator: is not estimator.kind of {config_path}")
        for key in ("alpha", "gamma"):
            if key in d and q(d[key]) != decimal_fraction(getattr(est, key)):
                raise CertificateError(f"data.{key}: is not estimator.{key} of {config_path}")


def _check_lam2_premise(cfg: Any, lam2: Any, config_path: str | Path) -> None:
    """The ``lam2_lower`` a claim is conditional on holds for the config's graph.

    Radius networks: at most the bound of every connected graph on n agents (what the
    claim uses, the graph changing as agents move).  Fixed integer graphs up to
    ``EXACT_INERTIA_MAX`` agents: inertia of ``L - lam2 I`` is (1, 0, n-1), exactly, by
    the verifier's own ``lambda2`` re-check.  Larger or weighted graphs: not re-checked
    here (their ``spectral.lambda2`` check carries interval evidence, no portable file).
    """
    from ..rigorous.bounds import path_lambda2_lower
    from ..rigorous.certificate import CertificateError, verify
    from . import _initial_laplacian
    from .spectral import EXACT_INERTIA_MAX, integer_laplacian

    if lam2 is None:
        raise CertificateError("data.lam2_lower: missing or not a rational")
    n = int(cfg.swarm.n)
    if cfg.network.topology == "radius":
        if lam2 > path_lambda2_lower(n):
            raise CertificateError(
                f"data.lam2_lower = {lam2}: above 2(1-cos(pi/n)), the lambda2 bound of every "
                f"connected graph on n = {n} agents (radius network of {config_path})"
            )
        return
    li = integer_laplacian(_initial_laplacian(cfg))
    if li is None or n > EXACT_INERTIA_MAX:
        return
    try:
        verify({"format": FORMAT, "kind": "lambda2",
                "data": {"L": [[str(x) for x in r] for r in li], "tau": str(lam2)}})  # fmt: skip
    except CertificateError as exc:
        raise CertificateError(
            f"data.lam2_lower = {lam2}: not a lambda2 lower bound of the graph of "
            f"{config_path} ({exc})"
        ) from exc
