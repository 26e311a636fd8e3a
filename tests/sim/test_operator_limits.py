"""A person's target near the slave's soft limits, and a device master re-joining a slave its hand has left: the
master never asks the slave for what it refuses (a position beyond its soft limits, a setpoint at its speed
limit), so neither ends in a latched setpoint_limit trip.

- A drag at the filter's top speed to the pad's edge, then still there (the page's 50 ms heartbeat): the pointer's
  speed carried the target 3.7 mm past the soft limit (master/operator_input.py added it to the braking curve) and
  the slave tripped; the target now stays console.limit_margin_m inside the limits, as the master's model does.
- A bilateral run (master.kind = "device"): an e-stop, during which the hand carries the switched-off device
  58 mm away from the resting slave, then an arm: the master's model, anchored on the slave, was pulled by the
  device's step (0.43 m/s), the slave ran at its setpoint limit and tripped; the reference now catches up with
  the device at the console's bounds (master/device_reference.py)."""

from __future__ import annotations

import numpy as np

from common.lab.lockstep import simulate
from master.operator_trace import samples_by_tick
from conftest import scenario


def _drag_to_the_edge(edge_m: float) -> list[tuple]:
    """(tick, n, epoch, browser ms, target m, drained ms): 0.15 m/s to ``edge_m``, a pointer event every 8 ms, then
    the heartbeat repeating the edge."""
    rows, n, k, u, t0 = [], 0, 200, 0.0, 1.7e12
    while u < edge_m:
        u = min(edge_m, 0.15 * (k - 200) * 1e-3)
        rows.append((k, n, 7, t0 + k, u, t0 + k))
        n, k = n + 1, k + 8
    for hb in range(k - 8 + 50, 3000, 50):
        rows.append((hb, n, 7, t0 + hb, edge_m, t0 + hb))
        n += 1
    return rows


def test_a_drag_to_the_pads_edge_stops_inside_the_soft_limit():
    s = scenario("paper-free-sine", "run.duration_s=3")
    r = simulate(s, samples_by_tick(_drag_to_the_edge(s.safety.soft_max_m)))
    o = r.series
    hi = s.safety.soft_max_m - s.console.limit_margin_m
    assert np.nanmax(o["target"]) <= hi + 1e-12, np.nanmax(o["target"])
    assert np.nanmax(o["target"]) > hi - 1e-6  # it does reach the edge of its range
    assert np.nanmax(o["x_model"]) < s.safety.soft_max_m
    assert not [e for e in r.slave["events"] if e[1] in ("trip", "torque_off")], r.slave["events"][:8]
    assert r.slave["counters"]["soft_limit"] == 0


def test_an_arm_after_the_hand_carried_the_device_away_rejoins_within_the_bounds():
    s = scenario("bilateral-contact-sine", "environment.enabled=false", "operator.approach=false", "run.duration_s=5",
                 "reference.offset_m=0.0", "reference.amplitudes_m=[0.03, 0.0]",
                 "faults.events=[{kind='estop', start_s=1.5, duration_s=0.9, station='master'}, "
                 "{kind='arm', start_s=2.5, station='master'}]")
    r = simulate(s)
    o = r.series
    t = o["time_s"]
    at_arm = np.searchsorted(t, 2.5)
    assert abs(o["x_device"][at_arm] - o["x_slave"][at_arm]) > 0.05  # the hand took the device 58 mm away
    after = t > 2.5
    v_max = s.console.max_speed_m_per_s
    assert np.nanmax(np.abs(o["v_model"][after])) <= v_max + 0.01, np.nanmax(np.abs(o["v_model"][after]))
    assert np.nanmax(np.abs(o["v_slave"][after])) <= v_max + 0.01
    assert not [e for e in r.slave["events"] if e[1] in ("trip", "torque_off")], r.slave["events"][:8]
    caught = t > 3.5  # caught up: the model is where the device is
    assert np.nanmax(np.abs(o["x_model"][caught] - o["x_device"][caught])) < 1e-3
