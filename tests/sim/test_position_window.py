"""The braking-curve position monitor (slave/monitor.py ``position``) trips with half the margin to spare, so that
the controlled stop it starts ends inside the hard window instead of in position_hard and a torque off."""

from __future__ import annotations

import numpy as np

from common.lab.lockstep import simulate
from conftest import scenario


def test_a_runaway_near_the_soft_limit_is_stopped_inside_the_window_not_switched_off():
    """The printed SMC form run near the soft limit (50 mm) runs away toward it: the position trip's stop and
    hold keep the axis inside soft limit + margin (51 mm); with the braking curve on the whole margin, the stop's
    lag behind its ramp carried it to 51.01 mm, position_hard switched it off, and it coasted to 51.4 mm."""
    s = scenario("paper-free-sine", 'smc.form="paper"', "run.duration_s=3", "reference.offset_m=0.0445",
                 "plant.initial_position_m=0.0445")
    r = simulate(s)
    assert r.slave["trips"] == {"position": 1} and r.slave["counters"]["torque_offs"] == 0, r.slave["events"][:6]
    x = r.series["x_slave"]
    window = s.safety.soft_max_m + s.safety.position_margin_m
    assert np.nanmax(x) < window - 0.25 * s.safety.position_margin_m, np.nanmax(x)
    assert r.series["mode"][-1] == 2.0  # holding
