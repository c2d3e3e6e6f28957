"""The deployment figure of the report: estimate error over time under delay, loss and noise."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["deployment_figures"]


def deployment_figures(checks: Sequence[Mapping[str, Any]]) -> list[tuple[str, str, bytes]]:
    """``(key, caption, png)`` of the ``deployment.sim.estimate-error`` series, if present."""
    row = next((c for c in checks if c.get("id") == "deployment.sim.estimate-error"), None)
    data = (row or {}).get("data") or {}
    t = data.get("t") or []
    if not t:
        return []
    import numpy as np

    from ..report.figures import _axes, _finish, _log_or_linear, _png

    fig, (ax,) = _axes(1, 3.4)
    emax = np.asarray(data["max"], dtype=float)
    ax.plot(t, emax, color="k", lw=1.2, label="max_i |x_i − f|")
    ax.plot(t, np.asarray(data["mean"], dtype=float), color="0.5", lw=1.0, label="mean_i |x_i − f|")
    if data.get("mean_drift"):
        ax.plot(t, np.asarray(data["mean_drift"], dtype=float), color="C3", lw=1.0, ls="--",
                label="|mean_i x_i − f| (mean tracking of (17))")  # fmt: skip
    _log_or_linear(ax, emax)
    _finish(ax, ylabel="estimate error [m, m²]")
    loss = data.get("packet_loss", 0.0)
    return [("deployment_estimate_error",
             f"Estimate error over time in the deployment simulation (packet loss {loss:g}, "
             "delays and noise of the [deployment] section)", _png(fig))]  # fmt: skip
