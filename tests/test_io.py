"""Atomic outputs (hyswarm._io)."""

import json
import math
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from hyswarm import _io


def test_write_json_is_atomic_and_numpy_safe(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "out.json"
    _io.write_json(path, {"a": np.arange(3), "b": np.float64(math.nan), "c": np.int64(4)})
    assert json.loads(path.read_text()) == {"a": [0, 1, 2], "b": None, "c": 4}
    assert [p.name for p in path.parent.iterdir()] == ["out.json"]  # no temporary left


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    path = tmp_path / "out.json"
    with pytest.raises(TypeError):
        _io.write_json(path, {"x": object()})
    assert list(tmp_path.iterdir()) == []


def test_file_mode_follows_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        _io.atomic_write_text(tmp_path / "r.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "r.txt").stat().st_mode) == 0o644
