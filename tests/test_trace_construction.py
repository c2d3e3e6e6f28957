"""Trace construction from a batch (hyswarm.simulate._traces): per-run slicing, every field."""

from __future__ import annotations

import dataclasses

import numpy as np

from hyswarm import simulate, simulate_batch
from hyswarm.config import load_config
from hyswarm.simulate import _run_rows


def test_run_rows_equals_index_of_the_whole_batch():
    rng = np.random.default_rng(3)
    samples = rng.normal(size=(7, 12, 9))
    for idx in (np.array([0, 2, 3, 6]), np.arange(7), np.array([5])):
        for rows in (slice(0, 4), slice(4, 8), slice(8, 12)):
            np.testing.assert_array_equal(_run_rows(samples, idx, rows), samples[idx, rows])
    empty = _run_rows(samples, np.array([], dtype=np.int64), slice(4, 8))
    assert empty.shape == samples[np.array([], dtype=np.int64), 4:8].shape == (0, 4, 9)
    ints = rng.integers(-1, 30, size=(5, 12))
    np.testing.assert_array_equal(_run_rows(ints, np.array([1, 4]), slice(3, 9)),
                                  ints[np.array([1, 4]), 3:9])  # fmt: skip


def test_every_array_of_a_batch_run_equals_its_solo_run():
    """Modes, targets and estimator states too (the existing batch test compares t, p, psi)."""
    cfg = load_config("sims/formation_pass.toml")
    rng = np.random.default_rng(5)
    p0 = np.asarray(cfg.swarm.p0)
    starts = np.stack([p0 + rng.normal(0.0, 0.05, p0.shape) for _ in range(3)])
    v0 = np.zeros_like(starts)
    batch = simulate_batch(cfg, p0=starts, v0=v0, t_end=6.0, check_halving=False)
    assert all(np.any(tr.mode != 0) and np.any(tr.target >= 0) for tr in batch)  # avoidance on
    for k in (0, 2):
        solo = simulate(cfg, p0=starts[k], v0=v0[k], t_end=6.0, check_halving=False)
        for f in dataclasses.fields(solo):
            a, b = getattr(batch[k], f.name), getattr(solo, f.name)
            if isinstance(b, np.ndarray):
                assert a.shape == b.shape and a.dtype == b.dtype, f.name
                np.testing.assert_array_equal(a, b, err_msg=f.name)
