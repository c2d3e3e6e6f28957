r"""Deployment realism (issue 15): sampled control, communication delay and loss, saturation.

Modules (one concept each):

* :mod:`.config` — the optional ``[deployment]`` section (:class:`Deployment`);
* :mod:`.linear` — the linearisation of the closed loop about the target, per agent and per
  Laplacian mode;
* :mod:`.margins` — the sample-period and delay margins, the saturation-inactive region, and
  the ``deployment.*`` checks of ``hyswarm validate``;
* :mod:`.sim` — the sampled, delayed, lossy, saturated simulation;
* :mod:`.audit` — obligations for the paper's claims under delay, sampling and saturation.
"""

from __future__ import annotations

from .config import KEYS, Deployment, parse_deployment

__all__ = ["KEYS", "Deployment", "parse_deployment"]
