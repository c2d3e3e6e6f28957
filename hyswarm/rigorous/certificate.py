r"""Portable certificates: small JSON files that ``hyswarm verify-certificate`` re-checks.

A certificate file holds what a claim rests on, in exact rationals written as strings
(``"3/4"``, ``"-12"``), plus what it proves about which configuration:

.. code-block:: json

   {"format": "hyswarm-certificate/1", "kind": "psi_decrease", "check": "gains.psi_decrease",
    "claim": "...", "config": {"name": ..., "sha256": ...}, "data": {...}}

Kinds and what the verifier recomputes (exact rational arithmetic only; this module and
:mod:`.exact` import nothing but the standard library, so no solver, numpy or LAPACK is
trusted):

``psi_decrease``
    Δ_i, Γ, ν, a λ2 lower bound and ε: rebuilds :math:`Q_i` (:func:`psi_matrix`), checks the
    stored :math:`L_iD_iL_i^T = Q_i` exactly and :math:`D_i \ge 0`.  The λ2 bound is a
    separate claim (its own certificate), or, with ``data.lam2_premise = {"fiedler_n": n}``
    (radius networks), re-checked here: ``lam2_lower`` at most Fiedler's bound
    :math:`2(1-\cos(\pi/n))` of every connected unit-weight graph on ``n`` nodes, computed in
    exact rationals (:func:`hyswarm.rigorous.bounds.path_lambda2_lower`, standard library).
``lambda2``
    an integer Laplacian and a rational τ: the inertia of :math:`L - \tau I` is
    (1, 0, n-1), hence :math:`\lambda_2(L) > \tau`.
``lambda_max``
    an integer Laplacian and τ: :math:`\tau I - L \succ 0`.
``covariance``
    a waypoint's moments :math:`f^*`: its covariance is PSD (:math:`\succ 0` if ``strict``).
``estimator_modes``
    estimator kind, α, γ and a λ2 lower bound (``lam2_premise`` as for ``psi_decrease``):
    every error mode :math:`\lambda \ge \lambda_2` is Hurwitz by its closed form (:math:`-\lambda`, :math:`-(\gamma+\lambda)`, or trace
    :math:`-2\alpha\kappa` and determinant :math:`\alpha^2\kappa`, :math:`\kappa = \lambda/(1+\lambda)`).
``lyapunov``
    :math:`P`, a positive diagonal :math:`D` and matrices :math:`A_k`, with
    :math:`\tilde A_k = D^{-1}A_kD`: :math:`P \succ 0` and
    :math:`-(\tilde A_k^TP + P\tilde A_k) - 2\rho\,\|P\|_1 I \succ 0` for the stated
    allowance ρ, which covers every :math:`A` with :math:`\|D^{-1}(A - A_k)D\|_2 \le \rho`
    (floating-point construction of :math:`A_k`); :math:`x^TD^{-1}PD^{-1}x` is then a
    common Lyapunov function of the original systems.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

from .bounds import path_lambda2_lower
from .exact import decimal_fraction, fraction, inertia, inertia_integer_scaled, ldl_psd

__all__ = [
    "FORMAT",
    "CertificateError",
    "CertificateReadError",
    "config_sha256",
    "dump",
    "factor_payload",
    "psi_matrix",
    "verify",
    "verify_file",
]

FORMAT = "hyswarm-certificate/1"
RMat = list[list[Fraction]]


class CertificateError(ValueError):
    """A certificate that does not verify (or cannot be read); the message says which entry."""


class CertificateReadError(CertificateError):
    """The file cannot be read or is not JSON (bad input: exit status 2)."""


def config_sha256(raw: Any) -> str:
    """SHA-256 of the configuration's parsed TOML, canonical JSON (sorted keys)."""
    text = json.dumps(raw, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _s(x: Fraction) -> str:
    return str(x)


def smat(a: Sequence[Sequence[Fraction]]) -> list[list[str]]:
    return [[_s(x) for x in row] for row in a]


MAX_DIGITS = 4096
"""Longest numerator or denominator a certificate entry may have (``dump`` writes ``str`` of a
Fraction, ``p/q``; an entry such as ``"1e999999999"`` would make the verifier build a
billion-digit integer, so exponent notation is refused)."""

_RATIONAL = re.compile(rf"[+-]?[0-9]{{1,{MAX_DIGITS}}}(/[0-9]{{1,{MAX_DIGITS}}})?")


def _q(x: Any, where: str) -> Fraction:
    if not isinstance(x, (str, int)) or isinstance(x, bool):
        raise CertificateError(f"{where}: expected a rational as a string, got {x!r}")
    if isinstance(x, str) and not _RATIONAL.fullmatch(x):
        shown = x if len(x) <= 40 else x[:37] + "..."
        raise CertificateError(
            f"{where}: expected a rational 'p' or 'p/q' of at most {MAX_DIGITS} digits, "
            f"got {shown!r}"
        )
    try:
        return fraction(x)
    except (ValueError, ZeroDivisionError) as exc:
        raise CertificateError(f"{where}: not a rational: {x!r}") from exc


def _qmat(a: Any, where: str, shape: tuple[int, int] | None = None) -> RMat:
    if not isinstance(a, list) or not all(isinstance(r, list) for r in a):
        raise CertificateError(f"{where}: expected a list of rows")
    out = [[_q(x, f"{where}[{i}][{j}]") for j, x in enumerate(r)] for i, r in enumerate(a)]
    if shape is not None and (len(out) != shape[0] or any(len(r) != shape[1] for r in out)):
        raise CertificateError(f"{where}: expected shape {shape}")
    return out


def psi_matrix_weighted(delta: RMat, gamma: RMat, P: RMat, lam2: Fraction, eta: Fraction) -> RMat:
    r""":math:`Q(P,\eta) = [[2\,\mathrm{sym}\Delta, -(P-\Gamma)^T], [-(P-\Gamma), 2\lambda_2P - \eta I]]`
    exactly: the condition for :math:`\Psi_P = V + \sum_i e_i^TPe_i` (lemma ``psi_P.decrease``,
    :mod:`hyswarm.symbolic.psi_weighted`); ``P = (1+nu)I``, ``eta = nu eps`` is :func:`psi_matrix`."""
    n = len(gamma)
    m = [[P[i][j] - gamma[i][j] for j in range(n)] for i in range(n)]
    q = [[Fraction(0)] * (2 * n) for _ in range(2 * n)]
    for i in range(n):
        for j in range(n):
            q[i][j] = delta[i][j] + delta[j][i]
            q[i][n + j] = -m[j][i]
            q[n + i][j] = -m[i][j]
            q[n + i][n + j] = 2 * lam2 * P[i][j] - eta * int(i == j)
    return q


def psi_matrix(delta: RMat, gamma: RMat, nu: Fraction, lam2: Fraction, eps: Fraction) -> RMat:
    r""":math:`Q = [[2\,\mathrm{sym}\Delta, -M^T], [-M, (2(1+\nu)\lambda_2 - \nu\epsilon)I]]`,
    :math:`M = (1+\nu)I - \Gamma`, exactly (the block of
    :func:`hyswarm.symbolic.conditions.psi_condition_matrix`; a test checks they agree)."""
    n = len(gamma)
    m = [[(1 + nu) * int(i == j) - gamma[i][j] for j in range(n)] for i in range(n)]
    c = 2 * (1 + nu) * lam2 - nu * eps
    q = [[Fraction(0)] * (2 * n) for _ in range(2 * n)]
    for i in range(n):
        for j in range(n):
            q[i][j] = delta[i][j] + delta[j][i]
            q[i][n + j] = -m[j][i]
            q[n + i][j] = -m[i][j]
        q[n + i][n + i] = c
    return q


def factor_payload(res: Any) -> dict[str, Any]:
    """The ``L`` (strictly lower part, rows) and ``D`` of an exact :class:`~.exact.LDL`."""
    n = len(res.D)
    return {
        "L": [[_s(res.L[i][j]) for j in range(i)] for i in range(n)],
        "D": [_s(d) for d in res.D],
    }


def _check_factor(a: RMat, fac: Any, where: str, *, strict: bool) -> None:
    """``a == L D L^T`` exactly with ``D >= 0`` (``> 0`` if ``strict``)."""
    n = len(a)
    if not isinstance(fac, dict) or "L" not in fac or "D" not in fac:
        raise CertificateError(f"{where}: missing factorisation L, D")
    d = [_q(x, f"{where}.D[{i}]") for i, x in enumerate(fac["D"])]
    rows = fac["L"]
    if len(d) != n or not isinstance(rows, list) or len(rows) != n:
        raise CertificateError(f"{where}: factor sizes do not match the {n}x{n} matrix")
    lo = [[_q(x, f"{where}.L[{i}][{j}]") for j, x in enumerate(r)] for i, r in enumerate(rows)]
    if any(len(lo[i]) != i for i in range(n)):
        raise CertificateError(f"{where}.L: row i must hold i entries (strictly lower part)")
    lm = [[lo[i][j] if j < i else Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    for i in range(n):
        if d[i] < 0 or (strict and d[i] == 0):
            raise CertificateError(f"{where}.D[{i}] = {d[i]} is not {'> 0' if strict else '>= 0'}")
    for i in range(n):
        for j in range(i + 1):
            s = sum((lm[i][k] * d[k] * lm[j][k] for k in range(j + 1)), Fraction(0))
            if s != a[i][j] or a[i][j] != a[j][i]:
                raise CertificateError(
                    f"{where}: (L D L^T)[{i}][{j}] = {s} but the matrix entry is {a[i][j]}"
                )


def _covariance(f: list[Fraction]) -> RMat:
    mx, my, m2x, mxy, m2y = f
    return [[m2x - mx * mx, mxy - mx * my], [mxy - mx * my, m2y - my * my]]


def _shifted(a: RMat, tau: Fraction, sign: int) -> RMat:
    n = len(a)
    return [[sign * a[i][j] - (sign * tau if i == j else 0) for j in range(n)] for i in range(n)]


def balance_exact(a: RMat, d: Sequence[Fraction]) -> RMat:
    """:math:`D^{-1}AD` exactly, ``D = diag(d)``."""
    n = len(a)
    return [[a[i][j] * d[j] / d[i] for j in range(n)] for i in range(n)]


def _lyapunov_matrix(p: RMat, a: RMat, rho: Fraction) -> RMat:
    n = len(p)
    pa = [[sum((p[i][k] * a[k][j] for k in range(n)), Fraction(0)) for j in range(n)]
          for i in range(n)]  # fmt: skip
    norm1 = sum((abs(x) for row in p for x in row), Fraction(0))  # >= ||P||_2
    return [[-(pa[i][j] + pa[j][i]) - (2 * rho * norm1 if i == j else 0) for j in range(n)]
            for i in range(n)]  # fmt: skip


def _match_gains(cert: dict[str, Any], deltas: list[RMat], gamma: RMat, nu: Fraction) -> None:
    """The certificate's Δ_i, Γ, ν are the config's gains (read as the decimals written)."""
    cfg = cert.get("config")
    g = cfg.get("gains") if isinstance(cfg, dict) else None
    if not isinstance(g, dict):
        raise CertificateError("config.gains: missing (what the certificate is about)")
    try:
        gq = [[decimal_fraction(x) for x in r] for r in g["Gamma"]]
        dcfg = [[[decimal_fraction(x) for x in r] for r in m] for m in g["Delta"]]
        nq = decimal_fraction(g["nu"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CertificateError(f"config.gains: unreadable ({exc})") from exc
    if gq != gamma:
        raise CertificateError("data.Gamma: differs from config.gains.Gamma")
    if nq != nu:
        raise CertificateError(f"data.nu = {nu}: differs from config.gains.nu = {nq}")
    _match_weight(cert, g, gq)
    for i, d in enumerate(dcfg):
        if d not in deltas:
            raise CertificateError(f"config.gains.Delta[{i}] is not among data.Delta")


def _match_weight(cert: dict[str, Any], g: dict[str, Any], gq: RMat) -> None:
    """``data.P`` (the weight of Ψ) is ``config.gains.P`` ("Gamma": Γ itself); neither present
    means the paper's (1+ν)I."""
    d = cert.get("data") or {}
    cp, dp = g.get("P"), d.get("P")
    if cp is None and dp is None:
        return
    if cp is None or dp is None:
        raise CertificateError("data.P: present in only one of data and config.gains")
    want = gq if cp == "Gamma" else None
    if want is None:
        try:
            want = [[decimal_fraction(x) for x in r] for r in cp]
        except (TypeError, ValueError) as exc:
            raise CertificateError(f"config.gains.P: unreadable ({exc})") from exc
    if _qmat(dp, "data.P", (5, 5)) != want:
        raise CertificateError("data.P: differs from config.gains.P")


def _lam2_premise(d: dict[str, Any], lam2: Fraction) -> str:
    """Re-check ``data.lam2_premise`` (Fiedler's bound on ``n`` nodes) against ``lam2``;
    returns what it adds to the statement ("" without a premise)."""
    prem = d.get("lam2_premise")
    if prem is None:
        return ""
    n = prem.get("fiedler_n") if isinstance(prem, dict) else None
    if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= 10**9:
        raise CertificateError("data.lam2_premise: expected {'fiedler_n': n}, 2 <= n <= 1e9")
    bound = path_lambda2_lower(n)
    if lam2 > bound:
        raise CertificateError(
            f"data.lam2_lower = {lam2}: above 2(1-cos(pi/n)) >= {bound} (n = {n}), Fiedler's "
            "lambda2 bound of every connected graph on n nodes that the premise claims"
        )
    return f" (lambda2 >= {lam2} for every connected unit-weight graph on {n} nodes: Fiedler, re-checked)"


def _verify_weighted(cert: dict[str, Any], d: dict[str, Any], gamma: RMat) -> str:
    """``psi_decrease`` with a weight P: Q_i(P, eta) >= 0 for every distinct Δ_i."""
    P = _qmat(d.get("P"), "data.P", (5, 5))
    if any(P[i][j] != P[j][i] for i in range(5) for j in range(i)):
        raise CertificateError("data.P: not symmetric")
    if not ldl_psd(P).definite:
        raise CertificateError("data.P: not positive definite (Psi_P would not be a Lyapunov function)")
    lam2, eta = (_q(d.get(k), f"data.{k}") for k in ("lam2_lower", "eta"))
    nu = _q(d.get("nu"), "data.nu")
    if not (lam2 > 0 and eta > 0):
        raise CertificateError("data: lam2_lower and eta must be > 0")
    deltas, facs = d.get("Delta"), d.get("factors")
    if not isinstance(deltas, list) or not isinstance(facs, list) or len(deltas) != len(facs):
        raise CertificateError("data: one factorisation per distinct Delta_i expected")
    premise = _lam2_premise(d, lam2)
    dq = [_qmat(dl, f"data.Delta[{k}]", (5, 5)) for k, dl in enumerate(deltas)]
    _match_gains(cert, dq, gamma, nu)
    for k, (dl, fac) in enumerate(zip(dq, facs, strict=True)):
        _check_factor(psi_matrix_weighted(dl, gamma, P, lam2, eta), fac, f"data.factors[{k}]",
                      strict=False)  # fmt: skip
    return (
        f"Q_i(P, eta={eta}) >= 0 for {len(deltas)} distinct Delta_i given lambda2 >= {lam2}: "
        f"Psi_P = V + sum e^T P e decreases, dPsi_P/dt <= -sum[v^T(B+B^T)v + eta|e|^2]{premise}"
    )


def verify(cert: dict[str, Any]) -> str:
    """Re-check one certificate exactly; returns a one-line statement of what is proved.

    Raises :class:`CertificateError` naming the first entry that does not verify.
    """
    if not isinstance(cert, dict) or cert.get("format") != FORMAT:
        raise CertificateError(f"format: expected {FORMAT!r}")
    kind = cert.get("kind")
    d = cert.get("data")
    if not isinstance(d, dict):
        raise CertificateError("data: missing")
    if kind == "psi_decrease":
        gamma = _qmat(d.get("Gamma"), "data.Gamma", (5, 5))
        if any(gamma[i][j] != gamma[j][i] for i in range(5) for j in range(i)):
            # Q_i is the matrix of dPsi/dt only for a symmetric Gamma (Xi = e^T Gamma e)
            raise CertificateError("data.Gamma: not symmetric; (19) is derived for Gamma = Gamma^T")
        if d.get("P") is not None:
            return _verify_weighted(cert, d, gamma)
        nu, lam2, eps = (_q(d.get(k), f"data.{k}") for k in ("nu", "lam2_lower", "eps"))
        if not (nu > 0 and lam2 > 0 and eps > 0):
            raise CertificateError("data: nu, lam2_lower and eps must be > 0")
        deltas, facs = d.get("Delta"), d.get("factors")
        if not isinstance(deltas, list) or not isinstance(facs, list) or len(deltas) != len(facs):
            raise CertificateError("data: one factorisation per distinct Delta_i expected")
        premise = _lam2_premise(d, lam2)
        dq = [_qmat(dl, f"data.Delta[{k}]", (5, 5)) for k, dl in enumerate(deltas)]
        _match_gains(cert, dq, gamma, nu)
        for k, (dl, fac) in enumerate(zip(dq, facs, strict=True)):
            q = psi_matrix(dl, gamma, nu, lam2, eps)
            _check_factor(q, fac, f"data.factors[{k}]", strict=False)
        return (
            f"Q_i(nu={nu}, eps={eps}) >= 0 for {len(deltas)} distinct Delta_i given "
            f"lambda2 >= {lam2}: (19) holds{premise}"
        )
    if kind in ("lambda2", "lambda_max"):
        lap = _qmat(d.get("L"), "data.L")
        n = len(lap)
        if any(len(r) != n for r in lap):
            raise CertificateError("data.L: expected a square matrix")
        for i in range(n):
            if sum(lap[i], Fraction(0)) != 0 or any(
                lap[i][j] != lap[j][i] or (i != j and lap[i][j] > 0) for j in range(n)
            ):
                raise CertificateError(f"data.L: row {i} is not that of a Laplacian")
        tau = _q(d.get("tau"), "data.tau")
        integer = all(x.denominator == 1 for row in lap for x in row)
        if kind == "lambda2":
            got = (
                inertia_integer_scaled([[int(x) for x in r] for r in lap], tau.numerator,
                                       tau.denominator)
                if integer else None
            )  # fmt: skip
            neg, zero, _ = got if got is not None else inertia(_shifted(lap, tau, 1))
            if (neg, zero) != (1, 0):
                raise CertificateError(
                    f"data: inertia of L - tau I has {neg} negative and {zero} zero "
                    f"eigenvalues; lambda2 > {tau} needs (1, 0)"
                )
            return f"lambda2(L) > {tau} (n = {n})"
        res = ldl_psd(_shifted(lap, tau, -1))
        if not res.definite:
            raise CertificateError(f"data: tau I - L is not positive definite for tau = {tau}")
        return f"lambda_max(L) < {tau} (n = {n})"
    if kind == "covariance":
        f = [_q(x, f"data.f[{i}]") for i, x in enumerate(d.get("f") or [])]
        if len(f) != 5:
            raise CertificateError("data.f: expected 5 moments")
        _check_factor(_covariance(f), d.get("factor"), "data.factor", strict=bool(d.get("strict")))
        return f"covariance of f* = {[str(x) for x in f]} is {'> 0' if d.get('strict') else '>= 0'}"
    if kind == "lyapunov":
        p = _qmat(d.get("P"), "data.P")
        rho = _q(d.get("allowance", "0"), "data.allowance")
        if rho < 0:
            raise CertificateError("data.allowance: must be >= 0")
        _check_factor(p, d.get("P_factor"), "data.P_factor", strict=True)
        mats, facs = d.get("A"), d.get("factors")
        if not isinstance(mats, list) or not isinstance(facs, list) or len(mats) != len(facs):
            raise CertificateError("data: one factorisation per matrix A_k expected")
        dd = [_q(x, f"data.D[{i}]") for i, x in enumerate(d.get("D") or ["1"] * len(p))]
        if len(dd) != len(p) or any(x <= 0 for x in dd):
            raise CertificateError("data.D: expected positive diagonal scalings, one per state")
        for k, (am, fac) in enumerate(zip(mats, facs, strict=True)):
            a = balance_exact(_qmat(am, f"data.A[{k}]", (len(p), len(p))), dd)
            _check_factor(_lyapunov_matrix(p, a, rho), fac, f"data.factors[{k}]", strict=True)
        return (
            f"P > 0 and A_k^T P + P A_k < 0 for {len(mats)} matrices, and for every matrix "
            f"within {rho} (2-norm) of them"
        )
    if kind == "estimator_modes":
        est = d.get("estimator")
        lam2 = _q(d.get("lam2_lower"), "data.lam2_lower")
        if lam2 <= 0:
            raise CertificateError(f"data.lam2_lower = {lam2}: must be > 0")
        premise = _lam2_premise(d, lam2)
        if est == "pi":
            gam = _q(d.get("gamma"), "data.gamma")
            if gam < 0:
                raise CertificateError(f"data.gamma = {gam}: must be >= 0")
            what = f"A = -(gamma + lambda) <= -{gam + lam2} < 0"
        elif est == "dynamic":
            what = f"A = -lambda <= -{lam2} < 0"
        elif est == "ramp":
            alpha = _q(d.get("alpha"), "data.alpha")
            if alpha <= 0:
                raise CertificateError(f"data.alpha = {alpha}: must be > 0")
            k2 = lam2 / (1 + lam2)
            what = f"trace -2 alpha kappa <= {-2 * alpha * k2} < 0, det alpha^2 kappa >= {alpha * alpha * k2} > 0"
        else:
            raise CertificateError(f"data.estimator: unknown estimator {est!r}")
        return f"every error mode (lambda >= {lam2}) of estimator {est} is Hurwitz: {what}{premise}"
    raise CertificateError(f"kind: unknown certificate kind {kind!r}")


def dump(cert: dict[str, Any], path: str | Path) -> None:
    """Write one certificate (UTF-8 JSON, atomically)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(cert, indent=1) + "\n", encoding="utf-8")
    tmp.replace(p)


def verify_file(path: str | Path, *, config: str | Path | None = None) -> str:
    """Read and :func:`verify` one file; :class:`CertificateError` on anything wrong.

    With ``config`` (a TOML path), also check that the certificate is about that file:
    the SHA-256 of its parsed TOML (:func:`config_sha256`) must match.
    """
    try:
        cert = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CertificateReadError(f"cannot read certificate: {exc}") from exc
    if not isinstance(cert, dict):
        raise CertificateError(f"format: expected a JSON object ({FORMAT!r}), got {type(cert).__name__}")
    if config is not None:
        import tomllib

        try:
            raw = tomllib.loads(Path(config).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise CertificateReadError(f"cannot read config {str(config)!r}: {exc}") from exc
        want = config_sha256(raw)
        got = cert.get("config", {}).get("sha256") if isinstance(cert.get("config"), dict) else None
        if got != want:
            raise CertificateError(f"config.sha256: certificate is about {got}, not {config}")
        from ..certificates.portable import check_bound  # the sha256 alone binds nothing

        check_bound(cert, config)
    what = verify(cert)
    cfg = cert.get("config", {}) if isinstance(cert.get("config"), dict) else {}
    return f"{cert.get('check', '?')}: {what} [config {cfg.get('name', '?')}, sha256 {str(cfg.get('sha256', '?'))[:12]}]"


def cli_main(args: Any) -> int:
    """``hyswarm verify-certificate FILE...``: exit 0 if every file verifies, 1 if one is
    rejected, 2 if one cannot be read."""
    import sys

    rc = 0
    for f in args.files:
        try:
            print(f"verified {f}: {verify_file(f, config=getattr(args, 'config', None))}")
        except CertificateReadError as exc:
            print(f"{f}: {exc}", file=sys.stderr)
            rc = max(rc, 2)
        except CertificateError as exc:
            print(f"REJECTED {f}: {exc}", file=sys.stderr)
            rc = max(rc, 1)
    return rc
