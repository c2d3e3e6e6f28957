"""The ``[deployment]`` section (hyswarm.deployment.config): parsing, bad input, CLI exit 2."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib

import pytest

from hyswarm.config import config_from_dict
from hyswarm.deployment import Deployment
from hyswarm.errors import ConfigError

BASE = """
name = "t"
[swarm]
n = 4
initial = { kind = "explicit", positions = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]] }
[network]
topology = "complete"
[gains]
B = 2.0
Gamma = 1.0
[reference]
waypoints = [{ t = 0.0, mu = [0.5, 0.5], a1 = 0.25, a2 = 0.25, theta = 0.0 }]
[sim]
t_end = 1.0
max_step = 0.01
"""


def cfg(section: str):
    return config_from_dict(tomllib.loads(BASE + "\n[deployment]\n" + section))


def test_absent_section_is_none():
    assert config_from_dict(tomllib.loads(BASE)).deployment is None


def test_defaults_are_the_idealised_model():
    d = cfg("").deployment
    assert d == Deployment()
    assert d.trivial
    assert math.isinf(d.accel_max)


def test_values_parsed():
    d = cfg(
        "control_period = 0.02\nactuation_delay = 0.01\ncomm_delay = [0.01, 0.05]\n"
        "packet_loss = 0.3\naccel_max = 5\nposition_noise = 0.01\nseed = 7\n"
    ).deployment
    assert d == Deployment(0.02, 0.01, (0.01, 0.05), 0.3, 5.0, 0.01, 7)
    assert not d.trivial
    assert d.comm_delay_max == 0.05


def test_scalar_comm_delay_is_constant():
    assert cfg("comm_delay = 0.03").deployment.comm_delay == (0.03, 0.03)


@pytest.mark.parametrize(
    "key,value",
    [
        ("control_period", "1e-5"),  # t_end = 1 s: the smallest period of the sample budget
        ("actuation_delay", "1e-5"),  # continuous control: steps of at most the delay
        ("comm_delay", "1e-9"),
        ("packet_loss", "1e-9"),
        ("accel_max", "1e5"),
        ("position_noise", "1e-9"),
    ],
)
def test_each_key_just_off_default_is_not_trivial(key, value):
    assert not cfg(f"{key} = {value}").deployment.trivial


# (id, section text, field, fragment of the message)
BAD = [
    (
        "loss-above-one",
        "packet_loss = 1.5",
        "deployment.packet_loss",
        "expected a probability in [0, 1), got 1.5",
    ),
    ("loss-one", "packet_loss = 1.0", "deployment.packet_loss", "[0, 1)"),
    ("loss-negative", "packet_loss = -0.1", "deployment.packet_loss", "[0, 1)"),
    ("loss-string", 'packet_loss = "a"', "deployment.packet_loss", "expected a number"),
    ("period-negative", "control_period = -0.01", "deployment.control_period", "non-negative"),
    ("period-inf", "control_period = inf", "deployment.control_period", "finite"),
    ("period-nan", "control_period = nan", "deployment.control_period", "finite"),
    ("period-above-t-end", "control_period = 2.0", "deployment.control_period", "sim.t_end"),
    ("period-bool", "control_period = true", "deployment.control_period", "number"),
    ("act-negative", "actuation_delay = -1", "deployment.actuation_delay", "non-negative"),
    ("comm-negative", "comm_delay = -0.1", "deployment.comm_delay", "non-negative"),
    ("comm-reversed", "comm_delay = [0.2, 0.1]", "deployment.comm_delay", "lo <= hi"),
    ("comm-triple", "comm_delay = [0.1, 0.2, 0.3]", "deployment.comm_delay", "[lo, hi]"),
    ("comm-inf", "comm_delay = [0.0, inf]", "deployment.comm_delay", "finite"),
    ("amax-zero", "accel_max = 0.0", "deployment.accel_max", "positive"),
    ("amax-negative-inf", "accel_max = -inf", "deployment.accel_max", "finite"),
    ("noise-negative", "position_noise = -0.01", "deployment.position_noise", "non-negative"),
    ("seed-negative", "seed = -1", "deployment.seed", ">= 0"),
    ("seed-float", "seed = 1.5", "deployment.seed", "integer"),
    ("unknown-key", "packet_los = 0.1", "deployment.packet_los", "unknown key"),
    # the ranges of hyswarm._schema, as for every other key
    ("noise-huge", "position_noise = 1e308", "deployment.position_noise", "|value| <= 1e6"),
    ("noise-over", "position_noise = 1.000001e6", "deployment.position_noise", "|value| <= 1e6"),
    ("act-huge", "actuation_delay = 1e300", "deployment.actuation_delay", "|value| <= 1e9"),
    ("comm-huge", "comm_delay = [0.0, 2e9]", "deployment.comm_delay", "|value| <= 1e9"),
    ("comm-scalar-huge", "comm_delay = 1e10", "deployment.comm_delay", "|value| <= 1e9"),
    ("amax-huge", "accel_max = 1e308", "deployment.accel_max", "inf for no limit"),
]


@pytest.mark.parametrize("text", ["position_noise = 1e6", "actuation_delay = 1e9",
                                  "comm_delay = [0.0, 1e9]", "accel_max = 1e6",
                                  "accel_max = inf"])  # fmt: skip
def test_values_at_the_range_limit_are_accepted(text):
    assert cfg(text).deployment is not None


@pytest.mark.parametrize("text,field,fragment", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_values_name_the_field(text, field, fragment):
    with pytest.raises(ConfigError) as exc:
        cfg(text)
    assert exc.value.field == field
    assert str(exc.value).startswith(field + ": ")
    assert fragment in str(exc.value)


def test_section_not_a_table():
    with pytest.raises(ConfigError) as exc:
        config_from_dict(tomllib.loads("deployment = 3\n" + BASE))
    assert exc.value.field == "deployment"


def test_cli_exit_2_names_the_field(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(BASE + "\n[deployment]\npacket_loss = 1.5\n")
    out = tmp_path / "out.json"
    r = subprocess.run(
        [sys.executable, "-m", "hyswarm", "validate", str(p), "--json", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert "deployment.packet_loss: expected a probability in [0, 1), got 1.5" in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_cli_exit_2_names_a_field_beyond_its_range(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(BASE + "\n[deployment]\nposition_noise = 1e308\n")
    out = tmp_path / "out.json"
    r = subprocess.run([sys.executable, "-m", "hyswarm", "validate", str(p), "--json", str(out)],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "deployment.position_noise: expected |value| <= 1e6" in lines[0]
    assert "got 1e+308" in lines[0] and not out.exists()


# ----------------------------------------------------------------------------- campaign ranges


def test_campaign_draws_deployment_ranges():
    from hyswarm.campaign.spec import build_config, draw_trial, parse_spec

    base = config_from_dict(tomllib.loads(BASE))
    section = {
        "n": [4, 6],
        "control_period": [0.01, 0.05],
        "actuation_delay": 0.02,
        "comm_delay": [0.0, 0.1],
        "packet_loss": [0.0, 0.3],
        "accel_max": [2.0, 10.0],
        "position_noise": [0.0, 0.02],
    }
    spec = parse_spec(section, base)
    seen = []
    for k in range(6):
        _, _, params = draw_trial(spec, base, 3, k)
        dep = build_config(base.raw, params).deployment
        assert dep is not None
        assert 0.01 <= dep.control_period <= 0.05
        assert dep.actuation_delay == 0.02
        assert 0.0 <= dep.comm_delay[0] == dep.comm_delay[1] <= 0.1
        assert 0.0 <= dep.packet_loss <= 0.3
        assert 2.0 <= dep.accel_max <= 10.0
        assert 0.0 <= dep.position_noise <= 0.02
        seen.append(dep.control_period)
    assert len(set(seen)) == len(seen)  # drawn, not fixed


def test_campaign_without_deployment_keys_adds_no_section():
    from hyswarm.campaign.spec import build_config, draw_trial, parse_spec

    base = config_from_dict(tomllib.loads(BASE))
    spec = parse_spec({"n": 4}, base)
    _, _, params = draw_trial(spec, base, 0, 0)
    assert "deployment" not in params
    assert build_config(base.raw, params).deployment is None


@pytest.mark.parametrize(
    "key,value",
    [
        ("packet_loss", [0.0, 1.0]),
        ("packet_loss", 1.0),
        ("control_period", [-0.1, 0.1]),
        ("control_period", [0.0, 2.0]),
        ("comm_delay", [0.2, 0.1]),
        ("accel_max", 0.0),
        ("position_noise", -1.0),
    ],
)
def test_campaign_bad_ranges(key, value):
    from hyswarm.campaign.spec import parse_spec

    base = config_from_dict(tomllib.loads(BASE))
    with pytest.raises(ConfigError) as exc:
        parse_spec({key: value}, base)
    assert exc.value.field == f"campaign.{key}"


def test_a_period_beyond_the_step_budget_is_refused():
    """Found by review: control_period = 1e-300 was accepted and the simulation never ended."""
    from hyswarm._schema import MAX_STEPS
    from hyswarm.deployment.config import parse_deployment

    with pytest.raises(ConfigError, match="deployment.control_period"):
        parse_deployment({"control_period": 1e-300}, t_end=10.0)
    with pytest.raises(ConfigError, match="deployment.control_period"):
        parse_deployment({"control_period": 10.0 / MAX_STEPS * 0.99}, t_end=10.0)


def test_the_budget_counts_controller_samples():
    """control_period = 1e-7 with t_end = 0.5 s was within the 10^7-step budget yet ran for
    minutes (the deployed loop goes sample by sample): refused, naming the key; the last
    period within the sample budget is accepted."""
    from hyswarm.deployment.config import SAMPLE_MAX, parse_deployment

    with pytest.raises(ConfigError, match="deployment.control_period") as exc:
        parse_deployment({"control_period": 1e-7}, t_end=0.5)
    assert "5e+06 controller samples" in str(exc.value)
    assert parse_deployment({"control_period": 0.5 / SAMPLE_MAX}, t_end=0.5).control_period > 0
    with pytest.raises(ConfigError, match="deployment.control_period"):
        parse_deployment({"control_period": 0.5 / SAMPLE_MAX * 0.999}, t_end=0.5)
    # continuous control: a message exchange every max_step
    with pytest.raises(ConfigError, match="sim.max_step"):
        parse_deployment({"comm_delay": 0.01}, t_end=10.0, max_step=10.0 / SAMPLE_MAX * 0.999)
    assert parse_deployment({"comm_delay": 0.01}, t_end=10.0, max_step=10.0 / SAMPLE_MAX).comm_delay
    # an idealised section has no deployed loop: no sample budget
    assert parse_deployment({"control_period": 0.0}, t_end=10.0, max_step=1e-6).trivial


def test_cli_refuses_a_period_beyond_the_sample_budget(tmp_path):
    import subprocess
    import sys

    text = BASE.replace("t_end = 1.0", "t_end = 0.5") + "\n[deployment]\ncontrol_period = 1e-7\n"
    path = tmp_path / "c.toml"
    path.write_text(text)
    r = subprocess.run([sys.executable, "-m", "hyswarm", "simulate", str(path)],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "deployment.control_period" in r.stderr and "samples" in r.stderr
