"""``estimator.tracking`` at every scale: its eigenvalue filter is relative to λmax(L) (it was
an absolute 1e-9) and its error scale a1 + a2 has no absolute floor (it was max(a1+a2, 1e-12) m²,
which passed a swarm scaled by 1e-7 that fails at every other scale)."""

from __future__ import annotations

import numpy as np
import pytest

from hyswarm import graphs
from hyswarm.config import config_from_dict
from hyswarm.validate.tracking import estimator_poles, tracking_check


def _ramp(s: float, topology: str, final_size: float = 1.0) -> object:
    """The sparse-graph ramp of test_validate, every length multiplied by ``s`` (areas by s²)."""
    wp = [{"t": t, "mu": [mx * s, 0.0], "a1": z * s * s, "a2": z * s * s, "theta": 0.0}
          for t, mx, z in ((0.0, 0.0, 1.0), (10.0, 2.0, final_size))]  # fmt: skip
    return config_from_dict({
        "name": "scaled",
        "swarm": {"n": 5, "initial": {"kind": "random", "box": [-2.0 * s, 2.0 * s], "seed": 7,
                                      "min_separation": 0.5 * s}},
        "network": {"topology": topology},
        "estimator": {"kind": "dynamic"},
        "gains": {"B": 2.0, "Delta": 0.0, "Gamma": 2.0, "nu": 1.0},
        "reference": {"waypoints": wp},
        "sim": {"t_end": 10.0, "max_step": 0.01},
    })  # fmt: skip


@pytest.mark.parametrize("s", [1e-7, 1e-3, 1e5])
def test_tracking_verdict_and_relative_error_do_not_depend_on_the_scale(s: float) -> None:
    # a rigid translation: the first moments' slopes agree over agents (no error), the second
    # moments' scale with s², as do a1 + a2: the relative error is the same at every scale
    for topo, status in (("path", "fail"), ("complete", "pass")):
        ref = tracking_check(_ramp(1.0, topo), None)
        got = tracking_check(_ramp(s, topo), None)
        assert ref.status == status and got.status == status, (topo, s, got.detail)
        np.testing.assert_allclose(got.margin, ref.margin, rtol=1e-6)


def test_point_target_is_measured_against_the_waypoints_size() -> None:
    # the final waypoint is a point (a1 = a2 = 0): the error is measured against the first
    # waypoint's a1 + a2 = 2 m², not against 1e-12 m² (a relative error of ~1e11)
    c = tracking_check(_ramp(1.0, "complete", final_size=0.0), None)
    assert [r["spread"] for r in c.data["evaluations"]] == [2.0, 2.0]
    assert c.status == "pass" and 0 < c.margin < 0.1


@pytest.mark.parametrize("w", [1e-10, 1.0, 1e10])
def test_estimator_poles_keep_every_mode_of_a_scaled_graph_and_drop_its_zero(w: float) -> None:
    # a 6-path with edge weights w (time measured in other units): 5 modes, all kept; the
    # zero mode, computed as a few ulps of lambda_max (about 1e-6 at w = 1e10), dropped
    L = w * graphs.laplacian(graphs.topology_edges("path", 6), n=6).toarray()
    spec = np.linalg.eigvalsh(L)
    poles = estimator_poles("dynamic", spec)
    assert poles.shape == (5, 2)
    np.testing.assert_allclose(-poles[:, 0], np.sort(spec)[1:], rtol=1e-9)
