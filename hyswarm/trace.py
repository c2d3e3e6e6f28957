r"""Simulation traces: the recorded run, its summary, save/load, and the trace checks.

A :class:`Trace` holds every recorded sample of a run of
:func:`hyswarm.simulate.simulate` (every step, or every ``record_every``
seconds, plus every event time) and the event log.  :meth:`Trace.summary`
gives the DESIGN.md summary fields; :func:`trace_checks` turns a trace into
:class:`~hyswarm.verdict.Check` objects (the ``hyswarm simulate`` verdict).

Ψ-increase (the claim (19), (23)-(24) that Ψ never grows while ``f*`` is
constant): :func:`psi_rise` finds the largest rise
:math:`\max_{t_1 < t_2} \Psi(t_2) - \Psi(t_1)` over samples inside each
constant-``f*`` interval with a running minimum (O(T)).  Whether a rise is an
integration artefact is decided by re-running with half the step: RK4's local
error shrinks ~16x, a genuine rise does not (see ``simulate``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _io, safety, target
from .hybrid import Event, chattering, events_from_array, events_to_array, mode_events
from .verdict import Check

__all__ = ["PSI_RTOL", "XI_TOL", "Trace", "psi_rise", "trace_checks"]

Array = NDArray[np.float64]

XI_TOL = 0.05
"""Final-Ξ reference value of the ``sim.final-xi`` info row (it no longer decides: the target
is judged in shape space by ``sim.target-reached``, :mod:`hyswarm.target`)."""

PSI_RTOL = 1e-9
"""A rise of Ψ below ``PSI_RTOL * max(Ψ on the interval, 1)`` is round-off, not a rise."""

_ARRAYS = (
    "t", "p", "v", "x", "f", "f_star", "mode", "target", "xi", "V", "U", "psi",
    "min_distance", "clearance", "lambda2",
)  # fmt: skip


@dataclass
class Trace:
    """A recorded hybrid simulation (see the module docstring).

    Arrays: ``t`` (T,), ``p``/``v`` (T, n, 2), ``x`` estimates (T, n, 5), ``f``
    true moments (T, 5), ``f_star`` (T, 5), ``mode`` (T, n) int8, ``target``
    (T, n) the held avoidance target (``-1`` none, ``j < n`` agent ``j``,
    ``n + k`` obstacle ``k``), ``xi``, ``V``, ``U``, ``psi``, ``min_distance``
    (min pairwise agent distance), ``clearance`` (min signed agent-obstacle
    distance, ``inf`` without obstacles), ``lambda2`` (of the communication
    graph; ``0`` when disconnected, ``nan`` when not computed for large ``n``).
    """

    t: Array
    p: Array
    v: Array
    x: Array
    f: Array
    f_star: Array
    mode: NDArray[np.int8]
    target: NDArray[np.int64]
    xi: Array
    V: Array
    U: Array
    psi: Array
    min_distance: Array
    clearance: Array
    lambda2: Array
    events: list[Event] = field(default_factory=list)
    config_name: str = ""
    wall_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)
    """Run facts: ``status`` (completed | nonfinite | event-budget), ``message``,
    ``t_end`` requested, ``max_step``, ``steps``, the Ψ-rise analysis
    (``psi_increase_*``) and ``constant_intervals``."""

    @property
    def n(self) -> int:
        return int(self.p.shape[1])

    @property
    def switches(self) -> int:
        return len(mode_events(self.events))

    def summary(self) -> dict[str, Any]:
        """The DESIGN.md summary: ``Xi`` (final), ``min_distance``, ``switches``,
        ``psi_increase_max``, ``wall_s`` and the trouble fields."""
        m = self.meta
        sa = m.get("safety") if isinstance(m.get("safety"), dict) else None
        between = {}
        if sa is not None:  # minima over every step's interpolant (hyswarm.safety)
            between = {"min_distance": sa["pair"]["distance"], "min_distance_t": sa["pair"]["t"],
                       "min_clearance": sa["obstacle"]["distance"],
                       "min_clearance_t": sa["obstacle"]["t"],
                       "min_distance_sampled": sa["pair"]["sampled"]}  # fmt: skip
        return {
            "config": self.config_name,
            "status": m.get("status", "completed"),
            "message": m.get("message", ""),
            "t_final": float(self.t[-1]) if self.t.size else 0.0,
            "Xi": float(self.xi[-1]) if self.xi.size else math.nan,
            "min_distance": float(np.min(self.min_distance)) if self.t.size else math.nan,
            "min_clearance": float(np.min(self.clearance)) if self.t.size else math.inf,
            "switches": self.switches,
            "graph_events": len(self.events) - self.switches,
            "psi_increase_max": m.get("psi_increase_max", 0.0),
            "psi_increase_interval": m.get("psi_increase_interval"),
            "psi_increase_half_step": m.get("psi_increase_half_step"),
            "psi_increase_survives_halving": m.get("psi_increase_survives_halving"),
            "collisions": int(m.get("collisions", 0)),
            "chattering": m.get("chattering", []),
            "nonfinite": m.get("status") == "nonfinite",
            "lambda2_min": float(np.nanmin(self.lambda2))
            if np.any(np.isfinite(self.lambda2))
            else None,
            "wall_s": self.wall_s,
            "steps": m.get("steps"),
            "max_step": m.get("max_step"),
            **between,
        }

    # ------------------------------------------------------------------ save / load
    def save(self, path: str | Path) -> None:
        """Write the trace to ``path`` (``.npz``, compressed, atomic); :meth:`load` restores it exactly."""
        import io

        buf = io.BytesIO()
        arrays = {k: getattr(self, k) for k in _ARRAYS}
        header = {"config_name": self.config_name, "wall_s": self.wall_s, "meta": self.meta}
        np.savez_compressed(
            buf,
            events=events_to_array(self.events),
            header=np.array(json.dumps(header, default=_io._default)),
            **arrays,
        )
        _io.atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        """Read a trace written by :meth:`save`."""
        from .errors import ConfigError

        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in _ARRAYS}
                events = events_from_array(z["events"])
                header = json.loads(str(z["header"]))
        except (OSError, KeyError, ValueError) as exc:
            raise ConfigError(
                "trace", f"cannot read a hyswarm trace from {str(path)!r}: {exc}"
            ) from None
        return cls(
            **arrays,
            events=events,
            config_name=header["config_name"],
            wall_s=header["wall_s"],
            meta=header["meta"],
        )


def psi_rise(
    t: Array, psi: Array, intervals: list[tuple[float, float]]
) -> tuple[float, tuple[float, float] | None, tuple[float, float] | None]:
    """Largest rise of Ψ over sub-intervals of the constant-``f*`` intervals.

    Returns ``(rise, (t1, t2), interval)``: the largest ``Ψ(t2) - Ψ(t1)`` with
    ``t1 < t2`` both samples in one interval, the pair, and that interval.
    ``rise`` may be negative (Ψ strictly decreasing; then it is the mildest
    decrease between consecutive samples).  Running minimum, O(T).
    """
    best = -math.inf
    pair: tuple[float, float] | None = None
    where: tuple[float, float] | None = None
    for a, b in intervals:
        idx = np.flatnonzero((t >= a) & (t <= b))
        if idx.size < 2:
            continue
        s = psi[idx]
        runmin = np.minimum.accumulate(s)
        rise = s[1:] - runmin[:-1]
        k = int(np.argmax(rise))
        if rise[k] > best:
            best = float(rise[k])
            j2 = idx[k + 1]
            j1 = idx[int(np.argmin(s[: k + 1]))]
            pair = (float(t[j1]), float(t[j2]))
            where = (float(a), float(b))
    return (best if math.isfinite(best) else 0.0), pair, where


def psi_tolerance(t: Array, psi: Array, interval: tuple[float, float] | None) -> float:
    """Round-off floor for a Ψ rise on an interval (see :data:`PSI_RTOL`)."""
    if interval is None:
        return PSI_RTOL
    m = (t >= interval[0]) & (t <= interval[1])
    scale = float(np.max(np.abs(psi[m]))) if m.any() else 1.0
    return PSI_RTOL * max(scale, 1.0)


def _safety_data(trace: Trace, config: Any) -> dict[str, Any]:
    """:func:`hyswarm.safety.assess` of the run (from ``meta["safety"]`` when the simulator stored it)."""
    cached = trace.meta.get("safety")
    if isinstance(cached, dict) and cached.get("samples") == int(trace.t.size):
        return cached
    return safety.assess_trace(trace, config)


def trace_checks(
    trace: Trace, config: Any, *, xi_tol: float | None = None, settle_time: float = 5.0
) -> list[Check]:
    """Checks of a simulated run (the verdict of ``hyswarm simulate``).

    * ``sim.psi-decrease``: Ψ does not rise on constant-``f*`` intervals; a rise
      above round-off fails only if it survives halving the step, is a pass
      (integration error) if it shrinks like RK4's error, inconclusive otherwise.
    * ``sim.collision``: min pairwise distance > ``avoidance.safety_radius`` (> 0 without avoidance).
    * ``sim.clearance``: min obstacle clearance > safety radius.
    * ``sim.chattering``: no agent switches more than ``sim.chatter_count`` times within ``sim.chatter_window``.
    * ``sim.finite``: the state stayed finite (else inconclusive: the run stopped).
    * ``sim.connectivity``: λ2 of the communication graph > 0 at every recorded sample.
    * ``sim.collision``, ``sim.clearance``, ``sim.shell-guards``: between samples
      (:func:`hyswarm.safety.safety_checks`).
    * ``sim.target-reached``: the final formation in shape space, centre in metres, axes
      relative, θ in radians (:func:`hyswarm.target.target_check`; inconclusive when the
      run ends less than ``settle_time`` after the reference stops moving).
    * ``sim.final-xi`` (info): final Ξ against ``xi_tol``; ``sim.moment-conditioning``
      (info): the audit finding that raw moments are ill-conditioned away from the origin.
    """
    s = trace.summary()
    m = trace.meta
    xi_tol = XI_TOL if xi_tol is None else xi_tol
    out: list[Check] = []
    rise = float(m.get("psi_increase_max", 0.0))
    raw = float(m.get("psi_increase_raw", -rise))
    tol = float(m.get("psi_tolerance", PSI_RTOL))
    surv = m.get("psi_increase_survives_halving")
    interval = m.get("psi_increase_interval")
    half = m.get("psi_increase_half_step")
    if rise <= tol:
        out.append(Check("sim.psi-decrease", "Psi non-increasing while f* is constant", "pass",
                         -raw, f"largest rise {rise:.3g} <= round-off floor {tol:.3g}"))  # fmt: skip
    elif surv is True:
        out.append(Check("sim.psi-decrease", "Psi non-increasing while f* is constant", "fail",
                         -rise, f"Psi rises by {rise:.6g} over t in {interval}; with half the step "
                         f"the rise is {half:.6g}: not integration error",
                         {"interval": interval, "rise": rise, "rise_half_step": half}))  # fmt: skip
    elif surv is False:
        out.append(Check("sim.psi-decrease", "Psi non-increasing while f* is constant", "pass",
                         -rise, f"rise {rise:.3g} over {interval} shrinks to {half:.3g} with half the "
                         "step: integration error, not a violation"))  # fmt: skip
    else:
        out.append(Check("sim.psi-decrease", "Psi non-increasing while f* is constant",
                         "inconclusive", -rise, f"Psi rises by {rise:.6g} over {interval}; "
                         f"halving the step gave {half}: neither a clean RK4 shrink nor a "
                         "reproduced rise (or halving was not run)",
                         {"interval": interval, "rise": rise}))  # fmt: skip
    out += safety.safety_checks(_safety_data(trace, config))
    ch = chattering(trace.events, window=config.sim.chatter_window, count=config.sim.chatter_count)
    out.append(Check("sim.chattering", "no Zeno-like chattering", "fail" if ch else "pass",
                     None, f"{len(ch)} agent(s) switch more than {config.sim.chatter_count} times "
                     f"within {config.sim.chatter_window:g} s" if ch else "no chattering",
                     {"chattering": ch} if ch else {}))  # fmt: skip
    status = m.get("status", "completed")
    if status == "completed":
        out.append(Check("sim.finite", "state finite over the run", "pass", None,
                         f"run completed to t = {s['t_final']:.6g}"))  # fmt: skip
    else:
        out.append(Check("sim.finite", "state finite over the run", "inconclusive", None,
                         f"run stopped ({status}): {m.get('message', '')}"))  # fmt: skip
    l2 = trace.lambda2
    if np.any(l2 <= 0):
        k = int(np.argmax(l2 <= 0))
        out.append(Check("sim.connectivity", "communication graph connected", "fail", 0.0,
                         f"graph disconnected at t = {trace.t[k]:.6g}"))  # fmt: skip
    else:
        lm = s["lambda2_min"]
        out.append(Check("sim.connectivity", "communication graph connected", "pass", lm,
                         f"lambda2 >= {lm:.6g}" if lm is not None else
                         "connected at every recorded sample (lambda2 not computed)"))  # fmt: skip
    out.append(target.target_check(trace.t, trace.f, config, settle_time=settle_time))
    xi_end = s["Xi"]
    out.append(Check("sim.final-xi", "final Xi (informational)", "info",
                     xi_tol - xi_end if math.isfinite(xi_end) else None,
                     f"final Xi = {xi_end:.6g} (tolerance {xi_tol:g} no longer decides: Xi is on "
                     "raw moments and scales with Gamma; the target is judged in shape space "
                     "by sim.target-reached)", {}, "simulation"))  # fmt: skip
    if trace.f.size:
        out.append(target.moment_conditioning_check(trace.f[-1], config, xi_tol=xi_tol))
    return out
