"""Tests of hyswarm.hybrid: mode codes, event arrays, replay, chattering detection."""

from __future__ import annotations

import numpy as np

from hyswarm.hybrid import (
    MODE_NAMES,
    TLB,
    TRB,
    Event,
    N,
    cause_of,
    chattering,
    events_from_array,
    events_to_array,
    replay_modes,
)


def test_mode_codes_are_the_contract():
    assert (N, TLB, TRB) == (0, 1, 2)
    assert MODE_NAMES == ("N", "TLB", "TRB")
    assert cause_of(N, TLB) == "enter-shell"
    assert cause_of(TRB, N) == "leave-shell"
    assert cause_of(TLB, TRB) == "side"


def test_event_array_round_trip_is_lossless():
    ev = [
        Event(0.1234567890123, 3, N, TLB, "enter-shell"),
        Event(1.0 / 3.0, 0, TLB, TRB, "side"),
        Event(2.5, 7, 0, 1, "graph", 9),
    ]
    back = events_from_array(events_to_array(ev))
    assert back == ev


def test_replay_modes_applies_switches_at_or_before_each_sample():
    ev = [Event(0.5, 0, N, TLB, "enter-shell"), Event(0.7, 0, TLB, N, "leave-shell"),
          Event(0.7, 1, N, TRB, "enter-shell"), Event(0.6, 2, 0, 1, "graph", 1)]  # fmt: skip
    t = np.array([0.0, 0.5, 0.6, 0.7, 1.0])
    modes = replay_modes(np.zeros(3, np.int8), ev, t)
    expect = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 2, 0], [0, 2, 0]], dtype=np.int8)
    np.testing.assert_array_equal(modes, expect)


def test_chattering_fires_only_above_the_count():
    window, count = 0.1, 10
    fast = [Event(1.0 + 0.005 * k, 4, k % 2, 1 - k % 2, "x") for k in range(12)]
    fast = [
        Event(e.t, e.agent, e.from_mode, e.to_mode, cause_of(e.from_mode, e.to_mode)) for e in fast
    ]
    slow = [Event(2.0 + 0.05 * k, 5, k % 2, 1 - k % 2, "enter-shell") for k in range(40)]
    graph = [Event(3.0 + 1e-6 * k, 6, 0, 1, "graph", 7) for k in range(50)]  # not mode switches
    out = chattering(fast + slow + graph, window=window, count=count)
    assert [c["agent"] for c in out] == [4]
    assert out[0]["switches"] == 12
    assert out[0]["t_start"] == 1.0
    # exactly `count` switches in the window is allowed
    assert chattering(fast[:10], window=window, count=count) == []
