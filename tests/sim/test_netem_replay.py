"""netem.replay: the link a relay run applied, from its record, as the schedule profile the simulator replays."""

from __future__ import annotations

import json

import numpy as np
import pytest

from common.params.link import DelayPair, DelayParams
from common.timeseries import write_series
from netem.delay_line import DelayLine
from netem.records import write_records
from netem.replay import replayed_link, schedule_from_record, sender_ticks
from netem.scheduler import FATES

T = 1e-3
N = 1000
T0 = 5000.0  # the sender's tick-0 instant (CLOCK_MONOTONIC)


def _record(first_tick: int = 0, late: dict | None = None, dropped=(), switch: tuple | None = None, seed: int = 3):
    """A constant 100 ms link at 1 kHz from the sender's ``first_tick`` on: each packet enters the link
    0.15-0.45 ms into its tick (where the sender publishes), departs 0.02-0.2 ms after its intended departure
    (on time), those in ``late`` (index: error s) later, FIFO; ``dropped`` are lost; ``switch`` (index,
    delay s) changes the intended delay from that packet on (a live profile switch)."""
    rng = np.random.default_rng(seed)
    late = late or {}
    ticks = np.arange(first_tick, N)
    arrival = T0 + ticks * T + rng.uniform(0.15e-3, 0.45e-3, ticks.size)
    d = np.full(ticks.size, 0.1)
    if switch is not None:
        d[switch[0]:] = switch[1]
    intended = np.maximum.accumulate(arrival + d)  # the FIFO floor
    actual = intended + rng.uniform(0.02e-3, 0.2e-3, ticks.size)
    for n, e in late.items():
        actual[n] = intended[n] + e
    actual = np.maximum.accumulate(actual)  # the relay departs in order
    held = actual - arrival
    for n in dropped:
        held[n] = np.nan
    return ticks, arrival, intended - arrival, held


def _departures(params: DelayParams, first_tick: int = 0) -> np.ndarray:
    """When the simulator's link lets each tick's packet go, the sender sending from ``first_tick`` on (NaN:
    lost or never sent)."""
    line = DelayLine(params)
    out = np.full(N + 300, np.nan)
    for k in range(N + 300):
        if first_tick <= k < N:
            line.send(k * T, k)
        for n in line.deliver(k * T):
            out[n] = k * T
    return out[:N]


def _changed(got: np.ndarray, base: np.ndarray) -> set[int]:
    return set(np.flatnonzero(~np.isclose(got, base, rtol=0.0, atol=1e-9, equal_nan=True)).tolist())


def _schedule(ticks, arrival, intended, held, first_tick=0):
    k = sender_ticks(arrival, T0, T)
    assert k.tolist() == ticks.tolist()  # each packet's own tick, from where in the tick it was published
    return schedule_from_record(k, intended, held, first_tick, T, 1, False, "forward")


def test_an_on_time_constant_link_is_the_profile_itself():
    params, late = _schedule(*_record())
    assert late == 0 and len(params.segments) == 1
    assert params.segments[0].base_s == pytest.approx(0.1, abs=1e-12) and params.segments[0].loss == 0.0
    np.testing.assert_allclose(_departures(params), _departures(DelayParams(base_s=0.1)), atol=1e-12)


def test_late_departures_and_losses_are_replayed_at_their_own_ticks():
    params, late = _schedule(*_record(late={300: 4.0e-3, 301: 3.2e-3, 700: 12.0e-3}, dropped=(500, 501)))
    base, got = _departures(DelayParams(base_s=0.1)), _departures(params)
    # 300 leaves 4 ms late, less the 0.25 ms on-time allowance; 301 (3.2 ms) is used a tick later than the
    # profile's, 302 and 303 wait behind 301 (FIFO, ~2.2 and ~1.2 ms); 700 and the 11 behind it likewise
    assert got[300] == pytest.approx(base[300] + 4e-3, abs=1e-9)
    assert got[301] == pytest.approx(base[301] + 3e-3, abs=1e-9)
    assert got[700] == pytest.approx(base[700] + 12e-3, abs=1e-9)
    assert np.isnan(got[500]) and np.isnan(got[501])
    # (the last one behind a late packet is up to 0.6 ms late, with the publishing phase: moved or not)
    assert {300, 301, 302, 500, 501, 700, 701, 710} <= _changed(got, base) <= {
        *range(300, 305), 500, 501, *range(700, 713)}
    assert late in (15, 16, 17) and len(params.segments) < 40


def test_the_replay_starts_at_the_senders_first_tick_not_at_the_relays_first_packet():
    """A slave that started 48 ticks late, and whose first 12 packets never reached the relay: the
    simulator's link starts at the slave's first send, tick 48 (the injected stall), so a late departure at
    tick 300 is replayed at tick 300, not 12 ticks early."""
    ticks, arrival, intended, held = (x[12:] for x in _record(first_tick=48, late={300 - 48: 5e-3}))
    params, late = _schedule(ticks, arrival, intended, held, first_tick=48)
    base, got = _departures(DelayParams(base_s=0.1), 48), _departures(params, 48)
    assert got[300] == pytest.approx(base[300] + 5e-3, abs=1e-9)
    assert min(_changed(got, base)) == 300


def test_a_live_switch_is_replayed_when_it_happened():
    params, _late = _schedule(*_record(switch=(400, 0.15)))
    got = _departures(params)
    assert got[399] == pytest.approx(399 * T + 0.1, abs=1e-9)
    assert got[400] == pytest.approx(400 * T + 0.15, abs=1e-9)
    assert [round(s.base_s, 6) for s in params.segments] == [0.1, 0.15]


def _write_run(tmp_path, rows, first_ticks=(0, 0)):
    write_records(tmp_path, np.array(rows, dtype=np.float64), [], {})
    for role, k0 in zip(("master", "slave"), first_ticks):
        (tmp_path / f"{role}.json").write_text(json.dumps({"t0_monotonic_s": T0 + (0.5e-3 if role == "slave" else 0)}))
        write_series(tmp_path / f"{role}.parquet", {"tick": np.arange(k0, N, dtype=np.float64)})


def test_the_relays_own_record_round_trips_both_directions(tmp_path):
    ticks, arrival, intended, held = _record(late={10: 2.5e-3}, dropped=(20,))
    rows = []
    for d in (0, 1):
        off = 0.5e-3 * d  # the slave's ticks are 0.5 ms behind the master's
        for n in range(N):
            lost = not np.isfinite(held[n])
            rows.append((d, n, 0, arrival[n] + off, intended[n], arrival[n] + intended[n] + off,
                         np.nan if lost else arrival[n] + held[n] + off,
                         float(FATES.index("dropped" if lost else "delivered"))))
    # a copy (left out: the simulator's link sends each packet once) and a packet still held when the relay
    # stopped (never departed: not in netem.parquet, not counted as dropped)
    rows.append((0, 5, 0, arrival[5], 0.2, arrival[5] + 0.2, arrival[5] + 0.2, float(FATES.index("duplicated"))))
    rows.append((1, N, 0, arrival[-1] + 1e-3, 0.1, arrival[-1] + 0.101, np.nan, float(FATES.index("delivered"))))
    _write_run(tmp_path, rows)
    scen = DelayPair(DelayParams(base_s=0.1, seed=7), DelayParams(base_s=0.1, seed=8, reorder=True))
    link = replayed_link(tmp_path, scen, T)
    # 10 left 2.5 ms late, and 11 and 12 behind it about 1.5 and 0.5 ms late (FIFO)
    assert link.dropped == (1, 1) and link.late_packets == (3, 3)
    assert link.delay.forward.seed == 7 and link.delay.forward.reorder is False
    assert link.delay.backward.reorder is True
    for params in (link.delay.forward, link.delay.backward):
        got = _departures(params)
        assert np.isnan(got[20]) and got[10] == pytest.approx(10 * T + 0.1 + 3e-3, abs=1e-9)
        assert np.count_nonzero(np.isfinite(got)) == N - 1


def test_a_reordering_relay_makes_a_reordering_replay(tmp_path):
    """A live switch to a reordering profile: the relay let packet 1 leave before packet 0."""
    rows = [(0, 0, 0, T0 + 0.3e-3, 0.1, T0 + 0.1003, T0 + 0.1004, 0.0),
            (0, 1, 1, T0 + 1.3e-3, 0.05, T0 + 0.0513, T0 + 0.0514, 0.0),
            (1, 0, 0, T0 + 0.8e-3, 0.1, T0 + 0.1008, T0 + 0.1009, 0.0)]
    _write_run(tmp_path, rows)
    link = replayed_link(tmp_path, DelayPair(), T)
    assert link.delay.forward.reorder is True and link.delay.backward.reorder is False


def test_no_record_is_an_error_not_a_silent_profile(tmp_path):
    with pytest.raises(OSError):
        replayed_link(tmp_path, DelayPair(), T)
    with pytest.raises(ValueError, match="no packet"):
        schedule_from_record(np.array([3]), np.array([0.1]), np.array([0.1]), 5, T, 1, False, "forward")


def test_a_late_start_and_the_gaps_are_the_simulators_stalls(tmp_path):
    """teleop demo gives the simulator the ticks the slave did not run: its late start (the first row's
    ``skipped`` counts the ticks before it) and each gap that the next row's ``skipped`` counts."""
    import dataclasses

    from common.lab.sim_replay import stall_events
    from common.scenarios import load_scenario

    tick = np.array([48, 49, 50, 55, 56], dtype=np.float64)
    write_series(tmp_path / "slave.parquet", {"tick": tick, "skipped": np.array([48, 0, 0, 4, 0], dtype=np.float64)})
    s = load_scenario("paper-contact-sine")
    events = stall_events(tmp_path, s)
    assert [(e.kind, round(e.start_s / T), round(e.duration_s / T)) for e in events] == [
        ("slave_stall", 0, 48), ("slave_stall", 51, 4)]
    from common.lab.lockstep import simulate
    from common.params import apply_overrides
    from common.params.faults import FaultsParams

    short = apply_overrides(s, ["run.duration_s=0.2", "run.metrics_start_s=0.1"])
    ran = simulate(dataclasses.replace(short, faults=FaultsParams(events))).series["slave_ran"]
    assert np.flatnonzero(ran == 1.0).tolist() == [k for k in range(200) if not (k < 48 or 51 <= k < 55)]
