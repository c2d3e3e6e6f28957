"""hyswarm: verify decentralized swarm controllers before they fly.

Public names: :func:`load_config`, :func:`simulate`, :func:`simulate_batch`, and the modules
``hyswarm.moments``, ``hyswarm.graphs``, ``hyswarm.testing``.

Nothing heavy is imported here: ``hyswarm --help`` must not pay for numpy, scipy, cvxpy,
matplotlib or dask.  ``simulate`` and ``simulate_batch`` are resolved on first use by the
module ``__getattr__`` below (PEP 562).
"""

from __future__ import annotations

import sys
import types
from typing import TYPE_CHECKING, Any

from .errors import ConfigError, HyswarmError, SolverError

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "HyswarmError",
    "SolverError",
    "__version__",
    "load_config",
    "simulate",
    "simulate_batch",
]

if TYPE_CHECKING:  # pragma: no cover
    from .config import Config
    from .simulate import simulate, simulate_batch


def load_config(path: Any) -> Config:
    """Parse and validate a TOML scenario file into a frozen :class:`~hyswarm.config.Config`."""
    from .config import load_config as _load

    return _load(path)


class _Package(types.ModuleType):
    """The package's module type: binding the submodule ``simulate`` keeps the function."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "simulate" and isinstance(value, types.ModuleType):
            # the import system binds a loaded submodule to its parent's attribute; the public
            # name is the function of DESIGN.md (the module stays in sys.modules)
            super().__setattr__("simulate", value.simulate)
            if hasattr(value, "simulate_batch"):
                super().__setattr__("simulate_batch", value.simulate_batch)
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str) -> Any:
    # ``hyswarm.simulate`` is both a submodule and the public function of DESIGN.md.  Importing
    # the submodule binds the package attribute to the module, so rebind it to the function
    # once the module is loaded (``from hyswarm.simulate import Trace`` still finds the module,
    # which lives in sys.modules).
    if name in ("simulate", "simulate_batch"):
        import importlib

        importlib.import_module(".simulate", __name__)  # binds the names through _Package
        if name in globals():
            return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
