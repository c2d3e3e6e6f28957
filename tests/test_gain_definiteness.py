"""Loading decides B + Bᵀ ≻ 0, Γ ≻ 0 and Δ ⪰ 0 exactly on the decimals written, at every scale.

Before: Δ's floating-point eigenvalue against an absolute −1e-12 (an eigenvalue of −1e-13
loaded; an exactly PSD rank-one Δ of entries ~1e5, whose computed eigenvalue is −1.7e-10, was
refused), and symmetry by ``allclose(atol=1e-12)`` (a near-symmetric Δ loaded, then the exact
``gains.Delta`` check raised ``ValueError: matrix is not exactly symmetric``; and a Δ of
entries ~1e-13 passed as symmetric whatever its entries).  Symmetry is now relative to each
matrix's largest entry and definiteness is decided on the exact symmetric part."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hyswarm.config import config_from_dict
from hyswarm.errors import ConfigError
from hyswarm.rigorous.definite import definite
from hyswarm.validate.checks import structural_checks

ROOT = Path(__file__).resolve().parents[1]
RAW = tomllib.loads((ROOT / "sims" / "formation_pass.toml").read_text())


def _with(**gains: object) -> object:
    raw = copy.deepcopy(RAW)
    raw["gains"].update(gains)
    return config_from_dict(raw)


@pytest.mark.parametrize("scale", [1.0, 1e-13, 1e5])
def test_delta_with_a_negative_eigenvalue_is_refused_at_every_scale(scale: float) -> None:
    d = [3.83 * scale, 3.83 * scale, 0.0, 0.0, -1e-13 * scale]
    with pytest.raises(ConfigError, match="gains.Delta"):
        _with(Delta=d)
    _with(Delta=[3.83 * scale, 3.83 * scale, 0.0, 0.0, 0.0])  # the boundary itself loads


def test_exactly_psd_rank_one_delta_of_large_entries_loads_and_passes() -> None:
    v = np.array([1.0, 3.0, 7.0, 2.0, 5.0]) * 1e2
    D = np.outer(v, v)  # exactly PSD; numpy's computed smallest eigenvalue is about -1.7e-10
    cfg = _with(Delta=D.tolist())
    by = {c.id: c for c in structural_checks(cfg)}
    assert by["gains.Delta"].status == "pass" and by["gains.Delta"].evidence == "exact"
    D2 = D.copy()
    D2[4, 4] -= 1e-6  # just beyond: vvᵀ - 1e-6 e5e5ᵀ is indefinite
    with pytest.raises(ConfigError, match="gains.Delta"):
        _with(Delta=D2.tolist())


def test_near_symmetric_delta_is_decided_on_its_symmetric_part_not_a_crash() -> None:
    D = np.diag([3.83, 3.83, 0.0, 0.0, 0.0])
    D[0, 1], D[1, 0] = 0.5, 0.5000000000001  # round-off of a computed matrix: loads
    by = {c.id: c for c in structural_checks(_with(Delta=D.tolist()))}
    assert by["gains.Delta"].status == "pass" and by["gains.Delta"].evidence == "exact"
    D[0, 0] = D[1, 1] = 0.5  # the symmetric part is just indefinite (det -1e-13 / 4)
    with pytest.raises(ConfigError, match="gains.Delta"):
        _with(Delta=D.tolist())


@pytest.mark.parametrize("scale", [1.0, 1e-13])
def test_non_symmetric_delta_is_refused_at_every_scale(scale: float) -> None:
    D = np.diag([3.83, 3.83, 0.0, 0.0, 0.0]) * scale
    D[0, 1], D[1, 0] = 0.5 * scale, 0.6 * scale
    with pytest.raises(ConfigError, match="gains.Delta.*symmetric"):
        _with(Delta=D.tolist())


def test_gamma_and_B_definiteness_at_small_scale() -> None:
    with pytest.raises(ConfigError, match="gains.Gamma"):
        _with(Gamma=[1e-13, 1e-13, 1e-13, 1e-13, 0.0])
    _with(Gamma=[1e-13, 1e-13, 1e-13, 1e-13, 1e-300])
    with pytest.raises(ConfigError, match="gains.B"):
        _with(B=[[1e-13, 1e-13], [-1e-13, -1e-300]])  # B + Bᵀ = diag(2e-13, -2e-300)


def test_screened_and_exact_decisions_agree_near_the_boundary() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        v = rng.integers(-9, 10, size=(2, 5)).astype(float)
        m = v.T @ v * 10.0 ** rng.integers(-12, 8)
        m[4, 4] += rng.choice([-1, 0, 1]) * 1e-3 * np.abs(m).max() * rng.choice([0.0, 1e-10])
        assert definite(m, strict=False, screen_rtol=1e-9) == definite(m, strict=False)
