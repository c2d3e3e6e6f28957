"""General-n lemmas of hyswarm.symbolic.lemmas, and statuses that numeric experiments cannot move."""

import numpy as np
import pytest
import sympy as sp

from hyswarm.symbolic import lemmas, obl_consensus, run_audit
from hyswarm.symbolic._spec import experiment


def test_every_laplacian_lemma_is_derived() -> None:
    lem = lemmas.laplacian_lemmas()
    assert set(lem) == {
        "laplacian.sums",
        "laplacian.row",
        "laplacian.quadratic_form",
        "laplacian.courant_fischer",
        "laplacian.disagreement",
    }
    assert all(v.ok for v in lem.values()), {k: v.steps for k, v in lem.items() if not v.ok}


def test_column_sum_needs_symmetric_weights() -> None:
    # beyond the boundary: a directed graph (a_ij != a_ji) has L 1 = 0 but 1^T L != 0
    lem = lemmas._column_sum(symmetric=False)
    assert not lem.ok
    assert "-> 0" in lem.steps[2] and "-> 0" not in lem.steps[1]


def test_courant_fischer_needs_the_orthogonal_complement_of_one() -> None:
    # including the mode lambda_1 = 0 (delta not orthogonal to 1) breaks the sign argument
    assert not lemmas._courant_fischer(first_mode=1).ok


def test_courant_fischer_numerically_on_random_graphs() -> None:
    # the lemma's consequence, on graphs it was not derived from (n = 2..40)
    rng = np.random.default_rng(7)
    for n in (2, 3, 9, 40):
        W = np.triu(rng.uniform(0.1, 2.0, (n, n)), 1)
        L = np.diag((W + W.T).sum(1)) - (W + W.T)
        lam = np.linalg.eigvalsh(L)
        d = rng.normal(size=n)
        d -= d.mean()
        scale = lam[-1] * (d @ d)  # |L| |delta|^2
        assert d @ L @ d >= lam[1] * (d @ d) - 1e-12 * scale


def test_spectral_inverse_per_mode_and_its_boundary() -> None:
    s, lam, alpha = sp.symbols("s lambda alpha", positive=True)
    assert lemmas.spectral_inverse(s, lam).ok
    assert lemmas.spectral_inverse(s**2 / (s + alpha) ** 2, lam).ok


def test_schur_threshold_lemma() -> None:
    assert lemmas.schur_threshold().ok


def test_experiment_tolerance_is_relative_to_the_named_scale() -> None:
    e = experiment("x", 1.0 + 1e-10, 1.0, scale=1e3, scale_name="s", rtol=1e-12)
    assert e["tolerance"] == pytest.approx(1e-9) and e["agrees"]
    assert not experiment("x", 1.0 + 1e-8, 1.0, scale=1e3, scale_name="s", rtol=1e-12)["agrees"]
    assert experiment("x", 0.5, 1.0, scale=1.0, scale_name="s", rtol=0.0, kind="at_most")["agrees"]
    assert not experiment("x", 1.5, 1.0, scale=1.0, scale_name="s", rtol=0.0, kind="at_most")[
        "agrees"
    ]
    assert not experiment("x", float("nan"), 1.0, scale=1.0, scale_name="s", rtol=1.0)["agrees"]


def test_sec4_static_status_does_not_depend_on_the_numeric_experiment(monkeypatch) -> None:
    # the experiment is corrupted: the status stays proved (symbolic), the discrepancy is reported
    (good,) = run_audit(["sec4.static"])
    assert good.status == "proved" and good.data["discrepancies"] == []
    assert len(good.data["evidence"]) >= 2
    monkeypatch.setattr(obl_consensus, "expm_mul", lambda L, x0, t: np.asarray(x0) + 1.0)
    (bad,) = run_audit(["sec4.static"])
    assert bad.status == "proved"
    assert bad.data["discrepancies"] and all("t =" in d for d in bad.data["discrepancies"])


def test_no_numeric_experiment_can_move_a_status(monkeypatch) -> None:
    """Corrupt every numeric helper the audit's experiments use: every status stays as derived
    (the statuses are symbolic), and the corrupted experiments are reported as discrepancies."""
    from hyswarm.symbolic import numeric

    from .test_symbolic_audit import EXPECTED

    def shifted(fn, by=1.0):
        def wrapped(*a, **k):
            out = fn(*a, **k)
            if isinstance(out, tuple):
                return tuple(np.asarray(o) + by for o in out)
            return out + by

        return wrapped

    for mod, name in [
        (numeric, "psi_dot_complex_step"),
        (numeric, "psi_dot_formula"),
        (numeric, "claimed_bound"),
        (numeric, "psi"),
        (obl_consensus, "rk4_integrate"),
        (obl_consensus, "expm_mul"),
    ]:
        monkeypatch.setattr(mod, name, shifted(getattr(mod, name)))
    obs = run_audit()
    assert {o.id: o.status for o in obs} == EXPECTED
    flagged = {o.id for o in obs if o.data["discrepancies"]}
    # at least these use the corrupted helpers and must say so
    assert {
        "sec4.static",
        "eq13.steady",
        "eq17.mean",
        "eq19",
        "eq19.ramp",
        "eq19.delta0",
    } <= flagged
