"""The slave's supervision events and the master device's torque off, as warnings: each one's time is the
series' own, else its tick times the period, else its tick (never a period assumed)."""

from __future__ import annotations

import numpy as np
import pytest

from common.lab.supervision_warnings import device_warnings, supervision_events, supervision_warnings

SUPERVISOR = {"events": [[2400, "trip", "force"], [2400, "torque_off", "force"], [3100, "trip", "force"]]}
SCENARIO = {"safety": {"force_limit_n": 50.0}, "drive": {"setpoint_watchdog_s": 0.02}}
MASTER = {"bilateral": {"device_faults": 1, "device_fault_ticks": [[3080, 80]]}}


def _series(period_s: float) -> dict:
    k = np.arange(0.0, 4000.0)
    return {"tick": k, "time_s": k * period_s, "dob_estimate": np.full(k.size, -61.0)}


def test_times_from_the_series_then_the_period_then_the_tick():
    assert [e.t_s for e in supervision_events(SUPERVISOR, SCENARIO, _series(2e-3), None)] == [4.8, 6.2]
    no_time = {"tick": np.arange(0.0, 4000.0)}
    assert [e.t_s for e in supervision_events(SUPERVISOR, SCENARIO, no_time, 5e-4)] == [1.2, 1.55]
    unknown = supervision_events(SUPERVISOR, SCENARIO, None, None)
    assert [(e.t_s, e.tick) for e in unknown] == [(None, 2400), (None, 3100)]
    (text, cause), = supervision_warnings(SUPERVISOR, SCENARIO, None, None)
    assert cause == "slave.trip.force"
    assert "2 times, first at tick 2400:" in text and "safety.force_limit_n = 50" in text


def test_the_force_value_and_the_limit_are_named():
    (text, _), = supervision_warnings(SUPERVISOR, SCENARIO, _series(1e-3), 1e-3)
    assert "2 times, first at 2.400 s:" in text and "|DOB force estimate| 61 N" in text


def test_a_device_torque_off_without_a_period_is_given_in_ticks():
    (text, cause), = device_warnings(MASTER, SCENARIO, None, None)
    assert cause == "master.torque_off.drive"
    assert " at tick 3080" in text and "not run for 80 ticks" in text and "setpoint_watchdog_s = 0.02 s" in text
    (text, _), = device_warnings(MASTER, SCENARIO, None, 1e-3)
    assert " at 3.080 s" in text and "not run for 80 ms" in text


ESTOP_KEPT = {"events": [[4000, "engage", "master"], [4000, "rest", "estop"], [5000, "release", "master"]]}
ESTOP_ARMED = {"events": ESTOP_KEPT["events"] + [[6000, "arm", "master"], [6100, "resume", ""]]}


def test_an_estop_rest_the_run_never_left_ends_the_window_and_says_how_to_resume():
    (text, cause), = supervision_warnings(ESTOP_KEPT, SCENARIO, None, 1e-3)
    assert cause == "slave.rest.estop"
    assert "rested on estop at 4.000 s" in text and "the metrics window ends at the last command it played" in text
    assert text.endswith("To resume: release the e-stop (teleop estop --release), then arm the slave (teleop arm)")
    assert "Change" not in text


def test_an_estop_rest_left_after_an_arm_says_the_window_goes_on():
    (text, cause), = supervision_warnings(ESTOP_ARMED, SCENARIO, None, 1e-3)
    assert cause == "slave.rest.estop"
    assert text.endswith("it resumed following commands at 6.100 s, after teleop arm at 6.000 s, so the metrics "
                         "window goes on to the last command played")
    assert "window ends" not in text and "Change" not in text
    ev, = supervision_events(ESTOP_ARMED, SCENARIO, None, 1e-3)
    assert (ev.resumed.tick, ev.resumed.arm_tick) == (6100, 6000)


def test_repeated_rests_are_judged_by_the_last_one():
    """Watchdog rests resume on the next command played (no arm); the window ends only where the last is not left."""
    left = {"events": [[2000, "rest", "watchdog"], [2060, "resume", ""], [3000, "rest", "watchdog"],
                       [3040, "resume", ""]]}
    (text, _), = supervision_warnings(left, SCENARIO, None, 1e-3)
    assert "2 times, first at 2.000 s:" in text
    assert "after the last one it resumed following commands at 3.040 s, so the metrics window goes on" in text
    assert "after teleop arm" not in text and text.endswith("Change safety.command_watchdog_s, or a link with fewer "
                                                            "losses and a steadier delay")
    kept = {"events": left["events"][:3]}
    (text, _), = supervision_warnings(kept, SCENARIO, None, 1e-3)
    assert "it did not resume after the last (at 3.000 s): the metrics window ends at the last command it played" in text


def test_a_limit_in_another_unit_than_the_value_is_given_in_both():
    """The speed is printed in mm/s, its limit is in m/s: the limit reads in both (not '490.8 mm/s, limit ...
    = 0.3')."""
    k = np.arange(0.0, 2000.0)
    series = {"tick": k, "time_s": k * 1e-3, "v_slave": np.full(k.size, -0.4908)}
    (text, _), = supervision_warnings({"events": [[1500, "trip", "speed"]]},
                                      {"safety": {"speed_limit_m_per_s": 0.3}}, series, 1e-3)
    assert "|slave velocity| 490.8 mm/s, limit safety.speed_limit_m_per_s = 0.3 (300 mm/s)" in text, text
    (text, _), = supervision_warnings(SUPERVISOR, SCENARIO, _series(1e-3), 1e-3)
    assert "limit safety.force_limit_n = 50;" in text  # the same unit: once


def test_the_speed_a_trip_names_is_the_encoders_the_one_the_monitor_judged():
    """The monitor trips on the encoder's backward difference (slave/monitor.py), not on the simulator's true
    velocity: the warning gives that one (here 310 mm/s measured where the truth says 290)."""
    k = np.arange(0.0, 2000.0)
    x = np.where(k < 1500, 0.0, 0.31e-3 * (k - 1499))
    series = {"tick": k, "time_s": k * 1e-3, "v_slave": np.full(k.size, 0.29), "x_encoder": x}
    (text, _), = supervision_warnings({"events": [[1500, "trip", "speed"]]},
                                      {"safety": {"speed_limit_m_per_s": 0.3}}, series, 1e-3)
    assert "|slave velocity| 310 mm/s" in text, text


def test_a_recordings_rows_give_the_slaves_rests_trips_resumes_and_arms():
    """A recording has no slave summary: the events come from its rows' rest_cause and latch."""
    from common.lab.supervision_warnings import events_from_rows, supervision_warnings
    from common.rest_causes import rest_code

    n = 60
    tick = np.arange(1000, 1000 + n, dtype=np.float64)
    cause = np.zeros(n)
    latch = np.zeros(n)
    cause[10:20], latch[10:15], latch[15:20] = rest_code("estop"), 1, 2  # e-stop, released, re-armed at 20
    cause[30:40], latch[30:40] = rest_code("force"), 2  # a force trip, armed at 40
    cause[50:] = rest_code("position_hard")  # torque off to the end
    ev = events_from_rows({"tick": tick, "rest_cause": cause, "latch": latch})
    assert ev == [[1010, "rest", "estop"], [1020, "arm", ""], [1020, "resume", ""], [1030, "trip", "force"],
                  [1040, "arm", ""], [1040, "resume", ""], [1050, "torque_off", "position_hard"]], ev
    texts = " | ".join(t for t, _ in supervision_warnings({"events": ev}, None, {"tick": tick}, 1e-3))
    assert "force" in texts and "position_hard" in texts and "estop" in texts, texts
    assert events_from_rows({"tick": tick}) == []  # rows without the column: nothing rebuilt


def test_a_recordings_last_link_rest_after_the_master_stopped_is_the_runs_end(tmp_path):
    """A compose run stopped master first: the slave rests on link just after the master's last row. That is the
    run's end, not a lost link; a link rest while the master's rows go on is one."""
    from common.lab.runs import _without_the_masters_end

    ev = [[1010, "rest", "estop"], [1020, "resume", ""], [57676, "rest", "link"]]
    master = {"tick": np.arange(0, 57600, dtype=np.float64)}
    assert _without_the_masters_end(ev, master, 0, 1e-3) == ev[:2]
    master = {"tick": np.arange(0, 60000, dtype=np.float64)}  # the master ran on: the link was lost
    assert _without_the_masters_end(ev, master, 0, 1e-3) == ev
    assert _without_the_masters_end(ev, None, 0, 1e-3) == ev


def test_a_position_trip_names_the_stopping_position_it_judged():
    """The position trip is on where a stop from here would end, x + v|v| / (2 a_stop), not on x itself: the
    warning printed x, a value inside the limit it said was crossed (9.5 mm against safety.soft_max_m = 10 mm)."""
    k = np.arange(0.0, 100.0)
    x = 0.0095 - 0.2e-3 * (50 - k)  # 0.2 m/s, at 9.5 mm on tick 50
    series = {"tick": k, "time_s": k * 1e-3, "x_encoder": x}
    sup = {"events": [[50, "trip", "position"]]}
    scen = {"safety": {"soft_min_m": -0.01, "soft_max_m": 0.01, "position_margin_m": 0.001,
                       "stop_deceleration_m_per_s2": 5.0}}
    (e,) = supervision_events(sup, scen, series, 1e-3)
    assert e.value == pytest.approx(13.5, abs=1e-6)  # mm: 9.5 + 0.2^2 / 10 m
    (text, _), = supervision_warnings(sup, scen, series, 1e-3)
    assert "stopping position" in text and "13.5 mm" in text and "safety.soft_max_m = 0.01" in text
