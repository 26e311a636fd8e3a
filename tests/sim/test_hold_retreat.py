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
    held = s["mode"] == HOLD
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
