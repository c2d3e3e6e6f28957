"""The hybrid automaton of section 6: modes N / TLB / TRB (21), events, chattering.

Each agent carries a mode (``int8``): :data:`N` (normal), :data:`TLB` (turn
left and brake), :data:`TRB` (turn right and brake).  Switches are driven by
guards, continuous functions of the state (see :mod:`hyswarm.avoidance`):
entering / leaving the detection shell and the side of the approach.  The
simulator locates every switch by root finding and logs it as an
:class:`Event`.

Event causes: ``"enter-shell"`` (N -> TLB/TRB), ``"leave-shell"`` (TLB/TRB ->
N), ``"side"`` (TLB <-> TRB) and ``"graph"`` (a communication link appears or
disappears; then ``agent`` and ``other`` are the two endpoints and
``from_mode``/``to_mode`` are the link state before/after, 0 absent, 1 present).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "EVENT_DTYPE",
    "MODE_NAMES",
    "MODE_CAUSES",
    "N",
    "TLB",
    "TRB",
    "Event",
    "cause_of",
    "chattering",
    "events_from_array",
    "events_to_array",
    "replay_modes",
]

N, TLB, TRB = 0, 1, 2
MODE_NAMES = ("N", "TLB", "TRB")
MODE_CAUSES = ("enter-shell", "leave-shell", "side")

EVENT_DTYPE = np.dtype(
    [
        ("t", "f8"),
        ("agent", "i8"),
        ("from_mode", "i1"),
        ("to_mode", "i1"),
        ("cause", "U16"),
        ("other", "i8"),
    ]
)


@dataclass(frozen=True)
class Event:
    """One located switch: time, agent, modes before/after, cause (``other``: graph peer)."""

    t: float
    agent: int
    from_mode: int
    to_mode: int
    cause: str
    other: int = -1

    def to_dict(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "agent": self.agent,
            "from_mode": self.from_mode,
            "to_mode": self.to_mode,
            "cause": self.cause,
            "other": self.other,
        }


def cause_of(from_mode: int, to_mode: int) -> str:
    """Cause name of a mode switch."""
    if from_mode == N:
        return "enter-shell"
    if to_mode == N:
        return "leave-shell"
    return "side"


def events_to_array(events: Sequence[Event]) -> NDArray[Any]:
    """Events as a structured array (lossless round trip with :func:`events_from_array`)."""
    arr = np.zeros(len(events), dtype=EVENT_DTYPE)
    for k, e in enumerate(events):
        arr[k] = (e.t, e.agent, e.from_mode, e.to_mode, e.cause, e.other)
    return arr


def events_from_array(arr: NDArray[Any]) -> list[Event]:
    return [
        Event(float(r["t"]), int(r["agent"]), int(r["from_mode"]), int(r["to_mode"]),
              str(r["cause"]), int(r["other"]))
        for r in arr
    ]  # fmt: skip


def mode_events(events: Sequence[Event]) -> list[Event]:
    """The mode switches among ``events`` (graph events dropped)."""
    return [e for e in events if e.cause in MODE_CAUSES]


def replay_modes(
    mode0: NDArray[np.int8], events: Sequence[Event], t: NDArray[Any]
) -> NDArray[np.int8]:
    """Modes at the sample times ``t`` obtained by applying the switches in order.

    A switch at time ``te`` is in effect at every sample with ``t >= te``.
    Used to check that an event log is consistent with a recorded mode array.
    """
    t = np.asarray(t, dtype=float)
    out = np.empty((t.size, mode0.size), dtype=np.int8)
    cur = np.array(mode0, dtype=np.int8)
    ev = sorted(mode_events(events), key=lambda e: e.t)
    k = 0
    for i, ti in enumerate(t):
        while k < len(ev) and ev[k].t <= ti:
            cur[ev[k].agent] = ev[k].to_mode
            k += 1
        out[i] = cur
    return out


def chattering(events: Sequence[Event], *, window: float, count: int) -> list[dict[str, Any]]:
    """Zeno-like chattering: agents with more than ``count`` switches within ``window`` seconds.

    Returns one entry per offending agent: ``{"agent", "t_start", "t_stop",
    "switches"}`` for the densest window found (the first such window).
    """
    ev = mode_events(events)
    if not ev:
        return []
    ag = np.array([e.agent for e in ev])
    tt = np.array([e.t for e in ev])
    out = []
    for a in np.unique(ag):
        ts = np.sort(tt[ag == a])
        if ts.size <= count:
            continue
        # number of switches in [ts[k], ts[k] + window]
        hi = np.searchsorted(ts, ts + window, side="right")
        num = hi - np.arange(ts.size)
        k = int(np.argmax(num))
        if num[k] > count:
            out.append(
                {
                    "agent": int(a),
                    "t_start": float(ts[k]),
                    "t_stop": float(ts[hi[k] - 1]),
                    "switches": int(num[k]),
                }
            )
    return out
