"""A located switch that lands on the step start and switches nothing there must not repeat.

Event location (:func:`hyswarm.events.locate_exact`, the kernel's ``locate_run``) and the
step-end guard are meant to agree; when they do not (the equidistant tie of stop 18 was one
such cause), the locator says "switch now" (``s = 0``), the guard at that state switches
nothing, and a zero-length step is taken again and again at the same instant.  The engine now
steps on instead: the switch comes at the step's end and is counted in
``RunInfo.late_switches`` (reference path); the kernel hands such a step to the reference
path.  The locators are replaced by ones that always answer ``s = 0``; each run is a
subprocess with a timeout, so a regression fails instead of hanging the suite.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT = 120.0
"""Seconds for one subprocess (each takes about 2-5 s; the hang was unbounded)."""
CALLS_MAX = 5000
"""Located calls after which the faked locator declares the run stuck (the run takes 50 steps)."""
H = 0.01

SCRIPT = r"""
import importlib, json, sys
import numpy as np
from hyswarm import _numba_loop
from hyswarm.config import config_from_dict

sim_mod = importlib.import_module("hyswarm.simulate")  # the module (the package exports the function)
which, loop, calls_max, h = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
calls = [0]

def _count():
    calls[0] += 1
    if calls[0] > calls_max:
        print(json.dumps({"stuck": calls[0]}))
        sys.exit(0)

def kernel_at_start(k, n, t, h, tol, y, y1, *rest):
    _count()
    return 0.0, y[k * n:(k + 1) * n].copy()

def python_at_start(model, hybrid, t, y, h, k1, y1, changed, tol, step=None):
    _count()
    s = h.copy()
    y_out = y1.copy()
    runs = np.unique(model.run_of[changed])
    s[runs] = 0.0
    rows = np.isin(model.run_of, runs)
    y_out[rows] = y[rows]
    return s, y_out

if which in ("kernel", "both"):
    _numba_loop.locate_run = kernel_at_start
if which in ("python", "both"):
    sim_mod.locate_exact = python_at_start

raw = {
    "name": "stuck",
    "swarm": {"n": 2, "initial": {"kind": "explicit", "positions": [[3.0, 3.0], [3.0, -3.0]],
                                   "velocities": [[3.0, 0.0], [0.0, 0.0]]}},
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi", "gamma": 0.0},
    "gains": {"B": 1.0, "Delta": 0.0, "Gamma": [1.0, 1.0, 0.5, 0.5, 0.5], "nu": 1.0},
    "reference": {"waypoints": [{"t": 0.0, "mu": [3.0, 0.0], "a1": 9.0, "a2": 0.01, "theta": 0.0}]},
    "avoidance": {"r_s": 1.2, "alpha_s_deg": 60.0, "k_gyro": 1.0, "k_brake": 0.5,
                  "agents_as_obstacles": False, "safety_radius": 0.05,
                  "obstacles": [{"kind": "circle", "center": [5.5, 3.0], "radius": 0.8}]},
    "sim": {"t_end": 0.5, "max_step": h},
}
tr = sim_mod.simulate(config_from_dict(raw), loop=loop, check_halving=False, assess_safety=False)
print(json.dumps({"status": tr.run.status.value, "t_final": float(tr.t[-1]),
                  "events": [[e.t, e.agent, e.from_mode, e.to_mode] for e in tr.events],
                  "late": tr.run.late_switches, "calls": calls[0]}))
"""


def _run(which: str, loop: str, *, jit: bool = True) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    if not jit:  # the kernel as plain Python, so its locate_run can be replaced
        env["NUMBA_DISABLE_JIT"] = "1"
    out = subprocess.run([sys.executable, "-c", SCRIPT, which, loop, str(CALLS_MAX), repr(H)], capture_output=True,
                         text=True, timeout=TIMEOUT, env=env, cwd=ROOT)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert "stuck" not in res, f"a zero-length located step repeated {res['stuck']} times"
    return res


@pytest.fixture(scope="module")
def reference() -> dict:
    """The run with the real locator: two switches, each at its located crossing."""
    return _run("none", "python")


def test_real_locator_switches_inside_steps_and_none_late(reference):
    # the case beyond the guard: a genuine location is taken (not stepped over)
    assert reference["status"] == "completed" and reference["t_final"] == pytest.approx(0.5)
    ev = reference["events"]
    assert [(a, fm, tm) for _, a, fm, tm in ev] == [(0, 0, 2), (0, 2, 0)]
    assert reference["late"] == 0
    for t, *_ in ev:  # strictly inside a step: not a multiple of the step
        assert abs(t / H - round(t / H)) > 1e-6


def test_reference_path_steps_on_when_located_at_the_start_with_no_switch(reference):
    res = _run("python", "python")
    assert res["status"] == "completed" and res["t_final"] == pytest.approx(0.5)
    ev, ref = res["events"], reference["events"]
    assert [e[1:] for e in ev] == [e[1:] for e in ref]  # the same switches
    assert ref[0][0] < ev[0][0] <= ref[0][0] + H  # the end of the step holding the crossing
    for t, *_ in ev:  # every switch at a step end (the later one follows the late first one)
        assert abs(t / H - round(t / H)) < 1e-9
    assert res["late"] == len(ev) == 2


def test_kernel_hands_a_start_location_with_no_switch_to_the_reference_path(reference):
    """The kernel (run as plain Python so that its locator can be replaced) gives the step to
    the reference path, whose real locator then finds the crossings."""
    res = _run("kernel", "auto", jit=False)
    assert res["status"] == "completed" and res["late"] == 0
    ev, ref = res["events"], reference["events"]
    assert [e[1:] for e in ev] == [e[1:] for e in ref]
    for (t, *_), (tr, *_) in zip(ev, ref, strict=True):
        assert t == pytest.approx(tr, abs=1e-9)  # event_tol


def test_both_locators_at_the_start_step_on():
    res = _run("both", "auto", jit=False)
    assert res["status"] == "completed" and res["t_final"] == pytest.approx(0.5)
    assert res["late"] == len(res["events"]) == 2
