"""The package's public names (DESIGN.md)."""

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
