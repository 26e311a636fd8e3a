"""A held slave pushed harder than ``safety.hold_force_max_n`` backs away from the push (slave/node.py), and the
supervisor tells it: one ``hold_retreat`` event each time the setpoint has backed away by another
HOLD_RETREAT_STEP_M since the hold began, counted per hold (slave/supervisor.py). A hold nobody pushes tells
nothing. The wall is stiffened to 20 kN/m and brought to +2 mm at 3 s, into the sine's stroke."""

from __future__ import annotations

import numpy as np

from common.lab.lockstep import simulate
from conftest import scenario
from slave.supervisor import HOLD_RETREAT_STEP_M

STIFF = ('environment.schedule=[{time_s=3.0, parameter="stiffness_n_per_m", value=20000.0}, '
         '{time_s=3.0, parameter="wall_position_m", value=0.002}]')
HOLD = 2.0  # the mode column's code of a hold (slave/node.py MODE_NAMES)


def _retreats(r) -> list:
    return [e for e in r.slave["events"] if e[1] == "hold_retreat"]


def _check_told(r) -> None:
    """Each event's tick: the hold's setpoint as far from where that hold began as the event says, in steps.
    A row's x_virtual is the setpoint at the tick's start (the station records it before the update), its mode
    the one after: the setpoint a tick leaves is the next row's."""
    s = r.series
    ticks = np.round(s["time_s"] / 1e-3).astype(int)
    told = _retreats(r)
    assert told, r.slave["events"]
    mode = np.asarray(s["mode"], dtype=float).copy()
    for i in np.flatnonzero(np.isnan(mode)):  # a tick the slave did not run (a stall): the mode it was in goes on
        mode[i] = mode[i - 1]
    held = mode == HOLD
    begun = np.flatnonzero(held & ~np.r_[False, held[:-1]])  # the first tick of each hold
    x_after = s["x_virtual"][1:]  # the setpoint each tick left
    for i, (tick, _kind, detail) in enumerate(told):
        j = int(np.flatnonzero(ticks == tick)[0])
        origin = x_after[begun[begun <= j][-1]]
        d = abs(x_after[j] - origin)
        assert float(detail.split(" mm")[0]) == round(1e3 * d, 1)
        assert d >= (i + 1) * HOLD_RETREAT_STEP_M  # another step each time (one hold here)
        assert abs(x_after[j - 1] - origin) < (i + 1) * HOLD_RETREAT_STEP_M  # told on the tick it crossed
    c = r.slave["counters"]
    assert c["hold_retreats"] == 1
    assert len(told) == int(c["hold_retreat_max_m"] / HOLD_RETREAT_STEP_M)


def test_the_hold_after_a_force_trip_tells_how_far_it_backed_off_the_wall():
    r = simulate(scenario("paper-contact-sine", "run.duration_s=6", STIFF))
    assert [e[2] for e in r.slave["events"] if e[1] == "trip"] == ["force"]
    _check_told(r)
    assert r.slave["counters"]["hold_retreat_max_m"] > 2 * HOLD_RETREAT_STEP_M


def test_an_estop_pressing_the_wall_tells_the_hold_giving_way():
    """E-stopped while it presses the wall (before the force trip): the stop and hold press on, above the hold
    force, so the hold backs away, and each step of it is an event after the engage."""
    r = simulate(scenario("paper-contact-sine", "run.duration_s=6", STIFF,
                          'faults.events=[{kind="estop", start_s=3.95, duration_s=0}]'))
    kinds = [e[1] for e in r.slave["events"]]
    assert "engage" in kinds and "trip" not in kinds, r.slave["events"]
    assert kinds.index("engage") < kinds.index("hold_retreat")
    _check_told(r)


def test_a_hold_nobody_pushes_tells_nothing():
    r = simulate(scenario("paper-free-sine", "run.duration_s=5",
                          'faults.events=[{kind="estop", start_s=2.0, duration_s=0}]'))
    assert "engage" in [e[1] for e in r.slave["events"]]
    assert _retreats(r) == [] and r.slave["counters"]["hold_retreats"] == 0
    assert r.slave["counters"]["hold_retreat_max_m"] < 0.01 * HOLD_RETREAT_STEP_M


def test_a_stall_while_the_hold_backs_away_moves_it_no_faster_than_the_retreat_speed():
    """The slave not run for 39 ms (below the drive's setpoint watchdog) from the second tick of its hold, while
    the hold's setpoint speeds up to back away from the wall (it reaches the retreat speed on the third): the setpoint is brought over the gap period by period, so it backs away at most at
    hold_retreat_speed_m_per_s over the gap, and in all no farther than that speed over the gap adds to the
    retreat without the stall (taken over the gap at the acceleration of its first period, the setpoint ran past
    that speed by far)."""
    base = scenario("paper-contact-sine", "run.duration_s=6", STIFF)
    stalled = simulate(scenario("paper-contact-sine", "run.duration_s=6", STIFF,
                                'faults.events=[{kind="slave_stall", start_s=4.007, duration_s=0.039}]'))
    s = stalled.series
    missed = np.flatnonzero(~(s["slave_ran"] == 1.0))  # the rows of the ticks the slave did not run (NaN)
    gap, resumed = int(missed[0]) - 1, int(missed[-1]) + 1  # the last row run before the stall, the first after
    n = resumed - gap
    assert missed.size == 39 and s["mode"][gap] == HOLD, (missed.size, s["mode"][gap])
    v_r = base.safety.hold_retreat_speed_m_per_s
    # the setpoint the tick after the stall left (the next row's), against the one the tick before it left (the
    # stalled rows hold NaN: the first row after them is at its start)
    moved = abs(s["x_virtual"][resumed + 1] - s["x_virtual"][resumed])
    assert moved <= v_r * n * 1e-3 + 1e-9, (moved, v_r * n * 1e-3)
    free = simulate(base).slave["counters"]["hold_retreat_max_m"]
    # at most what the gap could add at the retreat speed (the estimate, held over the gap, keeps it backing away)
    assert abs(stalled.slave["counters"]["hold_retreat_max_m"] - free) <= v_r * n * 1e-3, \
        (stalled.slave["counters"]["hold_retreat_max_m"], free)
    _check_told(stalled)


def test_a_hold_begun_outside_the_soft_limits_is_not_a_retreat():
    """Armed again where a torque off left the axis, between a soft limit and its margin: the hold's setpoint is
    brought inside the limits on its first tick, which is no retreat from a push."""
    from slave.node import SlaveNode

    sc = scenario("paper-free-sine", "safety.position_margin_m=0.003")
    node = SlaveNode(1e-3, sc.plant, sc.nominal, sc.dob, sc.smc, sc.link, sc.safety)
    x = sc.safety.soft_max_m + 0.0025
    node.sense(x, 1)
    node.hold()
    for k in range(5):
        node.sense(x, 1)
        node.control(k)
    assert node.hold_origin_m == sc.safety.soft_max_m and node.hold_retreat_m < 1e-9, node.hold_retreat_m
