"""The slave in contact under frequent short stalls (the controller run two ticks in three, as a loaded container
does for a while): its DOB goes on estimating over the uneven spans (slave/dob.py), so the force monitor still
trips and the hold after the trip backs off the wall as it does without stalls. The wall is stiffened to 20 kN/m
and brought to +2 mm at 3 s, into the sine's stroke, which trips force at 4.005 s without stalls."""

from __future__ import annotations

import numpy as np

from common.lab.lockstep import simulate
from conftest import scenario

STIFF = ('environment.schedule=[{time_s=3.0, parameter="stiffness_n_per_m", value=20000.0}, '
         '{time_s=3.0, parameter="wall_position_m", value=0.002}]')
TRIP_WITHOUT_STALLS_TICK = 4005


def _stalls(t0_s: float, t1_s: float) -> str:
    """One missed tick in three from t0_s to t1_s."""
    ev, k = [], int(round(t0_s * 1000))
    while k < t1_s * 1000:
        ev.append(f'{{kind="slave_stall", start_s={k / 1000:.3f}, duration_s=0.001}}')
        k += 3
    return "faults.events=[" + ", ".join(ev) + "]"


def test_the_force_monitor_trips_under_frequent_stalls():
    r = simulate(scenario("paper-contact-sine", "run.duration_s=6", STIFF, _stalls(1.0, 5.9)))
    trips = [e for e in r.slave["events"] if e[1] == "trip"]
    assert [e[2] for e in trips] == ["force"], r.slave["events"][:20]
    assert trips[0][0] - TRIP_WITHOUT_STALLS_TICK <= 10  # within 10 ms of the trip without stalls
    assert r.slave["counters"]["torque_offs"] == 0


def test_the_hold_after_a_force_trip_backs_off_the_wall_under_frequent_stalls():
    """The stalls begin right after the trip: the hold presses no harder than without them (below the hold
    force once it has backed off), and the axis stays put when the stalls end (no release of a pent-up push)."""
    r = simulate(scenario("paper-contact-sine", "run.duration_s=7", STIFF, _stalls(4.01, 5.5)))
    s = r.series
    t, f = s["time_s"], s["f_env"]
    hold_force = scenario("paper-contact-sine").safety.hold_force_max_n
    late = (t > 4.3) & (t < 5.5) & np.isfinite(f)
    assert np.nanmax(f[late]) < hold_force, np.nanmax(f[late])
    after = t > 4.0
    assert np.nanmax(np.abs(s["v_slave"][after])) < 0.05
    assert np.nanmin(s["x_slave"][after]) > 0.0  # it backs off the wall, it is not thrown across the travel
    assert r.slave["counters"]["torque_offs"] == 0


def test_the_setpoint_limits_time_counts_the_periods_not_the_samples_run():
    """A forged stream asking for full current (15 A, position 49 mm): the setpoint limits act on every command,
    and the slave trips setpoint_limit after safety.setpoint_limit_time_s, whether it runs every tick or one in
    two (a gap counted as the periods it spans, not as one sample)."""
    # the genuine commands lost meanwhile (from 1.8 s on), so that the forged ones are played, not a conflict
    bomb = ('{kind="link_outage", start_s=1.8, duration_s=2.3, direction="forward"}, '
            '{kind="forged_commands", start_s=2.0, duration_s=2.0, current_a=15.0, position_m=0.049}')
    stalls = ", ".join(f'{{kind="slave_stall", start_s={k / 1000:.3f}, duration_s=0.001}}'
                       for k in range(1000, 4500, 2))
    ticks = {}
    for name, events in (("every tick", bomb), ("one in two", bomb + ", " + stalls)):
        r = simulate(scenario("paper-free-sine", "run.duration_s=5", f"faults.events=[{events}]"))
        trips = [e for e in r.slave["events"] if e[1] == "trip"]
        assert trips and trips[0][2] == "setpoint_limit", (name, r.slave["events"][:12])
        ticks[name] = trips[0][0]
    assert abs(ticks["one in two"] - ticks["every tick"]) <= 2, ticks
