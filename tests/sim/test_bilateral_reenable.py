"""The force rendered when the device is switched back on with the hand's device past the rendered wall (the
renderer's R0 rule after a tick not applied, master/feedback.py): an e-stop in contact during which the hand carries
the switched-off device 3 mm into the wall, then an arm; and a device master stalled past its drive's setpoint
watchdog while entering contact. Before, the whole spring force came back in one tick (15.4 N on the contact sine,
62.3 N on the stiff wall), the port handed the operator up to 39 mJ, and the passivity damping then dragged the
hand in free space; now the wall is met where the device is: no step, the port stays passive."""

from __future__ import annotations

import numpy as np
import pytest

from common.lab.lockstep import simulate
from conftest import scenario

ESTOP = ("faults.events=[{kind='estop', start_s=4.40, duration_s=0.25, station='master'}, "
         "{kind='arm', start_s=4.70, station='master'}]")
STALL = "faults.events=[{kind='master_stall', start_s=4.45, duration_s=0.1}]"  # past the 50 ms watchdog
STEP_N = 1.5  # the largest change of the rendered force from one tick to the next without a fault: 0.75 N


@pytest.mark.parametrize("name", ["bilateral-contact-sine", "bilateral-stiff-wall"])
@pytest.mark.parametrize("fault", [ESTOP, STALL], ids=["estop-then-arm", "device-master-stall"])
def test_switching_the_device_back_on_past_the_wall_steps_no_force_and_stays_passive(name, fault):
    s = scenario(name, fault)
    r = simulate(s)
    o = r.series
    f = np.asarray(o["f_rendered"])
    steps = np.abs(np.diff(f))
    assert np.nanmax(steps) < STEP_N, np.nanmax(steps)
    assert r.bilateral.port_energy_min_j >= -1e-5, r.bilateral.port_energy_min_j
    if fault == ESTOP:
        j = np.searchsorted(o["time_s"], 4.69)
        assert o["x_device"][j] > s.environment.wall_position_m + 2e-3  # the hand had carried it past the wall
        assert r.slave["counters"]["torque_offs"] == 0


@pytest.mark.parametrize("name", ["bilateral-contact-sine", "bilateral-stiff-wall"])
def test_an_arm_with_the_device_left_inside_the_wall_does_not_carry_the_slave_into_it(name):
    """The same e-stop, the hand carrying the switched-off device 3 mm into the wall, then the arm: the re-join
    used to catch up with the device and take the slave after it into its environment (f_env 15.0 N on the contact
    sine, 56.9 N on the stiff wall, where contact is 3-8 N); now it waits at the wall the slave reported until the
    hand brings the device out, and then follows it as before."""
    s = scenario(name, ESTOP)
    r = simulate(s)
    o = r.series
    t, f_env = o["time_s"], np.asarray(o["f_env"])
    rejoin = (t >= 4.70) & (t < 5.5)
    assert o["x_device"][np.searchsorted(t, 4.71)] > s.environment.wall_position_m + 2e-3
    assert np.nanmax(f_env[rejoin]) < 2.0, np.nanmax(f_env[rejoin])
    assert r.master["bilateral"]["rejoin_held_ticks"] > 0
    after = t > 5.5  # the device came out: the device is the reference again, and the task's contact returns
    assert np.nanmax(np.abs(o["x_device"][after] - o["x_master"][after])) < 1e-6
    assert np.nanmax(f_env[after]) > 2.0


def test_direct_mode_renders_no_stale_force_once_the_backward_link_is_lost():
    """Direct force reflection, the backward link lost for 0.8 s while the slave presses the wall: the master stays
    linked (the peers' liveliness), and the last force estimate was held the whole time (8.7 N while the slave had
    left the wall), pushing the device away; now nothing is rendered once no state has come for
    feedback.direct_timeout_s."""
    s = scenario("bilateral-contact-sine", "feedback.mode='direct'",
                 "faults.events=[{kind='link_outage', direction='backward', start_s=4.65, duration_s=0.8}]")
    o = simulate(s).series
    t = o["time_s"]
    before = (t > 4.7) & (t < 4.76)  # the states sent before the outage, arriving a backward delay later
    assert np.nanmax(o["f_rendered"][before]) > 5.0  # it was rendering the contact when the link went
    stale = (t > 4.65 + 0.1 + s.feedback.direct_timeout_s + 0.01) & (t < 5.45)  # last state in, then the timeout
    assert np.nanmax(np.abs(o["f_rendered"][stale])) == 0.0, np.nanmax(np.abs(o["f_rendered"][stale]))
    back = t > 5.6
    assert np.nanmax(np.abs(o["f_rendered"][back])) > 0.1  # states again: it renders again (0 while stale)
