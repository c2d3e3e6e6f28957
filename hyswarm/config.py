"""Scenario configuration: TOML -> validated, frozen dataclasses.

The schema is the one in DESIGN.md.  Everything is validated here, once; inner
code trusts a :class:`Config`.  A bad value raises
:class:`~hyswarm.errors.ConfigError` whose message names the dotted field path,
the offending value and what was expected.

A well-formed configuration that is *unsafe* (a disconnected graph, gains under
which Ψ grows) is not rejected here: that is a verification verdict.

Arrays stored in the dataclasses are read-only.  Use :func:`config_from_dict`
to build a configuration programmatically (campaigns do), with ``Config.raw``
as a starting point.
"""

from __future__ import annotations

import copy
import functools
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _schema, moments
from ._fields import Section as _Section
from ._fields import array as _array
from ._fields import integer as _integer
from ._fields import min_eig as _min_eig
from ._fields import number as _number
from ._fields import positive as _positive
from ._fields import read_only as _ro
from ._fields import shaped as _shaped
from ._fields import symmetric as _symmetric
from .deployment.config import Deployment, parse_deployment
from .errors import ConfigError

__all__ = [
    "ESTIMATORS",
    "TOPOLOGIES",
    "Avoidance",
    "Config",
    "Estimator",
    "Gains",
    "Network",
    "Obstacle",
    "Reference",
    "Sim",
    "Swarm",
    "Waypoint",
    "config_from_dict",
    "load_config",
]

TOPOLOGIES = ("complete", "path", "cycle", "star", "radius", "explicit", "tree", "erdos_renyi")
RANDOM_TOPOLOGIES = ("tree", "erdos_renyi")
"""Drawn from ``network.seed`` (and ``network.edge_probability``), as campaigns draw them."""
ESTIMATORS = ("pi", "dynamic", "ramp")
INITIAL_KINDS = ("random", "explicit")
OBSTACLE_KINDS = ("circle", "polygon")
MAX_STEPS = _schema.MAX_STEPS
"""Largest ``sim.t_end / sim.max_step`` (a documented budget: see :data:`hyswarm._schema.MAX_STEPS`)."""
REALISABILITY_RTOL = 1e-9
"""A waypoint given as raw moments is refused (exit 2) when its covariance's smallest eigenvalue
is below ``-REALISABILITY_RTOL`` times the magnitude of its second moments (the scale of the
cancellation in ``M2x - mu_x^2``); nearer the boundary ``reference.realisable`` decides exactly."""

Array = NDArray[np.float64]


# ----------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class Swarm:
    n: int
    p0: Array
    v0: Array
    initial_kind: str
    seed: int | None
    min_separation: float


@dataclass(frozen=True)
class Network:
    topology: str
    radius: float | None
    edges: NDArray[np.int64] | None
    """Edges ``(m, 2)`` with ``i < j`` for named and explicit topologies; ``None`` for ``radius``."""


@dataclass(frozen=True)
class Estimator:
    kind: str
    gamma: float
    alpha: float
    w0: Array


@dataclass(frozen=True)
class Gains:
    B: Array
    """Per-agent damping ``(n, 2, 2)``; not necessarily symmetric, ``B + B^T`` positive definite."""
    Delta: Array
    """Per-agent ``(n, 5, 5)`` symmetric positive semidefinite."""
    Gamma: Array
    """``(5, 5)`` symmetric positive definite."""
    nu: float
    P: Array | None = None
    """Estimator-error weight of Ψ = V + Σ e_iᵀPe_i as a written matrix, ``(5, 5)`` symmetric
    positive definite; ``None``: key absent (the paper's (1+ν)I of (18)) or ``"Gamma"``."""
    P_is_gamma: bool = False
    """``gains.P = "Gamma"`` was written: P follows Γ (also after ``replace(gains, Gamma=...)``)."""

    @property
    def psi_weight(self) -> Array:
        """The weight P of Ψ: Γ for ``"Gamma"``, the written matrix, or (1+ν)I when absent."""
        if self.P_is_gamma:
            return self.Gamma
        return (1.0 + self.nu) * np.eye(5) if self.P is None else self.P

    @property
    def psi_name(self) -> str:
        """Which Ψ the certificate uses, for check details."""
        if self.P_is_gamma:
            return "Psi with P = Gamma"
        return "the paper's Psi, P = (1+nu)I" if self.P is None else "Psi with P = gains.P"


@dataclass(frozen=True)
class Obstacle:
    kind: str
    center: Array | None = None
    radius: float | None = None
    vertices: Array | None = None
    """Counter-clockwise vertices ``(k, 2)`` of a convex polygon."""

    def contains(self, p: Any) -> NDArray[np.bool_]:
        """Whether points ``(..., 2)`` lie in the closed obstacle."""
        p = np.asarray(p, dtype=float)
        if self.kind == "circle":
            assert self.center is not None and self.radius is not None
            return np.linalg.norm(p - self.center, axis=-1) <= self.radius
        assert self.vertices is not None
        v = self.vertices
        e = np.roll(v, -1, axis=0) - v
        rel = p[..., None, :] - v
        cross = e[:, 0] * rel[..., 1] - e[:, 1] * rel[..., 0]
        return np.all(cross >= 0.0, axis=-1)


@dataclass(frozen=True)
class Avoidance:
    r_s: float
    alpha_s: float
    """Half-angle of the detection shell, radians."""
    k_gyro: float
    k_brake: float
    agents_as_obstacles: bool
    safety_radius: float
    obstacles: tuple[Obstacle, ...]
    hysteresis_r: float = 0.0
    """Leave-shell band: an avoiding agent leaves at radius ``r_s * (1 + hysteresis_r)``."""
    hysteresis_alpha: float = 0.0
    """Leave-shell / side band, radians: leave at ``alpha_s + hysteresis_alpha``, change side past it."""


@dataclass(frozen=True)
class Waypoint:
    t: float
    mu: Array
    a1: float
    a2: float
    theta: float
    f: Array


@dataclass(frozen=True)
class Reference:
    waypoints: tuple[Waypoint, ...]
    _t: Array = field(repr=False)
    _shape: Array = field(repr=False)
    """``(k, 5)`` rows ``[mu_x, mu_y, a1, a2, theta]``."""

    def shape_at(self, t: Any) -> Array:
        """Shape variables ``[mu_x, mu_y, a1, a2, theta]`` at times ``t`` (linear, held outside;
        :func:`hyswarm._numba_reference.shape_at`, ``np.interp``'s operations)."""
        from . import _numba_reference

        return _numba_reference.shapes(self._tables, t)

    def f_star(self, t: Any) -> Array:
        """Reference moments ``f*(t)``, shape ``t.shape + (5,)``, from (9)
        (:func:`hyswarm._numba_reference.fstar_at`, the compiled loop's f*)."""
        from . import _numba_reference

        return _numba_reference.f_star(self._tables, t)

    @functools.cached_property
    def _tables(self) -> tuple[Any, ...]:
        """This reference in the layout of :func:`hyswarm._numba_reference.pack` (one run)."""
        from . import _numba_reference

        return _numba_reference.pack([self])

    def constant_intervals(self, t_end: float = math.inf) -> list[tuple[float, float]]:
        """Maximal intervals of ``[0, t_end]`` on which ``f*`` is constant."""
        tk = list(self._t)
        same = [
            bool(np.array_equal(self._shape[i], self._shape[i + 1])) for i in range(len(tk) - 1)
        ]
        out: list[tuple[float, float]] = []
        start: float | None = 0.0  # held before the first waypoint
        for i in range(len(tk) - 1):
            if same[i]:
                if start is None:
                    start = tk[i]
            else:
                if start is not None:
                    out.append((start, tk[i]))
                start = None
        if start is None:
            start = tk[-1]
        out.append((start, t_end))
        return [(a, min(b, t_end)) for a, b in out if min(b, t_end) > a]


@dataclass(frozen=True)
class Sim:
    t_end: float
    max_step: float
    event_tol: float
    chatter_window: float
    chatter_count: int
    target_center_tol: float = 0.1
    """``sim.target_center_tol``: final centre error allowed by ``sim.target-reached``, metres."""
    target_axes_rtol: float = 0.05
    """``sim.target_axes_rtol``: final a1, a2 errors allowed, relative to the target's a1, a2."""
    target_theta_tol: float = 0.05
    """``sim.target_theta_tol``: final orientation error allowed, radians (mod π; judged only
    when the target's a1 and a2 differ by more than the axes tolerance)."""


@dataclass(frozen=True)
class Config:
    name: str
    source: str | None
    swarm: Swarm
    network: Network
    estimator: Estimator
    gains: Gains
    avoidance: Avoidance | None
    reference: Reference
    sim: Sim
    campaign: Mapping[str, Any] | None
    """The ``[campaign]`` section as given; validated by :mod:`hyswarm.campaign`."""
    raw: Mapping[str, Any] = field(repr=False)
    """The parsed TOML document (a deep copy), for building variants with :func:`config_from_dict`."""
    deployment: Deployment | None = None
    """The optional ``[deployment]`` section (:mod:`hyswarm.deployment`); ``None`` when absent."""

    @property
    def n(self) -> int:
        return self.swarm.n


# ----------------------------------------------------------------------------- sections


def _obstacles(value: Any, path: str) -> tuple[Obstacle, ...]:
    if not isinstance(value, list):
        raise ConfigError(path, f"expected a list of obstacle tables, got {value!r}")
    out = []
    for k, item in enumerate(value):
        sec = _Section(item, f"{path}[{k}]")
        kind = sec.get("kind", required=True)
        if kind == "circle":
            sec.reject_unknown(variant="circle")
            c = _shaped(sec.get("center", required=True), sec.sub("center"), (2,), "a point")
            r = _positive(sec.get("radius", required=True), sec.sub("radius"))
            out.append(Obstacle("circle", center=_ro(c), radius=r))
        elif kind == "polygon":
            sec.reject_unknown(variant="polygon")
            vp = sec.sub("vertices")
            v = _array(sec.get("vertices", required=True), vp)
            if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
                raise ConfigError(
                    vp, f"expected at least 3 vertices [[x, y], ...], got shape {v.shape}"
                )
            e = np.roll(v, -1, axis=0) - v
            cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
            if np.all(cross < 0):
                v = v[::-1]
            elif not np.all(cross > 0):
                raise ConfigError(
                    vp,
                    "expected a strictly convex polygon (vertices in order, no repeats or collinear triples)",
                )
            out.append(Obstacle("polygon", vertices=_ro(v)))
        else:
            raise ConfigError(sec.sub("kind"), f"expected 'circle' or 'polygon', got {kind!r}")
    return tuple(out)


def _avoidance(data: Any) -> Avoidance:
    sec = _Section(data, "avoidance")
    sec.reject_unknown()
    r_s = _positive(sec.get("r_s", required=True), "avoidance.r_s")
    deg = _positive(sec.get("alpha_s_deg", required=True), "avoidance.alpha_s_deg")
    if deg > 180:
        raise ConfigError(
            "avoidance.alpha_s_deg", f"expected a half-angle in (0, 180] degrees, got {deg!r}"
        )
    k_gyro = _positive(sec.get("k_gyro"), "avoidance.k_gyro", strict=False)
    k_brake = _positive(sec.get("k_brake"), "avoidance.k_brake")
    aao = sec.get("agents_as_obstacles")
    if not isinstance(aao, bool):
        raise ConfigError("avoidance.agents_as_obstacles", f"expected true or false, got {aao!r}")
    safety = _positive(sec.get("safety_radius"), "avoidance.safety_radius", strict=False)
    obstacles = _obstacles(sec.get("obstacles"), "avoidance.obstacles")
    # hysteresis bands of the hybrid automaton (simulator's Zeno regularisation; 0 = as printed)
    hr = _positive(sec.get("hysteresis_r"), "avoidance.hysteresis_r", strict=False)
    hdeg = _positive(sec.get("hysteresis_deg"), "avoidance.hysteresis_deg", strict=False)
    if deg + hdeg > 180:
        raise ConfigError(
            "avoidance.hysteresis_deg",
            f"expected alpha_s_deg + hysteresis_deg <= 180, got {deg!r} + {hdeg!r}",
        )
    return Avoidance(
        r_s, math.radians(deg), k_gyro, k_brake, aao, safety, obstacles, hr, math.radians(hdeg)
    )


def _place_random(
    n: int, box: Array, seed: int, min_sep: float, obstacles: tuple[Obstacle, ...]
) -> Array:
    """Uniform positions in ``box`` with pairwise distance >= ``min_sep`` and outside obstacles."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    lo, hi = box
    p = rng.uniform(lo, hi, size=(n, 2))
    for _ in range(200):
        bad = np.zeros(n, dtype=bool)
        for ob in obstacles:
            bad |= ob.contains(p)
        if min_sep > 0:
            pairs = cKDTree(p).query_pairs(min_sep, output_type="ndarray")
            if len(pairs):
                bad[pairs[:, 1]] = True
        if not bad.any():
            return p
        p[bad] = rng.uniform(lo, hi, size=(int(bad.sum()), 2))
    raise ConfigError(
        "swarm.initial.min_separation",
        f"could not place {n} agents at least {min_sep} apart (and outside obstacles) in the box "
        f"[{lo}, {hi}]^2; enlarge the box or reduce min_separation",
    )


def _swarm(data: Any, avoidance: Avoidance | None) -> Swarm:
    sec = _Section(data, "swarm")
    sec.reject_unknown()
    n = _integer(sec.get("n", required=True), "swarm.n", minimum=2)
    ini = _Section(sec.get("initial"), "swarm.initial")
    kind = ini.get("kind")
    obstacles = avoidance.obstacles if avoidance else ()
    seed: int | None = None
    if kind == "random":
        ini.reject_unknown(variant="random")
        box = _shaped(ini.get("box"), "swarm.initial.box", (2,), "a [low, high] pair")
        if not box[0] < box[1]:
            raise ConfigError("swarm.initial.box", f"expected low < high, got {box.tolist()}")
        seed = _integer(ini.get("seed"), "swarm.initial.seed", minimum=0)
        min_sep = _positive(ini.get("min_separation"), "swarm.initial.min_separation", strict=False)
        p0 = _place_random(n, box, seed, min_sep, obstacles)
        v0 = np.zeros((n, 2))
    elif kind == "explicit":
        ini.reject_unknown(variant="explicit")
        p0 = _shaped(
            ini.get("positions", required=True), "swarm.initial.positions", (n, 2), "n positions"
        )
        v0 = (
            _shaped(ini.get("velocities"), "swarm.initial.velocities", (n, 2), "n velocities")
            if ini.has("velocities")
            else np.zeros((n, 2))
        )
        min_sep = _positive(ini.get("min_separation"), "swarm.initial.min_separation", strict=False)
    else:
        raise ConfigError(
            "swarm.initial.kind", f"expected one of {', '.join(INITIAL_KINDS)}, got {kind!r}"
        )
    # overlapping agents and agents inside obstacles are bad input
    from scipy.spatial import cKDTree

    sep = max(min_sep, avoidance.safety_radius if avoidance else 0.0)
    tree = cKDTree(p0)
    d, j = tree.query(p0, k=2)
    i = int(np.argmin(d[:, 1]))
    if d[i, 1] <= 0.0 or (sep > 0 and d[i, 1] < sep):
        raise ConfigError(
            "swarm.initial.positions",
            f"agents {min(i, int(j[i, 1]))} and {max(i, int(j[i, 1]))} start {d[i, 1]:.6g} apart; "
            f"expected distinct positions at least {sep:g} apart",
        )
    for k, ob in enumerate(obstacles):
        inside = np.flatnonzero(ob.contains(p0))
        if inside.size:
            a = int(inside[0])
            raise ConfigError(
                "swarm.initial.positions",
                f"agent {a} at {p0[a].tolist()} starts inside avoidance.obstacles[{k}] ({ob.kind})",
            )
    return Swarm(n, _ro(p0), _ro(v0), kind, seed, min_sep)


def _random_edges(sec: _Section, topo: str, n: int) -> NDArray[np.int64]:
    """``tree`` / ``erdos_renyi`` edges drawn from ``network.seed`` as campaigns draw them."""
    from .testing import random_graph_edges

    seed = _integer(sec.get("seed", 0), "network.seed", minimum=0)
    prob = _positive(sec.get("edge_probability", 0.3), "network.edge_probability", strict=False)
    if prob > 1:
        raise ConfigError(
            "network.edge_probability", f"expected a probability in [0, 1], got {prob!r}"
        )
    return np.asarray(random_graph_edges(topo, n, np.random.default_rng(seed), prob), np.int64)


def _network(data: Any, n: int) -> Network:
    from . import graphs

    sec = _Section(data, "network")
    sec.reject_unknown(variant="*")  # radius/edges with another topology: the clearer errors below
    topo = sec.get("topology", required=True)
    if topo not in TOPOLOGIES:
        raise ConfigError(
            "network.topology", f"expected one of {', '.join(TOPOLOGIES)}, got {topo!r}"
        )
    for opt, topos in (("seed", RANDOM_TOPOLOGIES), ("edge_probability", ("erdos_renyi",))):
        if sec.has(opt) and topo not in topos:
            raise ConfigError(
                f"network.{opt}",
                f"only used with topology = {' or '.join(map(repr, topos))}, got topology {topo!r}",
            )
    radius = None
    edges = None
    if topo == "radius":
        radius = _positive(sec.get("radius", required=True), "network.radius")
    elif sec.has("radius"):
        raise ConfigError(
            "network.radius", f"only used with topology = 'radius', got topology {topo!r}"
        )
    if topo == "explicit":
        raw = sec.get("edges", required=True)
        if not isinstance(raw, list) or not raw:
            raise ConfigError(
                "network.edges", f"expected a non-empty list of [i, j] pairs, got {raw!r}"
            )
        seen: set[tuple[int, int]] = set()
        rows = []
        for k, e in enumerate(raw):
            path = f"network.edges[{k}]"
            if not isinstance(e, list) or len(e) != 2:
                raise ConfigError(path, f"expected a pair [i, j], got {e!r}")
            i, j = (_integer(v, path, minimum=0) for v in e)
            if i >= n or j >= n:
                raise ConfigError(path, f"agent index out of range 0..{n - 1}, got {e!r}")
            if i == j:
                raise ConfigError(path, f"self-loop [{i}, {j}] is not allowed")
            key = (min(i, j), max(i, j))
            if key in seen:
                raise ConfigError(path, f"duplicate edge {e!r}")
            seen.add(key)
            rows.append(key)
        edges = np.array(rows, dtype=np.int64)
    elif sec.has("edges"):
        raise ConfigError(
            "network.edges", f"only used with topology = 'explicit', got topology {topo!r}"
        )
    elif topo in RANDOM_TOPOLOGIES:
        edges = _random_edges(sec, topo, n)
    elif topo != "radius":
        edges = np.asarray(graphs.topology_edges(topo, n), dtype=np.int64)
    return Network(topo, radius, None if edges is None else _ro(edges, np.int64))


def _estimator(data: Any, n: int) -> Estimator:
    sec = _Section(data, "estimator")
    sec.reject_unknown()
    kind = sec.get("kind")
    if kind not in ESTIMATORS:
        raise ConfigError(
            "estimator.kind", f"expected one of {', '.join(ESTIMATORS)}, got {kind!r}"
        )
    gamma = _positive(sec.get("gamma"), "estimator.gamma", strict=False)
    alpha = _positive(sec.get("alpha"), "estimator.alpha")
    if sec.has("gamma") and kind != "pi" and gamma != 0.0:
        raise ConfigError(
            "estimator.gamma",
            f"the forgetting factor only applies to kind = 'pi', got kind {kind!r}",
        )
    w0 = np.zeros((n, 5))
    if sec.has("w0"):
        w0 = _shaped(sec.get("w0"), "estimator.w0", (n, 5), "one 5-vector per agent")
    return Estimator(kind, gamma, alpha, _ro(w0))


def _gains(data: Any, n: int) -> Gains:
    from .rigorous.definite import SCREEN_RTOL as _SCREEN
    from .rigorous.definite import definite as _definite

    sec = _Section(data, "gains")
    sec.reject_unknown()
    # B: scalar, 2x2, n scalars, or n 2x2 matrices
    b = _array(sec.get("B", required=True), "gains.B")
    if b.shape == ():
        B = np.broadcast_to(b * np.eye(2), (n, 2, 2))
    elif b.shape == (2, 2):
        B = np.broadcast_to(b, (n, 2, 2))
    elif b.shape == (n,):
        B = b[:, None, None] * np.eye(2)
    elif b.shape == (n, 2, 2):
        B = b
    else:
        raise ConfigError(
            "gains.B",
            f"expected a scalar, a 2x2 matrix, {n} scalars or {n} 2x2 matrices, got shape {b.shape}",
        )
    sym = B + np.swapaxes(B, -1, -2)
    # a broadcast B is n views of one matrix: decide that one (np.unique over n copies cost more)
    if not _definite(B[:1] if b.ndim <= 2 else B, strict=True, symmetrise=True,
                     screen_rtol=_SCREEN):  # fmt: skip
        eig = np.linalg.eigvalsh(sym).min(axis=-1)
        a = int(np.argmin(eig))
        raise ConfigError(
            "gains.B",
            f"expected B_i + B_i^T positive definite, got eigenvalue {eig[a]:.6g} for agent {a} "
            "(decided exactly on the decimals written)",
        )
    # Delta: scalar, 5 diagonal entries, 5x5, or n 5x5
    d = _array(sec.get("Delta"), "gains.Delta")
    if d.shape == ():
        D = np.broadcast_to(d * np.eye(5), (n, 5, 5))
    elif d.shape == (5,):
        D = np.broadcast_to(np.diag(d), (n, 5, 5))
    elif d.shape == (5, 5):
        D = np.broadcast_to(d, (n, 5, 5))
    elif d.shape == (n, 5, 5):
        D = d
    else:
        raise ConfigError(
            "gains.Delta",
            f"expected a scalar, 5 diagonal entries, a 5x5 matrix or {n} 5x5 matrices, got shape {d.shape}",
        )
    _symmetric(D, "gains.Delta", "positive-semidefinite 5x5 matrix")
    if not _definite(D[:1] if d.ndim <= 2 else D, strict=False, symmetrise=True,
                     screen_rtol=_SCREEN):  # fmt: skip
        dmin = float(np.linalg.eigvalsh(D).min())
        raise ConfigError(
            "gains.Delta",
            f"expected a symmetric positive-semidefinite 5x5 matrix, got eigenvalue {dmin:.6g} "
            "(decided exactly on the decimals written)",
        )
    G = _weight_5x5(sec.get("Gamma", required=True), "gains.Gamma")
    nu = _positive(sec.get("nu"), "gains.nu")
    P, p_is_gamma = _psi_weight(sec)
    return Gains(_ro(B), _ro(D), _ro(G), nu, P, p_is_gamma)


def _weight_5x5(raw: Any, field: str, forms: str = "a scalar") -> Array:
    """A symmetric positive-definite 5x5 weight written as a scalar (times I), 5 diagonal
    entries or a 5x5 matrix (``gains.Gamma``, ``gains.P``), decided exactly on the decimals
    written; ``forms`` starts the list of accepted forms in the message."""
    from .rigorous.definite import SCREEN_RTOL, definite

    g = _array(raw, field)
    if g.shape == ():
        M = g * np.eye(5)
    elif g.shape == (5,):
        M = np.diag(g)
    elif g.shape == (5, 5):
        M = g
    else:
        raise ConfigError(
            field, f"expected {forms}, 5 diagonal entries or a 5x5 matrix, got shape {g.shape}"
        )
    _symmetric(M, field, "positive-definite 5x5 matrix")
    if not definite(M, strict=True, symmetrise=True, screen_rtol=SCREEN_RTOL):
        raise ConfigError(
            field,
            f"expected a symmetric positive-definite 5x5 matrix, got eigenvalue {_min_eig(M):.6g} "
            "(decided exactly on the decimals written)",
        )
    return M


def _psi_weight(sec: Any) -> tuple[Array | None, bool]:
    """``gains.P``: absent (the paper's (1+nu)I), ``"Gamma"``, or a symmetric positive-definite
    5x5 matrix (scalar and 5 diagonal entries accepted, as for Gamma: :func:`_weight_5x5`)."""
    if not sec.has("P"):
        return None, False
    raw = sec.get("P")
    if isinstance(raw, str):
        if raw != "Gamma":
            raise ConfigError("gains.P", f'expected "Gamma" or a 5x5 matrix, got the string {raw!r}')
        return None, True
    return _ro(_weight_5x5(raw, "gains.P", '"Gamma", a scalar')), False


def _reference(data: Any) -> Reference:
    sec = _Section(data, "reference")
    sec.reject_unknown()
    wps = sec.get("waypoints", required=True)
    if not isinstance(wps, list) or not wps:
        raise ConfigError(
            "reference.waypoints", f"expected a non-empty list of waypoint tables, got {wps!r}"
        )
    out: list[Waypoint] = []
    last_t = -math.inf
    for k, item in enumerate(wps):
        w = _Section(item, f"reference.waypoints[{k}]")
        t = _positive(w.get("t", required=True), w.sub("t"), strict=False)
        if t <= last_t:
            raise ConfigError(
                w.sub("t"), f"waypoint times must increase strictly, got {t!r} after {last_t!r}"
            )
        last_t = t
        if w.has("f"):
            w.reject_unknown(variant="moments")
            f = _shaped(w.get("f"), w.sub("f"), (5,), "a moment vector [mu_x, mu_y, M2x, Mxy, M2y]")
            margin = float(moments.realisability_margin(f))
            if margin < -REALISABILITY_RTOL * float(np.max(np.abs(f[2:5]))):
                raise ConfigError(
                    w.sub("f"),
                    f"unrealisable target {f.tolist()}: the covariance it implies has eigenvalue "
                    f"{margin:.6g} < 0 (need M2x >= mu_x^2, M2y >= mu_y^2 and "
                    f"(Mxy - mu_x mu_y)^2 <= (M2x - mu_x^2)(M2y - mu_y^2))",
                )
            mu_f, th_f, a1_f, a2_f = moments.shape_from_moments(f)
            out.append(
                Waypoint(
                    t, _ro(mu_f), max(float(a1_f), 0.0), max(float(a2_f), 0.0), float(th_f), _ro(f)
                )
            )
        else:
            w.reject_unknown(variant="shape")
            mu = _shaped(w.get("mu", required=True), w.sub("mu"), (2,), "a point")
            a1 = _positive(w.get("a1", required=True), w.sub("a1"), strict=False)
            a2 = _positive(w.get("a2", required=True), w.sub("a2"), strict=False)
            th = _number(w.get("theta"), w.sub("theta"))
            f = moments.moments_from_shape(mu, th, a1, a2)
            out.append(Waypoint(t, _ro(mu), a1, a2, th, _ro(f)))
    t_arr = np.array([w.t for w in out])
    shape = np.array([[w.mu[0], w.mu[1], w.a1, w.a2, w.theta] for w in out])
    return Reference(tuple(out), _ro(t_arr), _ro(shape))


def _sim(data: Any) -> Sim:
    sec = _Section(data, "sim")
    sec.reject_unknown()
    t_end = _positive(sec.get("t_end", required=True), "sim.t_end")
    max_step = _positive(sec.get("max_step"), "sim.max_step")
    if max_step > t_end:
        raise ConfigError("sim.max_step", f"expected max_step <= t_end = {t_end}, got {max_step}")
    check_step_budget(t_end, max_step, "sim.t_end")
    event_tol = _positive(sec.get("event_tol"), "sim.event_tol")
    if event_tol >= max_step:
        raise ConfigError(
            "sim.event_tol", f"expected event_tol < max_step = {max_step}, got {event_tol}"
        )
    window = _positive(sec.get("chatter_window"), "sim.chatter_window")
    count = _integer(sec.get("chatter_count"), "sim.chatter_count", minimum=2)
    tol_mu = _positive(sec.get("target_center_tol"), "sim.target_center_tol")
    tol_ax = _positive(sec.get("target_axes_rtol"), "sim.target_axes_rtol")
    tol_th = _positive(sec.get("target_theta_tol"), "sim.target_theta_tol")
    for key, val, hi in (("target_axes_rtol", tol_ax, 1.0), ("target_theta_tol", tol_th, math.pi / 2)):
        if val >= hi:
            raise ConfigError(f"sim.{key}", f"expected a value below {hi:g}, got {val!r}")
    return Sim(t_end, max_step, event_tol, window, count, tol_mu, tol_ax, tol_th)


def check_step_budget(t_end: float, max_step: float, field: str = "sim.t_end") -> None:
    """Refuse a run of more than :data:`MAX_STEPS` steps of ``max_step`` (``t_end = 1e308``
    would otherwise run forever); ``field`` names the key (or option) to blame."""
    steps = t_end / max_step
    if not steps <= MAX_STEPS:
        raise ConfigError(
            field,
            f"t_end = {t_end:g} s at max_step = {max_step:g} s is {steps:.3g} steps, more than "
            f"the budget of {MAX_STEPS:.0e} steps; shorten t_end or lengthen max_step",
        )


def _deployment(raw: Any, sim: Sim, estimator: Estimator) -> Any:
    """The ``[deployment]`` section against the run it deploys (one call for
    :func:`config_from_dict` and :func:`trial_config`: the sample budget needs ``sim.t_end`` and
    ``sim.max_step``, the estimator kind decides what is simulated)."""
    return parse_deployment(raw, t_end=sim.t_end, estimator=estimator.kind, max_step=sim.max_step)


TRIAL_SECTIONS = ("swarm", "network", "estimator", "gains", "avoidance", "sim", "deployment")
"""The sections :func:`_sections` parses (in dependency order: avoidance before swarm, the
swarm's ``n`` before the others, sim before deployment), for :func:`config_from_dict` and
:func:`trial_config` alike; the sections a campaign trial may change."""
_OPTIONAL = ("estimator", "avoidance", "deployment")


def _sections(get: Callable[[str], Any], has: Callable[[str], bool],
              reference: Callable[[], Reference]) -> dict[str, Any]:  # fmt: skip
    """The keyword arguments of :class:`Config` for every section of :data:`TRIAL_SECTIONS` and
    ``reference``, validated in one order (the one parser list of :func:`config_from_dict` and
    :func:`trial_config`, so a document's first error is the same on both); ``get(key)`` reads a
    section's raw table, ``has(key)`` whether it is written."""
    avoidance = _avoidance(get("avoidance")) if has("avoidance") else None
    swarm = _swarm(get("swarm"), avoidance)
    network = _network(get("network"), swarm.n)
    estimator = _estimator(get("estimator"), swarm.n)
    gains = _gains(get("gains"), swarm.n)
    ref = reference()
    sim = _sim(get("sim"))
    deployment = _deployment(get("deployment"), sim, estimator) if has("deployment") else None
    return {"swarm": swarm, "network": network, "estimator": estimator, "gains": gains,
            "avoidance": avoidance, "reference": ref, "sim": sim, "deployment": deployment}


def config_from_dict(data: Mapping[str, Any], *, source: str | None = None) -> Config:
    """Validate a parsed TOML document (a mapping) into a :class:`Config`."""
    top = _Section(data, "")
    top.reject_unknown()
    name = top.get("name", Path(source).stem if source else "scenario")
    if not isinstance(name, str):
        raise ConfigError("name", f"expected a string, got {name!r}")
    desc = top.get("description")
    if not isinstance(desc, str):
        raise ConfigError("description", f"expected a string, got {desc!r}")
    sections = _sections(lambda key: top.get(key, required=key not in _OPTIONAL), top.has,
                         lambda: _reference(top.get("reference", required=True)))
    campaign = top.get("campaign", None)
    if campaign is not None and not isinstance(campaign, Mapping):
        raise ConfigError("campaign", f"expected a table, got {campaign!r}")
    return Config(name=name, source=source, campaign=campaign, raw=copy.deepcopy(dict(data)),
                  **sections)


def trial_config(base: Config, data: dict[str, Any]) -> Config:
    """:func:`config_from_dict` of ``data`` (with ``source=None``, no ``campaign``) for a
    document that equals ``base.raw`` outside :data:`TRIAL_SECTIONS` — a campaign trial.

    Those sections are validated in full, exactly as :func:`config_from_dict` does (a bad
    value raises :class:`ConfigError` naming its field); ``name``, ``description`` and
    ``reference`` are ``base``'s, already validated.  ``data`` becomes ``raw`` without a copy:
    the caller hands over a document it built.
    """
    extra = sorted(set(data) - set(base.raw) - set(TRIAL_SECTIONS))
    if extra:  # the document is not base's: a caller's bug, not a user's input
        raise ValueError(f"trial_config: keys {extra} are not in the base document")
    return Config(name=data["name"] if "name" in data else "scenario",  # as config_from_dict
                  source=None, campaign=None, raw=data,
                  **_sections(data.get, data.__contains__, lambda: base.reference))  # fmt: skip


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML scenario file.

    Raises
    ------
    ConfigError
        For a missing or unreadable file, malformed TOML, or any invalid value;
        the message names the field path and the value.
    """
    p = Path(path)
    try:
        text = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError("config", f"file not found: {str(p)!r}") from None
    except OSError as exc:
        raise ConfigError("config", f"cannot read {str(p)!r}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError("config", f"{str(p)!r} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config", f"malformed TOML in {str(p)!r}: {exc}") from None
    return config_from_dict(data, source=str(p))


def _main(argv: list[str] | None = None) -> int:
    """``python -m hyswarm.config --reference``: print the scenario-file reference (Markdown)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m hyswarm.config")
    parser.add_argument(
        "--reference", action="store_true", help="print docs/scenario-reference.md (generated)"
    )
    args = parser.parse_args(argv)
    if not args.reference:
        parser.print_help()
        return 2
    print(_schema.render_reference(), end="")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main())
