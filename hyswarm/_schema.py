"""The scenario-file schema: every key, its type, default, meaning, paper symbol and range.

This table is the single place where scenario keys are declared.  The parser
(:mod:`hyswarm.config`, through :class:`hyswarm._fields.Section`) takes from it

* the keys a table accepts (anything else is ``unknown key``),
* the default of an optional key,
* the magnitude limit of every number (``limit``), enforced by the validators
  in :mod:`hyswarm._fields` for any field whose dotted path is declared here,

and ``python -m hyswarm.config --reference`` renders it as
``docs/scenario-reference.md``.  A test checks that the committed reference
equals the generated one, and that every key the parser accepted while loading
the shipped scenarios is declared here.

Adding a key: add a :class:`Key` below (``path`` is the dotted path; list items
are written ``[]``, as in ``reference.waypoints[].t``), read it in
``config.py`` with ``sec.get("key")``, then regenerate the reference.

The limits (:data:`POSITION_MAX`, :data:`GAIN_MAX`, ...) are physical or
numerical, not arbitrary; their reasons are in :data:`LIMITS` and in the
rendered reference.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import Any

__all__ = [
    "ACCEL_MAX",
    "ANGLE_MAX",
    "GAIN_MAX",
    "LIMITS",
    "MAX_STEPS",
    "MOMENT_MAX",
    "N_MAX",
    "POSITION_MAX",
    "REQUIRED",
    "SCHEMA",
    "SECTIONS",
    "TIME_MAX",
    "Key",
    "accepted_keys",
    "declared",
    "lookup",
    "normalize",
]


class _Required:
    def __repr__(self) -> str:
        return "required"


REQUIRED: Any = _Required()
"""Sentinel default of a key that must be given."""

POSITION_MAX = 1e6
"""Largest |coordinate| and length, metres.  Raw second moments are mu^2 + sigma^2, so at
|p| = 1e6 m they are 1e12 m^2 and the covariance M2 - mu^2 of a metre-sized formation keeps
only ~4 of float64's 16 digits: beyond this, shape is numerically meaningless."""
MOMENT_MAX = POSITION_MAX**2
"""Largest |raw moment| (m^2 for the second moments): the square of :data:`POSITION_MAX`."""
GAIN_MAX = 1e6
"""Largest |gain| (B, Gamma, Delta, nu, gamma, alpha, k_gyro, k_brake).  A gain g gives the
closed loop a mode of rate ~g; explicit RK4 is stable only for h * rate <= 2.78, so g = 1e6
needs h <= ~3e-6 s, and even a 30 s run then needs 10^7 steps, the :data:`MAX_STEPS` budget."""
SPEED_MAX = 1e6
"""Largest |initial velocity|, m/s (a unit error long before that)."""
ANGLE_MAX = 1e6
"""Largest |theta|, radians: sin/cos of larger floats have lost their fractional turn."""
TIME_MAX = 1e9
"""Largest time, seconds (about 32 years)."""
ACCEL_MAX = 1e6
"""Largest finite acceleration bound (m/s^2, ``deployment.accel_max``; ``inf`` = no limit)."""
MAX_STEPS = 10**7
"""Largest number of steps ``sim.t_end / sim.max_step`` of one simulation (a 20-agent run takes
~0.4 ms per step, so 10^7 steps is about an hour)."""
N_MAX = 10**6
"""Largest number of agents."""
COUNT_MAX = 10**7
"""Largest count (``sim.chatter_count``)."""

LIMITS: dict[str, tuple[float, str]] = {
    "position": (POSITION_MAX, "metres; raw second moments ~ |p|^2 lose the shape to cancellation"),
    "moment": (MOMENT_MAX, "raw moments of positions within the position limit"),
    "gain": (GAIN_MAX, "a gain g is a mode of rate ~g: no step within the step budget is stable"),
    "speed": (SPEED_MAX, "m/s"),
    "angle": (ANGLE_MAX, "radians"),
    "time": (TIME_MAX, "seconds"),
    "acceleration": (ACCEL_MAX, "m/s^2; write inf for no limit"),
    "count": (COUNT_MAX, "a count"),
    "agents": (N_MAX, "agents"),
}


@dataclass(frozen=True)
class Key:
    """One scenario key.

    ``path``: dotted path, ``[]`` for the items of an array of tables.  ``type``: as written in
    TOML.  ``default``: :data:`REQUIRED`, a value, or ``None`` with ``default_doc`` saying what
    is computed.  ``limit``: a :data:`LIMITS` name bounding every number in the value.
    ``variant``: the table's ``kind`` (or form) under which the key is accepted.
    ``choices``: the name of a tuple in :mod:`hyswarm.config` listing the accepted strings.
    """

    path: str
    type: str
    default: Any
    meaning: str
    symbol: str = ""
    unit: str = ""
    limit: str | None = None
    variant: str | None = None
    default_doc: str = ""
    choices: str = ""

    @property
    def section(self) -> str:
        return self.path.rpartition(".")[0]

    @property
    def name(self) -> str:
        return self.path.rpartition(".")[2]


SECTIONS: dict[str, str] = {
    "": "Top level of the file.",
    "swarm": "The agents: how many, and where they start.",
    "swarm.initial": "Initial positions and velocities. `kind = \"random\"` draws positions "
    "uniformly in a square box (seeded, redrawn until `min_separation` holds and no agent is "
    "inside an obstacle); `kind = \"explicit\"` lists them.",
    "network": "The communication graph. Named topologies: `complete` (every pair), `path` "
    "(i -- i+1, the paper's Figures 1-2), `cycle` (the path plus 0 -- n-1), `star` (agent 0 "
    "to every other), `radius` (agents closer than `radius` talk; the graph follows the "
    "agents), `explicit` (the `edges` listed).",
    "estimator": "The consensus estimator of the swarm's moments f: `pi` is the PI estimator "
    "(17) with forgetting factor gamma; `dynamic` is dynamic consensus (13), which tracks "
    "constant and slowly varying moments; `ramp` is the ramp-tracking estimator (14) with "
    "gain alpha.",
    "gains": "The formation controller, law (16): p''_i = -B_i v_i - Dphi_i^T Delta_i Dphi_i "
    "v_i - Dphi_i^T Gamma (x_i - f*).",
    "avoidance": "Optional: absent means no collision avoidance. The gyroscopic/braking law of "
    "section 6 with modes N/TLB/TRB.",
    "avoidance.obstacles[]": "One obstacle. `kind = \"circle\"` has a centre and radius; "
    "`kind = \"polygon\"` is a convex polygon given by its vertices in order (either sense; "
    "stored counter-clockwise).",
    "reference": "The target formation f*(t): waypoints in shape variables, linear between "
    "them, held before the first and after the last.",
    "reference.waypoints[]": "One waypoint: either shape variables (`mu`, `a1`, `a2`, `theta`) "
    "or raw moments `f`, which must be realisable (a positive-semidefinite covariance).",
    "sim": "The simulation: fixed-step RK4 with mode switches located by root finding.",
    "campaign": "Optional: the ranges that `hyswarm campaign` draws trials from; validated by "
    "`hyswarm.campaign.spec`.",
    "deployment": "Optional: what the idealised model leaves out (sampled control, delays, "
    "message loss, actuator saturation, sensor noise). Absent, or every key at its default, "
    "is the continuous-time model bit for bit.",
}


def _k(*args: Any, **kw: Any) -> Key:
    return Key(*args, **kw)


SCHEMA: tuple[Key, ...] = (
    # ------------------------------------------------------------------ top level
    _k("name", "string", None, "Scenario name shown in reports.", default_doc="the file's stem"),
    _k("description", "string", "", "Free text shown in reports."),
    _k("swarm", "table", REQUIRED, "See [swarm]."),
    _k("network", "table", REQUIRED, "See [network]."),
    _k("estimator", "table", {}, "See [estimator].", default_doc="`kind = \"pi\"`, gamma = 0"),
    _k("gains", "table", REQUIRED, "See [gains]."),
    _k("avoidance", "table", None, "See [avoidance].", default_doc="no avoidance"),
    _k("reference", "table", REQUIRED, "See [reference]."),
    _k("sim", "table", REQUIRED, "See [sim]."),
    _k("campaign", "table", None, "See [campaign].", default_doc="none"),
    _k("deployment", "table", None, "See [deployment].", default_doc="the idealised model"),
    # ------------------------------------------------------------------ swarm
    _k("swarm.n", "integer >= 2", REQUIRED, "Number of agents.", "n", limit="agents"),
    _k("swarm.initial", "table", {"kind": "random"}, "Initial conditions (see [swarm.initial])."),
    _k(
        "swarm.initial.kind", "string", "random", "How the initial positions are given.",
        choices="INITIAL_KINDS",
    ),
    _k(
        "swarm.initial.box", "[low, high]", [-5.0, 5.0],
        "Positions are uniform in [low, high]^2.", "", "m", "position", "random",
    ),
    _k(
        "swarm.initial.seed", "integer >= 0", 0, "Seed of the random placement.",
        variant="random",
    ),
    _k(
        "swarm.initial.min_separation", "number >= 0", 0.0,
        "Smallest distance between two agents at t = 0 (random: redrawn until it holds; "
        "explicit: checked).", "", "m", "position",
    ),
    _k(
        "swarm.initial.positions", "n x 2 array", REQUIRED, "Initial positions [[x, y], ...].",
        "p_i(0)", "m", "position", "explicit",
    ),
    _k(
        "swarm.initial.velocities", "n x 2 array", None, "Initial velocities.", "v_i(0)", "m/s",
        "speed", "explicit", default_doc="zero",
    ),
    # ------------------------------------------------------------------ network
    _k("network.topology", "string", REQUIRED, "The graph (see [network]).", choices="TOPOLOGIES"),
    _k(
        "network.radius", "number > 0", REQUIRED,
        "Communication radius: agents closer than this are neighbours.", "", "m", "position",
        "radius",
    ),
    _k(
        "network.edges", "list of [i, j]", REQUIRED,
        "Undirected edges between agent indices 0..n-1 (no self-loops or duplicates).",
        "", "", None, "explicit",
    ),
    _k(
        "network.seed", "integer >= 0", 0,
        "Seed of the random graph (topology = \"tree\" or \"erdos_renyi\"), drawn as "
        "campaigns draw it.", variant="random-graph",
    ),
    _k(
        "network.edge_probability", "number in [0, 1]", 0.3,
        "Probability of each pair beyond the spanning tree of an erdos_renyi graph.",
        variant="erdos_renyi",
    ),
    # ------------------------------------------------------------------ estimator
    _k("estimator.kind", "string", "pi", "Which estimator (see [estimator]).", choices="ESTIMATORS"),
    _k(
        "estimator.gamma", "number >= 0", 0.0,
        "Forgetting factor of the PI estimator (17); only with kind = \"pi\". gamma > 0 "
        "forgets a bad start but leaves each agent a steady bias.", "γ", "1/s", "gain",
    ),
    _k(
        "estimator.alpha", "number > 0", 1.0,
        "Ramp-tracking gain of estimator (14): larger tracks faster, with a smaller ramp lag.",
        "α", "1/s", "gain",
    ),
    _k(
        "estimator.w0", "n x 5 array", None,
        "Initial internal state w_i(0) of the PI estimator; the mean estimate is exact only "
        "if the rows sum to zero.", "w_i(0)", "moments", "moment", default_doc="zero",
    ),
    # ------------------------------------------------------------------ gains
    _k(
        "gains.B", "scalar, 2x2, n scalars or n 2x2", REQUIRED,
        "Velocity damping of each agent; B_i + B_i^T must be positive definite (B_i need not "
        "be symmetric).", "B_i", "1/s", "gain",
    ),
    _k(
        "gains.Delta", "scalar, 5 diagonal entries, 5x5 or n 5x5", 0.0,
        "Moment-space damping (symmetric positive semidefinite); it must dominate the cross "
        "term of (19) unless Gamma = (1+nu) I.", "Δ_i", "", "gain",
    ),
    _k(
        "gains.Gamma", "scalar, 5 diagonal entries or 5x5", REQUIRED,
        "Weights of the formation error in Xi = (f - f*)^T Gamma (f - f*) (symmetric positive "
        "definite), in the order [mu_x, mu_y, M2x, Mxy, M2y].", "Γ", "", "gain",
    ),
    _k(
        "gains.nu", "number > 0", 1.0,
        "Weight of the estimation error in Psi = V + (1+nu) U.", "ν", "", "gain",
    ),
    _k(
        "gains.P", "\"Gamma\", scalar, 5 diagonal entries or 5x5", None,
        "Estimator-error weight of the Lyapunov function Psi = V + sum_i e_i^T P e_i used by "
        "the Psi-decrease certificate (symmetric positive definite). \"Gamma\" means P = "
        "Gamma: the cross term of dPsi/dt vanishes and Delta = 0 is certified for every Gamma. "
        "It changes no dynamics, only which Psi is checked.",
        "(1+ν)I in (18)", "", "gain", default_doc="(1+nu) I, the paper's Psi",
    ),
    # ------------------------------------------------------------------ avoidance
    _k(
        "avoidance.r_s", "number > 0", REQUIRED, "Radius of the detection shell.", "r_s", "m",
        "position",
    ),
    _k(
        "avoidance.alpha_s_deg", "number in (0, 180]", REQUIRED,
        "Half-angle of the detection shell around the velocity direction.", "α_s", "degrees",
    ),
    _k(
        "avoidance.k_gyro", "number >= 0", 1.0,
        "Gyroscopic gain: S = sigma (k_gyro / d) J turns the velocity (does no work).", "k_g",
        "m/s", "gain",
    ),
    _k(
        "avoidance.k_brake", "number > 0", 1.0,
        "Braking gain: D = (k_brake / d) I removes energy near obstacles.", "k_b", "m/s", "gain",
    ),
    _k(
        "avoidance.agents_as_obstacles", "boolean", True,
        "Whether each agent treats the other agents as obstacles.",
    ),
    _k(
        "avoidance.safety_radius", "number >= 0", 0.0,
        "Distance below which two agents, or an agent and an obstacle, count as a collision.",
        "", "m", "position",
    ),
    _k("avoidance.obstacles", "array of tables", [], "The obstacles (see [avoidance.obstacles[]])."),
    _k(
        "avoidance.hysteresis_r", "number >= 0", 0.0,
        "Leave-shell band: an avoiding agent leaves at radius r_s (1 + hysteresis_r); 0 is the "
        "automaton as printed. Cures chattering on the shell boundary.", "", "", "gain",
    ),
    _k(
        "avoidance.hysteresis_deg", "number >= 0", 0.0,
        "Angular band: leave the shell at alpha_s + hysteresis, change side only past it; "
        "alpha_s_deg + hysteresis_deg <= 180.", "", "degrees", "angle",
    ),
    _k(
        "avoidance.obstacles[].kind", "string", REQUIRED, "`circle` or `polygon`.",
        choices="OBSTACLE_KINDS",
    ),
    _k(
        "avoidance.obstacles[].center", "[x, y]", REQUIRED, "Centre of a circle.", "", "m",
        "position", "circle",
    ),
    _k(
        "avoidance.obstacles[].radius", "number > 0", REQUIRED, "Radius of a circle.", "", "m",
        "position", "circle",
    ),
    _k(
        "avoidance.obstacles[].vertices", "k x 2 array, k >= 3", REQUIRED,
        "Vertices of a strictly convex polygon, in order (no repeats or collinear triples).",
        "", "m", "position", "polygon",
    ),
    # ------------------------------------------------------------------ reference
    _k("reference.waypoints", "array of tables", REQUIRED, "The waypoints, times increasing."),
    _k(
        "reference.waypoints[].t", "number >= 0", REQUIRED,
        "Time of the waypoint (strictly increasing).", "t", "s", "time",
    ),
    _k(
        "reference.waypoints[].mu", "[x, y]", REQUIRED, "Centre of the formation.", "μ", "m",
        "position", "shape",
    ),
    _k(
        "reference.waypoints[].a1", "number >= 0", REQUIRED,
        "First relative second moment (variance along the formation's axis at angle theta, "
        "eq. (5)-(7)).", "a_1", "m^2", "moment", "shape",
    ),
    _k(
        "reference.waypoints[].a2", "number >= 0", REQUIRED,
        "Second relative second moment (variance across that axis).", "a_2", "m^2", "moment",
        "shape",
    ),
    _k(
        "reference.waypoints[].theta", "number", 0.0, "Orientation of the formation's axis.",
        "θ", "rad", "angle", "shape",
    ),
    _k(
        "reference.waypoints[].f", "5 numbers", REQUIRED,
        "Raw moments [mu_x, mu_y, M2x, Mxy, M2y] (instead of the shape variables).", "f*",
        "m, m^2", "moment", "moments",
    ),
    # ------------------------------------------------------------------ sim
    _k(
        "sim.t_end", "number > 0", REQUIRED,
        "End time; t_end / max_step may not exceed the step budget of 10^7 steps.", "", "s",
        "time",
    ),
    _k(
        "sim.max_step", "number in (0, t_end]", 0.01,
        "Largest RK4 step (switches are located inside a step).", "h", "s", "time",
    ),
    _k(
        "sim.event_tol", "number in (0, max_step)", 1e-9,
        "Time tolerance of the located mode switches.", "", "s", "time",
    ),
    _k(
        "sim.chatter_window", "number > 0", 0.1,
        "Window over which switches are counted for chattering detection.", "", "s", "time",
    ),
    _k(
        "sim.chatter_count", "integer >= 2", 10,
        "Switches of one agent within chatter_window that count as chattering.", limit="count",
    ),
    _k(
        "sim.target_center_tol", "number > 0", 0.1,
        "Final centre error allowed by the check sim.target-reached (empirical: Psi's "
        "decrease gives grad Xi -> 0, not f -> f*).", "", "m", "position",
    ),
    _k(
        "sim.target_axes_rtol", "number in (0, 1)", 0.05,
        "Final a1, a2 errors allowed by sim.target-reached, relative to the target's a1, a2.",
    ),
    _k(
        "sim.target_theta_tol", "number in (0, pi/2)", 0.05,
        "Final orientation error allowed (mod pi), judged only when the target's a1 and a2 "
        "differ by more than the axes tolerance.", "", "rad",
    ),

    # ------------------------------------------------------------------ deployment
    _k(
        "deployment.control_period", "number >= 0", 0.0,
        "Sample period of every agent's controller and estimator (zero-order hold of (16)); "
        "0 = continuous; at most sim.t_end.", "T_s", "s", "time",
    ),
    _k(
        "deployment.actuation_delay", "number >= 0", 0.0,
        "Latency from sampling to applying the acceleration.", "", "s", "time",
    ),
    _k(
        "deployment.comm_delay", "number or [lo, hi]", 0.0,
        "Message delay; [lo, hi] draws each message's delay uniformly (from seed).", "", "s", "time",
    ),
    _k(
        "deployment.packet_loss", "number in [0, 1)", 0.0,
        "Probability that one message is lost; the receiver keeps the last value received.",
    ),
    _k(
        "deployment.accel_max", "number > 0 or inf", float("inf"),
        "Norm bound of the commanded acceleration (saturation); inf = no limit.", "", "m/s^2", "acceleration",
    ),
    _k(
        "deployment.position_noise", "number >= 0", 0.0,
        "Standard deviation of each position measurement, per axis.", "", "m", "position",
    ),
    _k(
        "deployment.seed", "integer >= 0", 0,
        "Seed of the message delays, losses and measurement noise of a run.",
    ),
    _k(
        "deployment.sensing_period", "number > 0", 0.01,
        "Continuous control only: the sensor and radio rate. The position error is redrawn "
        "and held, and messages are sent (received values taking effect), this often; a "
        "comm_delay d acts as ceil(d/sensing_period) of these instants. Independent of "
        "sim.max_step: the steps (at most max_step) end at the sensing instants. With "
        "control_period > 0 both happen at each sample.",
        "", "s", "time",
    ),
)

_BY_PATH: dict[str, Key] = {k.path: k for k in SCHEMA}
_INDEX = re.compile(r"\[\d+\]")

_accepted: set[str] = set()
"""Every ``section.key`` a parser accepted (registered by ``Section.reject_unknown``)."""


def normalize(path: str) -> str:
    """``reference.waypoints[3].mu`` -> ``reference.waypoints[].mu``."""
    return _INDEX.sub("[]", path)


def lookup(path: str) -> Key | None:
    """The declared key at a dotted path (list indices are ignored), or ``None``."""
    return _BY_PATH.get(normalize(path))


def declared(section: str, variant: str | None = None) -> tuple[str, ...]:
    """Names of the keys declared in ``section`` (for ``variant``, plus the common ones;
    ``variant="*"``: every variant's)."""
    return _declared(normalize(section), variant)


@functools.cache
def _declared(sec: str, variant: str | None) -> tuple[str, ...]:
    # SCHEMA is a constant tuple: one scan per (section, variant) per process (a campaign
    # validates thousands of trial documents; the scan was ~4% of a trial)
    return tuple(
        k.name
        for k in SCHEMA
        if k.section == sec and (k.variant is None or variant in ("*", k.variant))
    )


def register(section: str, allowed: tuple[str, ...]) -> None:
    sec = normalize(section)
    _accepted.update(f"{sec}.{a}" if sec else a for a in allowed)


def accepted_keys() -> frozenset[str]:
    """The dotted keys the parsers have accepted so far in this process (for the drift test)."""
    return frozenset(_accepted)


def limit(path: str) -> tuple[float, str] | None:
    """``(bound, reason)`` on |every number| of the field at ``path``, if it has one."""
    k = lookup(path)
    if k is None or k.limit is None:
        return None
    return LIMITS[k.limit]


# ----------------------------------------------------------------------------- the reference

_VARIANT_DOC = {
    ("swarm.initial", "random"): 'kind = "random"',
    ("swarm.initial", "explicit"): 'kind = "explicit"',
    ("network", "radius"): 'topology = "radius"',
    ("network", "explicit"): 'topology = "explicit"',
    ("network", "random-graph"): 'topology = "tree" or "erdos_renyi"',
    ("network", "erdos_renyi"): 'topology = "erdos_renyi"',
    ("avoidance.obstacles[]", "circle"): 'kind = "circle"',
    ("avoidance.obstacles[]", "polygon"): 'kind = "polygon"',
    ("reference.waypoints[]", "shape"): "shape form",
    ("reference.waypoints[]", "moments"): "moment form (`f` given)",
}


def _toml(value: Any) -> str:
    if value is REQUIRED:
        return "**required**"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return "inf" if value == float("inf") else repr(value)
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return str(value)


def sci(x: float) -> str:
    """``1e6`` for 1e+06: the form a TOML file would use."""
    return f"{x:.0e}".replace("e+0", "e").replace("e+", "e")


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


REFERENCE_COMMAND = "python -m hyswarm.config --reference > docs/scenario-reference.md"


def render_reference() -> str:
    """``docs/scenario-reference.md``: every key of :data:`SCHEMA`, section by section."""
    from . import config

    out = [
        "# Scenario-file reference",
        "",
        "<!-- Generated from hyswarm/_schema.py; do not edit. Regenerate with",
        f"     {REFERENCE_COMMAND}",
        "     tests/test_config.py fails when this file and the schema differ. -->",
        "",
        "A scenario is a TOML file (`hyswarm validate FILE`, `hyswarm.load_config(FILE)`). "
        "Every key is listed below with its type, default, unit, the paper's symbol, its range "
        "and its meaning. A key that is not listed is an error, and so is a value out of range "
        "or of the wrong type: exit status 2 with one line naming the dotted key "
        "(`gains.Gamma: ...`). Symbols are explained in the README's glossary.",
        "",
        "## Ranges",
        "",
        "Every number of a key with a range must lie within it in magnitude; the bounds are "
        "physical or numerical, not arbitrary.",
        "",
        "| range | bound | why |",
        "|---|---|---|",
    ]
    for name, (bound, why) in LIMITS.items():
        out.append(f"| {name} | {sci(bound)} | {_cell(why)} |")
    out += [
        f"| steps | {sci(MAX_STEPS)} | `sim.t_end / sim.max_step` may not exceed it "
        "(a 20-agent run takes ~0.4 ms a step, so the budget is about an hour) |",
        "",
    ]
    for section, about in SECTIONS.items():
        keys = [k for k in SCHEMA if k.section == section]
        title = "Top level" if not section else f"`[{section}]`"
        if section.endswith("[]"):
            title = f"Each item of `{section[:-2]}`"
        out += [f"## {title}", "", about, ""]
        if section == "campaign":
            out += _campaign_keys()
            continue
        if not keys:
            continue
        out += [
            "| key | type | default | unit | symbol | range | when | meaning |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for k in keys:
            default = k.default_doc if k.default_doc else _toml(k.default)
            meaning = k.meaning
            if k.choices:
                names = getattr(config, k.choices)
                meaning += " One of: " + ", ".join(f"`{c}`" for c in names) + "."
            rng = f"{k.limit} (≤ {sci(LIMITS[k.limit][0])})" if k.limit else ""
            when = _VARIANT_DOC.get((section, k.variant or ""), k.variant or "")
            cells = [f"`{k.name}`", k.type, default, k.unit, k.symbol, rng, when, meaning]
            out.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        out.append("")
    return "\n".join(out).rstrip("\n") + "\n"


def _campaign_keys() -> list[str]:
    from .campaign import spec

    keys = ", ".join(f"`{k}`" for k in spec._KEYS)
    return [
        f"Keys: {keys}. A number fixes a value and `[lo, hi]` draws it uniformly per trial; "
        "their meanings and defaults are in the docstring of `hyswarm/campaign/spec.py`, and "
        "`sims/campaign_small.toml` is an example.",
        "",
    ]
