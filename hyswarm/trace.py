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

import dataclasses
import enum
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _io, _repr, safety, target
from .hybrid import Event, chattering, events_from_array, events_to_array, mode_events
from .verdict import Check

__all__ = ["PSI_RTOL", "XI_TOL", "PsiAnalysis", "RunInfo", "RunStatus", "Trace", "psi_rise",
           "psi_roundoff_scale", "trace_checks"]

Array = NDArray[np.float64]

XI_TOL = 0.05
"""Final-Ξ reference value of the ``sim.final-xi`` info row (it no longer decides: the target
is judged in shape space by ``sim.target-reached``, :mod:`hyswarm.target`)."""

PSI_RTOL = 2.0**-40
"""A rise of Ψ below ``PSI_RTOL`` (about 9.1e-13, 4096 units in the last place) times the
scale of :func:`psi_roundoff_scale` (the magnitude of Ψ's terms before cancellation,
largest on the interval) is round-off, not a rise.  The scale is Ψ's own (it is at least
Ψ): no absolute floor, so a run scaled to Ψ ~ 1e-6 is judged as the same run at Ψ ~ 1.
The floor is a few thousand ulps, not more: the scale grows like |p|², so a wider floor
hid a genuine 9% rise of a swarm 1000 m from the origin (found by review; it was 1e-9).
A rise above the floor is not failed on that alone: it fails only if it survives halving
the step (:data:`hyswarm.simulate.HALVING_SURVIVES`), and is inconclusive when it neither
survives nor shrinks like RK4's error, which is what round-off noise does."""

_ARRAYS = (
    "t", "p", "v", "x", "f", "f_star", "mode", "target", "xi", "V", "U", "psi",
    "min_distance", "clearance", "lambda2",
)  # fmt: skip


class RunStatus(enum.StrEnum):
    """How a run ended (diffrax's ``RESULTS``): trouble is recorded, never raised."""

    COMPLETED = "completed"
    NONFINITE = "nonfinite"
    """The state became non-finite; the run stopped at the last finite state."""
    EVENT_BUDGET = "event-budget"
    """More mode switches than ``max_events`` (a Zeno guard that scales with ``n``)."""


@dataclass(frozen=True)
class RunInfo:
    """Facts of the integration: status, the step used and why, counters, regularisation.

    ``max_step`` is the step actually used; ``requested_step`` the one asked for
    (``sim.max_step`` or the override); ``stable_step`` the largest step the
    stiffness prediction allows (RK4 on the fastest linear mode, ``inf`` when
    unbounded) and ``stiffness_rate`` that mode's rate bound (1/s).
    ``regularised`` lists ``(agent, from_t)`` of the agents held by the Zeno
    dwell; ``graph_changes`` counts radius-graph link changes (all of them),
    ``graph_events_logged`` those written to the event log.  ``late_switches`` counts mode
    switches applied at a step's end instead of at a located crossing: in ``batch`` location a
    second crossing in the step; in ``exact`` location a step whose crossing was located at
    its start with no switch there (the locator and the guard disagree), which would otherwise
    repeat as a zero-length step forever.
    """

    status: RunStatus = RunStatus.COMPLETED
    message: str = ""
    t_end: float = 0.0
    max_step: float = 0.0
    requested_step: float = 0.0
    stable_step: float = math.inf
    stiffness_rate: float = 0.0
    steps: int = 0
    nfev: int = 0
    dwell: float = 0.0
    event_location: str = "exact"
    late_switches: int = 0
    regularised: tuple[tuple[int, float], ...] = ()
    graph_changes: int = 0
    graph_events_logged: int = 0

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["status"] = self.status.value
        d["regularised"] = [{"agent": a, "from_t": t} for a, t in self.regularised]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunInfo:
        kw = {k: d[k] for k in (f.name for f in dataclasses.fields(cls)) if k in d}
        kw["status"] = RunStatus(d.get("status", "completed"))
        kw["regularised"] = tuple((int(r["agent"]), float(r["from_t"])) for r in d.get("regularised", []))
        return cls(**kw)


@dataclass(frozen=True)
class PsiAnalysis:
    """The Ψ-rise analysis of a trace (claims (19), (23)-(24)); see :func:`psi_rise`.

    ``increase_raw`` is the largest rise over samples of one constant-``f*``
    interval (negative when Ψ strictly decreases), ``increase_max`` its positive
    part, ``interval`` the pair ``(t1, t2)`` of the rise and ``where`` its
    constant interval, ``tolerance`` the round-off floor (:data:`PSI_RTOL` times
    the scale of Ψ there).  When the rise is above the floor and halving ran:
    ``half_step`` the rise with half the step, ``ratio`` their ratio and
    ``survives_halving`` True (genuine), False (integration error) or None
    (neither, or not run).  ``chattering`` and ``collisions`` are the trouble
    counts of the run.
    """

    constant_intervals: tuple[tuple[float, float], ...] = ()
    increase_raw: float = 0.0
    increase_max: float = 0.0
    interval: tuple[float, float] | None = None
    where: tuple[float, float] | None = None
    tolerance: float = PSI_RTOL
    half_step: float | None = None
    survives_halving: bool | None = None
    ratio: float | None = None
    chattering: tuple[dict[str, Any], ...] = ()
    collisions: int = 0

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "constant_intervals": [list(iv) for iv in self.constant_intervals],
            "psi_increase_raw": self.increase_raw,
            "psi_increase_max": self.increase_max,
            "psi_increase_interval": list(self.interval) if self.interval is not None else None,
            "psi_increase_where": list(self.where) if self.where is not None else None,
            "psi_tolerance": self.tolerance,
            "psi_increase_half_step": self.half_step,
            "psi_increase_survives_halving": self.survives_halving,
            "chattering": [dict(c) for c in self.chattering],
            "collisions": self.collisions,
        }
        if self.ratio is not None:
            d["psi_increase_ratio"] = self.ratio
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PsiAnalysis:
        def pair(x: Any) -> tuple[float, float] | None:
            return (float(x[0]), float(x[1])) if x is not None else None

        return cls(
            constant_intervals=tuple((float(a), float(b)) for a, b in d.get("constant_intervals", [])),
            increase_raw=float(d.get("psi_increase_raw", 0.0)),
            increase_max=float(d.get("psi_increase_max", 0.0)),
            interval=pair(d.get("psi_increase_interval")),
            where=pair(d.get("psi_increase_where")),
            tolerance=float(d.get("psi_tolerance", PSI_RTOL)),
            half_step=d.get("psi_increase_half_step"),
            survives_halving=d.get("psi_increase_survives_halving"),
            ratio=d.get("psi_increase_ratio"),
            chattering=tuple(d.get("chattering", [])),
            collisions=int(d.get("collisions", 0)),
        )


@dataclass(frozen=True)
class Trace:
    """A recorded hybrid simulation (see the module docstring).

    Arrays: ``t`` (T,), ``p``/``v`` (T, n, 2), ``x`` estimates (T, n, 5), ``f``
    true moments (T, 5), ``f_star`` (T, 5), ``mode`` (T, n) int8, ``target``
    (T, n) the held avoidance target (``-1`` none, ``j < n`` agent ``j``,
    ``n + k`` obstacle ``k``), ``xi``, ``V``, ``U``, ``psi``, ``min_distance``
    (min pairwise agent distance), ``clearance`` (min signed agent-obstacle
    distance, ``inf`` without obstacles), ``lambda2`` (of the communication
    graph; ``0`` when disconnected, ``nan`` when not computed for large ``n``).
    ``run`` (:class:`RunInfo`) and ``analysis`` (:class:`PsiAnalysis`) are the
    typed facts; ``meta`` is the same as a JSON-ready dict (read-only view).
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
    events: tuple[Event, ...] = ()
    config_name: str = ""
    wall_s: float = 0.0
    run: RunInfo = field(default_factory=RunInfo)
    analysis: PsiAnalysis = field(default_factory=PsiAnalysis)
    thinned_from: int | None = None
    """Original sample count when the arrays were thinned for a report."""
    safety: Mapping[str, Any] | None = None
    """:func:`hyswarm.safety.assess_trace` of the run (distances between samples), when computed."""
    report: Mapping[str, Any] | None = None
    """What ``hyswarm report TRACE.npz`` shows besides the arrays: ``checks`` (the run's own
    checks) and ``meta`` (gain set, obstacles, graph); stored by ``hyswarm simulate --out``."""
    deployment: Mapping[str, Any] | None = None
    """The ``[deployment]`` run's facts (:mod:`hyswarm.deployment.sim`): the section, the period,
    message counts and the estimate-error series; ``None`` for the idealised model."""

    @property
    def n(self) -> int:
        return int(self.p.shape[1])

    def __repr__(self) -> str:  # one line: n, T, t range, status (never the arrays)
        return _repr.trace_repr(self)

    def _repr_html_(self) -> str:
        return _repr.trace_html(self)

    def to_xarray(self) -> Any:
        """The trace as an ``xarray.Dataset`` (needs the extra: ``pip install 'hyswarm[xarray]'``)."""
        return _repr.trace_to_xarray(self)

    @property
    def switches(self) -> int:
        return len(mode_events(self.events))

    @property
    def status(self) -> RunStatus:
        return self.run.status

    @property
    def meta(self) -> dict[str, Any]:
        """``run`` and ``analysis`` as one JSON-ready dict (the pre-typed ``meta`` keys)."""
        d = {**self.run.to_dict(), **self.analysis.to_dict()}
        if self.safety is not None:
            d["safety"] = dict(self.safety)
        if self.thinned_from is not None:
            d["thinned_from"] = self.thinned_from
        if self.deployment is not None:
            d["deployment"] = dict(self.deployment)
        return d

    def summary(self) -> dict[str, Any]:
        """The DESIGN.md summary: ``Xi`` (final), ``min_distance``, ``switches``,
        ``psi_increase_max``, ``wall_s`` and the trouble fields."""
        r, a = self.run, self.analysis
        sa = self.safety
        between = {}
        if sa is not None:  # minima over every step's interpolant (hyswarm.safety)
            between = {"min_distance": sa["pair"]["distance"], "min_distance_t": sa["pair"]["t"],
                       "min_clearance": sa["obstacle"]["distance"],
                       "min_clearance_t": sa["obstacle"]["t"],
                       "min_distance_sampled": sa["pair"]["sampled"]}  # fmt: skip
        return {
            "config": self.config_name,
            "status": r.status.value,
            "message": r.message,
            "t_final": float(self.t[-1]) if self.t.size else 0.0,
            "Xi": float(self.xi[-1]) if self.xi.size else math.nan,
            "min_distance": float(np.min(self.min_distance)) if self.t.size else math.nan,
            "min_clearance": float(np.min(self.clearance)) if self.t.size else math.inf,
            "switches": self.switches,
            "graph_events": len(self.events) - self.switches,
            "psi_increase_max": a.increase_max,
            "psi_increase_interval": list(a.interval) if a.interval is not None else None,
            "psi_increase_half_step": a.half_step,
            "psi_increase_survives_halving": a.survives_halving,
            "collisions": a.collisions,
            "chattering": [dict(c) for c in a.chattering],
            "nonfinite": r.status is RunStatus.NONFINITE,
            "lambda2_min": float(np.nanmin(self.lambda2))
            if np.any(np.isfinite(self.lambda2))
            else None,
            "wall_s": self.wall_s,
            "steps": r.steps,
            "max_step": r.max_step,
            **between,
        }

    # ------------------------------------------------------------------ save / load
    def save(self, path: str | Path) -> None:
        """Write the trace to ``path`` (``.npz``, compressed, atomic); :meth:`load` restores it exactly."""
        import io

        buf = io.BytesIO()
        arrays = {k: getattr(self, k) for k in _ARRAYS}
        header = {"config_name": self.config_name, "wall_s": self.wall_s,
                  "run": self.run.to_dict(), "analysis": self.analysis.to_dict(),
                  "thinned_from": self.thinned_from,
                  "safety": dict(self.safety) if self.safety is not None else None,
                  "report": dict(self.report) if self.report is not None else None,
                  "deployment": dict(self.deployment) if self.deployment is not None else None}  # fmt: skip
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
        old = header.get("meta", {})  # traces written before the typed header
        return cls(
            **arrays,
            events=tuple(events),
            config_name=header["config_name"],
            wall_s=header["wall_s"],
            run=RunInfo.from_dict(header.get("run", old)),
            analysis=PsiAnalysis.from_dict(header.get("analysis", old)),
            thinned_from=header.get("thinned_from", old.get("thinned_from")),
            safety=header.get("safety", old.get("safety")),
            report=header.get("report"),
            deployment=header.get("deployment"),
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


def psi_roundoff_scale(trace: Trace, Gamma: Any, nu: float, P: Any = None) -> Array:
    r"""The magnitude of Ψ's terms before cancellation at every sample (Ψ's units), ``(T,)``:

    .. math::
        \sum_i |v_i|^2 + n\,(|f| + |f^*|)^T|\Gamma|\,|f - f^*|
        + (1+\nu)\sum_i (|x_i| + |f|)^T|x_i - f| \;\ge\; \Psi .

    Floating-point evaluation of Ψ (18) errs by a few units in the last place of this, not
    of Ψ: ``f - f*`` and ``x_i - f`` cancel.  :data:`PSI_RTOL` is relative to it.  With the
    weight ``P`` (``gains.P``) the last term is :math:`\sum_i (|x_i|+|f|)^T|P|\,|x_i - f|`.
    One compiled pass over the samples (:func:`hyswarm._numba_series.scale_rows`).
    """
    from . import _numba_series

    v = np.ascontiguousarray(trace.v, dtype=float)
    x = np.ascontiguousarray(trace.x, dtype=float)
    f = np.ascontiguousarray(trace.f, dtype=float)
    fs = np.asarray(trace.f_star, dtype=float)
    fs = np.ascontiguousarray(fs if fs.shape == f.shape else np.array(np.broadcast_to(fs, f.shape)))
    G = np.ascontiguousarray(Gamma, dtype=float)
    W = np.zeros((0, 0)) if P is None else np.ascontiguousarray(P, dtype=float)
    if G.shape != (5, 5) or W.shape not in ((0, 0), (5, 5)):
        raise ValueError(f"psi_roundoff_scale: Gamma {G.shape} and P {W.shape} must be (5, 5)")
    out = np.empty(v.shape[0])
    _numba_series.scale_rows(v, x, f, fs, G, 1.0 + float(nu), W, out)
    return out


def psi_tolerance(t: Array, scale: Array, interval: tuple[float, float] | None) -> float:
    """Round-off floor for a Ψ rise on an interval: :data:`PSI_RTOL` times the largest finite
    :func:`psi_roundoff_scale` there (over the whole run without an interval)."""
    m = np.ones(t.shape, bool) if interval is None else (t >= interval[0]) & (t <= interval[1])
    s = np.asarray(scale, dtype=float)[m]
    s = s[np.isfinite(s)]
    return PSI_RTOL * float(np.max(s)) if s.size else 0.0


def _safety_data(trace: Trace, config: Any) -> Mapping[str, Any]:
    """:func:`hyswarm.safety.assess` of the run (``trace.safety`` when the simulator stored it)."""
    cached = trace.safety
    if isinstance(cached, Mapping) and cached.get("samples") == int(trace.t.size):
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
    an = trace.analysis
    xi_tol = XI_TOL if xi_tol is None else xi_tol
    out: list[Check] = []
    rise = an.increase_max
    raw = an.increase_raw
    tol = an.tolerance
    surv = an.survives_halving
    interval = list(an.interval) if an.interval is not None else None
    half = an.half_step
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
    out += safety.safety_checks(dict(_safety_data(trace, config)))
    ch = chattering(trace.events, window=config.sim.chatter_window, count=config.sim.chatter_count)
    out.append(Check("sim.chattering", "no Zeno-like chattering", "fail" if ch else "pass",
                     None, f"{len(ch)} agent(s) switch more than {config.sim.chatter_count} times "
                     f"within {config.sim.chatter_window:g} s" if ch else "no chattering",
                     {"chattering": ch} if ch else {}))  # fmt: skip
    run = trace.run
    if run.status is RunStatus.COMPLETED:
        out.append(Check("sim.finite", "state finite over the run", "pass", None,
                         f"run completed to t = {s['t_final']:.6g}"))  # fmt: skip
    else:
        out.append(Check("sim.finite", "state finite over the run", "inconclusive", None,
                         f"run stopped ({run.status.value}): {run.message}"))  # fmt: skip
    out.append(step_check(run))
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
    # every row here rests on the simulated run, whatever arithmetic judged it
    return [
        dataclasses.replace(c, evidence="simulation") if c.evidence == "floating-point" else c
        for c in out
    ]


def step_check(run: RunInfo) -> Check:
    """``sim.step`` (info): the RK4 step used, against the stiffness prediction."""
    auto = run.max_step < run.requested_step
    detail = (
        f"RK4 step {run.max_step:.6g} s"
        + (f" (chosen automatically: the requested {run.requested_step:.6g} s exceeds the stable "
           "step)" if auto else "")
        + f"; fastest linear mode bounded by {run.stiffness_rate:.6g} 1/s, largest stable step "
        + (f"{run.stable_step:.6g} s" if math.isfinite(run.stable_step) else "unbounded")
    )  # fmt: skip
    margin = run.stable_step - run.max_step if math.isfinite(run.stable_step) else None
    return Check("sim.step", "integration step within the predicted stability bound", "info",
                 margin, detail, {"max_step": run.max_step, "requested_step": run.requested_step,
                                  "stable_step": run.stable_step if margin is not None else None,
                                  "stiffness_rate": run.stiffness_rate},
                 evidence="floating-point")  # fmt: skip
