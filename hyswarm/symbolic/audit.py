"""Running the proof obligations: registry, time budget, table, JSON and certificates."""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .._io import atomic_write_text, write_json
from ..errors import ConfigError
from ..verdict import Obligation
from ._spec import Spec, discrepancies

__all__ = ["format_table", "obligation_ids", "run_audit", "specs", "write_certificate"]

SECTIONS: tuple[str, ...] = ("section3", "section4", "section5", "section6")


def specs() -> list[Spec]:
    """Every obligation of the audit, in paper order."""
    from . import obl_consensus, obl_decrease, obl_hybrid, obl_lyapunov, obl_moments

    return [
        *obl_moments.SPECS,
        *obl_consensus.SPECS,
        *obl_lyapunov.SPECS,
        *obl_decrease.SPECS,
        *obl_hybrid.SPECS,
    ]


def obligation_ids() -> list[str]:
    """Identifiers accepted by :func:`run_audit` ``only=`` and ``hyswarm prove --only``."""
    return [s.id for s in specs()]


class _Timeout(BaseException):
    """Raised by the alarm; a BaseException so that ``except Exception`` inside sympy cannot
    swallow it."""


@contextmanager
def _deadline(seconds: float) -> Iterator[None]:
    """Raise :class:`_Timeout` after ``seconds`` (SIGALRM; only possible in the main thread)."""
    use_alarm = threading.current_thread() is threading.main_thread() and hasattr(
        signal, "setitimer"
    )
    if use_alarm and signal.getitimer(signal.ITIMER_REAL)[0] > 0:
        use_alarm = False  # somebody else's timer is running: do not clobber it (post-hoc check)
    if not use_alarm or seconds <= 0:
        yield
        return

    def _handler(signum: int, frame: Any) -> None:
        raise _Timeout

    old = signal.signal(signal.SIGALRM, _handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _select(only: Iterable[str] | None) -> list[Spec]:
    all_specs = specs()
    if only is None:
        return all_specs
    wanted = list(only)
    by_id = {s.id: s for s in all_specs}
    out: list[Spec] = []
    for w in wanted:
        if w in by_id:
            out.append(by_id[w])
        elif w in SECTIONS:
            out += [s for s in all_specs if s.section == w]
        else:
            raise ConfigError(
                "only",
                f"unknown obligation id {w!r}; expected one of {[s.id for s in all_specs]} "
                f"or a section {list(SECTIONS)}",
            )
    unique: dict[str, Spec] = {}
    for s in out:
        unique.setdefault(s.id, s)
    return list(unique.values())


def run_audit(only: Iterable[str] | None = None, *, budget_s: float = 60.0) -> list[Obligation]:
    """Decide the obligations (all, or the ids / sections in ``only``), each within ``budget_s``.

    An obligation that runs out of time, or whose derivation raises, ends ``unknown`` with the
    reason in its detail; ``data["elapsed_s"]`` records the time spent on each.

    Raises
    ------
    ConfigError
        If ``only`` names an unknown obligation (field ``only``).
    """
    if not (isinstance(budget_s, int | float) and budget_s > 0):
        raise ConfigError("budget_s", f"expected a positive number of seconds, got {budget_s!r}")
    if isinstance(only, str):
        only = [only]
    selected = _select(only)
    results: list[Obligation] = []
    for spec in selected:
        t0 = time.perf_counter()
        try:
            with _deadline(budget_s):
                out = spec.run()
            elapsed = time.perf_counter() - t0
            status, condition, detail, data = out.status, out.condition, out.detail, dict(out.data)
            if elapsed > budget_s:
                status, detail = "unknown", f"exceeded budget {budget_s:g} s ({elapsed:.1f} s)"
        except _Timeout:
            elapsed = time.perf_counter() - t0
            status, condition, data = "unknown", None, {}
            detail = f"undecided within the budget of {budget_s:g} s"
        except Exception as exc:  # a derivation that breaks is undecided, and says why
            elapsed = time.perf_counter() - t0
            status, condition, data = "unknown", None, {}
            detail = f"derivation raised {type(exc).__name__}: {exc}"
        data["elapsed_s"] = round(elapsed, 4)
        data["discrepancies"] = discrepancies(data)
        results.append(
            Obligation(
                id=spec.id,
                claim=spec.claim,
                source=spec.source,
                status=status,  # type: ignore[arg-type]
                condition=condition,
                detail=detail,
                data=data,
            )
        )
    return results


def format_table(obligations: Sequence[Obligation]) -> str:
    """A fixed-width table: id, source, status, time, and the condition or first detail line."""
    rows = [("id", "source", "status", "time_s", "condition / detail")]
    for o in obligations:
        note = o.condition if o.status == "conditional" and o.condition else o.detail
        note = note.splitlines()[0] if note else ""
        if o.data.get("discrepancies"):
            note = f"DISCREPANCY {o.data['discrepancies']}; {note}"
        if len(note) > 90:
            note = note[:87] + "..."
        rows.append((o.id, o.source, o.status, f"{o.data.get('elapsed_s', 0.0):.2f}", note))
    widths = [max(len(r[k]) for r in rows) for k in range(4)]
    lines = []
    for r in rows:
        lines.append("  ".join(r[k].ljust(widths[k]) for k in range(4)) + "  " + r[4])
    counts: dict[str, int] = {}
    for o in obligations:
        counts[o.status] = counts.get(o.status, 0) + 1
    lines.append("")
    lines.append(", ".join(f"{k}: {v}" for k, v in sorted(counts.items())))
    return "\n".join(lines)


def _json_doc(obligations: Sequence[Obligation], *, with_data: bool) -> dict[str, Any]:
    items = []
    for o in obligations:
        d: dict[str, Any] = {
            "id": o.id,
            "claim": o.claim,
            "source": o.source,
            "status": o.status,
            "condition": o.condition,
            "detail": o.detail,
        }
        if with_data:
            d["data"] = o.data
        items.append(d)
    return {"obligations": items}


def _latex_doc(obligations: Sequence[Obligation]) -> str:
    def esc(s: str) -> str:
        s = s.replace("\\", r"\textbackslash{}")
        for ch in "_%&#$":
            s = s.replace(ch, "\\" + ch)
        return s.replace("^", r"\^{}").replace("~", r"\~{}")

    out = ["% hyswarm prove: key expressions of each obligation", ""]
    for o in obligations:
        out.append(rf"\paragraph{{{esc(o.id)} ({esc(o.source)}): {o.status}}} {esc(o.claim)}")
        if o.condition:
            out.append(rf"\emph{{Condition:}} {esc(o.condition)}")
        for name, tex in o.data.get("latex", {}).items():
            out.append(f"% {name}")
            out.append(r"\begin{equation*}" + tex + r"\end{equation*}")
        out.append("")
    return "\n".join(out)


def write_certificate(
    obligations: Sequence[Obligation], out_dir: str | Path, name: str
) -> tuple[Path, Path]:
    """Write ``name.json`` (obligations with all their data) and ``name.tex`` into ``out_dir``."""
    out = Path(out_dir)
    jpath, tpath = out / f"{name}.json", out / f"{name}.tex"
    write_json(jpath, _json_doc(obligations, with_data=True))
    atomic_write_text(tpath, _latex_doc(obligations))
    return jpath, tpath


def write_json_report(path: str | Path, obligations: Sequence[Obligation]) -> None:
    """``hyswarm prove --json``: the DESIGN.md fields (plus ``data`` with the evidence)."""
    write_json(path, _json_doc(obligations, with_data=True))


def write_latex_dir(out_dir: str | Path, obligations: Sequence[Obligation]) -> None:
    """``hyswarm prove --latex DIR``: one ``<id>.tex`` per obligation and ``audit.tex``."""
    out = Path(out_dir)
    for o in obligations:
        atomic_write_text(out / f"{o.id}.tex", _latex_doc([o]))
    atomic_write_text(out / "audit.tex", _latex_doc(obligations))


def proof_script_main(
    section: str, name: str, title: str, default_out: str | Path, argv: Sequence[str] | None = None
) -> int:
    """Body of the ``proofs/<name>.py`` scripts: decide one section, print it, write its certificate.

    Prints, per obligation, the claim, the derivation steps, the detail and the verdict; writes
    ``<out>/<name>.json`` and ``<out>/<name>.tex``.  Exit 0, or 3 if an obligation is unknown.
    """
    import argparse

    parser = argparse.ArgumentParser(prog=f"{name}.py", description=title)
    parser.add_argument("--out", default=str(default_out), help="certificate folder")
    parser.add_argument("--budget", type=float, default=60.0, help="seconds per obligation")
    ns = parser.parse_args(argv)
    obligations = run_audit([section], budget_s=ns.budget)
    print(title)
    print("=" * len(title))
    for o in obligations:
        print(f"\n[{o.id}] {o.source}: {o.claim}")
        for step in o.data.get("steps", []):
            print(f"  - {step}")
        print(f"  {o.detail}")
        if o.condition:
            print(f"  condition: {o.condition}")
        print(f"  verdict: {o.status.upper()}  ({o.data.get('elapsed_s', 0.0):.2f} s)")
    jpath, tpath = write_certificate(obligations, ns.out, name)
    print(f"\ncertificate: {jpath}  latex: {tpath}")
    return 3 if any(o.status == "unknown" for o in obligations) else 0
