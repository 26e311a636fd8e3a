"""netem.replay: the link a relay run applied, from its record, as the schedule profile the simulator replays."""

from __future__ import annotations

import numpy as np
import pytest

from common.params import DelayParams, DelayPair
from netem.delay_line import DelayLine
from netem.relay import write_records
from netem.replay import ON_TIME_S, replayed_link, schedule_from_record
from netem.scheduler import FATES

T = 1e-3
N = 1000


def _record(t0: float = 5000.0, late: dict | None = None, dropped=(), jitter_s: float = 0.1e-3):
    """A constant 100 ms link at 1 kHz: arrivals 0.3 ms after each tick, every departure ``jitter_s`` late
    (on time), those in ``late`` (index: error s) later, FIFO, and ``dropped`` lost."""
    late = late or {}
    arrival = t0 + np.arange(N) * T + 0.3e-3
    intended = arrival + 0.1
    actual = intended + jitter_s
    for n, e in late.items():
        actual[n] = intended[n] + e
    actual = np.maximum.accumulate(actual)  # the relay departs in order
    held = actual - arrival
    for n in dropped:
        held[n] = np.nan
    return arrival, intended - arrival, held


def _departures(params: DelayParams) -> np.ndarray:
    """When the simulator's link lets each tick's packet go (NaN: lost)."""
    line = DelayLine(params)
    out = np.full(N + 200, np.nan)
    for k in range(N + 200):
        if k < N:
            line.send(k * T, k)
        for n in line.deliver(k * T):
            out[n] = k * T
    return out[:N]


def test_an_on_time_constant_link_is_the_profile_itself():
    arrival, intended, held = _record()
    params, late = schedule_from_record(arrival, intended, held, DelayParams(base_s=0.1), "forward")
    assert late == 0 and len(params.segments) == 1
    assert params.segments[0].base_s == pytest.approx(0.1, abs=1e-12) and params.segments[0].loss == 0.0
    np.testing.assert_allclose(_departures(params), _departures(DelayParams(base_s=0.1)), atol=1e-12)


def test_late_departures_and_losses_are_replayed_packet_by_packet():
    arrival, intended, held = _record(late={300: 4.0e-3, 301: 3.2e-3, 700: 12.0e-3}, dropped=(500, 501))
    params, late = schedule_from_record(arrival, intended, held, DelayParams(base_s=0.1), "forward")
    base = _departures(DelayParams(base_s=0.1))
    got = _departures(params)
    # 300 leaves 4 ms late, less the on-time allowance: the tick after 0.1 + 3.75 ms; 301 waits for it (FIFO);
    # the relay held 302 until 300 had gone as well
    assert got[300] == pytest.approx(base[300] + 4e-3, abs=1e-9)
    assert got[301] == pytest.approx(base[301] + 3e-3, abs=1e-9)
    assert got[700] == pytest.approx(base[700] + 12e-3, abs=1e-9)
    assert np.isnan(got[500]) and np.isnan(got[501])
    # those late because of 700 (FIFO behind it) are late in the replay too; every other packet is on time
    changed = set(np.flatnonzero(~np.isclose(got, base, rtol=0.0, atol=1e-9)).tolist())
    assert {300, 301, 500, 501, 700} <= changed
    assert all(n in (300, 301, 302, 303, 500, 501) or 700 <= n < 712 for n in changed), sorted(changed)
    assert late == int(np.count_nonzero(held - intended > ON_TIME_S))
    assert len(params.segments) < 40


def test_the_relays_own_record_round_trips_both_directions(tmp_path):
    arrival, intended, held = _record(late={10: 2.5e-3}, dropped=(20,))
    rows = []
    for d in (0, 1):
        for n in range(N):
            lost = not np.isfinite(held[n])
            rows.append((d, n, 0, arrival[n] + d * 0.5e-3, intended[n], arrival[n] + intended[n] + d * 0.5e-3,
                         np.nan if lost else arrival[n] + held[n] + d * 0.5e-3,
                         float(FATES.index("dropped" if lost else "delivered"))))
    # a duplicated copy is left out: the simulator's link sends each packet once
    rows.append((0, 5, 0, arrival[5], 0.2, arrival[5] + 0.2, arrival[5] + 0.2, float(FATES.index("duplicated"))))
    write_records(tmp_path, np.array(rows), [], {})
    scen = DelayPair(DelayParams(base_s=0.1, seed=7), DelayParams(base_s=0.1, seed=8, reorder=True))
    link = replayed_link(tmp_path, scen)
    # 10 left 2.5 ms late, and 11 and 12 behind it 1.5 and 0.5 ms late (FIFO)
    assert link.dropped == (1, 1) and link.late_packets == (3, 3)
    assert link.delay.forward.seed == 7 and link.delay.backward.reorder is True
    for params in (link.delay.forward, link.delay.backward):
        got = _departures(params)
        assert np.isnan(got[20]) and got[10] == pytest.approx(10 * T + 0.1 + 3e-3, abs=1e-9)
        assert np.count_nonzero(np.isfinite(got)) == N - 1


def test_no_record_is_an_error_not_a_silent_profile(tmp_path):
    with pytest.raises(OSError):
        replayed_link(tmp_path, DelayPair())
    with pytest.raises(ValueError, match="no packet"):
        schedule_from_record(np.array([]), np.array([]), np.array([]), DelayParams(), "forward")
