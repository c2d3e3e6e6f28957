r"""Simulation of the deployed loop: sampling, actuation delay, message delay and loss, saturation.

One period :math:`T` (``control_period``; with ``control_period = 0`` the step
``sim.max_step``, at which rate messages are sent and positions measured) of every agent:

1. measure the position :math:`\tilde p_i = p_i + \sigma\,\mathcal N(0, I_2)` (``position_noise``);
2. form the own estimate, (17) :math:`x_i = w_i + \phi(\tilde p_i)`, (13) :math:`x_i \mathrel{+}=
   \phi(\tilde p_i(t_k)) - \phi(\tilde p_i(t_{k-1}))`, and broadcast it; each message is lost
   with probability ``packet_loss`` and otherwise arrives ``comm_delay`` later (``[lo, hi]``:
   uniform per message).  A receiver uses, at its samples, the newest value (by send time)
   among those arrived, and keeps it while later ones are lost or late; a message is used at
   the first sample at or after its arrival, so a delay ``d`` acts as ``ceil(d/T)`` periods.
   The swarm rests before ``t = 0``: every receiver starts holding its neighbours' ``x(0)``
   (the history of the delay equation); a link of a radius graph that appears later is left
   out of the sum until its first message arrives;
3. compute (16) with the avoidance mode chosen at the sample (:func:`hyswarm.avoidance.select`
   on the measured positions), saturate it in norm to ``accel_max``, and apply it
   ``actuation_delay`` later, held until the next command applies (zero-order hold; before the
   first command the acceleration is zero);
4. integrate its estimator over the period exactly with its measurement and the received values
   held (ZOH of (17): :math:`\dot w_i = -(\gamma + d_i)w_i + \sum_j \hat x_{ij} - d_i\phi(\tilde p_i)`);
5. the vehicle, a double integrator under piecewise-constant acceleration, is integrated in
   closed form (exact); the radius graph follows the true positions at every sample.

This is the discrete law whose linearisation is :func:`~.linear.sampled_matrix` (the margins'
model).  Seeds: ``deployment.seed`` drives noise, losses and delays, in that order per period.
Everything is vectorised over agents and directed links.  A config whose ``[deployment]``
section is absent or idealised (:attr:`~.config.Deployment.trivial`) never reaches this module
(:func:`hyswarm.simulate.simulate` keeps its own engine, bit for bit).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .. import controller, graphs, moments
from ..avoidance import ObstacleSet, Shell, avoidance_acceleration, candidates, select
from ..errors import ConfigError
from ..hybrid import Event, cause_of
from ..trace import RunInfo, RunStatus, Trace
from .config import Deployment

__all__ = ["simulate_deployment"]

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


def _zoh(state: Array, rate: Array, drive: Array, dt: float) -> Array:
    r"""Exact solution of :math:`\dot s = -c\,s + r` over ``dt`` with ``c`` and ``r`` held."""
    c = rate[:, None]
    e = np.exp(-c * dt)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(c > 0, -np.expm1(-c * dt) / np.where(c > 0, c, 1.0), dt)
    return np.asarray(e * state + f * drive)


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
    steps = int(math.ceil(te / T - 1e-9))
    g = config.gains
    B = np.asarray(g.B)
    Gamma = np.asarray(g.Gamma)
    Delta = None if not np.any(g.Delta) else np.asarray(g.Delta)
    av = config.avoidance
    obstacles = ObstacleSet(av.obstacles if av is not None else ())
    shell = Shell.from_config(av) if av is not None else None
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
    links = _Links(n, slots)
    edges = graphs.radius_edges(p, net.radius) if radius_graph else np.asarray(net.edges)
    links.set_edges(edges)
    history = True  # the swarm rests before t = 0: receivers hold their neighbours' x(0)
    mode = np.zeros(n, dtype=np.int8)
    target = np.full(n, -1, dtype=np.int64)
    noise = dep.position_noise
    pm = p + noise * rng.standard_normal((n, 2)) if noise > 0 else p.copy()
    if est.kind == "pi":
        s_est = np.array(est.w0, dtype=float)
    else:
        s_est = moments.phi(pm)
    phi_prev = moments.phi(pm)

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
        rec["t"].append(t)
        rec["p"].append(p.copy())
        rec["v"].append(v.copy())
        rec["x"].append(x.copy())
        rec["mode"].append(mode.copy())
        rec["target"].append(target.copy())
        dd, _ = cKDTree(p).query(p, k=2)
        rec["min_distance"].append(float(np.min(dd[:, 1])))
        rec["clearance"].append(float(np.min(obstacles.clearance(p))) if obstacles.k else math.inf)
        rec["lambda2"].append(lam2())

    status, message = "completed", ""
    t = 0.0
    last_rec = -math.inf
    x = np.zeros((n, 5))
    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            t = k * T if k < steps else te
            if k > 0:
                if noise > 0:
                    pm = p + noise * rng.standard_normal((n, 2))
                else:
                    pm = p
            phi_m = moments.phi(pm)
            if est.kind == "pi":
                x = s_est + phi_m
            else:
                s_est = s_est + (phi_m - phi_prev)
                x = s_est
            phi_prev = phi_m
            if record_every is None or t - last_rec >= record_every - 1e-12 or k == steps:
                record(t, x)
                last_rec = t
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and np.all(np.isfinite(x))):
                status = "nonfinite"
                message = f"non-finite state at t = {t:.9g}"
                break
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
            deg, nsum = links.sums()
            # command (16) + avoidance at the sample, saturated
            u = controller.control_law(pm, v, x, _f_star(config, t), B, Gamma, Delta)
            if shell is not None and av is not None:
                c = candidates(pm, v, radius=shell.r_out, alpha=shell.alpha_s, obstacles=obstacles,
                               agents_as_obstacles=av.agents_as_obstacles,
                               alpha_held=shell.alpha_out, held_target=target)  # fmt: skip
                sel = select(c, n, shell, mode, target)
                sw = np.flatnonzero(sel.mode != mode)
                for a in sw:
                    events.append(Event(t, int(a), int(mode[a]), int(sel.mode[a]),
                                        cause_of(int(mode[a]), int(sel.mode[a]))))  # fmt: skip
                mode, target = sel.mode.copy(), sel.target.copy()
                act = np.flatnonzero(target >= 0)
                if act.size:
                    u += avoidance_acceleration(pm, v, mode, target, obstacles,
                                                k_gyro=av.k_gyro, k_brake=av.k_brake, active=act)  # fmt: skip
            if math.isfinite(dep.accel_max):
                un = np.hypot(u[:, 0], u[:, 1])
                scale = np.where(un > dep.accel_max, dep.accel_max / np.where(un > 0, un, 1.0), 1.0)
                u = u * scale[:, None]
            cmd = np.roll(cmd, 1, axis=0)
            cmd[0] = u  # cmd[j] = u_{k-j}
            # estimator over the period (ZOH)
            if est.kind == "pi":
                s_est = _zoh(s_est, est.gamma + deg, nsum - deg[:, None] * phi_m, dt)
            else:
                s_est = _zoh(s_est, deg, nsum, dt)
            # vehicle: u_{k-q-1} on [0, r), u_{k-q} on [r, dt)
            for a_seg, span in ((cmd[q + 1], min(r, dt)), (cmd[q], dt - min(r, dt))):
                if span > 0:
                    p = p + v * span + 0.5 * a_seg * span * span
                    v = v + a_seg * span
            if radius_graph:
                e_new = graphs.radius_edges(p, net.radius)
                if not np.array_equal(e_new, edges):
                    old = {(int(i), int(j)) for i, j in edges}
                    new = {(int(i), int(j)) for i, j in e_new}
                    for i, j in sorted(new - old):
                        events.append(Event(t + dt, i, 0, 1, "graph", j))
                    for i, j in sorted(old - new):
                        events.append(Event(t + dt, i, 1, 0, "graph", j))
                    edges = e_new
                    links.set_edges(edges)
                    l2_cache.clear()
    run = RunInfo(status=RunStatus(status), message=message, t_end=te, max_step=T,
                  requested_step=h, steps=k, event_location="sampled")  # fmt: skip
    return _trace(config, rec, events, time.perf_counter() - wall0, run, {
        "section": dep.to_dict(), "period": T, "messages_sent": sent,
        "messages_lost": lost_total,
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
