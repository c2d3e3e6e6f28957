"""Validators for configuration fields: each names the dotted field path on failure.

Used by :mod:`hyswarm.config` (and by other sections' parsers, e.g. ``[campaign]``).
Every function raises :class:`~hyswarm.errors.ConfigError` whose message names
the field, the offending value and what was expected.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _schema
from .errors import ConfigError

Array = NDArray[np.float64]


def read_only(a: Any, dtype: Any = float) -> NDArray[Any]:
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


class Section:
    """A TOML table with its dotted path; tracks which keys were read to reject unknown ones."""

    def __init__(self, data: Any, path: str) -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(path, f"expected a table, got {type(data).__name__} {data!r}")
        self.data = data
        self.path = path

    def sub(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, default: Any = ..., *, required: bool = False) -> Any:
        """The value at ``key``; if absent, ``default``, else the schema's default.

        A key declared :data:`~hyswarm._schema.REQUIRED` in :mod:`hyswarm._schema` (or not
        declared, with no ``default``) is a ``missing required key`` error.
        """
        if key in self.data:
            return self.data[key]
        if default is ... and not required:
            k = _schema.lookup(self.sub(key))
            if k is not None and k.default is not _schema.REQUIRED:
                return copy.deepcopy(k.default)
        if required or default is ...:
            raise ConfigError(self.sub(key), "missing required key")
        return default

    def reject_unknown(
        self, allowed: tuple[str, ...] | None = None, *, variant: str | None = None
    ) -> None:
        """Reject keys not in ``allowed`` (default: the keys :mod:`hyswarm._schema` declares
        for this table and ``variant``).  Accepted keys are registered for the drift test
        that keeps ``docs/scenario-reference.md`` complete."""
        if allowed is None:
            allowed = _schema.declared(self.path, variant)
        _schema.register(self.path, allowed)
        for key in self.data:
            if key not in allowed:
                raise ConfigError(
                    self.sub(str(key)), f"unknown key; expected one of {', '.join(allowed)}"
                )


def number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(path, f"expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ConfigError(path, f"expected a finite number, got {value!r}")
    check_limit(abs(x), path)
    return x


def check_limit(magnitude: float, path: str) -> None:
    """Reject a value whose largest magnitude exceeds the field's limit in :mod:`hyswarm._schema`."""
    lim = _schema.limit(path)
    if lim is not None and magnitude > lim[0]:
        raise ConfigError(
            path,
            f"expected |value| <= {_schema.sci(lim[0])} ({lim[1]}; see docs/scenario-reference.md), "
            f"got {magnitude:.6g}",
        )


def positive(value: Any, path: str, *, strict: bool = True) -> float:
    x = number(value, path)
    if (strict and x <= 0) or (not strict and x < 0):
        raise ConfigError(
            path, f"expected a {'positive' if strict else 'non-negative'} number, got {value!r}"
        )
    return x


def integer(value: Any, path: str, *, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(path, f"expected an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(path, f"expected an integer >= {minimum}, got {value}")
    check_limit(abs(value), path)
    return int(value)


def array(value: Any, path: str) -> Array:
    """A rectangular, finite float array from nested lists."""
    if isinstance(value, bool | str) or value is None:
        raise ConfigError(path, f"expected a number or an array of numbers, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (ValueError, TypeError):
        raise ConfigError(path, f"expected a rectangular array of numbers, got {value!r}") from None
    if arr.dtype == object:
        raise ConfigError(path, f"expected a rectangular array of numbers, got {value!r}")
    reject_bool_leaves(value, path)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(path, f"expected finite numbers, got {value!r}")
    if arr.size:
        check_limit(float(np.max(np.abs(arr))), path)
    return arr


def reject_bool_leaves(value: Any, path: str) -> None:
    if isinstance(value, bool):
        raise ConfigError(path, f"expected numbers, got boolean {value!r}")
    if isinstance(value, list):
        for v in value:
            reject_bool_leaves(v, path)


def shaped(value: Any, path: str, shape: tuple[int, ...], what: str) -> Array:
    arr = array(value, path)
    if arr.shape != shape:
        raise ConfigError(path, f"expected {what} of shape {shape}, got shape {arr.shape}")
    return arr


def symmetric(m: Array, path: str, what: str) -> None:
    """Each matrix of the stack ``m`` equal to its transpose to ``SYMMETRY_RTOL`` of its largest
    entry (relative: it was ``allclose(atol=1e-12)``, which took any matrix of entries below
    1e-12 for symmetric).  Definiteness is then decided on the symmetric part, exactly."""
    d = np.abs(m - np.swapaxes(m, -1, -2)).max(axis=(-2, -1))
    if np.any(d > SYMMETRY_RTOL * np.abs(m).max(axis=(-2, -1))):
        raise ConfigError(
            path, f"expected a symmetric {what}, got a non-symmetric matrix {m.tolist()}"
        )


SYMMETRY_RTOL = 1e-12
"""Asymmetry allowed in a symmetric gain, relative to the matrix's largest entry (round-off of
a matrix computed in floating point, e.g. ``A @ A.T``)."""


def min_eig(m: Array) -> float:
    return float(np.min(np.linalg.eigvalsh(m)))
