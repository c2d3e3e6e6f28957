"""tracking_class without python-control: the same numbers as the python-control TF path."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hyswarm import consensus_tf as ct


@pytest.mark.parametrize(
    ("kind", "alpha", "gamma"),
    [("dynamic", 1.0, 0.0), ("ramp", 1.7, 0.0), ("ramp", 0.2, 0.0), ("pi", 1.0, 0.0),
     ("pi", 1.0, 0.3), ("pi", 1.0, 1e-12)],
)  # fmt: skip
def test_tracking_class_coefficients_equal_the_python_control_tfs(kind, alpha, gamma):
    lam = np.array([0.0, 1e-8, 0.05, 0.7, 1.0, 3.0, 17.5, 1e6])
    got = ct.tracking_class(lam, kind, alpha=alpha, gamma=gamma)
    modes = got.eigenvalues
    assert modes.size == lam.size - 1  # the mean mode is left out
    for m, c in enumerate(ct.INPUT_CLASSES):
        ref = [ct.final_value(ct.mode_tf(lk, kind, alpha=alpha, gamma=gamma), m) for lk in modes]
        np.testing.assert_array_equal(got.per_mode[c], np.array(ref))  # bit for bit
    # an exact zero kept as a mode (zero_tol = 0) is the error TF of lambda = 0: zero, as mode_tf
    z = ct.tracking_class(np.array([0.0, 2.0]), kind, alpha=alpha, gamma=gamma, zero_tol=0.0)
    ref0 = ct.final_value(ct.mode_tf(0.0, kind, alpha=alpha, gamma=gamma), 0)
    assert z.per_mode["step"][0] == ref0 == 0.0


def test_tracking_does_not_import_python_control():
    code = (
        "import sys, numpy as np\n"
        "from hyswarm.consensus_tf import tracking_class\n"
        "r = tracking_class(np.array([0.0, 1.0, 2.0]), 'pi', gamma=0.1)\n"
        "print('control' in sys.modules, r.tracked)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "none"]
