"""The ``[campaign]`` section: validation, and the draw of one trial from (seed, index).

Keys (every one optional; a number fixes a quantity, ``[lo, hi]`` makes it a range)::

    [campaign]
    n = [6, 12]                  # agents, integers lo..hi inclusive
    topology = ["complete", "path", "radius", "erdos_renyi", "tree"]
    edge_probability = [0.1, 0.5]  # erdos_renyi: random spanning tree + each other pair w.p. p
    radius_margin = [0.5, 2.0]   # radius: communication radius = longest Euclidean-MST edge + margin
    box = [-5.0, 5.0]            # initial positions: jittered grid in box^2 (default swarm.initial.box)
    min_separation = 0.5         # by construction (default swarm.initial.min_separation or 0.5)
    speed = [0.0, 1.0]           # initial speed |v_i| (random heading); default 0
    B = [0.5, 4.0]               # eigenvalues of the symmetric part of B (one B shared by all agents,
    B_skew = [0.0, 1.0]          #   random orientation) plus B_skew * J; default: the base config's B
    Gamma = [0.2, 3.0]           # the 5 eigenvalues of Gamma (diagonal unless Gamma_rotate = true)
    Gamma_rotate = false         # true: Gamma = Q diag Q^T with a Haar-random Q from the trial's rng
    Delta = [0.0, 1.0]           # Delta = d I5
    nu = 1.0
    gamma = [0.0, 0.5]           # estimator forgetting factor (estimator.kind = "pi" only)
    k_gyro = [0.5, 2.0]          # avoidance gains (need an [avoidance] section)
    k_brake = [0.2, 2.0]
    t_end = 5.0                  # overrides sim.t_end / sim.max_step for every trial
    max_step = 0.01
    checks = ["psi-decrease", "collisions"]   # check ids that decide a trial (default: all)
    objective = "psi"            # falsification target: "psi" | "min_distance" | "clearance"
    falsify_budget = 200         # simulations the falsification search may spend
    falsify_popsize = 4          # differential-evolution population = popsize * dimensions
    falsify_vary = ["B", "Gamma"]  # blocks searched (default: every ranged block)
    shrink = 3                   # failing trials to shrink (0: none)
    shrink_budget = 40           # simulations per shrink
    control_period = [0.0, 0.05] # [deployment] keys (hyswarm.deployment): each trial gets a
    actuation_delay = [0.0, 0.02] #   [deployment] section with the drawn values; comm_delay is
    comm_delay = [0.0, 0.05]     #   drawn as one constant delay per trial; packet_loss < 1;
    packet_loss = [0.0, 0.3]     #   accel_max > 0 (a finite range; omit it for no limit);
    accel_max = [2.0, 10.0]      #   position_noise >= 0.  Default: the base config's section.
    position_noise = [0.0, 0.02]

A trial is a discrete part drawn from ``numpy.random.default_rng([seed, index])``
(``n``, topology, edge set, grid-cell order, the rotation of ``Gamma``) and a
point ``u`` of the unit cube whose blocks (:func:`blocks`) map affinely onto the
ranges.  Random trials draw ``u`` from the same generator; the falsification
search moves ``u`` with the discrete part held.  :func:`decode` turns both into
``params``, a JSON mapping of concrete values from which :func:`build_config`
rebuilds the trial's :class:`~hyswarm.config.Config` — so a stored trial is
replayable without the drawing code.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .. import testing
from ..config import Config, config_from_dict, trial_config
from ..errors import ConfigError

__all__ = [
    "OBJECTIVES",
    "TOPOLOGIES",
    "CampaignSpec",
    "Discrete",
    "blocks",
    "build_config",
    "decode",
    "draw_discrete",
    "draw_trial",
    "parse_spec",
]

TOPOLOGIES = ("complete", "path", "cycle", "star", "radius", "erdos_renyi", "tree")
DEPLOYMENT_KEYS = (
    "control_period", "actuation_delay", "comm_delay", "packet_loss", "accel_max",
    "position_noise",
)  # fmt: skip
"""``[deployment]`` keys drawable as campaign ranges (:mod:`hyswarm.deployment`)."""
OBJECTIVES = ("psi", "min_distance", "clearance")
_KEYS = (
    "n",
    "topology",
    "edge_probability",
    "radius_margin",
    "box",
    "min_separation",
    "speed",
    "B",
    "B_skew",
    "Gamma",
    "Gamma_rotate",
    "Delta",
    "nu",
    "gamma",
    "k_gyro",
    "k_brake",
    "t_end",
    "max_step",
    "checks",
    "objective",
    "falsify_budget",
    "falsify_popsize",
    "falsify_vary",
    "shrink",
    "shrink_budget",
    *DEPLOYMENT_KEYS,
)
_SCALAR_BLOCKS = (
    "Delta", "nu", "gamma", "k_gyro", "k_brake", "radius_margin", *DEPLOYMENT_KEYS,
)  # fmt: skip


@dataclass(frozen=True)
class CampaignSpec:
    """A validated ``[campaign]`` section; ranges are ``(lo, hi)`` pairs (``lo == hi``: fixed)."""

    n: tuple[int, int]
    topology: tuple[str, ...]
    edge_probability: tuple[float, float]
    radius_margin: tuple[float, float]
    box: tuple[float, float]
    min_separation: float
    speed: tuple[float, float]
    B: tuple[float, float] | None
    B_skew: tuple[float, float]
    Gamma: tuple[float, float] | None
    Gamma_rotate: bool
    Delta: tuple[float, float] | None
    nu: tuple[float, float] | None
    gamma: tuple[float, float] | None
    k_gyro: tuple[float, float] | None
    k_brake: tuple[float, float] | None
    t_end: float
    max_step: float
    checks: tuple[str, ...] | None
    objective: str
    falsify_budget: int
    falsify_popsize: int
    falsify_vary: tuple[str, ...] | None
    shrink: int
    shrink_budget: int
    control_period: tuple[float, float] | None = None
    actuation_delay: tuple[float, float] | None = None
    comm_delay: tuple[float, float] | None = None
    packet_loss: tuple[float, float] | None = None
    accel_max: tuple[float, float] | None = None
    position_noise: tuple[float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def _num(v: Any, path: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise ConfigError(path, f"expected a finite number, got {v!r}")
    return float(v)


def _range(
    data: Mapping[str, Any], key: str, *, minimum: float, strict: bool, maximum: float = math.inf
) -> tuple[float, float] | None:
    if key not in data:
        return None
    path = f"campaign.{key}"
    v = data[key]
    if isinstance(v, list):
        if len(v) != 2:
            raise ConfigError(path, f"expected a number or a [lo, hi] pair, got {v!r}")
        lo, hi = _num(v[0], path), _num(v[1], path)
    else:
        lo = hi = _num(v, path)
    if lo > hi:
        raise ConfigError(path, f"expected lo <= hi, got {v!r}")
    if lo < minimum or (strict and lo <= minimum) or hi > maximum:
        rel = ">" if strict else ">="
        top = f" and <= {maximum}" if math.isfinite(maximum) else ""
        raise ConfigError(path, f"expected values {rel} {minimum}{top}, got {v!r}")
    return (lo, hi)


def _int(data: Mapping[str, Any], key: str, default: int, minimum: int) -> int:
    v = data.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ConfigError(f"campaign.{key}", f"expected an integer >= {minimum}, got {v!r}")
    return int(v)


def _names(data: Mapping[str, Any], key: str, allowed: tuple[str, ...] | None) -> tuple[str, ...]:
    v = data[key]
    items = [v] if isinstance(v, str) else v
    path = f"campaign.{key}"
    if not isinstance(items, list) or not items or not all(isinstance(s, str) for s in items):
        raise ConfigError(path, f"expected a string or a non-empty list of strings, got {v!r}")
    if allowed is not None:
        for s in items:
            if s not in allowed:
                raise ConfigError(path, f"expected names from {', '.join(allowed)}, got {s!r}")
    return tuple(items)


def parse_spec(section: Mapping[str, Any] | None, base: Config) -> CampaignSpec:
    """Validate the ``[campaign]`` section against its base scenario ``base``.

    Raises
    ------
    ConfigError
        Naming the field (``campaign.n``, ...), the value and what was expected.
    """
    if section is None:
        raise ConfigError(
            "campaign", "missing [campaign] section (the ranges trials are drawn from)"
        )
    if not isinstance(section, Mapping):
        raise ConfigError("campaign", f"expected a table, got {section!r}")
    for key in section:
        if key not in _KEYS:
            raise ConfigError(f"campaign.{key}", f"unknown key; expected one of {', '.join(_KEYS)}")
    d = section
    nr = d.get("n", base.n)
    if isinstance(nr, int) and not isinstance(nr, bool):
        nr = [nr, nr]
    if (
        not isinstance(nr, list)
        or len(nr) != 2
        or not all(isinstance(x, int) and not isinstance(x, bool) for x in nr)
        or not 2 <= nr[0] <= nr[1]
    ):
        raise ConfigError(
            "campaign.n", f"expected an integer or [lo, hi] with 2 <= lo <= hi, got {nr!r}"
        )
    topo = _names(d, "topology", TOPOLOGIES) if "topology" in d else None
    if topo is None:
        if base.network.topology not in TOPOLOGIES:
            raise ConfigError(
                "campaign.topology",
                f"the base topology {base.network.topology!r} does not scale with n; give topology",
            )
        topo = (base.network.topology,)
    ini = base.raw.get("swarm", {}).get("initial", {})
    box = _range(d, "box", minimum=-math.inf, strict=False) or tuple(ini.get("box", (-5.0, 5.0)))
    if not box[0] < box[1]:
        raise ConfigError("campaign.box", f"expected lo < hi, got {list(box)}")
    min_sep = _num(
        d.get("min_separation", base.swarm.min_separation or 0.5), "campaign.min_separation"
    )
    if min_sep < 0:
        raise ConfigError("campaign.min_separation", f"expected >= 0, got {min_sep}")
    if base.avoidance is not None:
        min_sep = max(min_sep, base.avoidance.safety_radius)
    t_end = _num(d.get("t_end", base.sim.t_end), "campaign.t_end")
    max_step = _num(d.get("max_step", base.sim.max_step), "campaign.max_step")
    if t_end <= 0 or not 0 < max_step <= t_end:
        raise ConfigError(
            "campaign.t_end",
            f"expected 0 < max_step <= t_end, got t_end={t_end}, max_step={max_step}",
        )
    gamma = _range(d, "gamma", minimum=0.0, strict=False)
    if gamma is not None and base.estimator.kind != "pi" and gamma != (0.0, 0.0):
        raise ConfigError(
            "campaign.gamma",
            f"the forgetting factor applies to estimator.kind = 'pi', got {base.estimator.kind!r}",
        )
    k_gyro = _range(d, "k_gyro", minimum=0.0, strict=False)
    k_brake = _range(d, "k_brake", minimum=0.0, strict=True)
    for key, val in (("k_gyro", k_gyro), ("k_brake", k_brake)):
        if val is not None and base.avoidance is None:
            raise ConfigError(f"campaign.{key}", "avoidance gains need an [avoidance] section")
    if "B" not in d and not np.allclose(base.gains.B, base.gains.B[0]):
        raise ConfigError("campaign.B", "the base config has per-agent B; give campaign.B")
    if "Delta" not in d and not np.allclose(base.gains.Delta, base.gains.Delta[0]):
        raise ConfigError(
            "campaign.Delta", "the base config has per-agent Delta; give campaign.Delta"
        )
    rot = d.get("Gamma_rotate", False)
    if not isinstance(rot, bool):
        raise ConfigError("campaign.Gamma_rotate", f"expected true or false, got {rot!r}")
    objective = d.get("objective", "psi")
    if objective not in OBJECTIVES:
        raise ConfigError(
            "campaign.objective", f"expected one of {', '.join(OBJECTIVES)}, got {objective!r}"
        )
    spec = CampaignSpec(
        n=(int(nr[0]), int(nr[1])),
        topology=topo,
        edge_probability=_range(d, "edge_probability", minimum=0.0, strict=False, maximum=1.0)
        or (0.1, 0.5),
        radius_margin=_range(d, "radius_margin", minimum=0.0, strict=True) or (0.5, 2.0),
        box=(float(box[0]), float(box[1])),
        min_separation=min_sep,
        speed=_range(d, "speed", minimum=0.0, strict=False) or (0.0, 0.0),
        B=_range(d, "B", minimum=0.0, strict=True),
        B_skew=_range(d, "B_skew", minimum=-math.inf, strict=False) or (0.0, 0.0),
        Gamma=_range(d, "Gamma", minimum=0.0, strict=True),
        Gamma_rotate=rot,
        Delta=_range(d, "Delta", minimum=0.0, strict=False),
        nu=_range(d, "nu", minimum=0.0, strict=True),
        gamma=gamma,
        k_gyro=k_gyro,
        k_brake=k_brake,
        t_end=t_end,
        max_step=max_step,
        checks=_names(d, "checks", None) if "checks" in d else None,
        objective=objective,
        falsify_budget=_int(d, "falsify_budget", 200, 1),
        falsify_popsize=_int(d, "falsify_popsize", 4, 1),
        falsify_vary=_names(d, "falsify_vary", None) if "falsify_vary" in d else None,
        shrink=_int(d, "shrink", 3, 0),
        shrink_budget=_int(d, "shrink_budget", 40, 1),
        **_deployment_ranges(d, t_end),
    )
    _check_grid(spec, base)  # the largest n must fit in the box
    return spec


def _deployment_ranges(d: Mapping[str, Any], t_end: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in ("control_period", "actuation_delay", "comm_delay", "position_noise"):
        out[key] = _range(d, key, minimum=0.0, strict=False)
    cp = out["control_period"]
    if cp is not None and cp[1] > t_end:
        raise ConfigError(
            "campaign.control_period", f"expected periods <= t_end = {t_end:g} s, got {list(cp)}"
        )
    loss = _range(d, "packet_loss", minimum=0.0, strict=False, maximum=1.0)
    if loss is not None and loss[1] >= 1.0:
        raise ConfigError(
            "campaign.packet_loss", f"expected probabilities in [0, 1), got {d['packet_loss']!r}"
        )
    out["packet_loss"] = loss
    out["accel_max"] = _range(d, "accel_max", minimum=0.0, strict=True)
    return out


def _check_grid(spec: CampaignSpec, base: Config) -> None:
    try:
        testing.jittered_grid(
            spec.n[1],
            box=spec.box,
            min_separation=spec.min_separation,
            order=np.arange(10**6),
            jitter=np.zeros((spec.n[1], 2)),
            obstacles=base.avoidance.obstacles if base.avoidance else (),
        )
    except ConfigError as exc:
        raise ConfigError("campaign.box", str(exc)) from None


# ----------------------------------------------------------------------------- drawing


@dataclass(frozen=True)
class Discrete:
    """The discrete part of a trial (held fixed by the falsification search)."""

    n: int
    topology: str
    order: tuple[int, ...]
    edges: tuple[tuple[int, int], ...] | None
    gamma_q: tuple[tuple[float, ...], ...] | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Discrete:
        return cls(
            int(d["n"]),
            str(d["topology"]),
            tuple(d["order"]),
            None if d["edges"] is None else tuple(tuple(e) for e in d["edges"]),
            None if d["gamma_q"] is None else tuple(tuple(r) for r in d["gamma_q"]),
        )


def _ranged(r: tuple[float, float] | None) -> bool:
    return r is not None and r[0] < r[1]


def blocks(spec: CampaignSpec, disc: Discrete) -> list[tuple[str, int]]:
    """The named blocks of the unit vector ``u`` of a trial, in order, with their sizes."""
    out: list[tuple[str, int]] = []
    if _ranged(spec.B):
        out.append(("B", 3))  # two eigenvalues, orientation
    if _ranged(spec.B_skew):
        out.append(("B_skew", 1))
    if _ranged(spec.Gamma):
        out.append(("Gamma", 5))
    for key in _SCALAR_BLOCKS:
        if key == "radius_margin" and disc.topology != "radius":
            continue
        if _ranged(getattr(spec, key)):
            out.append((key, 1))
    out.append(("p0", 2 * disc.n))
    if spec.speed[1] > 0:
        out.append(("v0", 2 * disc.n))
    return out


def draw_discrete(spec: CampaignSpec, rng: np.random.Generator) -> Discrete:
    n = int(rng.integers(spec.n[0], spec.n[1] + 1))
    topology = str(spec.topology[int(rng.integers(len(spec.topology)))])
    cells = testing.grid_side(n, spec.box[1] - spec.box[0], spec.min_separation) ** 2
    order = tuple(int(k) for k in rng.permutation(cells))
    edges = None
    if topology in ("erdos_renyi", "tree"):
        e = testing.random_graph_edges(topology, n, rng, spec.edge_probability)
        edges = tuple((int(i), int(j)) for i, j in e)
    q = None
    if spec.Gamma_rotate:
        Q = testing.orthogonal_from(rng.standard_normal((5, 5)))
        q = tuple(tuple(float(x) for x in row) for row in Q)
    return Discrete(n, topology, order, edges, q)


def _affine(r: tuple[float, float], u: Any) -> Any:
    return r[0] + (r[1] - r[0]) * np.asarray(u, dtype=float)


def decode(spec: CampaignSpec, base: Config, disc: Discrete, u: Any) -> dict[str, Any]:
    """Concrete trial parameters (JSON-ready) from the discrete part and ``u`` in ``[0, 1]^d``."""
    u = np.asarray(u, dtype=float)
    layout = blocks(spec, disc)
    if u.shape != (sum(s for _, s in layout),):
        raise ValueError(f"u: expected shape ({sum(s for _, s in layout)},), got {u.shape}")
    parts: dict[str, Any] = {}
    k = 0
    for name, size in layout:
        parts[name] = u[k : k + size]
        k += size
    n = disc.n
    # B: one matrix for all agents
    if spec.B is None:
        B = np.asarray(base.gains.B[0])
    else:
        b = parts.get("B")
        if b is None:
            eig, ang = [spec.B[0], spec.B[0]], 0.0
        else:
            eig, ang = list(_affine(spec.B, b[:2])), math.pi * float(b[2])
        skew = (
            float(_affine(spec.B_skew, parts["B_skew"][0])) if "B_skew" in parts else spec.B_skew[0]
        )
        B = testing.damping_from([eig], [ang], [skew])[0]
    if spec.Gamma is None:
        G = np.asarray(base.gains.Gamma)
    else:
        g = _affine(spec.Gamma, parts["Gamma"]) if "Gamma" in parts else np.full(5, spec.Gamma[0])
        G = testing.spd_from_eigen(g, None if disc.gamma_q is None else np.array(disc.gamma_q))

    def scalar(key: str, default: float | None) -> float | None:
        r = getattr(spec, key)
        if r is None:
            return default
        return float(_affine(r, parts[key][0])) if key in parts else float(r[0])

    delta = scalar("Delta", None)
    D = np.asarray(base.gains.Delta[0]) if delta is None else delta * np.eye(5)
    obstacles = base.avoidance.obstacles if base.avoidance else ()
    p0 = testing.jittered_grid(
        n,
        box=spec.box,
        min_separation=spec.min_separation,
        order=disc.order,
        jitter=2.0 * parts["p0"].reshape(n, 2) - 1.0,
        obstacles=obstacles,
    )
    if "v0" in parts:
        w = parts["v0"].reshape(n, 2)
        speed = _affine(spec.speed, w[:, 0])
        head = 2.0 * math.pi * w[:, 1]
        v0 = np.stack([speed * np.cos(head), speed * np.sin(head)], axis=1)
    else:
        v0 = np.zeros((n, 2))
    radius = None
    if disc.topology == "radius":
        radius = testing.connecting_radius(p0) + float(scalar("radius_margin", 0.0) or 0.0)
    params: dict[str, Any] = {
        "n": n,
        "topology": disc.topology,
        "radius": radius,
        "edges": None if disc.edges is None else [list(e) for e in disc.edges],
        "p0": p0.tolist(),
        "v0": v0.tolist(),
        "B": B.tolist(),
        "Gamma": G.tolist(),
        "Delta": D.tolist(),
        "nu": scalar("nu", base.gains.nu),
        "gamma": scalar("gamma", base.estimator.gamma),
        "k_gyro": scalar("k_gyro", base.avoidance.k_gyro if base.avoidance else None),
        "k_brake": scalar("k_brake", base.avoidance.k_brake if base.avoidance else None),
        "min_separation": spec.min_separation,
        "t_end": spec.t_end,
        "max_step": spec.max_step,
    }
    dep = {k: scalar(k, None) for k in DEPLOYMENT_KEYS}
    if any(v is not None for v in dep.values()):
        params["deployment"] = {k: v for k, v in dep.items() if v is not None}
    return params


def draw_trial(
    spec: CampaignSpec, base: Config, seed: int, index: int
) -> tuple[Discrete, np.ndarray, dict[str, Any]]:
    """Trial ``index`` of the campaign with ``seed``: a pure function of ``(seed, index)``."""
    rng = np.random.default_rng([int(seed), int(index)])
    disc = draw_discrete(spec, rng)
    d = sum(s for _, s in blocks(spec, disc))
    u = rng.random(d)
    return disc, u, decode(spec, base, disc, u)


def build_config(
    base_raw: Mapping[str, Any], params: Mapping[str, Any], base: Config | None = None
) -> Config:
    """The trial's scenario: the base document with the trial's values written in.

    With ``base`` (``config_from_dict(base_raw)``, validated once per task) only the sections
    a trial changes are validated again (:func:`hyswarm.config.trial_config`); the result
    equals the one without."""
    # the sections written below are replaced whole: copy the others only (the campaign
    # section's value lists are the bulk of the document)
    raw: dict[str, Any] = {k: (None if k in ("swarm", "network") else copy.deepcopy(v))
           for k, v in base_raw.items() if k != "campaign"}  # fmt: skip  (same key order)
    raw["swarm"] = {
        "n": params["n"],
        "initial": {
            "kind": "explicit",
            "positions": params["p0"],
            "velocities": params["v0"],
            "min_separation": params.get("min_separation", 0.0),
        },
    }
    topo = params["topology"]
    if topo == "radius":
        raw["network"] = {"topology": "radius", "radius": params["radius"]}
    elif params.get("edges") is not None:
        raw["network"] = {"topology": "explicit", "edges": params["edges"]}
    else:
        raw["network"] = {"topology": topo}
    est = dict(raw.get("estimator", {}))
    est.pop("w0", None)
    if est.get("kind", "pi") == "pi" and params.get("gamma") is not None:
        est["gamma"] = params["gamma"]
    raw["estimator"] = est
    gains = dict(raw.get("gains", {}))
    gains.update(B=params["B"], Gamma=params["Gamma"], Delta=params["Delta"])
    if params.get("nu") is not None:
        gains["nu"] = params["nu"]
    raw["gains"] = gains
    if "avoidance" in raw:
        av = dict(raw["avoidance"])
        for key in ("k_gyro", "k_brake"):
            if params.get(key) is not None:
                av[key] = params[key]
        raw["avoidance"] = av
    sim = dict(raw.get("sim", {}))
    sim.update(t_end=params["t_end"], max_step=params["max_step"])
    raw["sim"] = sim
    if params.get("deployment"):
        dep = dict(raw.get("deployment", {}))
        dep.update(params["deployment"])
        raw["deployment"] = dep
    if base is not None:
        return trial_config(base, raw)
    return config_from_dict(raw, source=None)
