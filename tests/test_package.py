"""The package's public names (DESIGN.md)."""

import numpy as np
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


# --------------------------------------------------------------------------- notebooks


@pytest.fixture(scope="module")
def small_trace():  # type: ignore[no-untyped-def]
    import tomllib

    from hyswarm.config import config_from_dict

    from .test_config import BASE

    cfg = config_from_dict(tomllib.loads(BASE.replace("t_end = 1.0", "t_end = 0.5")))
    return hyswarm.simulate(cfg, progress=False)


def test_trace_repr_is_short_and_informative(small_trace) -> None:  # type: ignore[no-untyped-def]
    text = repr(small_trace)
    assert len(text) < 500, len(text)  # was a 40 KB array dump
    T = len(small_trace.t)
    assert T > 10
    for part in ("n=4 agents", f"T={T} samples", "t=0..0.5 s", "status=completed", "'t'"):
        assert part in text, (part, text)
    assert "array(" not in text and "[[" not in text
    html = small_trace._repr_html_()
    assert len(html) < 2000 and "<table>" in html and "4 agents" in html


def test_result_repr_names_the_verdict_and_what_failed() -> None:
    from hyswarm.verdict import Check, Result

    def chk(i: str, status: str) -> Check:
        return Check(id=i, title="t", status=status, margin=-1.0 if status == "fail" else 1.0, detail="d<b>")  # type: ignore[arg-type]

    checks = [chk(f"ok{i}", "pass") for i in range(30)] + [chk("gains.psi_decrease", "fail")]
    r = Result(tuple(checks))
    text = repr(r)
    assert text.startswith("<Result fail: 1 fail, 30 pass") and "gains.psi_decrease" in text
    assert len(text) < 200
    html = r._repr_html_()
    # failures first, and the detail is escaped
    assert html.index("gains.psi_decrease") < html.index("ok0")
    assert "d&lt;b&gt;" in html and "d<b>" not in html
    assert repr(Result((chk("a", "pass"),))) == "<Result pass: 1 pass (0 proofs)>"


def test_trace_to_xarray(small_trace) -> None:  # type: ignore[no-untyped-def]
    ds = small_trace.to_xarray()
    assert ds["p"].dims == ("time", "agent", "axis")
    assert ds["x"].dims == ("time", "agent", "moment")
    assert list(ds["moment"].values) == ["mu_x", "mu_y", "M2x", "Mxy", "M2y"]
    np.testing.assert_array_equal(ds["time"].values, small_trace.t)
    np.testing.assert_array_equal(ds["p"].sel(agent=2, axis="y").values, small_trace.p[:, 2, 1])
    np.testing.assert_array_equal(ds["psi"].values, small_trace.psi)
    assert ds["p"].attrs["units"] == "m" and ds.attrs["status"] == "completed"


def test_trace_to_xarray_without_xarray_names_the_extra(
    small_trace, monkeypatch: pytest.MonkeyPatch  # type: ignore[no-untyped-def]
) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "xarray", None)  # import xarray -> ImportError
    with pytest.raises(ImportError, match=r"pip install 'hyswarm\[xarray\]'"):
        small_trace.to_xarray()


def test_constraints_pin_every_dependency() -> None:
    # .ci/run installs with constraints.txt: a dependency missing from it is untested drift
    import tomllib
    from pathlib import Path

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    root = Path(__file__).resolve().parents[1]
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        reqs += extra
    pinned = {}
    for line in (root / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            pinned[canonicalize_name(name)] = version
    for text in reqs:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        assert name in pinned, (
            f"{req.name} is a dependency but not pinned in constraints.txt; regenerate it "
            "(command in its header)"
        )
        assert req.specifier.contains(pinned[name], prereleases=True), (req, pinned[name])
