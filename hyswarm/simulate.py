r"""Hybrid simulation of the swarm: law (16), estimator (13)/(14)/(17), avoidance (21).

Entry points
    ``simulate(config, *, settings=None, p0=None, v0=None, **overrides) -> Trace``
    and ``simulate_batch(configs, *, p0=None, v0=None, settings=None, **overrides)
    -> list[Trace]``: K runs of equal shape (perturbed starts, campaign trials
    with the same ``n``) integrated as one state (:class:`hyswarm.model.ClosedLoop`
    with K blocks), each run with its own time, step and events.  ``settings``
    is a frozen :class:`Settings`; keyword overrides replace its fields
    (``simulate(config, max_step=0.005)`` works as before).

Integrator (:mod:`hyswarm.solver`)
    Classical fixed-step RK4 with step ``h = sim.max_step``, vectorised over
    agents and runs.  Within a step the modes, the avoidance *targets* (which
    obstacle or which agent each avoiding agent reacts to; the distance to it
    is re-evaluated at every stage) and the communication graph are held fixed
    (:class:`hyswarm.model.Hybrid`).

Compiled loop (:mod:`hyswarm._numba_loop`, ``Settings.loop = "auto"``)
    The steps run in one numba kernel: the same RK4 of the same right-hand side, the guard of
    every agent at each step end, the radius graph's Verlet list and link changes, and the
    recording, for estimators (17)/(13) (the LU solve of (14) stays here).  Mode switches are
    located in the kernel too, by the method of ``event_location="exact"`` below (the same
    Illinois on the same Hermite estimate and re-integrations, :func:`hyswarm.events.
    locate_exact`); the guards use libm's ``atan2``/``asin`` on both paths
    (:mod:`hyswarm._libm`), so every decision is the same.  Each run of a batch is handled on
    its own: after a located switch a run waits for the next chunk, and a run whose step needs
    the reference path (a non-finite state, a switch under ``"batch"`` location, the event
    budget) waits for it while the other runs go on.  Link changes are located afterwards,
    all at once, on each step's Hermite interpolant exactly as below.  The trace is the
    reference path's (``loop="python"``; tested: bit for bit on this machine, and at least
    the same switches within ``event_tol``).

Stiffness, predicted (:meth:`hyswarm.model.ClosedLoop.fastest_linear_rate`)
    Before integrating, the fastest linear mode is bounded
    (:func:`hyswarm.stiffness.rate_bound`: damping with Δ, the Γ coupling
    through Dφ, the estimator) and RK4's left half-disk of stability gives the
    largest stable step ``h_s = 2.6156 / rate``.  ``stiffness="auto"`` (default) integrates with
    ``min(max_step, 0.9 h_s)`` and records both in ``Trace.run`` (and the
    ``sim.step`` info check of the report); ``"refuse"`` raises a
    :class:`~hyswarm.errors.ConfigError` naming the largest stable
    ``sim.max_step``.  For a radius graph the bound is that of the initial graph.

Budget
    A run of more than :data:`hyswarm.config.MAX_STEPS` steps (``t_end / max_step``,
    with the step actually used after the stiffness prediction) is refused with a
    ConfigError naming ``sim.t_end`` (``t_end`` for an override).

Event location (no sample-and-switch; :mod:`hyswarm.events`)
    After each step every agent's guard is evaluated (shell membership and
    side, :mod:`hyswarm.avoidance`).  If some agent's mode no longer matches
    the state, ``event_location="exact"`` (default for ``n <= 200``) locates
    the earliest crossing of its run on re-integrations of the step from its
    start with shorter steps (started from the dense-output root, refined by
    Illinois until the bracket is narrower than ``sim.event_tol``); the run
    advances to the right end of the bracket (the first state where the guard
    has crossed), applies every switch found there, logs them, and continues.
    The located time is that of the numerical trajectory, so its error is
    ``event_tol`` plus the integrator's error in the state.  ``"batch"``
    (default above 200 agents, where many agents switch in every step) locates
    all switches of a step at once on its dense output and re-integrates the
    step once with each switch blended in at its own time (O(n) per step;
    local error O(h^2) across a switch).  A guard that crosses and returns
    within one step is not seen (the step bounds that).

Zeno
    The automaton as printed can be Zeno (an agent sliding along a shell
    boundary).  ``avoidance.hysteresis_r`` / ``hysteresis_deg`` regularise it
    in the model; independently, an agent that switches more than
    ``sim.chatter_count`` times within ``sim.chatter_window`` is held in its
    mode for ``window / count`` after each switch, so that the run goes on;
    this is reported (``Trace.run.regularised``) and the chattering check
    fails.  The event budget (``max_events``, default
    :data:`EVENTS_PER_AGENT` per agent) counts mode switches only: a link of
    the radius graph changing state is not a Zeno symptom.

Communication graph
    For ``network.topology = "radius"`` the edges are maintained at the end of
    every step (:class:`_RadiusTracker`: a Verlet list of candidate pairs within
    ``radius + skin``, rebuilt only when an agent has moved more than half the
    skin; changes detected by comparing the per-pair link masks, without set
    differences).  The Laplacian and its factorisation are rebuilt only when a
    link changes; λ2 is recomputed only for runs whose graph changed.  Each
    link change is logged as a ``"graph"`` event whose time is located on the
    step's cubic Hermite interpolant of the positions (root of
    ``|p_i - p_j| - radius``, Illinois to ``event_tol``), up to
    ``max_graph_events`` per run (all changes are counted in
    ``Trace.run.graph_changes``); the estimator uses the new Laplacian from the
    end of that step (a link change acts at most one step late).

Estimators, with ``x_i`` the estimate of agent ``i``:
    ``pi`` (17) ``ẇ = -γw - Lx``, ``x = w + φ(p)``, ``w(0) = estimator.w0``;
    ``dynamic`` (13) ``ẋ = -Lx + Dφ(p)v``, ``x(0) = φ(p0)``;
    ``ramp`` (14) ``(I+L)ẍ = -2αLẋ - α²Lx + z̈`` with
    ``z̈ = Dφ(p)a + hessian_terms(v)`` (``a`` the control acceleration, computed
    first: no algebraic loop); the sparse LU of ``I + L`` is built once per
    graph; ``x(0) = φ(p0)``, ``ẋ(0) = Dφ(p0)v0``.

Trouble is recorded, never raised: a non-finite state (or one above
:data:`DIVERGED` in magnitude) stops the run (``RunStatus.NONFINITE``), as does exhausting ``max_events``
(``RunStatus.EVENT_BUDGET``, a Zeno guard).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from itertools import repeat
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _io, _kernels, controller, graphs
from ._loop import (
    CHUNK_MAX,
    CHUNK_MIN,
    STOP_LAMBDA2,
    STOP_PAUSED,
    STOP_PYTHON,
    CompiledLoop,
    Stretch,
    clearance,
)
from .config import check_step_budget
from .errors import ConfigError
from .events import locate_batch, locate_exact, scheduled_step
from .hybrid import Event, cause_of, chattering
from .model import ClosedLoop, FixedGraph, Hybrid
from .safety import assess_trace
from .solver import rk4_step
from .stiffness import stable_step
from .trace import (
    PsiAnalysis,
    RunInfo,
    RunStatus,
    Trace,
    psi_rise,
    psi_roundoff_scale,
    psi_tolerance,
    trace_checks,
)
from .verdict import Result

__all__ = [
    "Settings",
    "Trace",
    "cli_main",
    "simulate",
    "simulate_batch",
    "trace_checks",
]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

BATCH_MIN_N = 200
"""``event_location="auto"`` locates switches exactly up to this many agents, in batch above."""

HALVING_SURVIVES = 0.5
"""A rise that keeps at least this fraction with half the step is a genuine rise."""
HALVING_SHRINKS = 0.25
"""A rise that shrinks below this fraction with half the step is integration error (RK4: ~1/16)."""

EVENTS_PER_AGENT = 2000
"""Default mode-switch budget per agent (``max_events = EVENTS_PER_AGENT * n`` per run)."""

GRAPH_EVENTS_PER_AGENT = 20
"""Default number of radius-graph link changes logged as events per agent (``max_graph_events
= GRAPH_EVENTS_PER_AGENT * n`` per run); every change is counted in ``Trace.run.graph_changes``
and acts on the estimator whether logged or not."""

STABLE_FRACTION = 0.9
"""``stiffness="auto"`` integrates with this fraction of the largest stable step."""

DIVERGED = 1e100
"""A state entry above this magnitude counts as non-finite (its square would overflow in the
distance computations downstream); the run stops at the last state below it."""

RECORD_BYTES = 1 << 28
"""Samples preallocated at the start of a run (256 MB; the recorder doubles beyond)."""

SKIN = 0.25
"""Verlet skin of the radius graph, as a fraction of the radius."""


def _no_hugepage_advice() -> bool:
    """Stop numpy advising transparent huge pages for its large arrays, unless the user set
    ``NUMPY_MADVISE_HUGEPAGE``.  With THP in ``madvise`` mode (this machine, and the default of
    many distributions) every new multi-MB array (the trace's samples, a batch's records and
    their temporaries) waits for the kernel to assemble huge pages: 16 perturbed starts of
    ``sims/paper_fig4_7_certified.toml`` took 3.1-3.7 s CPU with the advice, 2.2 s without.
    Numbers are unchanged (only how memory is mapped).  Returns whether it was switched off."""
    import os

    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        return False
    setter = getattr(getattr(np, "_core", None), "multiarray", None)
    setter = getattr(setter, "_set_madvise_hugepage", None)
    if setter is None:  # pragma: no cover - older numpy layouts
        return False
    setter(False)
    return True


_NO_HUGEPAGE_ADVICE = _no_hugepage_advice()


@dataclass(frozen=True)
class Settings:
    """Keyword-only settings of :func:`simulate` and :func:`simulate_batch`.

    Parameters
    ----------
    t_end, max_step : float, optional
        Override ``sim.t_end`` / ``sim.max_step``.
    progress : bool
        tqdm progress bar on stderr (shown only when stderr is a terminal).
    record_every : float, optional
        Record a sample every this many seconds (plus every event time);
        default every step.
    check_halving : bool
        When Ψ rises above round-off on a constant-``f*`` interval, re-run up to
        the end of the rise with half the step and classify the rise
        (``Trace.analysis.survives_halving``).
    max_events : int, optional
        Stop (``RunStatus.EVENT_BUDGET``) after this many mode switches in one
        run; default ``EVENTS_PER_AGENT * n``.
    max_graph_events : int, optional
        Radius-graph link changes logged individually per run (all are counted);
        default ``GRAPH_EVENTS_PER_AGENT * n``.
    lambda2_max_n : int
        Largest ``n`` for which λ2 is computed at each graph change; above it
        only connectivity is recorded (``0`` disconnected, ``nan`` connected).
    event_location : {"auto", "exact", "batch"}
        How switches are located (:mod:`hyswarm.events`).
    stiffness : {"auto", "refuse"}
        A requested step above the predicted stable step is reduced (``auto``)
        or refused with a ConfigError naming the largest stable ``sim.max_step``.
    assess_safety : bool
        Store :func:`hyswarm.safety.assess_trace` (minimum distances between samples, on
        every step's interpolant) in ``Trace.safety`` so that the summary reports them;
        ``False`` leaves it to :func:`trace_checks`, which computes it when needed.
    loop : {"auto", "python"}
        ``"auto"``: the quiet stretches between events run compiled
        (:mod:`hyswarm._numba_loop`, estimators (17)/(13)); ``"python"``: every step on the
        reference path.  Both give the same trace (tested).
    """

    t_end: float | None = None
    max_step: float | None = None
    progress: bool = False
    record_every: float | None = None
    check_halving: bool = True
    max_events: int | None = None
    max_graph_events: int | None = None
    lambda2_max_n: int = 2000
    event_location: str = "auto"
    stiffness: str = "auto"
    assess_safety: bool = True
    loop: str = "auto"

    def checked(self) -> Settings:
        """``self`` after validating every field (ConfigError naming it)."""
        for name in ("t_end", "max_step"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(name, f"expected a positive finite value, got {v!r}")
        if self.record_every is not None and not self.record_every > 0:
            raise ConfigError("record_every", f"expected a positive interval, got {self.record_every!r}")
        if self.event_location not in ("auto", "exact", "batch"):
            raise ConfigError("event_location", "expected 'auto', 'exact' or 'batch', got "
                              f"{self.event_location!r}")  # fmt: skip
        if self.loop not in ("auto", "python"):
            raise ConfigError("loop", f"expected 'auto' or 'python', got {self.loop!r}")
        if self.stiffness not in ("auto", "refuse"):
            raise ConfigError("stiffness", f"expected 'auto' or 'refuse', got {self.stiffness!r}")
        for name in ("max_events", "max_graph_events"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int) and v >= 0):
                raise ConfigError(name, f"expected a non-negative integer, got {v!r}")
        return self


def _settings(settings: Settings | None, overrides: dict[str, Any]) -> Settings:
    base = Settings() if settings is None else settings
    known = {f.name for f in fields(Settings)}
    bad = sorted(set(overrides) - known)
    if bad:
        raise TypeError(f"simulate() got unexpected keyword argument(s) {bad}; settings are "
                        f"{sorted(known)}")  # fmt: skip
    return replace(base, **overrides).checked()


# --------------------------------------------------------------------------------- radius graph


class _RadiusTracker:
    """Verlet list of within-run pairs closer than ``radius (1 + SKIN)`` (module docstring)."""

    def __init__(self, model: ClosedLoop, p: Array) -> None:
        assert not isinstance(model.provider, FixedGraph)
        self.model = model
        self.r = model.provider.radius
        self.skin = SKIN * self.r
        self._build(p)

    def _build(self, p: Array) -> None:
        m = self.model
        self.cand = _kernels.radius_pairs(p, self.r + self.skin, m.n, m.K)
        self.p_build = p.copy()
        self.on = self._link(p)
        self.rebuilds = getattr(self, "rebuilds", -1) + 1

    def _link(self, p: Array) -> NDArray[np.bool_]:
        i, j = self.cand[:, 0], self.cand[:, 1]
        r = p[j] - p[i]
        return np.asarray(np.hypot(r[:, 0], r[:, 1]) <= self.r)

    def edges(self) -> IntArray:
        return self.cand[self.on]

    def step(self, p0: Array, p1: Array) -> tuple[IntArray, NDArray[np.bool_]]:
        """Pairs whose link changed between ``p0`` (current edges) and ``p1``; the new state."""
        d = p1 - self.p_build
        moved = float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d)))) if d.size else 0.0
        if moved > 0.5 * self.skin:  # rebuild at p0 (edges there are the current ones), then step
            self._build(p0)
            d = p1 - p0
            moved = float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d)))) if d.size else 0.0
            if moved > 0.5 * self.skin:  # one step moved farther than the skin: build at p1
                old = self.edges()
                self._build(p1)
                k_old = old[:, 0] * self.model.N + old[:, 1]
                k_new = self.edges()[:, 0] * self.model.N + self.edges()[:, 1]
                both = np.union1d(k_old, k_new)
                was = np.isin(both, k_old)
                now = np.isin(both, k_new)
                ch = both[was != now]
                pr = np.stack([ch // self.model.N, ch % self.model.N], axis=1)
                return pr, now[was != now]
        new = self._link(p1)
        ch = np.flatnonzero(new != self.on)
        self.on = new
        return self.cand[ch], new[ch]


def _log_budget(pr_run: IntArray, logged: IntArray, budget: int) -> IntArray:
    """Indices of the changes to log: each run's first ones until it has logged ``budget``."""
    order = np.argsort(pr_run, kind="stable")
    runs = pr_run[order]
    first = np.searchsorted(runs, runs, side="left")
    rank = np.arange(runs.size) - first
    keep = rank < np.maximum(budget - logged[runs], 0)
    np.add.at(logged, runs[keep], 1)
    return np.sort(order[keep])


def _link_times(y0: Array, y1: Array, k0: Array, k1: Array, h: Array, pairs: IntArray,
                radius: float, tol: float) -> Array:  # fmt: skip
    """Offsets in the step where ``|p_i - p_j| = radius`` on the step's Hermite interpolant."""
    i, j = pairs[:, 0], pairs[:, 1]
    args = (y0[i, 0:2] - y0[j, 0:2], k0[i, 0:2] - k0[j, 0:2], y1[i, 0:2] - y1[j, 0:2],
            k1[i, 0:2] - k1[j, 0:2])  # fmt: skip
    return _link_times_rel(*args, h[i], radius, tol)


def _link_times_rel(d0: Array, w0: Array, d1: Array, w1: Array, hp: Array, radius: float,
                    tol: float) -> Array:  # fmt: skip
    """:func:`_link_times` from the pairs' relative positions ``d`` and velocities ``w`` at both
    ends: the root of ``|d(s)| - radius`` on the Hermite interpolant by the Illinois iteration
    of :func:`hyswarm.solver.illinois`, compiled (:func:`hyswarm._numba_graph.link_times`)."""
    from . import _numba_graph

    kernel: Any = _numba_graph.link_times
    out = np.empty(len(hp))
    kernel(*(np.ascontiguousarray(a, dtype=float) for a in (d0, w0, d1, w1, hp)), float(radius),
           float(tol), out)  # fmt: skip
    return out


def _log_links(st: Stretch, run: IntArray, n: int, radius: float, tol: float, budget: int,
               n_graph: IntArray, logged: IntArray, events: list[list[Event]]) -> int:  # fmt: skip
    """Count and log the link changes of a compiled stretch as the reference path does per
    step (located on each step's Hermite interpolant, all at once); returns the extra RHS
    evaluations the reference path makes for them (one per step with a logged change)."""
    pairs = st.ch_pairs
    pr_run = run[pairs[:, 0]]
    counts = np.bincount(pr_run, minlength=n_graph.size)
    n_graph += counts
    if np.all(logged + counts <= budget):  # every change is logged: _log_budget's answer
        log = np.arange(pr_run.size)
        logged += counts
    else:
        log = _log_budget(pr_run, logged, budget)
    if not log.size:
        return 0
    cy = st.ch_y[log]  # (m, agent i/j, start/end, p and v)
    stp = st.ch_step[log]
    rl = pr_run[log]
    rel = cy[:, 0] - cy[:, 1]
    frac = _link_times_rel(rel[:, 0, 0:2], rel[:, 0, 2:4], rel[:, 1, 0:2], rel[:, 1, 2:4],
                           st.hs[stp, rl], radius, tol)  # fmt: skip
    te = st.ts[stp, rl] + frac
    lp = pairs[log]
    on = st.ch_on[log].astype(np.int64)
    cols = (te, lp[:, 0] % n, 1 - on, on, lp[:, 1] % n)
    if rl.size and rl.min() == rl.max():  # one run: its events in order
        events[int(rl[0])].extend(map(Event, *(c.tolist() for c in cols[:4]),
                                      repeat("graph"), cols[4].tolist()))  # fmt: skip
    else:  # run by run, each in the order of the changes (a stable sort)
        order = np.argsort(rl, kind="stable")
        bounds = np.flatnonzero(np.diff(rl[order])) + 1
        for part in np.split(order, bounds):
            events[int(rl[part[0]])].extend(map(Event, *(c[part].tolist() for c in cols[:4]),
                                                repeat("graph"), cols[4][part].tolist()))  # fmt: skip
    return int(np.count_nonzero(np.diff(stp))) + 1  # steps with a logged change (stp ascending)


# --------------------------------------------------------------------------------- the driver


@dataclass
class _Zeno:
    """Dwell regularisation: an agent switching more than ``count`` times in ``window`` is held."""

    ring: Array
    pos: IntArray
    hold_until: Array
    window: float
    dwell: float
    regularised: dict[int, float]

    @classmethod
    def new(cls, N: int, window: float, count: int) -> _Zeno:
        return cls(np.full((N, count), -np.inf), np.zeros(N, np.int64), np.full(N, -np.inf),
                   window, window / count, {})  # fmt: skip

    def switched(self, agents: IntArray, times: Array) -> None:
        for a, te in zip(agents.tolist(), times.tolist(), strict=True):
            oldest = self.ring[a, self.pos[a]]
            self.ring[a, self.pos[a]] = te
            self.pos[a] = (self.pos[a] + 1) % self.ring.shape[1]
            if te - oldest < self.window:
                self.hold_until[a] = te + self.dwell
                self.regularised.setdefault(a, te)


class _Recorder:
    """Samples of every run: the batch state at a step, and which runs recorded there.

    Rows are preallocated (``capacity``, doubled when full) so that the compiled loop writes
    its samples in place (:meth:`room`, :meth:`commit`) and nothing is concatenated at the end.
    """

    def __init__(self, K: int, N: int, W: int, capacity: int) -> None:
        cap = max(int(capacity), 4)
        self.t = np.empty((cap, K))
        self.y = np.empty((cap, N, W))
        self.mode = np.empty((cap, N), np.int8)
        self.target = np.empty((cap, N), np.int64)
        self.mask = np.empty((cap, K), np.bool_)
        self.l2 = np.empty((cap, K))
        self.count = 0
        self.K = K

    def _grow(self, need: int) -> None:
        cap = self.t.shape[0]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for name in ("t", "y", "mode", "target", "mask", "l2"):
            old = getattr(self, name)
            arr = np.empty((new,) + old.shape[1:], old.dtype)
            arr[: self.count] = old[: self.count]
            setattr(self, name, arr)

    def record(self, t: Array, y: Array, hyb: Hybrid, mask: NDArray[np.bool_], l2: Array) -> None:
        self._grow(self.count + 1)
        c = self.count
        self.t[c], self.y[c], self.mode[c], self.target[c] = t, y, hyb.mode, hyb.target
        self.mask[c], self.l2[c] = mask, l2
        self.count = c + 1

    def free(self) -> int:
        """Rows left before the arrays grow."""
        return self.t.shape[0] - self.count

    def room(self, rows: int) -> tuple[Array, Array, NDArray[np.int8], IntArray, NDArray[np.bool_]]:
        """Views of the next ``rows`` rows (t, y, mode, target, mask) for the compiled loop."""
        self._grow(self.count + rows)
        sl = slice(self.count, self.count + rows)
        return self.t[sl], self.y[sl], self.mode[sl], self.target[sl], self.mask[sl]

    def commit(self, rows: int, l2: Array) -> None:
        """The compiled loop wrote ``rows`` rows at :meth:`room`; their λ2 are ``l2`` (rows, K)."""
        self.l2[self.count : self.count + rows] = l2
        self.count += rows

    def arrays(self) -> tuple[Array, Array, NDArray[np.int8], IntArray, NDArray[np.bool_], Array]:
        """``t (S, K), y (S, N, w), mode (S, N), target (S, N), mask (S, K), l2 (S, K)``."""
        c = self.count
        return self.t[:c], self.y[:c], self.mode[:c], self.target[:c], self.mask[:c], self.l2[:c]

    def last_times(self) -> Array:
        """Time of each run's last sample (``-inf`` if none)."""
        out = np.full(self.K, -np.inf)
        mask = self.mask[: self.count]
        has = mask.any(axis=0)
        last = mask.shape[0] - 1 - np.argmax(mask[::-1], axis=0)
        out[has] = self.t[last[has], np.flatnonzero(has)]
        return out


def _lambda2_block(L: Any, rows: slice, max_n: int) -> float:
    n = rows.stop - rows.start
    if 2 <= n <= min(max_n, graphs.SMALL_MAX):  # a small run: its dense block, no sparse slicing
        return graphs.lambda2(graphs.dense_block(L, rows.start, n))
    blk = L if rows.start == 0 and rows.stop == L.shape[0] else L[rows][:, rows]  # one run: all of L
    n = blk.shape[0]
    if n < 2:
        return math.nan
    if n > max_n:
        return math.nan if graphs.is_connected(blk) else 0.0
    return graphs.lambda2(blk)


def _stop_nonfinite(y1: Array, y: Array, t: Array, hs: Array, live: NDArray[np.bool_],
                    done: NDArray[np.bool_], status: list[RunStatus], message: list[str],
                    n: int) -> Array:  # fmt: skip
    """Stop the runs whose new state is not finite (in place: ``y1`` rows back to ``y``)."""
    K = live.size
    if float(np.abs(y1).max()) <= DIVERGED:  # nan fails the comparison too
        return y1
    with np.errstate(invalid="ignore"):
        fine = np.abs(y1) <= DIVERGED  # False for nan and inf too
    fin = fine.reshape(K, -1).all(axis=1)
    for k in np.flatnonzero(live & ~fin).tolist():
        rows = slice(k * n, (k + 1) * n)
        ag = np.flatnonzero(~fine[rows, 0:4].all(axis=1))
        status[k] = RunStatus.NONFINITE
        message[k] = (f"non-finite or diverged (|y| > {DIVERGED:g}) state in the step from "
                      f"t = {t[k]:.9g} (h = {hs[k]:.3g}); agents {ag[:10].tolist()}")  # fmt: skip
        y1.reshape(K, n, -1)[k] = y.reshape(K, n, -1)[k]
        hs[k] = 0.0
        live[k] = False
        done[k] = True
    return y1


def _integrate(
    model: ClosedLoop, configs: Sequence[Any], y0: Array, *, t_end: Array, h: Array,
    settings: Settings, hyb0: Hybrid | None = None,
) -> tuple[_Recorder, list[list[Event]], list[RunInfo]]:  # fmt: skip
    K, n, N = model.K, model.n, model.N
    run = model.run_of
    sim = configs[0].sim
    tol = sim.event_tol
    hyb = model.initial_hybrid(y0) if hyb0 is None else hyb0
    y = y0
    radius = None if isinstance(model.provider, FixedGraph) else model.provider.radius
    tracker = _RadiusTracker(model, y[:, 0:2]) if radius is not None else None
    zeno = _Zeno.new(N, sim.chatter_window, sim.chatter_count)
    batch = settings.event_location == "batch" or (
        settings.event_location == "auto" and n > BATCH_MIN_N
    )
    max_events = EVENTS_PER_AGENT * n if settings.max_events is None else settings.max_events
    max_graph = GRAPH_EVENTS_PER_AGENT * n if settings.max_graph_events is None else settings.max_graph_events
    events: list[list[Event]] = [[] for _ in range(K)]
    n_mode = np.zeros(K, np.int64)
    n_graph = np.zeros(K, np.int64)
    n_graph_logged = np.zeros(K, np.int64)
    late_switches = np.zeros(K, np.int64)
    status = [RunStatus.COMPLETED] * K
    message = [""] * K
    run_version = np.zeros(K, np.int64)
    l2_version = np.full(K, -1, np.int64)
    l2 = np.full(K, math.nan)
    steps_max = int(np.max(np.ceil(t_end / h))) + 64  # a row per step at most, plus event steps
    expect = steps_max
    if settings.record_every is not None:
        expect = min(steps_max, K * (int(float(np.max(t_end)) / settings.record_every) + 4))
    # preallocated up to RECORD_BYTES, grown by doubling beyond (a long run is not refused here)
    expect = min(expect, max(64, RECORD_BYTES // (8 * (N * y0.shape[1] + 4 * K) + 9 * N)))
    rec = _Recorder(K, N, y0.shape[1], expect)

    graph_stale = False  # the compiled loop changed links: hyb.graph is rebuilt when read

    def fresh_graph() -> None:
        nonlocal hyb, graph_stale
        if graph_stale:
            assert tracker is not None
            hyb = model.regraph(hyb, tracker.edges())
            graph_stale = False

    def lambda2_now() -> Array:
        fresh_graph()
        stale = np.flatnonzero(l2_version != run_version)
        for k in stale:
            l2[k] = _lambda2_block(hyb.graph.L, slice(k * n, (k + 1) * n), settings.lambda2_max_n)
            l2_version[k] = run_version[k]
        return l2

    t = np.zeros(K)
    done = t_end <= 0
    rec.record(t, y, hyb, np.ones(K, bool), lambda2_now())
    last_rec = np.zeros(K)
    steps = np.zeros(K, np.int64)
    nfev = 0
    bar = None
    if settings.progress:
        from tqdm import tqdm

        bar = tqdm(total=float(np.max(t_end)), unit="s", file=sys.stderr,
                   disable=not sys.stderr.isatty(),
                   bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]")  # fmt: skip
    rhs = model.stage_rhs
    shell = model.shell
    finish = t_end * (1 - 1e-14) - 1e-15
    fast = CompiledLoop(model) if settings.loop == "auto" and CompiledLoop.supports(model) else None
    python_runs: NDArray[np.bool_] | None = None  # runs whose next step the reference path does
    chunk = CHUNK_MIN
    y = np.array(y, dtype=float, order="C")  # the compiled loop advances it in place
    with np.errstate(all="ignore"):
        while not done.all():
            if fast is not None and python_runs is None:
                st = fast.stretch(y=y, hyb=hyb, t=t, h=h, t_end=t_end, finish=finish, done=done,
                                  zeno=zeno, tracker=tracker, stale=l2_version != run_version,
                                  last_rec=last_rec, record_every=settings.record_every,
                                  chunk=chunk, recorder=rec, locate=not batch, tol=tol,
                                  max_events=max_events, n_mode=n_mode)  # fmt: skip
                if st.steps:
                    y = st.y
                    t = st.t
                    steps += st.steps_run
                    done = st.done
                    nfev += st.nfev
                    if not (np.array_equal(st.target, hyb.target) and np.array_equal(st.mode, hyb.mode)):
                        hyb = hyb.with_selection(st.mode, st.target)
                    cols = zip(st.ev_t.tolist(), st.ev_agent.tolist(), st.ev_from.tolist(),
                               st.ev_to.tolist(), strict=True)  # fmt: skip
                    for tt, a, fm, tm in cols:
                        events[a // n].append(Event(tt, a % n, fm, tm, cause_of(fm, tm)))
                    l2_rows = np.repeat(l2[None], st.records, axis=0)
                    if tracker is not None:
                        assert st.cand is not None and st.on is not None and st.p_build is not None
                        tracker.cand, tracker.on, tracker.p_build = st.cand, st.on, st.p_build
                        tracker.rebuilds += st.rebuilds
                    if st.ch_step.size:
                        assert tracker is not None and radius is not None
                        nfev += _log_links(st, run, n, radius, tol, max_graph, n_graph,
                                           n_graph_logged, events)  # fmt: skip
                        # the next stretch reads the tracker's links, not hyb.graph: the
                        # Laplacian is rebuilt once something reads it (fresh_graph)
                        graph_stale = True
                        run_version[np.unique(run[st.ch_pairs[:, 0]])] += 1
                    if st.code == STOP_LAMBDA2:
                        l2_rows[-1] = lambda2_now()
                    rec.commit(st.records, l2_rows)
                    if bar is not None:
                        bar.update(float(np.sum(np.min(np.where(st.live, st.hs, np.inf), axis=1))))
                if st.code == STOP_PYTHON:
                    python_runs = ~done
                elif st.to_python.any():
                    python_runs = st.to_python & ~done
                if python_runs is not None and not python_runs.any():
                    python_runs = None
                if python_runs is not None:
                    chunk = CHUNK_MIN
                elif st.code == STOP_PAUSED:
                    chunk = min(max(CHUNK_MIN, 2 * st.steps), CHUNK_MAX)
                else:
                    chunk = min(2 * chunk, CHUNK_MAX)
                continue
            fresh_graph()  # a step on the reference path reads hyb.graph
            live = ~done if python_runs is None else python_runs & ~done
            python_runs = None
            hs = np.where(live, np.minimum(h, t_end - t), 0.0)
            model.prefetch(t, hs)
            k1 = model.rhs(t, y, hyb)
            if fast is not None:  # rk4_step's stage update on the compiled right-hand side
                y1 = fast.rk4(t, y, hs, hyb)
            else:
                y1 = rk4_step(rhs, t, y, hs, k1=k1, stages=(hyb,) * 4, rows=run)
            nfev += 4

            y1 = _stop_nonfinite(y1, y, t, hs, live, done, status, message, n)
            event_here = np.zeros(K, bool)
            if shell is not None and live.any():
                live_agent = live[run]
                sel = model.guards(y1, hyb)
                held_now = zeno.hold_until > t[run]
                diff = (sel.mode != hyb.mode) & ~held_now & live_agent
                changed = np.flatnonzero(diff)
                if changed.size and batch:
                    br = locate_batch(model, hyb, t, y, hs, k1, y1, changed, tol)
                    y1 = _stop_nonfinite(scheduled_step(model, hyb, t, y, hs, k1, br), y, t, hs, live,
                                         done, status, message, n)  # fmt: skip
                    nfev += 5
                    sw = br.mode != hyb.mode[br.agents]
                    ag, tau = br.agents[sw], br.tau[sw]
                    te = t[run[ag]] + tau
                    for a, tm, tt in zip(ag.tolist(), br.mode[sw].tolist(), te.tolist(), strict=True):
                        fm = int(hyb.mode[a])
                        events[a // n].append(Event(tt, a % n, fm, tm, cause_of(fm, tm)))
                    mode_upd = hyb.mode.copy()
                    tgt_upd = hyb.target.copy()
                    mode_upd[br.agents] = br.mode
                    tgt_upd[br.agents] = br.target
                    hyb = hyb.with_selection(mode_upd, tgt_upd)
                    sel = model.guards(y1, hyb)
                    late = np.flatnonzero((sel.mode != hyb.mode) & ~held_now & live[run])
                    for a in late.tolist():  # a second crossing, or one induced by a neighbour
                        fm, tm = int(hyb.mode[a]), int(sel.mode[a])
                        events[a // n].append(Event(float(t[a // n] + hs[a // n]), a % n, fm, tm,
                                                    cause_of(fm, tm)))  # fmt: skip
                    np.add.at(late_switches, run[late], 1)
                    np.add.at(n_mode, run[ag], 1)
                    np.add.at(n_mode, run[late], 1)
                    zeno.switched(np.concatenate([ag, late]),
                                  np.concatenate([te, t[run[late]] + hs[run[late]]]))  # fmt: skip
                elif changed.size:
                    s_ev, y_ev = locate_exact(model, hyb, t, y, hs, k1, y1, changed, tol,
                                              step=fast.rk4 if fast is not None else None)  # fmt: skip
                    nfev += 1
                    moved = s_ev < hs
                    sel_mode, sel_target = sel.mode, sel.target
                    if moved.any():
                        sel_ev = model.guards(y_ev, hyb)
                        # located at the step start (t + s == t), but no mode switches there (the
                        # locator and the guard disagree): a zero-length step would repeat forever,
                        # so the run steps on and switches at the step end (run.late_switches)
                        sw_ev = (sel_ev.mode != hyb.mode) & ~held_now & live_agent
                        stuck = moved & (t + s_ev <= t) & (np.bincount(run[sw_ev], minlength=K) == 0)
                        moved &= ~stuck
                        end = ~moved[run]
                        y1 = np.where(end[:, None], y1, y_ev)
                        hs = np.where(moved, s_ev, hs)
                        sel_mode = np.where(end, sel.mode, sel_ev.mode).astype(np.int8)
                        sel_target = np.where(end, sel.target, sel_ev.target)
                        if stuck.any():
                            late = stuck[run] & (sel_mode != hyb.mode) & ~held_now & live_agent
                            np.add.at(late_switches, run[late], 1)
                    sw = np.flatnonzero((sel_mode != hyb.mode) & ~held_now & live_agent)
                    te = t[run[sw]] + hs[run[sw]]
                    for a, tt in zip(sw.tolist(), te.tolist(), strict=True):
                        fm, tm = int(hyb.mode[a]), int(sel_mode[a])
                        events[a // n].append(Event(tt, a % n, fm, tm, cause_of(fm, tm)))
                    np.add.at(n_mode, run[sw], 1)
                    zeno.switched(sw, te)
                    event_here[run[sw]] = True
                    sel = replace(sel, mode=sel_mode, target=sel_target)
                keep = np.flatnonzero(held_now | ~live[run])  # held agents keep modes and targets
                mode_new, tgt_new = sel.mode.copy(), sel.target.copy()
                mode_new[keep] = hyb.mode[keep]
                tgt_new[keep] = hyb.target[keep]
                hyb = hyb.with_selection(mode_new, tgt_new)
            if tracker is not None and live.any():
                assert radius is not None
                pr, on = tracker.step(y[:, 0:2], y1[:, 0:2])
                if pr.size:
                    pr_run = run[pr[:, 0]]
                    np.add.at(n_graph, pr_run, 1)
                    log = _log_budget(pr_run, n_graph_logged, max_graph)
                    if log.size:  # located on the step's dense output, logged per run
                        k_end = model.rhs(t + hs, y1, hyb)
                        nfev += 1
                        lp = pr[log]
                        frac = _link_times(y, y1, k1, k_end, hs[run], lp, radius, tol)
                        te = t[pr_run[log]] + frac
                        for q, (i, j) in enumerate(lp.tolist()):
                            o = bool(on[log[q]])
                            events[i // n].append(Event(float(te[q]), i % n, 0 if o else 1,
                                                        1 if o else 0, "graph", j % n))  # fmt: skip
                    hyb = model.regraph(hyb, tracker.edges())
                    run_version[np.unique(pr_run)] += 1
            t = t + hs
            steps += live
            if bar is not None:
                bar.update(float(np.min(np.where(live, hs, np.inf))) if live.any() else 0.0)
            over = live & (n_mode > max_events)
            for k in np.flatnonzero(over).tolist():
                status[k] = RunStatus.EVENT_BUDGET
                message[k] = (f"more than max_events = {max_events} mode switches by "
                              f"t = {t[k]:.9g} (Zeno-like?)")  # fmt: skip
            ended = live & ((t >= finish) | over)
            if settings.record_every is None:
                rmask = live.copy()
            else:
                rmask = live & (event_here | (t - last_rec >= settings.record_every - 1e-12) | ended)
            y = y1
            done |= ended
            if rmask.any():
                rec.record(t, y, hyb, rmask, lambda2_now())
                last_rec = np.where(rmask, t, last_rec)
    if bar is not None:
        bar.close()
    # the final state of every run is recorded
    final = rec.last_times() != t
    if final.any():
        rec.record(t, y, hyb, final, lambda2_now())
    infos = [
        RunInfo(status=status[k], message=message[k], t_end=float(t_end[k]), max_step=float(h[k]),
                steps=int(steps[k]), nfev=nfev, dwell=zeno.dwell,
                event_location="batch" if batch else "exact", late_switches=int(late_switches[k]),
                regularised=tuple((a % n, tt) for a, tt in sorted(zeno.regularised.items())
                                  if a // n == k),
                graph_changes=int(n_graph[k]), graph_events_logged=int(n_graph_logged[k]))
        for k in range(K)
    ]  # fmt: skip
    return rec, events, infos


def _run_rows(samples: Any, idx: IntArray, rows: slice) -> Any:
    """``samples[idx, rows]`` of the recorder's ``(S, N)`` modes or targets, run by run (a fancy
    index into the whole batch costs far more than the copy itself)."""
    return samples[:, rows][idx]


def _traces(model: ClosedLoop, configs: Sequence[Any], rec: _Recorder, events: list[list[Event]],
            infos: list[RunInfo], wall: float) -> list[Trace]:  # fmt: skip
    from . import _numba_series

    K, n = model.K, model.n
    T, Y, modes, tgts, M, L2 = rec.arrays()  # (S, K), (S, N, w), (S, N), (S, N), (S, K), (S, K)
    out = []
    obstacles = model.obstacles
    pi = model.kind.value == "pi"
    for k in range(K):
        idx = np.flatnonzero(M[:, k])
        tk = T[idx, k]
        keep = np.ones(idx.size, bool)
        keep[:-1] = tk[1:] != tk[:-1]  # a switch at the start of a step replaces the sample
        idx = idx[keep]
        tk = T[idx, k]
        rows = slice(k * n, (k + 1) * n)
        S = idx.size
        p, v, x, f = np.empty((S, n, 2)), np.empty((S, n, 2)), np.empty((S, n, 5)), np.empty((S, 5))
        # one compiled pass over the run's samples: p, v, x (= w + phi(p) for (17)) and f, the
        # mean of phi(p) over agents (moments.swarm_moments(p), the same bits)
        _numba_series.run_samples(Y, idx, k * n, n, pi, p, v, x, f)
        cfg = configs[k]
        fs = np.asarray(cfg.reference.f_star(tk))
        G = cfg.gains.Gamma
        with np.errstate(all="ignore"):  # a run that blew up records huge (finite) values
            xi, V, U, psi = controller.psi_terms(v, x, f, fs, G, cfg.gains.nu,
                                                 controller.gains_weight(cfg.gains))
            flat = p.reshape(-1, 2)
            md = _kernels.min_distance_runs(flat, n, S)
            clear = (clearance(obstacles, flat).reshape(S, n).min(axis=1) if obstacles.k
                     else np.full(S, math.inf))  # fmt: skip
        tg = _run_rows(tgts, idx, rows)
        ag = (tg >= 0) & (tg < model.N)
        tg[ag] -= k * n
        ob = tg >= model.N
        tg[ob] = tg[ob] - model.N + n
        evs = tuple(sorted(events[k], key=lambda e: e.t))
        out.append(Trace(t=tk, p=p, v=v, x=x, f=f, f_star=fs, mode=_run_rows(modes, idx, rows),
                         target=tg, xi=xi, V=V, U=U, psi=psi, min_distance=md, clearance=clear,
                         lambda2=L2[idx, k], events=evs, config_name=cfg.name, wall_s=wall / K,
                         run=infos[k]))  # fmt: skip
    return out


def _analysis(trace: Trace, config: Any, intervals: list[tuple[float, float]]) -> PsiAnalysis:
    raw, pair, where = psi_rise(trace.t, trace.psi, intervals)
    safety = config.avoidance.safety_radius if config.avoidance is not None else 0.0
    return PsiAnalysis(
        constant_intervals=tuple(intervals),
        increase_raw=raw,
        increase_max=max(raw, 0.0),
        interval=pair if pair is not None and raw > 0 else None,
        where=where,
        tolerance=psi_tolerance(trace.t, psi_roundoff_scale(trace, config.gains.Gamma,
                                                            config.gains.nu,
                                                            P=controller.gains_weight(config.gains)),
                                         where),
        chattering=tuple(chattering(trace.events, window=config.sim.chatter_window,
                                    count=config.sim.chatter_count)),
        collisions=int(np.sum(trace.min_distance <= safety)),
    )  # fmt: skip


def _initial(configs: Sequence[Any], p0: Any, v0: Any) -> tuple[Array, Array]:
    n, K = configs[0].n, len(configs)
    out = []
    for name, given, attr in (("p0", p0, "p0"), ("v0", v0, "v0")):
        if given is None:
            arr = np.stack([np.asarray(getattr(c.swarm, attr), dtype=float) for c in configs])
        else:
            arr = np.array(given, dtype=float)
            if K == 1 and arr.ndim == 2:
                arr = arr[None]
        if arr.shape != (K, n, 2) or not np.all(np.isfinite(arr)):
            shape = arr.shape[1:] if K == 1 and arr.ndim == 3 else arr.shape
            want = f"({n}, 2)" if K == 1 else f"({K}, {n}, 2)"
            raise ConfigError(name, f"expected a finite array of shape {want}, got shape {shape}")
        out.append(arr.reshape(K * n, 2))
    return out[0], out[1]


def _run_batch(configs: Sequence[Any], p0: Array, v0: Array, t_end: Array, settings: Settings,
               requested: Any, field: str = "sim.t_end") -> list[Trace]:  # fmt: skip
    wall0 = time.perf_counter()
    model = ClosedLoop.from_configs(configs)
    y0 = model.initial_state(p0, v0)
    req = np.broadcast_to(np.asarray(requested, dtype=float), (model.K,))
    # each run's step depends on that run only, so a batch run equals its solo run
    hyb0 = model.initial_hybrid(y0)
    rate = model.fastest_linear_rate(y0, hyb0)
    stable = stable_step(rate)
    h = np.array([_step_for_one(float(req[k]), float(stable[k]), float(rate[k]), settings)
                  for k in range(model.K)])  # fmt: skip
    worst = int(np.argmax(t_end / h))
    check_step_budget(float(t_end[worst]), float(h[worst]), field)
    rec, events, infos = _integrate(model, configs, y0, t_end=t_end, h=h, settings=settings,
                                    hyb0=hyb0)  # fmt: skip
    infos = [replace(i, requested_step=float(req[k]), stable_step=float(stable[k]),
                     stiffness_rate=float(rate[k])) for k, i in enumerate(infos)]  # fmt: skip
    return _traces(model, configs, rec, events, infos, time.perf_counter() - wall0)


def _step_for_one(requested: float, stable: float, rate: float, settings: Settings) -> float:
    """The step of one run from the stiffness prediction (module docstring)."""
    if requested <= stable:
        return requested
    if settings.stiffness == "refuse":
        raise ConfigError("sim.max_step", f"max_step = {requested:g} s exceeds RK4's stability limit "
                          f"on the fastest linear mode (rate <= {rate:.6g} 1/s: damping B + "
                          f"Dphi^T Delta Dphi, the Gamma coupling, the estimator); the largest stable max_step is {stable:.6g} s")  # fmt: skip
    return STABLE_FRACTION * stable


def simulate_batch(
    configs: Any,
    *,
    p0: Any = None,
    v0: Any = None,
    settings: Settings | None = None,
    **overrides: Any,
) -> list[Trace]:
    """Simulate K runs of equal shape as one state (see the module docstring).

    Parameters
    ----------
    configs : Config or sequence of Config
        One config (then ``p0``/``v0`` give the K starts, ``(K, n, 2)``) or K
        configs of equal shape (same ``n``, estimator kind, avoidance, network kind).
    p0, v0 : array_like (K, n, 2), optional
        Initial positions / velocities of every run (default: each config's).
    settings : Settings, optional; ``**overrides`` replace its fields.

    Returns
    -------
    list of Trace, one per run, each as :func:`simulate` would return it
    (``wall_s`` is the batch's wall time divided by K).
    """
    s = _settings(settings, overrides)
    if hasattr(configs, "swarm"):
        K = 1 if p0 is None else int(np.shape(p0)[0])
        if p0 is None and v0 is not None:
            K = int(np.shape(v0)[0])
        cfgs = [configs] * K
    else:
        cfgs = list(configs)
    if not cfgs:
        return []
    for c in cfgs[1:]:
        if c.sim != cfgs[0].sim and (s.max_step is None or s.t_end is None):
            raise ConfigError("sim", "runs of a batch must share the [sim] section (or pass "
                              "t_end= and max_step=)")  # fmt: skip
    P0, V0 = _initial(cfgs, p0, v0)
    te = float(cfgs[0].sim.t_end if s.t_end is None else s.t_end)
    h = float(cfgs[0].sim.max_step if s.max_step is None else s.max_step)
    K = len(cfgs)
    check_step_budget(te, h, "sim.t_end" if s.t_end is None else "t_end")
    deployed = [c.deployment is not None and not c.deployment.trivial for c in cfgs]
    if any(deployed):  # [deployment]: sampled, delayed, lossy, saturated (hyswarm.deployment)
        from .deployment.sim import simulate_deployment, simulate_deployment_batch

        if not all(deployed):
            raise ConfigError("deployment", "runs of a batch must all have a [deployment] "
                              "section or all be idealised")  # fmt: skip
        # runs of equal shape as one state, each its solo run bit for bit (issue 15)
        dtraces = simulate_deployment_batch(cfgs, t_end=te, max_step=h, p0=P0.reshape(K, -1, 2),
                                            v0=V0.reshape(K, -1, 2), record_every=s.record_every)  # fmt: skip
        out: list[Trace] = []
        for tr, c in zip(dtraces, cfgs, strict=True):
            an = _analysis(tr, c, c.reference.constant_intervals(te))
            if an.increase_max > an.tolerance and an.interval is not None and an.where is not None:
                if c.deployment.control_period > 0:  # the period is the model's: same run
                    rh = an.increase_max
                else:  # messages every max_step: re-run with half of it
                    k = len(out)
                    half = simulate_deployment(c, t_end=min(te, an.interval[1] + h), max_step=0.5 * h,
                                               p0=P0.reshape(K, -1, 2)[k], v0=V0.reshape(K, -1, 2)[k])  # fmt: skip
                    rh = max(psi_rise(half.t, half.psi, [(an.where[0], min(an.where[1], an.interval[1]))])[0], 0.0)
                ratio = rh / an.increase_max
                surv = True if ratio >= HALVING_SURVIVES else (False if ratio <= HALVING_SHRINKS else None)
                an = replace(an, half_step=rh, ratio=ratio, survives_halving=surv)
            out.append(replace(tr, analysis=an, safety=assess_trace(tr, c)))
        return out
    traces = _run_batch(cfgs, P0, V0, np.full(K, te), s, h)
    traces = [replace(tr, analysis=_analysis(tr, c, c.reference.constant_intervals(te)))
              for tr, c in zip(traces, cfgs, strict=True)]  # fmt: skip
    if s.assess_safety:  # distances between samples (hyswarm.safety)
        traces = [replace(tr, safety=assess_trace(tr, c)) for tr, c in zip(traces, cfgs, strict=True)]
    if s.check_halving:
        traces = _halving(traces, cfgs, P0.reshape(K, -1, 2), V0.reshape(K, -1, 2), s)
    return traces


def _halving(traces: list[Trace], cfgs: Sequence[Any], P0: Array, V0: Array,
             s: Settings) -> list[Trace]:  # fmt: skip
    """Re-run every run whose Ψ rises above round-off with half the step (one sub-batch)."""
    todo = [k for k, tr in enumerate(traces)
            if tr.analysis.increase_max > tr.analysis.tolerance
            and tr.run.status is RunStatus.COMPLETED]  # fmt: skip
    if not todo:
        return traces
    hs = np.array([traces[k].run.max_step for k in todo])
    ends = np.array([min(traces[k].run.t_end, traces[k].analysis.interval[1] + hk)  # type: ignore[index]
                     for k, hk in zip(todo, hs, strict=True)])  # fmt: skip
    sub = replace(s, record_every=None, progress=False, stiffness="auto")
    halves = _run_batch([cfgs[k] for k in todo], P0[todo].reshape(-1, 2), V0[todo].reshape(-1, 2),
                        ends, sub, 0.5 * hs)  # fmt: skip
    out = list(traces)
    for k, half in zip(todo, halves, strict=True):
        an = traces[k].analysis
        assert an.interval is not None and an.where is not None
        t2 = an.interval[1]
        a, b = an.where
        rh, _, _ = psi_rise(half.t, half.psi, [(a, min(b, t2))])
        ratio = max(rh, 0.0) / an.increase_max
        surv = True if ratio >= HALVING_SURVIVES else (False if ratio <= HALVING_SHRINKS else None)
        out[k] = replace(traces[k], wall_s=traces[k].wall_s + half.wall_s,
                         analysis=replace(an, half_step=max(rh, 0.0), ratio=ratio,
                                          survives_halving=surv))  # fmt: skip
    return out


def simulate(
    config: Any,
    *,
    settings: Settings | None = None,
    p0: Any = None,
    v0: Any = None,
    **overrides: Any,
) -> Trace:
    """Simulate the hybrid closed loop of ``config`` (see the module docstring).

    Parameters
    ----------
    config : hyswarm.config.Config
    settings : Settings, optional
        Frozen settings; keyword ``overrides`` (``t_end=``, ``max_step=``,
        ``record_every=``, ``check_halving=``, ``max_events=``,
        ``event_location=``, ``stiffness=``, ...) replace its fields.
    p0, v0 : array_like (n, 2), optional
        Override the initial positions / velocities.

    Returns
    -------
    Trace
    """
    if p0 is not None:
        p0 = np.asarray(p0, dtype=float)[None] if np.ndim(p0) == 2 else np.asarray(p0, dtype=float)
    if v0 is not None:
        v0 = np.asarray(v0, dtype=float)[None] if np.ndim(v0) == 2 else np.asarray(v0, dtype=float)
    s = _settings(settings, overrides)
    return simulate_batch([config], p0=p0, v0=v0, settings=s)[0]


def cli_main(args: Any) -> int:
    """``hyswarm simulate CONFIG [--out TRACE] [--json SUMMARY] [--t-end T] [--no-progress]``."""
    from .config import load_config

    config = load_config(args.config)
    t_end = getattr(args, "t_end", None)
    if t_end is not None and not (math.isfinite(t_end) and t_end > 0):
        raise ConfigError("--t-end", f"expected a positive end time, got {t_end!r}")
    if t_end is not None:
        check_step_budget(t_end, config.sim.max_step, "--t-end")
    trace = simulate(config, t_end=t_end, progress=not getattr(args, "no_progress", False))
    checks = trace_checks(trace, config)
    result = Result(tuple(checks))
    s = trace.summary()
    print(f"{config.name}: t = {s['t_final']:.6g} s ({s['status']}), final Xi = {s['Xi']:.6g}, "
          f"min distance = {s['min_distance']:.6g}, min clearance = {s['min_clearance']:.6g}, "
          f"switches = {s['switches']}, psi rise = {s['psi_increase_max']:.3g}, "
          f"wall = {s['wall_s']:.2f} s")  # fmt: skip
    for c in checks:
        print(f"  [{c.status}] {c.id}: {c.detail}")
    print(f"verdict: {result.verdict}")
    if getattr(args, "out", None):
        from .report import trace_report_meta

        # `hyswarm report TRACE.npz` shows these checks and the gain set
        rep = {"checks": [c.to_dict() for c in checks], "meta": trace_report_meta(config)}
        replace(trace, report=rep).save(args.out)
    if getattr(args, "json", None):
        _io.write_json(args.json, {**s, **result.to_dict()})
    return result.exit_code
