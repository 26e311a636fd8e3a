"""The encoder's plausibility (slave/monitor.py ``feedback_check``): the force the drive applies, K_n I, changing by
more than ``encoder_stuck_force_n`` while the encoder does not count, for longer than ``encoder_stuck_time_s``,
is ``encoder_stuck``; a count, a gap or a reset starts the window again."""

from __future__ import annotations

from common.params.safety import SafetyParams
from slave.monitor import TORQUE_OFF_TRIPS, TRIP_ENCODER_STUCK, SafetyMonitor

T = 1e-3
K_N = 20.0  # N/A
P = SafetyParams()  # 10 N, 3 ms


def _monitor() -> SafetyMonitor:
    return SafetyMonitor(P, T, smc_enabled=True, force_constant_n_per_a=K_N)


def _first_trip(mon: SafetyMonitor, readings: list[float], currents: list[float]) -> int | None:
    for k, (x, i) in enumerate(zip(readings, currents)):
        if mon.feedback_check(x, i, 1) is not None:
            return k
    return None


def test_a_force_ramp_the_encoder_does_not_count_through_trips_after_the_time():
    """0.1 A a tick (2 N) on a still reading: the range is above 10 N from tick 6 (12 N), held for more than
    3 ticks: the trip at tick 9 (the fourth tick over it), torque off."""
    mon = _monitor()
    currents = [0.1 * k for k in range(40)]
    assert _first_trip(mon, [0.003] * 40, currents) == 9
    assert mon.trips == {TRIP_ENCODER_STUCK: 1} and TRIP_ENCODER_STUCK in TORQUE_OFF_TRIPS
    assert mon.still_force_peak_n > 10.0


def test_a_change_within_the_bound_or_an_encoder_that_counts_does_not_trip():
    mon = _monitor()
    assert _first_trip(mon, [0.003] * 200, [0.45 * (k % 2) for k in range(200)]) is None  # 9 N back and forth
    assert abs(mon.still_force_peak_n - 9.0) < 1e-9
    mon = _monitor()
    moving = [0.003 + 1e-6 * (k // 5) for k in range(200)]  # a count every 5 ticks
    assert _first_trip(mon, moving, [0.1 * k for k in range(200)]) is None and mon.trips == {}


def test_a_count_a_gap_or_a_reset_starts_the_window_again():
    for restart in ("count", "gap", "reset"):
        mon = _monitor()
        x = 0.003
        for k in range(9):  # 0.1 A a tick: 12 N of range at tick 6, 3 ticks over it by tick 8
            assert mon.feedback_check(x, 0.1 * k, 1) is None
        if restart == "count":
            x += 1e-6
            assert mon.feedback_check(x, 0.9, 1) is None
        elif restart == "gap":
            assert mon.feedback_check(x, 0.9, 3) is None
        else:
            mon.feedback_reset()
            assert mon.feedback_check(x, 0.9, 1) is None  # the first reading after it starts the window
        # from here the range starts at 0.9 A: over 10 N at the sixth tick, the trip at the fourth over it
        trip = next(k for k in range(1, 40) if mon.feedback_check(x, 0.9 + 0.1 * k, 1) is not None)
        assert trip == 6 + 3, (restart, trip)
