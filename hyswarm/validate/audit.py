r"""The proof obligations of ``hyswarm prove`` that a given gain set relies on.

The audit decides the paper's claims *in general*; a verdict concerns *one* gain set.
So each obligation is mapped to the situation in which this configuration relies on it:

=================  =====================================================  ======================
obligation         relied on when                                         refuted and relied on
=================  =====================================================  ======================
``eq19.delta0``    some :math:`\Delta_i = 0` and :math:`\Gamma \ne (1+\nu)I`  fail (counterexample)
``eq19.gamma``     estimator (17) with :math:`\gamma > 0`                 fail
``eq19.sumw``      estimator (17) with :math:`\sum_i w_i(0) \ne 0`        fail
``eq19``           estimator (17)                                         informational: the
                                                                          config-specific form is
                                                                          ``eq19.condition``,
                                                                          checked by the
                                                                          certificates
``eq19.ramp``      the reference moves                                    informational: Ψ is
                                                                          only claimed (and
                                                                          checked) on constant-f*
                                                                          intervals
``eq17.bias``      (17) with :math:`\gamma > 0`                           informational: the bias
                                                                          is quantified by
                                                                          ``estimator.tracking``
=================  =====================================================  ======================

``proved`` is a pass (evidence ``exact``: a symbolic derivation); ``conditional`` is an
``info`` row whose condition is quoted (the certificate or tracking check evaluates it for
this gain set and bears the verdict); ``unknown`` (budget exhausted) on an obligation the
gain set relies on is inconclusive.  Obligations not relied on, and refuted claims judged by
another check, are ``info`` rows with the reason, so the report shows why they do not matter
here without counting them as passes.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .._io import write_json
from ..config import Config
from ..verdict import Check, Obligation

__all__ = ["RELEVANCE", "audit_checks", "cached_audit", "relevant_ids", "relied_on"]

# id -> (relevance(config) -> (relied, why), refuted_is_fail)
Relevance = Callable[[Config], tuple[bool, str]]


def _psi_applies(c: Config) -> bool:
    """(18)-(19) are derived for (17); with gamma = 0, (13) has the same error dynamics."""
    return c.estimator.kind in ("pi", "dynamic")


def _delta0(c: Config) -> tuple[bool, str]:
    if not _psi_applies(c):
        return False, "estimator (14): (19) is derived for (17)/(13)"
    g = c.gains
    zero = [i for i in range(c.n) if not np.any(g.Delta[i])]
    m = (1.0 + g.nu) * np.eye(5) - g.Gamma
    if not zero:
        return False, "every Delta_i != 0"
    from ..rigorous.exact import decimal_fraction, matrix

    # exact, on the decimals the config wrote: Gamma = 2.0000000000001 with nu = 1 is NOT
    # (1+nu)I, however close (issue 12.5); Gamma = 1.1 with nu = 0.1 is
    one = 1 + decimal_fraction(g.nu)
    gq = matrix(np.asarray(g.Gamma, dtype=float), decimal=True)
    if all(gq[i][j] == (one if i == j else 0) for i in range(5) for j in range(5)):
        return False, "Gamma = (1+nu)I: the cross term vanishes, Delta = 0 is not needed"
    return True, (
        f"Delta_i = 0 for {len(zero)} agent(s) and Gamma != (1+nu)I "
        f"(|(1+nu)I - Gamma| = {np.linalg.norm(m, 2):.3g})"
    )


def _is_pi(c: Config) -> bool:
    return c.estimator.kind == "pi"


def _gamma(c: Config) -> tuple[bool, str]:
    if _is_pi(c) and c.estimator.gamma > 0:
        return True, f"estimator (17) with gamma = {c.estimator.gamma:g} > 0"
    return False, "gamma = 0" if _is_pi(c) else f"estimator {c.estimator.kind}, not (17)"


def _sumw(c: Config) -> tuple[bool, str]:
    s = float(np.abs(np.asarray(c.estimator.w0).sum(axis=0)).max())
    if _is_pi(c) and c.estimator.gamma == 0 and s > 1e-12:
        return True, f"gamma = 0 and |sum_i w_i(0)| = {s:.3g} != 0"
    return False, "sum_i w_i(0) = 0" if s <= 1e-12 else "gamma > 0 or not (17)"


def _eq19(c: Config) -> tuple[bool, str]:
    return (
        (True, f"estimator {c.estimator.kind}: stability argument (18)-(19)")
        if _psi_applies(c)
        else (False, "estimator (14): (19) is derived for (17)/(13)")
    )


def _ramp(c: Config) -> tuple[bool, str]:
    iv = c.reference.constant_intervals(c.sim.t_end)
    moving = len(iv) != 1 or iv[0] != (0.0, c.sim.t_end)
    return (moving, "the reference moves" if moving else "f* constant over the run")


def _bias(c: Config) -> tuple[bool, str]:
    return _gamma(c)


def _mean(c: Config) -> tuple[bool, str]:
    return (True, "estimator (17)") if _is_pi(c) else (False, "not (17)")


def _eq13(c: Config) -> tuple[bool, str]:
    k = c.estimator.kind
    return (True, f"estimator {k}") if k in ("dynamic", "pi") else (False, "estimator (14)")


def _hez(c: Config) -> tuple[bool, str]:
    return (True, "estimator (14)") if c.estimator.kind == "ramp" else (False, "not (14)")


def _avoid(c: Config) -> tuple[bool, str]:
    return (
        (True, "avoidance modes TLB/TRB (21)")
        if c.avoidance is not None
        else (False, "no [avoidance] section: only mode N")
    )


RELEVANCE: dict[str, tuple[Relevance, str]] = {
    "eq19.delta0": (_delta0, "fail"),
    "eq19.gamma": (_gamma, "fail"),
    "eq19.sumw": (_sumw, "fail"),
    "eq19": (_eq19, "info:gains.psi_decrease"),
    "eq19.condition": (_eq19, "info:gains.psi_decrease"),
    "eq19.ramp": (_ramp, "info:psi checked on constant-f* intervals only"),
    "eq17.bias": (_bias, "info:estimator.tracking"),
    "eq17.mean": (_mean, "info"),
    "eq13.steady": (_eq13, "info:estimator.tracking"),
    "Hez.steady": (_hez, "info:estimator.tracking"),
    "Hez.hurwitz": (_hez, "fail"),
    "eq22.skew": (_avoid, "fail"),
    "eq22.brake": (_avoid, "fail"),
    "eq23": (_eq19, "info:gains.psi_decrease"),
    "eq24": (_avoid, "info:gains.psi_decrease"),
    "hybrid.switching": (_avoid, "fail"),
    "eq22.clf": (_avoid, "info:sim.target-reached (convergence is shown by simulation only)"),
}
"""Obligation id -> (relevance test, what a refutation means for a gain set relying on it)."""


def relied_on(config: Config, id: str) -> tuple[bool, str]:
    """Whether ``config`` relies on obligation ``id``, and why (unlisted ids: not relied on)."""
    entry = RELEVANCE.get(id)
    if entry is None:
        return False, "not used by the validation"
    return entry[0](config)


def relevant_ids(config: Config, available: list[str]) -> list[str]:
    """The obligations the audit offers that ``config`` relies on, in :data:`RELEVANCE` order."""
    return [i for i in RELEVANCE if i in available and relied_on(config, i)[0]]


def _first_sentence(s: str, limit: int = 260) -> str:
    s = " ".join(s.split())
    return s if len(s) <= limit else s[: limit - 1] + "…"


def audit_checks(config: Config, obligations: list[Obligation]) -> list[Check]:
    """One check per obligation, judged for this gain set (see the module docstring)."""
    out = []
    for ob in obligations:
        rel_fn, on_refute = RELEVANCE.get(
            ob.id, (lambda c: (True, "hybrid modes (21)-(24)"), "fail")
        )
        if ob.id.startswith(("eq22", "eq23", "eq24", "hybrid")):
            relied, why = (
                (True, "avoidance modes TLB/TRB (21)")
                if config.avoidance is not None
                else (False, "no avoidance section")
            )
        else:
            relied, why = rel_fn(config)
        data: dict[str, Any] = {"obligation": ob.to_dict(), "relied_on": relied}
        title = f"paper claim {ob.source}: {ob.claim}"
        cid = f"audit.{ob.id}"
        evidence = "exact"  # audit statuses come from symbolic derivation
        if not relied:
            status, detail = "info", f"not relied on ({why}); audit: {ob.status}"
        elif ob.status == "proved":
            status, detail = "pass", f"proved ({why})"
        elif ob.status == "conditional":
            # the condition is judged by another check, which bears the verdict
            target = on_refute.split(":", 1)[1] if ":" in on_refute else "the certificates"
            status = "info"
            detail = f"holds under: {_first_sentence(ob.condition or '')} — evaluated by {target}"
        elif ob.status == "refuted":
            if on_refute == "fail":
                status = "fail"
                detail = f"refuted and relied on ({why}): {_first_sentence(ob.detail)}"
            else:
                target = on_refute.split(":", 1)[1] if ":" in on_refute else "other checks"
                status = "info"
                detail = (
                    f"refuted in general, not deciding here ({why}; judged by {target}): "
                    f"{_first_sentence(ob.detail, 160)}"
                )
        else:
            status, detail = (
                "inconclusive",
                f"undecided by the audit ({why}): {_first_sentence(ob.detail)}",
            )
        out.append(
            Check(
                id=cid,
                title=title,
                status=status,  # type: ignore[arg-type]
                margin=None,
                detail=detail,
                data=data,
                evidence=evidence,  # type: ignore[arg-type]
            )
        )
    return out


def _cache_dir() -> Path:
    env = os.environ.get("HYSWARM_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hyswarm"


def _source_key() -> str:
    """Hash of the symbolic package's source: a changed derivation invalidates the cache."""
    from .. import symbolic

    h = hashlib.sha256()
    for f in sorted(Path(symbolic.__file__).parent.glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:20]


def cached_audit(
    ids: list[str], *, budget_s: float, use_cache: bool = True
) -> tuple[list[Obligation], int]:
    """``run_audit(ids)``, reusing decided obligations from the on-disk cache.

    The audit decides the paper's claims in general, so its results do not depend on the
    configuration: they are cached per obligation under ``$HYSWARM_CACHE_DIR`` (default
    ``~/.cache/hyswarm``), keyed by a hash of ``hyswarm/symbolic/*.py``.  ``unknown``
    results (budget exhausted) are never cached.  Returns the obligations (in ``ids``
    order) and how many came from the cache.
    """
    from ..symbolic import run_audit

    path = _cache_dir() / f"audit-{_source_key()}.json"
    cache: dict[str, Any] = {}
    if use_cache and path.exists():
        try:
            cache = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            cache = {}
    todo = [i for i in ids if i not in cache]
    fresh = {o.id: o for o in run_audit(todo, budget_s=budget_s)} if todo else {}
    out: list[Obligation] = []
    for i in ids:
        if i in fresh:
            out.append(fresh[i])
        else:
            d = cache[i]
            out.append(Obligation(d["id"], d["claim"], d["source"], d["status"], d.get("condition"),
                                  d["detail"], dict(d.get("data") or {}, cached=True)))  # fmt: skip
    if use_cache and any(o.status != "unknown" for o in fresh.values()):
        cache.update({k: o.to_dict() for k, o in fresh.items() if o.status != "unknown"})
        try:
            write_json(path, cache)
        except OSError:  # a read-only home is not an error: the cache is an optimisation
            pass
    return out, len(ids) - len(todo)
