r"""Simulation of the deployed loop on the engine: sampling, delays, message loss, saturation.

The continuous parts run on the engine's closed loop (:class:`hyswarm.model.ClosedLoop`) and
its integrator (:func:`hyswarm.solver.rk4_step`); the sampled controller and the radio sit
around it and reach it only through the two hooks of :class:`hyswarm.model.Hybrid`:

* ``accel_hold``: the vehicle applies the commanded acceleration, held (zero-order hold)
  between the instants where it changes;
* ``seen``: each agent's estimator uses its neighbours' values *as received* — one value per
  directed link (delayed or lost messages: the last value that arrived), passed as a graph
  with one column per link (:func:`link_graph`).

Two controllers:

* ``control_period > 0``, a digital agent: at each sample it measures, computes (16) and its
  broadcast estimate; over the period the vehicle applies the held command and the estimator
  (17)/(13) integrates with the values of the last exchange held, *its own broadcast value
  included* (so with an ideal radio every agent uses the same values and (17) keeps
  :math:`\sum_i w_i` exactly, as in continuous time);
* ``control_period = 0``, continuous control: the estimator runs with its own state current
  (the engine's state) and the neighbours' values as received, exchanged every
  ``sim.max_step``; the law (16) runs continuously in the engine unless an actuation delay,
  saturation or position noise needs the sampled command (then held over ``sim.max_step``).

One period :math:`T` (``control_period``; with ``control_period = 0`` the step
``sim.max_step``, at which rate messages are sent and positions measured) of every agent:

1. measure the position :math:`\tilde p_i = p_i + \sigma\,\mathcal N(0, I_2)` (``position_noise``);
2. form its estimate from the measurement, (17) :math:`x_i = w_i + \phi(\tilde p_i)`,
   (13) the estimator state, and broadcast it; each message is lost with probability
   ``packet_loss`` and otherwise arrives ``comm_delay`` later (``[lo, hi]``: uniform per
   message).  A receiver uses, from its next sample on, the newest value (by send time)
   among those arrived, and keeps it while later ones are lost or late; a delay ``d`` acts
   as ``ceil(d/T)`` periods.  The swarm rests before ``t = 0``: every receiver starts holding
   its neighbours' ``x(0)``; a link of a radius graph that appears later is left out of the
   sum until its first message arrives;
3. compute (16) with the avoidance mode chosen at the sample (the engine's guards,
   :meth:`~hyswarm.model.ClosedLoop.guards`, on the measured state), saturate it in norm to
   ``accel_max``, and apply it ``actuation_delay`` later, held until the next command
   applies (before the first command the acceleration is zero);
4. between samples the engine integrates the vehicle and each estimator (17)/(13) as above,
   split at the instant the delayed command changes: one RK4 step per span when everything
   is held and :math:`\gamma = 0` (the right-hand side is then a cubic in time, which RK4
   integrates exactly), otherwise steps of at most ``sim.max_step``;
5. the radius graph follows the true positions at every sample.

This is the loop whose linearisation is :func:`~.linear.sampled_matrix` (the margins'
model).  Seeds: ``deployment.seed`` drives noise, losses and delays, in that order per period.
Vectorised over agents and directed links.  Mode switches happen at samples (a sampled
controller sees the shells only there); with ``control_period = 0`` that is every
``sim.max_step``, not a located event time.  A config whose ``[deployment]`` section is
absent or idealised (:attr:`~.config.Deployment.trivial`) never reaches this module
(:func:`hyswarm.simulate.simulate` keeps its own loop, bit for bit).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .. import controller, graphs, moments
from ..errors import ConfigError
from ..hybrid import Event, cause_of
from ..model import ClosedLoop, EstimatorKind, Graph, Hybrid
from ..solver import rk4_step
from ..trace import RunInfo, RunStatus, Trace
from .config import Deployment

__all__ = ["link_graph", "simulate_deployment"]

Array = NDArray[np.float64]


NONE = -(2**62)
"""Send stamp of a link that has received nothing (the history before t = 0 has stamp -1)."""


class _Links:
    """Directed links ``j -> i`` with the receiver's held value and in-flight messages."""

    def __init__(self, n: int, slots: int) -> None:
        self.n = n
        self.slots = slots
        self.keys = np.zeros(0, dtype=np.int64)
        self.held = np.zeros((0, 5))
        self.stamp = np.zeros(0, dtype=np.int64)  # send index of the held value; NONE: nothing
        self.p_val = np.zeros((slots, 0, 5))
        self.p_arr = np.zeros((slots, 0), dtype=np.int64)  # arrival index, -1 empty
        self.p_stamp = np.zeros((slots, 0), dtype=np.int64)

    @property
    def recv(self) -> NDArray[np.int64]:
        return self.keys // self.n

    @property
    def send(self) -> NDArray[np.int64]:
        return self.keys % self.n

    def set_edges(self, edges: NDArray[np.int64]) -> None:
        """Directed keys ``recv * n + send`` of undirected ``edges``; carry state of kept links."""
        e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        keys = np.unique(np.concatenate([e[:, 0] * self.n + e[:, 1], e[:, 1] * self.n + e[:, 0]]))
        m = keys.size
        held = np.zeros((m, 5))
        stamp = np.full(m, NONE, dtype=np.int64)
        p_val = np.zeros((self.slots, m, 5))
        p_arr = np.full((self.slots, m), -1, dtype=np.int64)
        p_stamp = np.full((self.slots, m), NONE, dtype=np.int64)
        if self.keys.size and m:
            pos = np.searchsorted(self.keys, keys)
            pos = np.minimum(pos, self.keys.size - 1)
            kept = self.keys[pos] == keys
            src = pos[kept]
            held[kept] = self.held[src]
            stamp[kept] = self.stamp[src]
            p_val[:, kept] = self.p_val[:, src]
            p_arr[:, kept] = self.p_arr[:, src]
            p_stamp[:, kept] = self.p_stamp[:, src]
        self.keys, self.held, self.stamp = keys, held, stamp
        self.p_val, self.p_arr, self.p_stamp = p_val, p_arr, p_stamp

    def exchange(self, k: int, x: Array, lost: NDArray[np.bool_], lag: NDArray[np.int64]) -> None:
        """Send ``x[send]`` at index ``k``; deliver what arrives at ``k`` (newest send wins).

        In-flight messages sit in the slot of their arrival index (mod ``slots`` > the largest
        lag), so each period touches one slot: O(links).
        """
        val = x[self.send]
        later = np.flatnonzero(~lost & (lag > 0))
        if later.size:
            slot = (k + lag[later]) % self.slots
            newer = self.p_stamp[slot, later] < k  # a later send to the same arrival wins
            sl, li = slot[newer], later[newer]
            self.p_val[sl, li] = val[li]
            self.p_arr[sl, li] = k + lag[li]
            self.p_stamp[sl, li] = k
        s = k % self.slots
        due = (self.p_arr[s] == k) & (self.p_stamp[s] > self.stamp)
        self.held[due] = self.p_val[s, due]
        self.stamp[due] = self.p_stamp[s, due]
        self.p_arr[s] = -1
        now = ~lost & (lag == 0)
        self.held[now] = val[now]
        self.stamp[now] = k

    def sums(self) -> tuple[Array, Array]:
        """Per receiver: number of neighbours with a value ``d_i`` and the sum of their values."""
        have = self.stamp > NONE
        r = self.recv[have]
        d = np.bincount(r, minlength=self.n).astype(float)
        s = np.zeros((self.n, 5))
        np.add.at(s, r, self.held[have])
        return d, s


def link_graph(N: int, recv: NDArray[np.int64], have: NDArray[np.bool_], *, own_held: bool) -> Graph:
    r"""The engine graph of directed links: ``N`` rows, ``N + m (+ N)`` columns.

    Row ``i`` has ``-1`` in column ``N + l`` for each link ``l`` into ``i`` that holds a value,
    and its degree ``d_i`` (those links) either on the diagonal (``own_held = False``: its own
    value current, the engine's state) or in column ``N + m + i`` (``own_held = True``: the
    value it broadcast at the sample, held).  With
    ``seen = [anything (N rows); received values (m rows); own broadcast values (N rows)]`` the
    engine's estimator product :math:`(Lu)_i = L_{ii}u_i + \sum_{j \ne i} L_{ij}\,seen_j` is
    :math:`d_i x_i - \sum_{l \to i} \hat x_l` (the ``seen`` hook of :class:`hyswarm.model.Hybrid`).
    """
    m = recv.size
    links = np.flatnonzero(have)
    r = recv[links]
    deg = np.bincount(r, minlength=N).astype(np.float64)
    diag_col = N + m + np.arange(N) if own_held else np.arange(N)
    rows = np.concatenate([np.arange(N), r])
    cols = np.concatenate([diag_col, N + links])
    data = np.concatenate([deg, -np.ones(links.size)])
    order = np.lexsort((cols, rows))
    indptr = np.zeros(N + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=N), out=indptr[1:])
    L = sp.csr_array((data[order], cols[order], indptr), shape=(N, N + m + (N if own_held else 0)))
    return Graph(np.zeros((0, 2), np.int64), L, deg, None)


def simulate_deployment(
    config: Any,
    *,
    t_end: float | None = None,
    max_step: float | None = None,
    p0: Any = None,
    v0: Any = None,
    record_every: float | None = None,
    **_ignored: Any,
) -> Trace:
    """Simulate ``config`` with its ``[deployment]`` section (see the module docstring).

    Returns a :class:`~hyswarm.trace.Trace` with one sample per period (or every
    ``record_every`` seconds); ``Trace.deployment`` holds the section, the message statistics
    and ``estimate_error``, the series ``t, max_i |x_i - f|, mean_i |x_i - f|``.
    """
    dep: Deployment = config.deployment
    est = config.estimator
    if est.kind == "ramp":
        raise ConfigError(
            "deployment",
            "the deployment simulation supports estimator.kind 'pi' (17) and 'dynamic' (13); "
            "(14) needs the neighbours' accelerations within a period",
        )
    wall0 = time.perf_counter()
    n = config.n
    te = float(config.sim.t_end if t_end is None else t_end)
    h = float(config.sim.max_step if max_step is None else max_step)
    T = dep.control_period if dep.control_period > 0 else h
    sampled = dep.control_period > 0  # a digital controller and estimator
    # continuous control with an ideal actuator and sensor: the engine's law runs continuously
    a_hold = sampled or dep.actuation_delay > 0 or math.isfinite(dep.accel_max) or (
        dep.position_noise > 0
    )
    # with everything held over a span the right-hand side is a polynomial in time of degree
    # <= 3 (p quadratic, v linear, Dphi(p) v cubic; w of (17) with gamma = 0 has a constant
    # rate): one RK4 step is exact.  Otherwise steps of at most sim.max_step.
    exact_span = sampled and float(est.gamma) == 0.0
    steps = int(math.ceil(te / T - 1e-9))
    model = ClosedLoop.from_configs([config])
    assert model.kind is not EstimatorKind.RAMP
    net = config.network
    radius_graph = net.topology == "radius"
    rng = np.random.default_rng(dep.seed)
    lo, hi = dep.comm_delay
    slots = int(math.ceil(hi / T - 1e-9)) + 2
    # actuation delay: tau = q T + r; commands u_{k-q-1} then u_{k-q} over period k
    tau = dep.actuation_delay
    q = int(math.floor(tau / T + 1e-9))
    r = tau - q * T
    if r < 1e-9 * T:
        r = 0.0
    cmd = np.zeros((q + 2, n, 2))  # ring of the last q + 2 commands (zero before the first)

    p = np.array(config.swarm.p0 if p0 is None else p0, dtype=float)
    v = np.array(config.swarm.v0 if v0 is None else v0, dtype=float)
    if p.shape != (n, 2) or v.shape != (n, 2):
        raise ConfigError("p0", f"expected arrays of shape ({n}, 2)")
    y = model.initial_state(p, v)
    hyb = model.initial_hybrid(y)
    links = _Links(n, slots)
    edges = hyb.graph.edges
    links.set_edges(edges)
    history = True  # the swarm rests before t = 0: receivers hold their neighbours' x(0)
    noise = dep.position_noise
    obstacles = model.obstacles

    rec: dict[str, list[Any]] = {k: [] for k in ("t", "p", "v", "x", "mode", "target",
                                                  "min_distance", "clearance", "lambda2")}  # fmt: skip
    events: list[Event] = []
    sent = lost_total = 0
    l2_cache: dict[str, float] = {}

    def lam2() -> float:
        key = "v"
        if key not in l2_cache:
            L = graphs.laplacian(edges, n=n) if len(edges) else None
            l2_cache[key] = 0.0 if L is None else (graphs.lambda2(L) if n <= 2000 else
                                                    (math.nan if graphs.is_connected(L) else 0.0))  # fmt: skip
        return l2_cache[key]

    def record(t: float, x: Array) -> None:
        p = y[:, 0:2]
        rec["t"].append(t)
        rec["p"].append(p.copy())
        rec["v"].append(y[:, 2:4].copy())
        rec["x"].append(x.copy())
        rec["mode"].append(hyb.mode.copy())
        rec["target"].append(hyb.target.copy())
        dd, _ = cKDTree(p).query(p, k=2)
        rec["min_distance"].append(float(np.min(dd[:, 1])))
        rec["clearance"].append(float(np.min(obstacles.clearance(p))) if obstacles.k else math.inf)
        rec["lambda2"].append(lam2())

    status, message = "completed", ""
    t = 0.0
    last_rec = -math.inf
    k = 0
    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            t = k * T if k < steps else te
            ym = y.copy()  # the measured state: noisy positions, true velocities and w
            if noise > 0:
                ym[:, 0:2] += noise * rng.standard_normal((n, 2))
            x = model.estimates(ym)
            if not (np.all(np.isfinite(y)) and np.all(np.isfinite(x))):
                status = "nonfinite"
                message = f"non-finite state at t = {t:.9g}"
                break
            if record_every is None or t - last_rec >= record_every - 1e-12 or k == steps:
                record(t, x)
                last_rec = t
            if k == steps:
                break
            dt = min(T, te - t)
            # messages
            m_links = links.keys.size
            lost = rng.random(m_links) < dep.packet_loss if dep.packet_loss > 0 else np.zeros(m_links, bool)
            if hi > 0:
                d = rng.uniform(lo, hi, m_links) if hi > lo else np.full(m_links, lo)
                lag = np.ceil(d / T - 1e-9).astype(np.int64)
            else:
                lag = np.zeros(m_links, dtype=np.int64)
            sent += m_links
            lost_total += int(lost.sum())
            if history:
                links.held[:] = x[links.send]
                links.stamp[:] = -1
                history = False
            links.exchange(k, x, lost, lag)
            # command (16) + avoidance at the sample (measured state), saturated
            if model.shell is not None:
                sel = model.guards(ym, hyb)
                for a in np.flatnonzero(sel.mode != hyb.mode):
                    events.append(Event(t, int(a), int(hyb.mode[a]), int(sel.mode[a]),
                                        cause_of(int(hyb.mode[a]), int(sel.mode[a]))))  # fmt: skip
                hyb = hyb.with_selection(sel.mode, sel.target)
            u = model.accel(t, ym, hyb)
            if math.isfinite(dep.accel_max):
                un = np.hypot(u[:, 0], u[:, 1])
                scale = np.where(un > dep.accel_max, dep.accel_max / np.where(un > 0, un, 1.0), 1.0)
                u = u * scale[:, None]
            cmd = np.roll(cmd, 1, axis=0)
            cmd[0] = u  # cmd[j] = u_{k-j}
            # the engine over the period: u_{k-q-1} on [0, r), u_{k-q} on [r, dt); received
            # values held (one per link)
            have = links.stamp > NONE
            lg = link_graph(n, links.recv, have, own_held=sampled)
            seen = np.concatenate([np.zeros((n, 5)), links.held] + ([x] if sampled else []))
            hold = a_hold
            ts = t
            for a_seg, span in ((cmd[q + 1], min(r, dt)), (cmd[q], dt - min(r, dt))):
                if span <= 0:
                    continue
                stage = Hybrid(hyb.mode, hyb.target, lg, accel_hold=a_seg if hold else None,
                               seen=seen)  # fmt: skip
                m_sub = 1 if exact_span else max(int(math.ceil(span / h - 1e-9)), 1)
                for _ in range(m_sub):
                    y = rk4_step(model.stage_rhs, ts, y, span / m_sub, stages=(stage,) * 4)
                    ts += span / m_sub
            if radius_graph:
                e_new = model.graph_edges(y[:, 0:2])
                if not np.array_equal(e_new, edges):
                    old = {(int(i), int(j)) for i, j in edges}
                    new = {(int(i), int(j)) for i, j in e_new}
                    for i, j in sorted(new - old):
                        events.append(Event(t + dt, i, 0, 1, "graph", j))
                    for i, j in sorted(old - new):
                        events.append(Event(t + dt, i, 1, 0, "graph", j))
                    edges = e_new
                    links.set_edges(edges)
                    hyb = model.regraph(hyb, edges)
                    l2_cache.clear()
    run = RunInfo(status=RunStatus(status), message=message, t_end=te, max_step=T,
                  requested_step=h, steps=k, event_location="sampled")  # fmt: skip
    return _trace(config, rec, events, time.perf_counter() - wall0, run, {
        "section": dep.to_dict(), "period": T, "messages_sent": sent,
        "messages_lost": lost_total, "engine": "hyswarm.model.ClosedLoop + hyswarm.solver.rk4_step",
    })  # fmt: skip


def _f_star(config: Any, t: float) -> Array:
    return np.asarray(config.reference.f_star(t), dtype=float)


def _trace(config: Any, r: dict[str, list[Any]], events: list[Event], wall: float,
           run: RunInfo, meta: dict[str, Any]) -> Trace:  # fmt: skip
    t = np.array(r["t"], dtype=float)
    p = np.array(r["p"], dtype=float)
    v = np.array(r["v"], dtype=float)
    x = np.array(r["x"], dtype=float)
    fs = np.asarray(config.reference.f_star(t))
    G = config.gains.Gamma
    with np.errstate(all="ignore"):
        f = moments.swarm_moments(p)
        xi = controller.xi(f, fs, G)
        V = controller.V_function(v, f, fs, G)
        U = controller.U_function(x, f)
        psi = V + (1.0 + config.gains.nu) * U
        err = np.linalg.norm(x - f[:, None, :], axis=2)
    meta["estimate_error"] = {"t": t.tolist(), "max": err.max(axis=1).tolist(),
                              "mean": err.mean(axis=1).tolist()}  # fmt: skip
    events.sort(key=lambda e: e.t)
    return Trace(t=t, p=p, v=v, x=x, f=f, f_star=fs, mode=np.array(r["mode"], dtype=np.int8),
                 target=np.array(r["target"], dtype=np.int64), xi=xi, V=V, U=U, psi=psi,
                 min_distance=np.array(r["min_distance"]), clearance=np.array(r["clearance"]),
                 lambda2=np.array(r["lambda2"]), events=tuple(events), config_name=config.name,
                 wall_s=wall, run=run, deployment=meta)  # fmt: skip
