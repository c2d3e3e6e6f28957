"""A campaign trial's config (``config.trial_config``, the fast path) applies the deployed
loop's sample budget as :func:`config_from_dict` does: with continuous control the budget
counts ``t_end / sim.max_step`` (it was skipped there: ``max_step`` was not passed)."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

from hyswarm.config import config_from_dict, trial_config
from hyswarm.deployment.config import SAMPLE_MAX
from hyswarm.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_trial_config_refuses_what_config_from_dict_refuses() -> None:
    raw = tomllib.loads((ROOT / "sims" / "formation_pass.toml").read_text())
    raw["deployment"] = {"comm_delay": 0.01}  # continuous control: steps of at most max_step
    base = config_from_dict(raw)
    trial = copy.deepcopy(base.raw)
    trial["sim"]["max_step"] = float(trial["sim"]["t_end"]) / SAMPLE_MAX * 0.5  # 2e5 samples
    with pytest.raises(ConfigError, match="sim.max_step") as full:
        config_from_dict(copy.deepcopy(trial))
    with pytest.raises(ConfigError, match="sim.max_step") as fast:
        trial_config(base, copy.deepcopy(trial))
    assert str(fast.value) == str(full.value)
    # the boundary itself is within the budget on both paths
    trial["sim"]["max_step"] = float(trial["sim"]["t_end"]) / SAMPLE_MAX
    assert trial_config(base, copy.deepcopy(trial)).deployment is not None
