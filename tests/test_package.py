"""The package's public names (DESIGN.md)."""

import pytest

import hyswarm


def test_simulate_is_the_function_even_after_the_submodule_is_imported() -> None:
    import hyswarm.simulate  # noqa: F401
    from hyswarm.simulate import Trace, trace_checks  # noqa: F401  (imports the submodule)

    assert callable(hyswarm.simulate)
    assert hyswarm.simulate.__module__ == "hyswarm.simulate"
    assert hyswarm.simulate.__name__ == "simulate"


def test_public_names() -> None:
    for name in ("load_config", "simulate", "ConfigError", "HyswarmError", "__version__"):
        assert hasattr(hyswarm, name)
    from hyswarm import graphs, moments, testing

    assert callable(moments.phi) and callable(moments.moments_from_shape)
    assert callable(moments.shape_from_moments) and callable(graphs.laplacian)
    assert hasattr(testing, "__all__")


def test_info_rows_do_not_bear_on_the_verdict_and_are_counted_apart() -> None:
    from hyswarm.verdict import Check, Result, combine

    def chk(status: str, evidence: str = "floating-point") -> Check:
        return Check(id=status, title="t", status=status, margin=None, detail="d", evidence=evidence)  # type: ignore[arg-type]

    assert combine(["info", "pass"]) == "pass"
    assert combine(["info"]) == "inconclusive"  # nothing bore on the verdict
    assert combine(["info", "fail"]) == "fail"
    r = Result((chk("fail"), chk("pass", "exact"), chk("pass"), chk("info"), chk("info")))
    assert r.verdict == "fail"
    assert r.counts() == {"pass": 2, "fail": 1, "inconclusive": 0, "info": 2, "proofs": 1}
    assert r.summary_line() == "1 fail, 2 pass (1 proofs), 2 info"
    with pytest.raises(ValueError, match="evidence"):
        chk("pass", "numerical")
