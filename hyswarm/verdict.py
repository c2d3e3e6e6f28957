"""Checks, verdicts and proof obligations: the shared result vocabulary.

A *check* is one verified property with a status
``pass | fail | inconclusive | info``, a numeric margin (positive = holds with
room, ``None`` when there is no meaningful number), a one-line detail and the
*evidence* its status rests on (``exact | interval | floating-point | sampled |
simulation``).  ``info`` rows do not bear on the verdict and are counted apart.
A *verdict* combines the other checks: ``fail`` if any check fails,
``inconclusive`` if any is inconclusive and none fail, ``pass`` otherwise.  Exit codes follow DESIGN.md: pass 0, fail 1,
inconclusive 3 (bad input, 2, is raised as :class:`~hyswarm.errors.ConfigError`).

A *proof obligation* (``hyswarm prove``) has status
``proved | refuted | conditional | unknown``.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, is_dataclass
from typing import Any, Literal

Status = Literal["pass", "fail", "inconclusive", "info"]
Verdict = Literal["pass", "fail", "inconclusive"]
Evidence = Literal["exact", "interval", "floating-point", "sampled", "simulation"]
ObligationStatus = Literal["proved", "refuted", "conditional", "unknown"]

STATUSES: tuple[str, ...] = ("pass", "fail", "inconclusive", "info")
EVIDENCE: tuple[str, ...] = ("exact", "interval", "floating-point", "sampled", "simulation")
PROOF_EVIDENCE: tuple[str, ...] = ("exact", "interval")
"""Evidence under which a pass is a proof (``validate --rigorous`` accepts only these)."""
OBLIGATION_STATUSES: tuple[str, ...] = ("proved", "refuted", "conditional", "unknown")
EXIT_CODES: dict[str, int] = {"pass": 0, "fail": 1, "inconclusive": 3}
EXIT_BAD_INPUT = 2


@dataclass(frozen=True)
class Check:
    """One verified property.

    ``data`` carries machine-readable extras (counterexamples, per-mode figures);
    it must be JSON-serialisable (numpy arrays are converted on output).
    """

    id: str
    title: str
    status: Status
    margin: float | None
    detail: str
    data: dict[str, Any] = field(default_factory=dict)
    evidence: Evidence = "floating-point"

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"Check.status: expected one of {STATUSES}, got {self.status!r}")
        if self.evidence not in EVIDENCE:
            raise ValueError(f"Check.evidence: expected one of {EVIDENCE}, got {self.evidence!r}")

    @property
    def is_proof(self) -> bool:
        """A pass resting on exact or interval arithmetic."""
        return self.status == "pass" and self.evidence in PROOF_EVIDENCE

    def to_dict(self) -> dict[str, Any]:
        """The check as a dict: what ``dataclasses.asdict`` gives (``data`` copied deeply,
        left out when empty), written out by hand — ``asdict`` recursed through every value of
        ``data`` generically and cost about 8% of a campaign trial."""
        d: dict[str, Any] = {
            "id": self.id,
            "title": self.title,
            "status": self.status,
            "margin": _copied(self.margin),
            "detail": self.detail,
        }
        if self.data:
            d["data"] = _copied(self.data)
        d["evidence"] = self.evidence
        return d


_ATOMS = (str, int, float, bool, type(None))


def _copied(x: Any) -> Any:
    """``x`` copied as ``dataclasses.asdict`` copies a field's value (dicts, lists and tuples
    rebuilt, dataclass instances turned into dicts, anything else ``copy.deepcopy``-ed), with
    the immutable scalars passed through without the generic machinery."""
    if type(x) in _ATOMS:
        return x
    if type(x) is dict:
        return {_copied(k): _copied(v) for k, v in x.items()}
    if type(x) is list:
        return [_copied(v) for v in x]
    if type(x) is tuple:
        return tuple(_copied(v) for v in x)
    if is_dataclass(x) and not isinstance(x, type):
        return asdict(x)
    if isinstance(x, tuple) and hasattr(x, "_fields"):  # a namedtuple, as asdict rebuilds it
        return type(x)(*[_copied(v) for v in x])
    if isinstance(x, list | tuple | dict):
        return asdict(_Box(x))["x"]  # subclasses: exactly asdict's rules
    return copy.deepcopy(x)


@dataclass
class _Box:
    x: Any


def combine(statuses: Iterable[str]) -> Verdict:
    """Verdict of a set of statuses: fail > inconclusive > pass (an empty set is inconclusive).

    ``info`` statuses do not bear on the verdict and are ignored.
    """
    s = [x for x in statuses if x != "info"]
    if not s:
        return "inconclusive"
    if "fail" in s:
        return "fail"
    if "inconclusive" in s:
        return "inconclusive"
    return "pass"


@dataclass(frozen=True)
class Result:
    """A verdict with every check behind it, as written by ``--json``."""

    checks: tuple[Check, ...]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def verdict(self) -> Verdict:
        return combine(c.status for c in self.checks)

    def counts(self) -> dict[str, int]:
        """How many checks have each status, plus ``proofs``: passes with exact/interval evidence."""
        out = {s: sum(c.status == s for c in self.checks) for s in STATUSES}
        out["proofs"] = sum(c.is_proof for c in self.checks)
        return out

    def summary_line(self) -> str:
        """``"4 fail, 20 pass (7 proofs), 12 info"``: statuses with a count, info counted apart."""
        c = self.counts()
        parts = [f"{c[s]} {s}" for s in ("fail", "inconclusive", "pass") if c[s]]
        if c["pass"]:
            parts[-1] += f" ({c['proofs']} proofs)"
        if c["info"]:
            parts.append(f"{c['info']} info")
        return ", ".join(parts) if parts else "no checks"

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.verdict]

    def __repr__(self) -> str:  # one line: verdict, counts, the failing ids
        from ._repr import result_repr

        return result_repr(self)

    def _repr_html_(self) -> str:
        from ._repr import result_html

        return result_html(self)

    def to_dict(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "checks": [c.to_dict() for c in self.checks],
            **({"meta": self.meta} if self.meta else {}),
        }


@dataclass(frozen=True)
class Obligation:
    """One audited claim of the paper (``hyswarm prove``)."""

    id: str
    claim: str
    source: str
    status: ObligationStatus
    condition: str | None
    detail: str
    data: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in OBLIGATION_STATUSES:
            raise ValueError(
                f"Obligation.status: expected one of {OBLIGATION_STATUSES}, got {self.status!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if not d["data"]:
            d.pop("data")
        return d
