"""hyswarm: verify decentralized swarm controllers before they fly.

Public names: :func:`load_config`, :func:`simulate`, and the modules
``hyswarm.moments``, ``hyswarm.graphs``, ``hyswarm.testing``.
Heavy submodules are imported lazily so that ``import hyswarm`` stays fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .errors import ConfigError, HyswarmError, SolverError

__version__ = "0.1.0"

__all__ = ["ConfigError", "HyswarmError", "SolverError", "__version__", "load_config", "simulate"]

if TYPE_CHECKING:  # pragma: no cover
    from .config import Config


def load_config(path: Any) -> Config:
    """Parse and validate a TOML scenario file into a frozen :class:`~hyswarm.config.Config`."""
    from .config import load_config as _load

    return _load(path)


# ``hyswarm.simulate`` is both a submodule and the public function of DESIGN.md.  Importing the
# submodule sets the package attribute to the module, so import it here, once, and bind the name
# to the function afterwards (``from hyswarm.simulate import Trace`` still finds the module).
from . import simulate as _simulate_module  # noqa: E402

simulate = _simulate_module.simulate
