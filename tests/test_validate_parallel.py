"""validate's side process (hyswarm.validate._Side): the same checks as in one process."""

from __future__ import annotations

import copy
import json
import os
import threading
from typing import Any

import pytest

import hyswarm.validate as V
from hyswarm.config import config_from_dict
from hyswarm.validate import Settings, run

RAW = {
    "name": "side",
    "swarm": {
        "n": 5,
        "initial": {"kind": "random", "box": [-2.0, 2.0], "seed": 7, "min_separation": 0.5},
    },
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi", "gamma": 0.0},
    "gains": {"B": 2.0, "Delta": 0.0, "Gamma": 2.0, "nu": 1.0},
    "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0, "theta": 0.0}]},
    "sim": {"t_end": 2.0, "max_step": 0.01},
    "avoidance": {"r_s": 0.6, "alpha_s_deg": 30.0, "k_gyro": 1.0, "k_brake": 0.5,
                  "safety_radius": 0.05},
}  # fmt: skip
VOLATILE = ("seconds", "wall_s")  # solver and run wall times


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HYSWARM_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def _plain(x: Any) -> Any:
    if hasattr(x, "tolist"):  # numpy arrays and scalars
        x = x.tolist()
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items() if k not in VOLATILE}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    return x


def _text(checks: list[Any]) -> str:
    """The checks as JSON text (NaN compares equal to NaN), volatile wall times removed."""
    return json.dumps(_plain(checks), sort_keys=True, default=repr)


def _settings(workers: int) -> Settings:
    return Settings.for_mode(True, perturbations=5, workers=workers, audit_budget_s=30.0)


needs_fork = pytest.mark.skipif(
    not hasattr(os, "fork") or (os.cpu_count() or 1) < 2, reason="the side process forks"
)


@needs_fork
def test_side_process_gives_the_checks_of_one_process() -> None:
    cfg = config_from_dict(copy.deepcopy(RAW))
    run(cfg, settings=_settings(1))  # decided obligations cached: both runs below read them
    two = run(cfg, settings=_settings(2))
    one = run(cfg, settings=_settings(1))
    assert "side_process" in two.timings and "side_process" not in one.timings
    a, b = one.result.to_dict()["checks"], two.result.to_dict()["checks"]
    assert [c["id"] for c in a] == [c["id"] for c in b]  # same checks, same order
    assert any(c["id"].startswith("avoidance.") for c in b)  # certificates came from the child
    assert _text(a) == _text(b)
    batch = next(c for c in b if c["id"] == "perturbed.batch")
    assert [r["k"] for r in batch["data"]["runs"]] == list(range(5))  # both halves, in order
    assert batch["data"]["seeds"] == list(range(5))
    assert one.result.verdict == two.result.verdict


@needs_fork
def test_an_error_in_the_side_process_is_raised_here(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = config_from_dict(copy.deepcopy(RAW))

    def boom(config: Any) -> list[Any]:
        raise ValueError("certificates: boom")

    monkeypatch.setattr(V, "_certificates", boom)
    for workers in (1, 2):
        with pytest.raises(ValueError, match="certificates: boom"):
            run(cfg, settings=_settings(workers))

    def die(config: Any) -> list[Any]:
        os._exit(9)  # killed: the side process sends nothing

    monkeypatch.setattr(V, "_certificates", die)
    with pytest.raises(RuntimeError, match="exited with status 9.*workers=1"):
        run(cfg, settings=_settings(2))


@needs_fork
def test_no_fork_beside_another_thread_or_with_one_worker() -> None:
    assert V._parallel(_settings(2))
    assert not V._parallel(_settings(1))
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert not V._parallel(_settings(2))  # a thread could hold a lock the child needs
    finally:
        stop.set()
        t.join()
