"""``config_from_dict`` and the campaign's fast path ``trial_config`` parse the sections with
one list (:func:`hyswarm.config._sections`): every schema key of those sections, written in
some document here, gives the same config on both paths, and every bad value the full path
refuses in those sections the fast path refuses with the same message."""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hyswarm import _schema
from hyswarm.config import TRIAL_SECTIONS, config_from_dict, trial_config
from hyswarm.errors import ConfigError

from .test_config import _VARIANTS, AVOID, BAD, BASE

ROOT = Path(__file__).resolve().parents[1]

EVERY_KEY = """
name = "every-key"
description = "every optional key of the trial sections, at a non-default value"
[swarm]
n = 4
[swarm.initial]
kind = "explicit"
positions = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]
velocities = [[0.1, 0.0], [0.0, 0.1], [0.0, 0.0], [0.0, 0.0]]
[network]
topology = "path"
[estimator]
kind = "pi"
gamma = 0.5
w0 = [[0.1, 0.0, 0.0, 0.0, 0.0], [-0.1, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0],
      [0.0, 0.0, 0.0, 0.0, 0.0]]
[gains]
B = 2.0
Delta = 0.5
Gamma = [1.0, 1.0, 1.0, 1.0, 1.0]
nu = 2.0
P = "Gamma"
[avoidance]
r_s = 2.0
alpha_s_deg = 60.0
k_gyro = 0.5
k_brake = 2.0
agents_as_obstacles = false
safety_radius = 0.01
hysteresis_r = 0.1
hysteresis_deg = 5.0
[[avoidance.obstacles]]
kind = "circle"
center = [5.0, 5.0]
radius = 1.0
[[avoidance.obstacles]]
kind = "polygon"
vertices = [[5, -5], [7, -5], [7, -3]]
[reference]
waypoints = [{ t = 0.0, mu = [0.0, 0.0], a1 = 1.0, a2 = 1.0, theta = 0.0 }]
[sim]
t_end = 1.0
max_step = 0.005
event_tol = 1e-10
chatter_window = 0.2
chatter_count = 5
target_center_tol = 0.2
target_axes_rtol = 0.1
target_theta_tol = 0.1
[deployment]
control_period = 0.01
actuation_delay = 0.002
comm_delay = [0.001, 0.003]
packet_loss = 0.1
accel_max = 50.0
position_noise = 0.001
sensing_period = 0.02
seed = 7
"""
"""Every optional key of the sections a trial changes, written at a non-default value."""


def _docs() -> list[tuple[str, dict[str, Any]]]:
    docs = [(f"variant{k}", tomllib.loads(t)) for k, t in enumerate(_VARIANTS)]
    docs.append(("every-key", tomllib.loads(EVERY_KEY)))
    ramp = tomllib.loads(EVERY_KEY)
    ramp["estimator"] = {"kind": "ramp", "alpha": 2.0}
    del ramp["deployment"]  # (14) is not deployed (its margins are not defined)
    docs.append(("every-key-ramp", ramp))
    for path in sorted((ROOT / "sims").rglob("*.toml")):
        raw = tomllib.loads(path.read_text())
        try:
            config_from_dict(raw)
        except ConfigError:
            continue  # a deliberately bad example
        docs.append((path.stem, raw))
    return docs


DOCS = _docs()


def _written(doc: Any, prefix: str = "") -> set[str]:
    """Dotted schema paths written in ``doc`` (array-of-table items as ``[]``)."""
    out: set[str] = set()
    for k, v in doc.items():
        path = f"{prefix}.{k}" if prefix else k
        out.add(path)
        if isinstance(v, dict):
            out |= _written(v, path)
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                out |= _written(x, path + "[]")
    return out


def _same(a: Any, b: Any, where: str) -> None:
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, tuple | list):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{k}]")
    else:
        assert a == b, where


def test_the_documents_write_every_key_of_the_trial_sections():
    written = set().union(*(_written(d) for _, d in DOCS))
    declared = {k.path for k in _schema.SCHEMA if k.path.split(".")[0].split("[")[0] in TRIAL_SECTIONS}
    missing = sorted(declared - written)
    assert not missing, f"no document here writes {missing}: add them to EVERY_KEY"


@pytest.mark.parametrize(("name", "doc"), DOCS, ids=[n for n, _ in DOCS])
def test_both_paths_give_the_same_config(name, doc):
    full = config_from_dict(copy.deepcopy(doc))
    base = config_from_dict(copy.deepcopy(doc))
    fast = trial_config(base, copy.deepcopy(doc))
    for section in (*TRIAL_SECTIONS, "reference", "name"):
        _same(getattr(full, section), getattr(fast, section), f"{name}: {section}")


OK = tomllib.loads(BASE + AVOID)
TRIAL_BAD = []
for _id, _text, _field in BAD:
    try:
        _doc = tomllib.loads(_text)
    except tomllib.TOMLDecodeError:
        continue
    if _field.split(".")[0].split("[")[0] in TRIAL_SECTIONS and set(_doc) <= set(OK):
        TRIAL_BAD.append((_id, _doc, _field))


def test_the_bad_table_reaches_every_trial_section():
    assert {f.split(".")[0].split("[")[0] for _, _, f in TRIAL_BAD} >= {
        "swarm", "network", "estimator", "gains", "avoidance", "sim"}


@pytest.mark.parametrize(("name", "doc", "field"), TRIAL_BAD, ids=[i for i, _, _ in TRIAL_BAD])
def test_both_paths_refuse_with_the_same_message(name, doc, field):
    base = config_from_dict(copy.deepcopy(OK))
    with pytest.raises(ConfigError) as full:
        config_from_dict(copy.deepcopy(doc))
    with pytest.raises(ConfigError) as fast:
        trial_config(base, copy.deepcopy(doc))
    assert str(fast.value) == str(full.value)
    assert str(full.value).startswith(field)


WEIGHTS = [
    ("shape", [1.0, 2.0], "{pre}, 5 diagonal entries or a 5x5 matrix, got shape (2,)"),
    ("indefinite", [1.0, 1.0, -0.5, 1.0, 1.0], "positive-definite 5x5 matrix, got eigenvalue -0.5"),
    ("semidefinite", [1.0, 1.0, 0.0, 1.0, 1.0], "positive-definite 5x5 matrix, got eigenvalue 0 "),
    ("asymmetric", (np.eye(5) + np.triu(np.ones((5, 5)), 1)).tolist(), "symmetric"),
]


@pytest.mark.parametrize(("case", "value", "message"), WEIGHTS, ids=[w[0] for w in WEIGHTS])
@pytest.mark.parametrize("key", ["Gamma", "P"])
def test_gamma_and_P_are_one_parser(case, value, message, key):
    """gains.Gamma and gains.P are parsed by one helper: the same refusals, each naming its key
    (P's forms also list "Gamma"); a scalar and 5 diagonal entries are accepted by both."""
    doc = tomllib.loads(BASE)
    doc["gains"][key] = value
    with pytest.raises(ConfigError) as ei:
        config_from_dict(doc)
    assert ei.value.field == f"gains.{key}"
    pre = "a scalar" if key == "Gamma" else '"Gamma", a scalar'
    assert message.format(pre=pre) in str(ei.value)
    for good in (2.0, [1.0, 2.0, 3.0, 4.0, 5.0]):
        doc["gains"][key] = good
        g = config_from_dict(doc).gains
        np.testing.assert_array_equal(g.Gamma if key == "Gamma" else g.P, np.diag(
            np.broadcast_to(np.asarray(good, dtype=float), (5,))))
