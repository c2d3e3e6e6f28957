r"""The closed loop as one frozen object: law (16), estimators (13)/(14)/(17), avoidance (21).

:class:`ClosedLoop` is built once (:meth:`ClosedLoop.from_configs`) from one
:class:`~hyswarm.config.Config` or from K configs of equal shape (a *batch*:
same ``n``, estimator kind, avoidance and network kind; gains, references,
fixed edge sets and initial conditions may differ per run).  It holds no
mutable state: everything that changes during a run travels in a
:class:`Hybrid` value that is passed in and returned.

State layout
    ``y`` is ``(N, 4 + w)`` with ``N = K n`` agent rows (run ``k`` owns rows
    ``k n .. (k+1) n - 1``): columns ``0:2`` position, ``2:4`` velocity, ``4:``
    the estimator state of width ``w`` (5: ``w`` of (17) or ``x`` of (13); 10:
    ``x, ẋ`` of (14)).  Times are per run: ``t`` is a scalar or ``(K,)``.

API (pure functions of their arguments)
    ``model.rhs(t, y, hybrid) -> dy/dt``  the closed-loop right-hand side with the
        modes, targets and graph of ``hybrid`` held;
    ``model.accel(t, y, hybrid) -> (N, 2)``  the acceleration (law + avoidance);
    ``model.guards(y, hybrid) -> Selection``  the shell test of every agent
        (:func:`hyswarm.avoidance.select`): the mode each agent *should* be in;
    ``model.psi(t, y) -> (K,)``  Ψ (18) of each run (:func:`hyswarm.controller.psi`);
    ``model.f_star(t) -> (N, 5)``  each agent's reference f*(t) of its run;
    ``model.initial_state(p0, v0)``, ``model.initial_hybrid(y)``, ``model.regraph(y, hybrid)``.

Hybrid state (:class:`Hybrid`, frozen)
    ``mode`` (N,) int8, ``target`` (N,) int64 (``-1`` none, ``j < N`` agent row
    ``j``, ``N + k`` obstacle ``k``), ``graph`` (:class:`Graph`: edges, Laplacian,
    the factorisation of ``I + L`` for (14), a version counter), ``blend``
    (switches scheduled inside a step, :class:`Blend`).  Two fields exist for a
    deployment stage (issue 15) and are ``None`` in the idealised model:

    * ``accel_hold`` (N, 2): a zero-order-held acceleration used *instead of*
      the law and avoidance forces (the sampled controller's last output);
    * ``seen`` (N, w'): the neighbours' estimator values *as received* (delayed or
      lost messages: the last value that arrived), used in every Laplacian product
      of the estimator, ``(L u)_i = L_ii u_i + sum_{j != i} L_ij seen_j``; ``w' = 5``
      (the estimates ``x``) for (17) and (13), ``10`` (``x, ẋ``) for (14);
    * ``accel_max`` (N,): the command saturated in norm inside the right-hand side
      (continuous control with a saturating actuator).

Graph providers (:class:`FixedGraph`, :class:`RadiusGraph`) build the block-diagonal
graph of a batch and, for radius graphs, detect its changes incrementally
(:meth:`ClosedLoop.regraph`): the Laplacian and its factorisation are rebuilt
only when an edge changes.
"""

from __future__ import annotations

import enum
import functools
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from . import consensus, controller, moments
from ._kernels import _jit
from .avoidance import ObstacleSet, Selection, Shell, avoidance_acceleration
from .errors import ConfigError

__all__ = [
    "Blend",
    "ClosedLoop",
    "EstimatorKind",
    "FixedGraph",
    "Graph",
    "Hybrid",
    "RadiusGraph",
    "saturate",
]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


class EstimatorKind(enum.Enum):
    """Estimator of the closed loop: PI (17), dynamic consensus (13), ramp tracking (14)."""

    PI = "pi"
    DYNAMIC = "dynamic"
    RAMP = "ramp"

    @property
    def width(self) -> int:
        """Columns of estimator state per agent."""
        return 10 if self is EstimatorKind.RAMP else 5


@dataclass(frozen=True)
class Graph:
    """The communication graph of a batch: block diagonal over runs, global agent rows.

    ``edges`` ``(m, 2)`` with ``i < j`` (rows sorted), ``L`` its Laplacian (CSR),
    ``degree`` the weighted degrees, ``ramp`` the factorisation of ``I + L``
    (estimator (14) only), ``version`` bumped on every change.
    """

    edges: IntArray
    L: sp.csr_array
    degree: Array
    ramp: consensus.RampSolver | None
    version: int = 0

    @classmethod
    def build(cls, edges: IntArray, N: int, *, ramp: bool, version: int = 0) -> Graph:
        e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        w = np.ones(e.shape[0])
        rows = np.concatenate([e[:, 0], e[:, 1], np.arange(N)])
        cols = np.concatenate([e[:, 1], e[:, 0], np.arange(N)])
        deg = np.bincount(e.ravel(), minlength=N).astype(np.float64)
        data = np.concatenate([-w, -w, deg])
        # canonical CSR directly (edges are unique, so no duplicates): rows, then columns
        order = np.argsort(rows * N + cols, kind="stable")
        indptr = np.zeros(N + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=N), out=indptr[1:])
        L = sp.csr_array((data[order], cols[order], indptr), shape=(N, N))
        L.has_sorted_indices = True
        solver = consensus.RampSolver(L) if ramp else None
        return cls(e, L, deg, solver, version)

    @property
    def max_degree(self) -> float:
        return float(self.degree.max()) if self.degree.size else 0.0


@dataclass(frozen=True)
class Blend:
    """Switches inside a step: agents, per-agent weight of the new mode, new modes and targets."""

    agents: IntArray
    theta: Array
    mode: NDArray[np.int8]
    target: IntArray


@dataclass(frozen=True)
class Hybrid:
    """Everything held during a step (see the module docstring)."""

    mode: NDArray[np.int8]
    target: IntArray
    graph: Graph
    blend: Blend | None = None
    accel_hold: Array | None = None
    seen: Array | None = None
    accel_max: Array | None = None
    r"""(N,) norm bound of each agent's acceleration (deployment, issue 15): the command is
    saturated inside the right-hand side, :math:`u \mapsto u\min(1, a_{max}/|u|)`
    (``inf`` rows are unlimited); ``None`` in the idealised model."""

    @functools.cached_property
    def active(self) -> IntArray:
        """Agents with an avoidance target (computed once per hybrid value)."""
        return np.flatnonzero(self.target >= 0)

    def with_selection(self, mode: NDArray[np.int8], target: IntArray) -> Hybrid:
        return replace(self, mode=np.array(mode, dtype=np.int8), target=np.array(target, dtype=np.int64))


@dataclass(frozen=True)
class FixedGraph:
    """A fixed topology per run (named or explicit edges)."""

    edges: IntArray
    """Global edges of the whole batch."""

    radius: None = None


@dataclass(frozen=True)
class RadiusGraph:
    """The communication-radius graph ``|p_i - p_j| <= radius`` within each run."""

    radius: float


_NO_DELTA = np.zeros((0, 5, 5))
_KIND = {"pi": 0, "dynamic": 1, "ramp": 2}


def saturate(a: Array, amax: Array) -> None:
    """Scale each row of ``a`` (N, 2) in place to norm at most ``amax`` (N,) (``inf``: none)."""
    un = np.hypot(a[:, 0], a[:, 1])
    over = un > amax
    if over.any():
        a[over] *= (amax[over] / un[over])[:, None]


def _same_reference(a: Any, b: Any) -> bool:
    """Two references with the same waypoint times and shapes (hence the same f*)."""
    return bool(np.array_equal(a._t, b._t) and np.array_equal(a._shape, b._shape))


def _tile(arrs: Sequence[Array]) -> Array:
    return np.ascontiguousarray(np.concatenate([np.asarray(a, dtype=float) for a in arrs]))


@dataclass(frozen=True)
class ClosedLoop:
    """The closed loop of a batch of K runs of ``n`` agents (see the module docstring)."""

    n: int
    K: int
    kind: EstimatorKind
    B: Array
    """(N, 2, 2)."""
    Gamma: Array
    """(K, 5, 5)."""
    Gamma_agent: Array
    """(N, 5, 5): each agent's run's Γ (views of ``Gamma``)."""
    Delta: Array | None
    """(N, 5, 5), ``None`` when zero for every agent."""
    nu: Array
    """(K,)."""
    gamma: Array
    """(N, 1) forgetting factor of (17)."""
    alpha: Array
    """(N, 1) gain of (14)."""
    references: tuple[Any, ...]
    """One :class:`~hyswarm.config.Reference` per run."""
    avoidance: Any
    obstacles: ObstacleSet
    shell: Shell | None
    provider: FixedGraph | RadiusGraph
    w0: Array
    """(N, 5) initial w of (17)."""
    run_of: IntArray = field(repr=False)
    _same_reference: bool = field(repr=False, default=True)
    psi_P: tuple[Array | None, ...] = field(repr=False, default=())
    """Per run: the weight P of Ψ (``gains.P``), ``None`` for the paper's (1+ν)I."""
    _memo: dict[Any, Array] = field(repr=False, default_factory=dict, compare=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_configs(cls, configs: Sequence[Any]) -> ClosedLoop:
        """Build the model of one config or of a batch of equal shape (ConfigError if not)."""
        c0 = configs[0]
        n, K = c0.n, len(configs)
        for k, c in enumerate(configs[1:], start=1):
            for what, a, b in (
                ("swarm.n", c.n, n),
                ("estimator.kind", c.estimator.kind, c0.estimator.kind),
                ("network.topology", c.network.topology == "radius", c0.network.topology == "radius"),
                ("network.radius", c.network.radius, c0.network.radius),
                ("avoidance", repr(c.avoidance), repr(c0.avoidance)),
            ):
                if a != b:
                    raise ConfigError(what, f"batch run {k} has {a!r}, run 0 has {b!r}: runs of a "
                                      "batch must have equal shape")  # fmt: skip
        kind = EstimatorKind(c0.estimator.kind)
        Gam = np.stack([np.asarray(c.gains.Gamma, dtype=float) for c in configs])
        run_of = np.repeat(np.arange(K), n)
        delta = _tile([c.gains.Delta for c in configs])
        av = c0.avoidance
        if c0.network.topology == "radius":
            provider: FixedGraph | RadiusGraph = RadiusGraph(float(c0.network.radius))
        else:
            ed = [np.asarray(c.network.edges, dtype=np.int64).reshape(-1, 2) + k * n
                  for k, c in enumerate(configs)]  # fmt: skip
            provider = FixedGraph(np.concatenate(ed) if ed else np.zeros((0, 2), np.int64))
        refs = tuple(c.reference for c in configs)
        same = all(r is refs[0] or _same_reference(r, refs[0]) for r in refs[1:])
        return cls(
            n=n, K=K, kind=kind,
            B=_tile([c.gains.B for c in configs]),
            Gamma=Gam, Gamma_agent=Gam[run_of],
            Delta=delta if np.any(delta) else None,
            nu=np.array([float(c.gains.nu) for c in configs]),
            psi_P=tuple(controller.gains_weight(c.gains) for c in configs),
            gamma=np.repeat([float(c.estimator.gamma) for c in configs], n)[:, None],
            alpha=np.repeat([float(c.estimator.alpha) for c in configs], n)[:, None],
            references=refs,
            avoidance=av,
            obstacles=ObstacleSet(av.obstacles if av is not None else ()),
            shell=Shell.from_config(av) if av is not None else None,
            provider=provider,
            w0=_tile([c.estimator.w0 for c in configs]),
            run_of=run_of,
            _same_reference=same,
        )  # fmt: skip

    @property
    def N(self) -> int:
        return self.n * self.K

    @property
    def width(self) -> int:
        return 4 + self.kind.width

    # ------------------------------------------------------------------ state
    @staticmethod
    def positions(y: Array) -> Array:
        return y[:, 0:2]

    @staticmethod
    def velocities(y: Array) -> Array:
        return y[:, 2:4]

    def estimates(self, y: Array) -> Array:
        """Each agent's estimate ``x_i`` of the swarm moments, (N, 5)."""
        if self.kind is EstimatorKind.PI:
            return y[:, 4:9] + moments.phi(y[:, 0:2])
        return y[:, 4:9]

    def initial_state(self, p0: Array, v0: Array) -> Array:
        """``y(0)``: ``w(0) = estimator.w0`` (17); ``x(0) = φ(p0)`` (13), also ``ẋ(0) = Dφ(p0) v0`` (14)."""
        p0 = np.asarray(p0, dtype=float).reshape(self.N, 2)
        v0 = np.asarray(v0, dtype=float).reshape(self.N, 2)
        if self.kind is EstimatorKind.PI:
            s = self.w0
        elif self.kind is EstimatorKind.DYNAMIC:
            s = moments.phi(p0)
        else:
            xd = np.einsum("nkj,nj->nk", moments.dphi(p0), v0)
            s = np.concatenate([moments.phi(p0), xd], axis=1)
        return np.ascontiguousarray(np.concatenate([p0, v0, s], axis=1))

    def graph_edges(self, p: Array) -> IntArray:
        """Edges of the provider's graph at positions ``p`` (global rows, within runs)."""
        if isinstance(self.provider, FixedGraph):
            return self.provider.edges
        from ._kernels import radius_pairs

        return radius_pairs(p, self.provider.radius, self.n, self.K)

    def initial_hybrid(self, y: Array) -> Hybrid:
        """All agents in N, then the shell test applied once (so a start inside a shell avoids)."""
        g = Graph.build(self.graph_edges(y[:, 0:2]), self.N, ramp=self.kind is EstimatorKind.RAMP)
        h = Hybrid(np.zeros(self.N, np.int8), np.full(self.N, -1, np.int64), g)
        if self.shell is not None:
            sel = self.guards(y, h)
            h = h.with_selection(sel.mode, sel.target)
        return h

    def regraph(self, hybrid: Hybrid, edges: IntArray) -> Hybrid:
        """``hybrid`` with the graph of ``edges`` (Laplacian and factorisation rebuilt)."""
        g = Graph.build(edges, self.N, ramp=self.kind is EstimatorKind.RAMP,
                        version=hybrid.graph.version + 1)  # fmt: skip
        return replace(hybrid, graph=g)

    # ------------------------------------------------------------------ reference
    def f_star_runs(self, t: Any) -> Array:
        """f*(t) of every run, (K, 5); ``t`` scalar or (K,) (:meth:`Reference.f_star`).

        Memoised on the last few times (:meth:`prefetch` fills the memo with a step's three
        stage times in one vectorised call); the memo only caches a pure function.
        """
        key = self._key(t)
        hit = self._memo.get(key)
        if hit is not None:
            return hit
        tt = np.broadcast_to(np.asarray(t, dtype=float), (self.K,))
        out = self._f_star_times(tt[None])[0]
        self._remember(key, out)
        return out

    def _key(self, t: Any) -> Any:
        if isinstance(t, np.ndarray) and t.shape == (self.K,) and t.dtype == np.float64:
            return float(t[0]) if self.K == 1 else t.tobytes()
        if self.K == 1:
            return float(t) if np.ndim(t) == 0 else float(np.asarray(t).reshape(-1)[0])
        return np.broadcast_to(np.asarray(t, dtype=float), (self.K,)).tobytes()

    def _f_star_times(self, tt: Array) -> Array:
        """f* at times ``tt`` (m, K) of every run, (m, K, 5) (:meth:`Reference.f_star`; inside a
        constant-f* interval that is the interval's value)."""
        if self._same_reference:
            return np.asarray(self.references[0].f_star(tt))
        return np.stack([np.asarray(r.f_star(tt[:, k])) for k, r in enumerate(self.references)],
                        axis=1)  # fmt: skip

    def _remember(self, key: Any, value: Array) -> None:
        memo = self._memo
        if len(memo) >= 12:
            memo.pop(next(iter(memo)))
        value.setflags(write=False)
        memo[key] = value

    def prefetch(self, t: Any, h: Any) -> None:
        """Evaluate f* at a step's stage times ``t, t + h/2, t + h`` at once (into the memo)."""
        tt = np.broadcast_to(np.asarray(t, dtype=float), (self.K,))
        hh = np.broadcast_to(np.asarray(h, dtype=float), (self.K,))
        times = np.stack([tt, tt + 0.5 * hh, tt + hh])
        vals = self._f_star_times(times)
        for m in range(3):
            key = self._key(times[m])
            if key not in self._memo:
                self._remember(key, np.ascontiguousarray(vals[m]))

    def f_star_steps(self, ts: Array, th: Array, t1: Array) -> Array:
        """f* at the stage times of ``m`` steps at once, ``(m, 3, K, 5)`` (compiled loop).

        The values are those :meth:`prefetch` gives each step's stage times ``ts[s], th[s],
        t1[s]`` (``(m, K)`` each): :meth:`Reference.f_star`'s.
        """
        times = np.stack([ts, th, t1], axis=1)  # (m, 3, K)
        m = times.shape[0]
        return self._f_star_times(times.reshape(3 * m, self.K)).reshape(m, 3, self.K, 5)

    def f_star(self, t: Any) -> Array:
        """Each agent's reference f*(t) of its run, (N, 5)."""
        fs = self.f_star_runs(t)
        return fs[self.run_of] if self.K > 1 else np.broadcast_to(fs[0], (self.N, 5))

    # ------------------------------------------------------------------ dynamics
    def _avoidance(self, y: Array, hybrid: Hybrid, a: Array) -> None:
        """Add the avoidance forces of (21) (and a scheduled blend) to ``a`` in place."""
        act = hybrid.active
        bl = hybrid.blend
        if not act.size and bl is None:
            return
        p, v = y[:, 0:2], y[:, 2:4]
        av = self.avoidance
        kw = {"k_gyro": av.k_gyro, "k_brake": av.k_brake}
        if act.size:
            a += avoidance_acceleration(p, v, hybrid.mode, hybrid.target, self.obstacles,
                                        active=act, **kw)  # fmt: skip
        if bl is not None and bl.agents.size:
            mode = hybrid.mode.copy()
            target = hybrid.target.copy()
            mode[bl.agents], target[bl.agents] = bl.mode, bl.target
            old = avoidance_acceleration(p, v, hybrid.mode, hybrid.target, self.obstacles,
                                         active=bl.agents[hybrid.target[bl.agents] >= 0], **kw)  # fmt: skip
            new = avoidance_acceleration(p, v, mode, target, self.obstacles,
                                         active=bl.agents[bl.target >= 0], **kw)  # fmt: skip
            a[bl.agents] += bl.theta[:, None] * (new[bl.agents] - old[bl.agents])

    def _law(self, t: Any, y: Array) -> tuple[Array, Array]:
        """Estimates (N, 5) and the law-(16) accelerations (N, 2) (compiled kernel)."""
        N = y.shape[0]
        x = np.empty((N, 5))
        a = np.empty((N, 2))
        fs = self.f_star_runs(t)
        if self.K > 1:
            fs = fs[self.run_of]
        G = self.Gamma if self.K == 1 else self.Gamma_agent
        D = self.Delta if self.Delta is not None else _NO_DELTA
        _jit().law(y, fs, self.B, G, D, _KIND[self.kind.value], x, a)
        return x, a

    def accel(self, t: Any, y: Array, hybrid: Hybrid) -> Array:
        """Acceleration of every agent: law (16) plus the avoidance forces of (21)."""
        if hybrid.accel_hold is not None:
            return np.array(hybrid.accel_hold, dtype=float)
        _, a = self._law(t, y)
        self._avoidance(y, hybrid, a)
        if hybrid.accel_max is not None:
            saturate(a, hybrid.accel_max)
        return a

    def rhs(self, t: Any, y: Array, hybrid: Hybrid) -> Array:
        """``dy/dt`` with ``hybrid`` held (see the module docstring for the estimators).

        Law (16) and the estimator run as compiled kernels (:mod:`hyswarm._numba_kernels`;
        :func:`hyswarm.controller.control_law` and :mod:`hyswarm.consensus` are the
        reference formulas they are tested against); the avoidance forces are added in numpy
        for the avoiding agents only; (14)'s ``(I + L) ẍ = b`` is solved with the graph's LU.
        """
        x, a = self._law(t, y)
        if hybrid.accel_hold is not None:
            a = np.array(hybrid.accel_hold, dtype=float)
        else:
            self._avoidance(y, hybrid, a)
        if hybrid.accel_max is not None:
            saturate(a, hybrid.accel_max)
        out = np.empty_like(y)
        out[:, 0:2] = y[:, 2:4]
        out[:, 2:4] = a
        L = hybrid.graph.L
        kind = _KIND[self.kind.value]
        if hybrid.seen is not None:
            _jit().estimator(y, x, a, hybrid.seen, L.indptr, L.indices, L.data, self.gamma,
                             self.alpha, kind, out)  # fmt: skip
        else:  # the loop's own values: the same sums (test_simulate), without the branch
            _jit().estimator_ideal(y, x, a, L.indptr, L.indices, L.data, self.gamma, self.alpha,
                                   kind, out)  # fmt: skip
        if self.kind is EstimatorKind.RAMP:
            assert hybrid.graph.ramp is not None
            out[:, 9:14] = hybrid.graph.ramp.solve_factored(out[:, 9:14])
        return out

    def stage_rhs(self, t: Any, y: Array, hybrid: Hybrid) -> Array:
        """:meth:`rhs` with the hybrid state as the per-stage argument of :func:`hyswarm.solver.rk4_step`."""
        return self.rhs(t, y, hybrid)

    def guards(self, y: Array, hybrid: Hybrid) -> Selection:
        """Shell test of every agent at ``y`` given the held modes/targets (hysteresis)."""
        from .events import full_selection

        return full_selection(self, y, hybrid)

    def psi(self, t: Any, y: Array) -> Array:
        """Ψ (18) of every run at ``(t, y)``, (K,)."""
        K, n = self.K, self.n
        p = y[:, 0:2].reshape(K, n, 2)
        f = moments.swarm_moments(p)
        fs = self.f_star_runs(t)
        x = self.estimates(y).reshape(K, n, 5)
        v = y[:, 2:4].reshape(K, n, 2)
        return np.array([float(controller.psi(v[k], x[k], f[k], fs[k], self.Gamma[k], self.nu[k],
                                              self.psi_P[k] if self.psi_P else None))
                         for k in range(K)])  # fmt: skip

    # ------------------------------------------------------------------ stiffness
    def fastest_linear_rate(self, y: Array, hybrid: Hybrid) -> Array:
        r"""Bound on the fastest linear rate of each run's closed loop (1/s), (K,).

        :func:`hyswarm.stiffness.rate_bound` (damping with Δ, the Γ coupling through Dφ, the
        estimator) at the state ``y`` and, at rest on target, at the start formation moved
        onto every waypoint (:func:`hyswarm.stiffness.formations`);
        :math:`\lambda_{max}(L) \le \min(n, 2 d_{max})` (unit weights; ``d_max`` at ``y``).
        Agents avoiding at ``y`` add braking and turning :math:`(k_b + k_g)/d` with ``d`` at
        least ``avoidance.safety_radius`` (when positive).  :math:`k_b/d` grows without bound
        as ``d -> 0``, so no step is stable for every avoidance encounter: those are left to
        event location and the step-halving check.
        """
        from .stiffness import formations, rate_bound

        K, n, N = self.K, self.n, self.N
        err = self.estimates(y) - self.f_star_runs(0.0)[self.run_of]
        lam = np.minimum(float(n), 2.0 * hybrid.graph.degree.reshape(K, n).max(axis=1))
        av = self.avoidance
        rows, pts = [np.arange(N)], [y[:, 0:2]]
        for k, ref in enumerate(self.references):  # every waypoint, every agent of the run
            fs = ref.f_star(np.array([w.t for w in ref.waypoints]))
            P = formations(y[k * n:(k + 1) * n, 0:2], fs)  # (W, n or 4, 2)
            idx = np.arange(k * n, (k + 1) * n)
            rows.append(np.broadcast_to(idx if P.shape[1] == n else idx[:1], P.shape[:2]).ravel())
            pts.append(P.reshape(-1, 2))
        r = np.concatenate(rows)
        v = np.zeros((r.size, 2))  # the first N samples are the state, the others at rest on target
        v[:N] = y[:, 2:4]
        e = np.zeros((r.size, 5))
        e[:N] = err
        brake = np.zeros(r.size)
        if av is not None and av.safety_radius > 0:
            brake[hybrid.active] = (av.k_brake + av.k_gyro) / av.safety_radius
        # gains as tables with each sample's row (no (samples, 5, 5) copies)
        return rate_bound(np.concatenate(pts), self.B, self.Gamma, self.Delta, v=v, err=e,
                          kind=self.kind.value, gamma=self.gamma[r, 0], alpha=self.alpha[r, 0],
                          lam_max=lam, brake=brake, groups=self.run_of[r], n_groups=K,
                          b_index=r, gamma_index=self.run_of[r], delta_index=r)  # fmt: skip

