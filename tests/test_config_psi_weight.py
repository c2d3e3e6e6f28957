"""gains.P: the estimator-error weight of Psi (absent = the paper's (1+nu)I)."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import numpy as np
import pytest

from hyswarm.config import config_from_dict
from hyswarm.errors import ConfigError

from .test_config import BASE, ROOT


def _cfg(p_line: str | None):
    text = BASE if p_line is None else BASE.replace("nu = 1.0\n", f"nu = 1.0\n{p_line}\n", 1)
    assert p_line is None or p_line in text
    return config_from_dict(tomllib.loads(text))


def test_absent_is_the_papers_weight() -> None:
    g = _cfg(None).gains
    assert g.P is None and not g.P_is_gamma
    np.testing.assert_array_equal(g.psi_weight, 2.0 * np.eye(5))


def test_gamma_string_and_matrix() -> None:
    g = _cfg('P = "Gamma"').gains
    assert g.P_is_gamma and "P = Gamma" in g.psi_name
    np.testing.assert_array_equal(g.psi_weight, g.Gamma)
    from dataclasses import replace

    g2 = replace(g, Gamma=3.0 * np.eye(5))  # P follows Gamma
    np.testing.assert_array_equal(g2.psi_weight, 3.0 * np.eye(5))
    m = _cfg("P = [[2.0, 0.5, 0, 0, 0], [0.5, 2.0, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 1, 0],"
             " [0, 0, 0, 0, 1]]").gains  # fmt: skip
    assert not m.P_is_gamma and m.P is not None and m.P[0, 1] == 0.5
    np.testing.assert_array_equal(_cfg("P = 3.0").gains.psi_weight, 3.0 * np.eye(5))


@pytest.mark.parametrize(
    "line",
    [
        'P = "gamma"',  # not the keyword
        "P = [1.0, 1.0, 1.0, 1.0, 0.0]",  # semidefinite, not definite
        "P = [1.0, 1.0, 1.0, 1.0, -1e-300]",  # just beyond the boundary
        "P = [[1, 2, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]]",
        "P = [[1, 2], [2, 1]]",
        "P = 0.0",
    ],
)
def test_bad_weight_names_the_field(line: str) -> None:
    with pytest.raises(ConfigError) as ei:
        _cfg(line)
    assert ei.value.field == "gains.P"


def test_bad_weight_exits_2_naming_the_field(tmp_path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(BASE.replace("nu = 1.0\n", "nu = 1.0\nP = [1.0, 1.0, 1.0, 1.0, 0.0]\n", 1))
    r = subprocess.run([sys.executable, "-m", "hyswarm", "validate", str(f), "--quick"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)  # fmt: skip
    assert r.returncode == 2
    assert "gains.P" in r.stderr


def test_simulated_psi_uses_the_weight() -> None:
    """One Psi: the trace's psi is V + sum e^T P e with gains.P, V + (1+nu)U without (bit for bit)."""
    from hyswarm import controller
    from hyswarm.simulate import simulate

    text = BASE.replace("[estimator]", "[estimator]", 1)
    base = config_from_dict(tomllib.loads(text))
    weighted = config_from_dict(tomllib.loads(text.replace(
        "nu = 1.0\n", "nu = 1.0\nP = [[3, 1, 0, 0, 0], [1, 3, 0, 0, 0], [0, 0, 1, 0, 0], "
        "[0, 0, 0, 1, 0], [0, 0, 0, 0, 0.5]]\n", 1)))  # fmt: skip
    a, b = simulate(base), simulate(weighted)
    np.testing.assert_array_equal(a.p, b.p)  # P changes no dynamics
    np.testing.assert_array_equal(a.psi, a.V + (1.0 + base.gains.nu) * a.U)
    e = b.x - b.f[:, None, :]
    want = b.V + np.einsum("tni,ij,tnj->t", e, weighted.gains.P, e)
    np.testing.assert_allclose(b.psi, want, rtol=1e-12, atol=0)
    assert not np.allclose(b.psi, a.psi)  # the weight is really used
    np.testing.assert_allclose(
        controller.psi(a.v[-1], a.x[-1], a.f[-1], a.f_star[-1], base.gains.Gamma, 1.0,
                       2.0 * np.eye(5)),
        a.psi[-1], rtol=1e-12)  # fmt: skip
