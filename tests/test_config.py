"""Configuration parsing and validation (hyswarm.config).

The bad-input table asserts, for each malformed file, a ConfigError whose
message starts with the offending field's dotted path; ``tests/test_cli.py``
runs the same table through the command line and asserts exit status 2.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import hyswarm
from hyswarm.config import config_from_dict
from hyswarm.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
BASE = """
name = "t"
[swarm]
n = 4
initial = { kind = "explicit", positions = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]] }
[network]
topology = "path"
[estimator]
kind = "pi"
gamma = 0.0
[gains]
B = 2.0
Delta = 0.0
Gamma = [1.0, 1.0, 1.0, 1.0, 1.0]
nu = 1.0
[reference]
waypoints = [{ t = 0.0, mu = [0.0, 0.0], a1 = 1.0, a2 = 1.0, theta = 0.0 }]
[sim]
t_end = 1.0
max_step = 0.01
"""


def edit(section: str, old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


AVOID = '\n[avoidance]\nr_s = 2.0\nalpha_s_deg = 60.0\nobstacles = [{ kind = "circle", center = [5.0, 5.0], radius = 1.0 }]\n'

# (id, TOML text, expected field path)
BAD = [
    ("malformed-toml", "[swarm\nn = 3", "config"),
    ("missing-swarm", BASE.replace("[swarm]\nn = 4\n", "[swarmx]\nn = 4\n"), "swarmx"),
    ("missing-gains", BASE.replace("[gains]", "[gainz]"), "gainz"),
    ("missing-reference", BASE.split("[reference]")[0] + "[sim]\nt_end = 1.0\n", "reference"),
    ("n-not-int", edit("swarm", "n = 4", "n = 4.5"), "swarm.n"),
    ("n-too-small", edit("swarm", "n = 4", "n = 1"), "swarm.n"),
    (
        "positions-wrong-shape",
        edit("swarm", "[1.0, 1.0]] }", "[1.0, 1.0, 2.0]] }"),
        "swarm.initial.positions",
    ),
    ("positions-wrong-count", edit("swarm", "n = 4", "n = 5"), "swarm.initial.positions"),
    ("positions-nan", edit("swarm", "[[0.0, 0.0]", "[[nan, 0.0]"), "swarm.initial.positions"),
    ("positions-inf", edit("swarm", "[[0.0, 0.0]", "[[inf, 0.0]"), "swarm.initial.positions"),
    ("agents-overlap", edit("swarm", "[1.0, 0.0]", "[0.0, 0.0]"), "swarm.initial.positions"),
    (
        "agent-inside-obstacle",
        BASE.replace("[1.0, 1.0]] }", "[5.2, 5.1]] }") + AVOID,
        "swarm.initial.positions",
    ),
    (
        "unknown-initial-kind",
        edit("swarm", 'kind = "explicit"', 'kind = "grid"'),
        "swarm.initial.kind",
    ),
    (
        "unknown-topology",
        edit("network", 'topology = "path"', 'topology = "ring"'),
        "network.topology",
    ),
    (
        "radius-missing",
        edit("network", 'topology = "path"', 'topology = "radius"'),
        "network.radius",
    ),
    (
        "negative-radius",
        edit("network", 'topology = "path"', 'topology = "radius"\nradius = -1.0'),
        "network.radius",
    ),
    (
        "edge-out-of-range",
        edit("network", 'topology = "path"', 'topology = "explicit"\nedges = [[0, 1], [1, 4]]'),
        "network.edges[1]",
    ),
    (
        "edge-duplicate",
        edit("network", 'topology = "path"', 'topology = "explicit"\nedges = [[0, 1], [1, 0]]'),
        "network.edges[1]",
    ),
    (
        "edge-self-loop",
        edit("network", 'topology = "path"', 'topology = "explicit"\nedges = [[2, 2]]'),
        "network.edges[0]",
    ),
    (
        "unknown-key",
        edit("network", 'topology = "path"', 'topology = "path"\nweight = 2'),
        "network.weight",
    ),
    ("unknown-estimator", edit("estimator", 'kind = "pi"', 'kind = "kalman"'), "estimator.kind"),
    ("negative-gamma", edit("estimator", "gamma = 0.0", "gamma = -0.5"), "estimator.gamma"),
    ("zero-alpha", edit("estimator", "gamma = 0.0", "alpha = 0.0"), "estimator.alpha"),
    ("B-indefinite", edit("gains", "B = 2.0", "B = [[1.0, 0.0], [0.0, -1.0]]"), "gains.B"),
    ("B-wrong-shape", edit("gains", "B = 2.0", "B = [1.0, 2.0, 3.0]"), "gains.B"),
    # (19) needs B_i + B_i^T > 0 strictly: semidefinite is bad input, not a pass
    ("B-semidefinite", edit("gains", "B = 2.0", "B = [[1.0, 0.0], [0.0, 0.0]]"), "gains.B"),
    (
        "Gamma-semidefinite",
        edit("gains", "Gamma = [1.0, 1.0, 1.0, 1.0, 1.0]", "Gamma = [1.0, 1.0, 1.0, 1.0, 0.0]"),
        "gains.Gamma",
    ),
    (
        "Delta-slightly-negative",
        edit("gains", "Delta = 0.0", "Delta = [0.0, 0.0, 0.0, 0.0, -1e-6]"),
        "gains.Delta",
    ),
    (
        "Gamma-nonsymmetric",
        edit(
            "gains",
            "Gamma = [1.0, 1.0, 1.0, 1.0, 1.0]",
            "Gamma = [[1,0.5,0,0,0],[0,1,0,0,0],[0,0,1,0,0],[0,0,0,1,0],[0,0,0,0,1]]",
        ),
        "gains.Gamma",
    ),
    (
        "Gamma-indefinite",
        edit("gains", "Gamma = [1.0, 1.0, 1.0, 1.0, 1.0]", "Gamma = [1.0, 1.0, -0.3, 1.0, 1.0]"),
        "gains.Gamma",
    ),
    (
        "Gamma-nan",
        edit("gains", "Gamma = [1.0, 1.0, 1.0, 1.0, 1.0]", "Gamma = [1.0, nan, 1.0, 1.0, 1.0]"),
        "gains.Gamma",
    ),
    ("Delta-negative", edit("gains", "Delta = 0.0", "Delta = -1.0"), "gains.Delta"),
    ("nu-zero", edit("gains", "nu = 1.0", "nu = 0.0"), "gains.nu"),
    ("gain-is-string", edit("gains", "B = 2.0", 'B = "two"'), "gains.B"),
    (
        "unrealisable-waypoint",
        edit(
            "reference",
            "{ t = 0.0, mu = [0.0, 0.0], a1 = 1.0, a2 = 1.0, theta = 0.0 }",
            "{ t = 0.0, f = [0.0, 0.0, 1.0, 2.0, 1.0] }",
        ),
        "reference.waypoints[0].f",
    ),
    ("negative-a1", edit("reference", "a1 = 1.0", "a1 = -1.0"), "reference.waypoints[0].a1"),
    (
        "non-increasing-times",
        edit(
            "reference",
            "waypoints = [{ t = 0.0, mu = [0.0, 0.0], a1 = 1.0, a2 = 1.0, theta = 0.0 }]",
            "waypoints = [{ t = 1.0, mu = [0.0, 0.0], a1 = 1.0, a2 = 1.0 }, { t = 1.0, mu = [1.0, 0.0], a1 = 1.0, a2 = 1.0 }]",
        ),
        "reference.waypoints[1].t",
    ),
    (
        "empty-waypoints",
        edit(
            "reference",
            "waypoints = [{ t = 0.0, mu = [0.0, 0.0], a1 = 1.0, a2 = 1.0, theta = 0.0 }]",
            "waypoints = []",
        ),
        "reference.waypoints",
    ),
    ("t-end-negative", edit("sim", "t_end = 1.0", "t_end = -1.0"), "sim.t_end"),
    ("max-step-too-big", edit("sim", "max_step = 0.01", "max_step = 5.0"), "sim.max_step"),
    (
        "shell-angle-too-big",
        BASE.replace("[1.0, 1.0]] }", "[1.0, 1.0]] }") + AVOID.replace("60.0", "270.0"),
        "avoidance.alpha_s_deg",
    ),
    (
        "polygon-nonconvex",
        BASE
        + AVOID.replace(
            '{ kind = "circle", center = [5.0, 5.0], radius = 1.0 }',
            '{ kind = "polygon", vertices = [[5,5],[7,5],[6,5.5],[7,7],[5,7]] }',
        ),
        "avoidance.obstacles[0].vertices",
    ),
    ("unknown-top-level", BASE + "\n[extras]\nx = 1\n", "extras"),
]

# Out-of-range values (limits in hyswarm/_schema.py, each just beyond its bound).  Each of these
# loaded on the old main and then crashed with a traceback and exit 1 (read by CI as "unsafe").
_G5 = "Gamma = [1.0, 1.0, 1.0, 1.0, 1.0]"
RANGE_BAD = [
    ("nu-1e300", edit("gains", "nu = 1.0", "nu = 1e300"), "gains.nu"),
    ("nu-just-over", edit("gains", "nu = 1.0", "nu = 1.000001e6"), "gains.nu"),
    ("B-1e308", edit("gains", "B = 2.0", "B = 1e308"), "gains.B"),
    ("B-matrix-entry", edit("gains", "B = 2.0", "B = [[2.0, 2e6], [-2e6, 2.0]]"), "gains.B"),
    ("Gamma-1e308", edit("gains", _G5, "Gamma = 1e308"), "gains.Gamma"),
    ("Gamma-just-over", edit("gains", _G5, "Gamma = [1.0, 1.0, 1.0000001e6, 1, 1]"), "gains.Gamma"),
    ("Delta-1e308", edit("gains", "Delta = 0.0", "Delta = 1e308"), "gains.Delta"),
    ("gamma-huge", edit("estimator", "gamma = 0.0", "gamma = 1e7"), "estimator.gamma"),
    (
        "box-1e308",
        edit(
            "swarm",
            'initial = { kind = "explicit", positions = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]] }',
            'initial = { kind = "random", box = [-1e308, 1e308] }',
        ),
        "swarm.initial.box",
    ),
    (
        "position-just-over",
        edit("swarm", "[[0.0, 0.0]", "[[1.000001e6, 0.0]"),
        "swarm.initial.positions",
    ),
    ("mu-1e308", edit("reference", "mu = [0.0, 0.0]", "mu = [1e308, 0.0]"), "reference.waypoints[0].mu"),
    ("theta-1e308", edit("reference", "theta = 0.0", "theta = 1e308"), "reference.waypoints[0].theta"),
    ("a1-huge", edit("reference", "a1 = 1.0", "a1 = 1e13"), "reference.waypoints[0].a1"),
    ("k-brake-huge", BASE + AVOID.replace("alpha_s_deg = 60.0", "alpha_s_deg = 60.0\nk_brake = 1e9"), "avoidance.k_brake"),
    ("r-s-huge", BASE + AVOID.replace("r_s = 2.0", "r_s = 1e7"), "avoidance.r_s"),
    ("obstacle-far", BASE + AVOID.replace("[5.0, 5.0]", "[5e6, 5.0]"), "avoidance.obstacles[0].center"),
    ("n-huge", edit("swarm", "n = 4", "n = 10000000"), "swarm.n"),
    # the step budget: t_end / max_step <= 10^7 (t_end = 1e308 ran forever)
    ("t-end-1e308", edit("sim", "t_end = 1.0", "t_end = 1e308"), "sim.t_end"),
    ("steps-over-budget", edit("sim", "t_end = 1.0", "t_end = 100000.01"), "sim.t_end"),
]
BAD += RANGE_BAD


@pytest.mark.parametrize(("text", "field"), [pytest.param(t, f, id=i) for i, t, f in BAD])
def test_bad_config_names_the_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        hyswarm.load_config(path)
    assert info.value.field == field
    assert str(info.value).startswith(field + ":")


def test_config_error_is_a_value_error() -> None:
    with pytest.raises(ValueError):
        hyswarm.load_config("/nonexistent/file.toml")


def test_base_config_parses_and_arrays_are_read_only() -> None:
    cfg = config_from_dict(tomllib.loads(BASE))
    assert cfg.n == 4
    assert cfg.gains.B.shape == (4, 2, 2) and cfg.gains.Delta.shape == (4, 5, 5)
    np.testing.assert_array_equal(cfg.network.edges, [[0, 1], [1, 2], [2, 3]])
    with pytest.raises(ValueError):
        cfg.swarm.p0[0, 0] = 3.0
    assert cfg.avoidance is None


@pytest.mark.parametrize("path", sorted((ROOT / "sims").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_scenarios_load(path: Path) -> None:
    cfg = hyswarm.load_config(path)
    assert cfg.swarm.p0.shape == (cfg.n, 2)


def test_random_placement_respects_separation_and_obstacles() -> None:
    cfg = hyswarm.load_config(ROOT / "sims" / "paper_fig4_7.toml")
    p = cfg.swarm.p0
    d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(cfg.n) * 1e9
    assert d.min() >= cfg.swarm.min_separation
    assert cfg.avoidance is not None
    for ob in cfg.avoidance.obstacles:
        assert not ob.contains(p).any()
    again = hyswarm.load_config(ROOT / "sims" / "paper_fig4_7.toml")
    np.testing.assert_array_equal(p, again.swarm.p0)  # seeded


def test_gain_forms_broadcast() -> None:
    doc = tomllib.loads(BASE)
    doc["gains"]["B"] = [[2.0, 1.0], [-1.0, 2.0]]  # non-symmetric, B + B^T = 4 I
    doc["gains"]["Delta"] = [0.1, 0.2, 0.3, 0.4, 0.5]
    cfg = config_from_dict(doc)
    np.testing.assert_array_equal(cfg.gains.B[3], [[2.0, 1.0], [-1.0, 2.0]])
    np.testing.assert_array_equal(np.diag(cfg.gains.Delta[0]), [0.1, 0.2, 0.3, 0.4, 0.5])
    doc["gains"]["B"] = [1.0, 2.0, 3.0, 4.0]
    np.testing.assert_array_equal(config_from_dict(doc).gains.B[:, 0, 0], [1, 2, 3, 4])


def test_reference_interpolates_shape_and_holds() -> None:
    cfg = hyswarm.load_config(ROOT / "sims" / "paper_fig4_7.toml")
    ref = cfg.reference
    np.testing.assert_allclose(ref.f_star(0.0), [0, 0, 3, 0, 3])
    # half-way along the ramp the centre is half-way, the shape unchanged: M2x = mu_x^2 + a
    mid = ref.f_star(12.0)
    np.testing.assert_allclose(mid, [8.5, 8.5, 8.5**2 + 3, 8.5**2, 8.5**2 + 3])
    np.testing.assert_allclose(ref.f_star(100.0), ref.f_star(21.0))
    assert ref.f_star(np.linspace(0, 30, 7)).shape == (7, 5)
    iv = ref.constant_intervals(30.0)
    assert iv == [(0.0, 3.0), (21.0, 30.0)]
    assert all(math.isfinite(a) for a, _ in iv)


def test_moment_waypoint_is_converted_to_shape() -> None:
    doc = tomllib.loads(BASE)
    doc["reference"]["waypoints"] = [{"t": 0.0, "f": [1.0, 2.0, 5.0, 2.5, 8.0]}]
    cfg = config_from_dict(doc)
    np.testing.assert_allclose(cfg.reference.f_star(0.0), [1.0, 2.0, 5.0, 2.5, 8.0], atol=1e-12)


def test_constant_intervals_plateau_between_ramps() -> None:
    doc = tomllib.loads(BASE)
    wp = [
        {"t": 0.0, "mu": [0.0, 0.0], "a1": 2.0, "a2": 1.0, "theta": 0.0},
        {"t": 2.0, "mu": [1.0, 0.0], "a1": 2.0, "a2": 1.0, "theta": 0.0},
        {"t": 5.0, "mu": [1.0, 0.0], "a1": 2.0, "a2": 1.0, "theta": 0.0},
        {"t": 7.0, "mu": [1.0, 3.0], "a1": 2.0, "a2": 1.0, "theta": 0.0},
    ]
    doc["reference"]["waypoints"] = wp
    ref = config_from_dict(doc).reference
    assert ref.constant_intervals(10.0) == [(2.0, 5.0), (7.0, 10.0)]
    # f* really is constant on (2, 5) and moves on either side of it
    ts = np.linspace(2.0, 5.0, 7)
    np.testing.assert_allclose(ref.f_star(ts), np.broadcast_to(ref.f_star(2.0), (7, 5)), atol=0)
    assert not np.allclose(ref.f_star(1.9), ref.f_star(2.0))
    assert not np.allclose(ref.f_star(5.1), ref.f_star(5.0))


def test_B_with_a_skew_part_is_accepted_by_its_symmetric_part() -> None:
    # B = I + 3J is not symmetric and not positive definite as a matrix "with its lower
    # triangle", but B + B^T = 2I > 0, which is all law (16) and claim (19) need
    doc = tomllib.loads(edit("gains", "B = 2.0", "B = [[1.0, 3.0], [-3.0, 1.0]]"))
    np.testing.assert_array_equal(config_from_dict(doc).gains.B[0], [[1.0, 3.0], [-3.0, 1.0]])


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("nu = 1.0", "nu = 1e6"),
        ("B = 2.0", "B = 1e6"),
        (_G5, "Gamma = 1e6"),
        ("Delta = 0.0", "Delta = 1e6"),
        ("[[0.0, 0.0]", "[[1e6, 0.0]"),
        ("mu = [0.0, 0.0]", "mu = [-1e6, 1e6]"),
        ("theta = 0.0", "theta = -1e6"),
        ("t_end = 1.0", "t_end = 100000.0"),  # exactly 10^7 steps of 0.01 s
    ],
    ids=lambda s: s,
)
def test_values_at_the_limit_are_accepted(old: str, new: str) -> None:
    # the boundary itself is valid input: only values beyond it are refused
    assert old in BASE
    cfg = config_from_dict(tomllib.loads(BASE.replace(old, new, 1)))
    assert cfg.n == 4


def test_step_budget_names_the_option() -> None:
    from hyswarm.config import MAX_STEPS, check_step_budget

    check_step_budget(MAX_STEPS * 0.01, 0.01)
    with pytest.raises(ConfigError) as info:
        check_step_budget(MAX_STEPS * 0.01 * (1 + 1e-9), 0.01, "--t-end")
    assert info.value.field == "--t-end" and "budget" in str(info.value)


# --------------------------------------------------------------------------- the reference


REGENERATE = (
    "docs/scenario-reference.md is generated from hyswarm/_schema.py: declare new keys there "
    "and regenerate with `python -m hyswarm.config --reference > docs/scenario-reference.md`"
)

# one scenario per variant the parser distinguishes, so that every branch registers its keys
_VARIANTS = [
    BASE,
    BASE.replace(
        'initial = { kind = "explicit", positions = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]] }',
        'initial = { kind = "random", box = [-3.0, 3.0], seed = 2, min_separation = 0.1 }',
    ),
    BASE.replace('topology = "path"', 'topology = "radius"\nradius = 3.0'),
    BASE.replace('topology = "path"', 'topology = "explicit"\nedges = [[0, 1], [1, 2], [2, 3]]'),
    BASE.replace('topology = "path"', 'topology = "erdos_renyi"\nseed = 3\nedge_probability = 0.5'),
    BASE.replace(
        "{ t = 0.0, mu = [0.0, 0.0], a1 = 1.0, a2 = 1.0, theta = 0.0 }",
        "{ t = 0.0, f = [0.0, 0.0, 1.0, 0.0, 1.0] }",
    ),
    BASE
    + AVOID.replace(
        '{ kind = "circle", center = [5.0, 5.0], radius = 1.0 }',
        '{ kind = "polygon", vertices = [[5, 5], [7, 5], [7, 7], [5, 7]] }',
    ),
    BASE + "\n[deployment]\ncontrol_period = 0.02\n",
]


def test_reference_is_generated_from_the_schema() -> None:
    from hyswarm._schema import render_reference

    committed = (ROOT / "docs" / "scenario-reference.md").read_text(encoding="utf-8")
    assert committed == render_reference(), REGENERATE


def test_every_key_the_parser_accepts_is_in_the_reference() -> None:
    from hyswarm import _schema

    for text in _VARIANTS:
        config_from_dict(tomllib.loads(text))
    for path in sorted((ROOT / "sims").rglob("*.toml")):
        try:
            hyswarm.load_config(path)
        except ConfigError:
            pass  # a deliberately bad example still registers the keys it got past
    declared = {k.path for k in _schema.SCHEMA}
    undeclared = sorted(_schema.accepted_keys() - declared)
    assert not undeclared, f"accepted by the parser but not declared: {undeclared}. {REGENERATE}"
    # and each declared key is rendered in its own section's table
    doc = (ROOT / "docs" / "scenario-reference.md").read_text(encoding="utf-8")
    for k in _schema.SCHEMA:
        title = "## Top level" if not k.section else None
        if k.section.endswith("[]"):
            title = f"## Each item of `{k.section[:-2]}`"
        elif k.section:
            title = f"## `[{k.section}]`"
        assert title is not None and title in doc, (k.path, REGENERATE)
        block = doc.split(title, 1)[1].split("\n## ", 1)[0]
        assert f"| `{k.name}` |" in block, (k.path, REGENERATE)


def test_reference_documents_the_names_users_must_choose_from() -> None:
    from hyswarm import config

    doc = (ROOT / "docs" / "scenario-reference.md").read_text(encoding="utf-8")
    for name in (*config.TOPOLOGIES, *config.ESTIMATORS, *config.INITIAL_KINDS, "polygon"):
        assert f"`{name}`" in doc, name


def test_schema_defaults_are_the_parsers_defaults() -> None:
    # an optional key written out at its documented default must change nothing
    from hyswarm import _schema
    from hyswarm.deployment.config import parse_deployment

    def spelled(section: str) -> dict[str, object]:
        return {
            k.name: k.default
            for k in _schema.SCHEMA
            if k.section == section and k.default is not _schema.REQUIRED and k.default is not None
        }

    assert parse_deployment(spelled("deployment")) == parse_deployment({})
    doc = tomllib.loads(BASE + AVOID)
    full = tomllib.loads(BASE + AVOID)
    for section in ("sim", "avoidance", "estimator"):
        full[section] = {**spelled(section), **full[section]}
    a, b = config_from_dict(doc), config_from_dict(full)
    assert a.sim == b.sim
    assert a.avoidance is not None and b.avoidance is not None
    assert replace(a.avoidance, obstacles=()) == replace(b.avoidance, obstacles=())
    assert (a.estimator.kind, a.estimator.gamma, a.estimator.alpha) == (
        b.estimator.kind,
        b.estimator.gamma,
        b.estimator.alpha,
    )


def test_reference_command_writes_the_reference() -> None:
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "hyswarm.config", "--reference"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == (ROOT / "docs" / "scenario-reference.md").read_text(encoding="utf-8")
    assert "RuntimeWarning" not in proc.stderr
