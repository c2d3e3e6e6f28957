"""Exceptions raised by hyswarm.

Every error subclasses the builtin it refines, so callers can catch either
(``except ValueError`` keeps working for a :class:`ConfigError`).
"""

from __future__ import annotations


class HyswarmError(Exception):
    """Base class of every error hyswarm raises on purpose."""


class ConfigError(HyswarmError, ValueError):
    """Bad input: a configuration value, an argument or a file.

    ``field`` is the dotted path of the offending key (``gains.Gamma``); the
    message names it, the value and what was expected.  The CLI turns this
    into one line on stderr and exit status 2.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}")


class SolverError(HyswarmError, RuntimeError):
    """A numerical solver failed in a way that makes a check inconclusive."""
