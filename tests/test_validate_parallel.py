"""validate's side process (hyswarm.validate._Side): the same checks as in one process.

Each case runs in a fresh interpreter: a test process may hold other threads (Dask tests leave
some), and :func:`hyswarm.validate._parallel` then refuses to fork, as it should.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import textwrap

import pytest

RAW = {
    "name": "side",
    "swarm": {"n": 5, "initial": {"kind": "random", "box": [-2.0, 2.0], "seed": 7,
                                  "min_separation": 0.5}},
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi", "gamma": 0.0},
    "gains": {"B": 2.0, "Delta": 0.0, "Gamma": 2.0, "nu": 1.0},
    "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0,
                                 "theta": 0.0}]},
    "sim": {"t_end": 2.0, "max_step": 0.01},
    "avoidance": {"r_s": 0.6, "alpha_s_deg": 30.0, "k_gyro": 1.0, "k_brake": 0.5,
                  "safety_radius": 0.05},
}  # fmt: skip
"""The scenario of the side-process cases: 5 agents, complete graph, agents avoiding each other."""

PRELUDE = f"RAW = {RAW!r}\n" + textwrap.dedent(
    """
    import copy, json, os, sys, threading
    import hyswarm.validate as V
    from hyswarm.config import config_from_dict
    from hyswarm.validate import Settings, run

    cfg = config_from_dict(copy.deepcopy(RAW))
    VOLATILE = ("seconds", "wall_s")  # solver and run wall times

    def plain(x):
        if hasattr(x, "tolist"):
            x = x.tolist()
        if isinstance(x, dict):
            return {str(k): plain(v) for k, v in x.items() if k not in VOLATILE}
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        return x

    def text(checks):  # JSON text: NaN equals NaN
        return json.dumps(plain(checks), sort_keys=True, default=repr)

    def settings(workers):
        return Settings.for_mode(True, perturbations=5, workers=workers, audit_budget_s=30.0)

    assert V._parallel(settings(2)), "a fresh interpreter may fork"
    """
)


def _run(body: str, tmp_path) -> str:
    env = dict(os.environ, HYSWARM_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", PRELUDE + textwrap.dedent(body)], env=env,
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


needs_fork = pytest.mark.skipif(
    not sys.platform.startswith("linux") or (os.cpu_count() or 1) < 2,
    reason="the side process forks (Linux only)",
)


@needs_fork
def test_side_process_gives_the_checks_of_one_process(tmp_path) -> None:
    out = _run(
        """
        run(cfg, settings=settings(1))  # decided obligations cached: both runs below read them
        two = run(cfg, settings=settings(2))
        one = run(cfg, settings=settings(1))
        assert "side_process" in two.timings and "side_process" not in one.timings
        a, b = one.result.to_dict()["checks"], two.result.to_dict()["checks"]
        assert [c["id"] for c in a] == [c["id"] for c in b]  # same checks, same order
        assert any(c["id"].startswith("avoidance.") for c in b)  # certificates from the child
        assert text(a) == text(b)
        batch = next(c for c in b if c["id"] == "perturbed.batch")
        assert [r["k"] for r in batch["data"]["runs"]] == list(range(5))  # both parts, in order
        assert batch["data"]["seeds"] == list(range(5))
        print("same", one.result.verdict, two.result.verdict, len(a))
        """,
        tmp_path,
    )
    word, v1, v2, n = out.split()
    assert word == "same" and v1 == v2 and int(n) > 20


@needs_fork
def test_an_error_in_the_side_process_is_raised_here(tmp_path) -> None:
    out = _run(
        """
        def boom(config):
            raise ValueError("certificates: boom")

        V._certificates = boom
        for workers in (1, 2):
            try:
                run(cfg, settings=settings(workers))
            except ValueError as exc:
                print(workers, exc)

        def die(config):
            os._exit(9)  # killed: the side process sends nothing

        V._certificates = die
        try:
            run(cfg, settings=settings(2))
        except RuntimeError as exc:
            print("died:", exc)
        """,
        tmp_path,
    )
    lines = out.splitlines()
    assert lines[:2] == ["1 certificates: boom", "2 certificates: boom"]
    assert lines[2].startswith("died: validate's side process exited with status 9")
    assert "workers=1" in lines[2]


@needs_fork
def test_no_fork_beside_another_thread_or_with_one_worker(tmp_path) -> None:
    out = _run(
        """
        print(V._parallel(settings(1)))
        stop = threading.Event()
        t = threading.Thread(target=stop.wait)
        t.start()
        print(V._parallel(settings(2)))  # a thread could hold a lock the child needs
        stop.set()
        t.join()
        print(V._parallel(settings(2)))
        """,
        tmp_path,
    )
    assert out.split() == ["False", "False", "True"]


def test_full_mode_runs_64_seeded_starts_and_says_so() -> None:
    from hyswarm.config import config_from_dict
    from hyswarm.validate import Settings
    from hyswarm.validate.batch import perturbation_check

    raw = {k: v for k, v in RAW.items() if k != "avoidance"}
    raw |= {"name": "tiny", "sim": {"t_end": 0.2, "max_step": 0.01},
            "swarm": {"n": 3, "initial": {**RAW["swarm"]["initial"], "seed": 3}}}  # fmt: skip
    cfg = config_from_dict(copy.deepcopy(raw))
    full, quick = Settings.for_mode(False, workers=1), Settings.for_mode(True, workers=1)
    assert (full.perturbations, quick.perturbations, Settings().perturbations) == (64, 4, 64)
    chk, runs = perturbation_check(cfg, full)
    assert chk.detail.startswith("64 perturbed starts") and chk.data["seeds"] == list(range(64))
    assert [r["k"] for r in runs] == list(range(64)) and "nominal_position_seeds" in chk.data
    again, _ = perturbation_check(cfg, full)  # seeded: the same starts, the same figures
    assert [r["min_distance"] for r in again.data["runs"]] == [r["min_distance"] for r in runs]
    shifted, _ = perturbation_check(cfg, Settings.for_mode(False, workers=1, seed=1))
    assert shifted.data["seeds"] == list(range(1, 65))
    assert [r["min_distance"] for r in shifted.data["runs"]][:-1] == [
        r["min_distance"] for r in runs
    ][1:]  # run k of seed 1 is run k + 1 of seed 0
