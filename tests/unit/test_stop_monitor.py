"""The stop monitor's envelope after a gap (slave/monitor.py): a stop started on the sample after a gap is
judged from the first on-time sample's speed, whether above or below the gap's mean; a stop already running
when a gap came keeps its envelope unless the speed found is above it."""

from __future__ import annotations

from common.params.safety import SafetyParams
from slave.monitor import TRIP_STOP_FAILED, SafetyMonitor

T = 1e-3
P = SafetyParams()  # a_stop 10 m/s^2 (0.01 m/s a tick), v_tol 0.05 m/s, t_ov 5 ms


def _first_trip(mon: SafetyMonitor, tick: int, speeds: list[float]) -> int | None:
    """The tick of the first trip as ``speeds`` (one a tick, on time) are checked from ``tick`` on."""
    for i, v in enumerate(speeds):
        if mon.stop_check(tick + i, v) is not None:
            return tick + i
    return None


def test_a_stop_started_after_a_gap_is_judged_from_the_speed_found_not_from_the_gaps_mean():
    """The gap's mean is 0.3 m/s; the axis is at 0.05 m/s on the next on-time sample and then runs away at
    10 m/s^2. From the speed found, the envelope max(0, 0.05 - 10 t) + 0.05 is crossed at 0.08 m/s and the
    stop fails t_ov later, at 0.13 m/s; kept on the gap's mean (0.3 - 10 t + 0.05) it would be crossed at
    0.20 m/s and the axis let reach 0.25 m/s."""
    mon = SafetyMonitor(P, T, smc_enabled=True)
    mon.stop_started(100, 0.3, periods=3)
    assert mon.stop_check(100, 0.3, periods=3) is None  # the gap's sample is not judged
    runaway = [0.05 + 0.01 * i for i in range(40)]
    trip = _first_trip(mon, 101, runaway)
    assert trip is not None and mon.trips == {TRIP_STOP_FAILED: 1}
    speed_at_trip = runaway[trip - 101]
    assert abs(speed_at_trip - 0.13) < 1e-9, speed_at_trip  # over its envelope from 0.08 m/s, for 6 ticks


def test_a_running_stop_keeps_its_envelope_over_a_gap_when_the_speed_found_is_below_it():
    """A stop from 0.3 m/s on time; a gap at tick 10; 0.10 m/s found at tick 11, under the envelope
    (0.3 - 0.11 = 0.19 m/s), then 0.12 m/s held: still within the stop's own envelope plus v_tol until
    tick 23 (0.3 - 0.23 + 0.05 = 0.12), over it from tick 24, failed t_ov later at tick 29. Anchored on
    0.10 m/s instead, it would be over from tick 15 (0.10 - 0.04 + 0.05 < 0.12) and fail at tick 20."""
    mon = SafetyMonitor(P, T, smc_enabled=True)
    mon.stop_started(0, 0.3)
    assert _first_trip(mon, 1, [0.3 - 0.01 * i for i in range(1, 10)]) is None
    assert mon.stop_check(10, 0.2, periods=2) is None
    assert mon.stop_check(11, 0.10) is None
    trip = _first_trip(mon, 12, [0.12] * 30)
    assert trip == 29, trip


def test_a_stop_after_a_gap_finding_the_axis_faster_than_the_mean_starts_from_that_speed():
    """0.2 m/s found after a gap whose mean was 0.1: judged from 0.2 m/s (braking at a_stop from there
    passes), not failed against the lower mean."""
    mon = SafetyMonitor(P, T, smc_enabled=True)
    mon.stop_started(50, 0.1, periods=4)
    braking = [max(0.0, 0.2 - 0.01 * i) for i in range(40)]
    assert _first_trip(mon, 51, braking) is None and mon.trips == {}
    assert not mon.stopping  # at rest: the stop is complete
