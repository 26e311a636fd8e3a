"""After a rest (link loss, watchdog, e-stop) the slave re-joins the master's moving model smoothly."""

import numpy as np

from common.messages import Command
from conftest import scenario
from drives.simulated import slave_motor
from slave.node import REJOIN_DECAYING, REJOIN_NONE, SlaveNode


def _run(rest_at: int, resume_at: int, n: int = 2500):
    s = scenario("paper-free-sine")
    node, drive = SlaveNode(s.run.period_s, s.plant, s.nominal, s.dob, s.smc, s.link, s.safety), slave_motor(s)
    T = s.run.period_s
    xs = []
    for k in range(n):
        t = k * T
        # the master's model: a 5 mm/s ramp (sent 100 ticks late, as the link would)
        if k >= 100 and not (rest_at <= k < resume_at):
            seq = k - 100
            node.receive(k, Command(seq, seq * T, 0.0, 0.005 * seq * T, 0.005, 0.005 * seq * T, 0.005))
        node.sense(drive.read(t).position_m)
        if k == rest_at:
            node.stop()
        drive.write(t, node.control(k))
        xs.append(node.virtual.position_m)
    return np.array(xs), node


def test_rejoin_has_no_jump_and_converges():
    x, node = _run(rest_at=1000, resume_at=1300)
    steps = np.abs(np.diff(x))
    # the model moved 1.5 mm during the 300 ms outage: re-anchoring at once would jump by that much
    assert steps[1300:].max() < 20e-6  # no jump: at most 5 mm/s * T plus the gentle re-join motion
    # 1.2 s after resuming it is back on the model (the command in force plus its held motion)
    c = node._command
    model = c.model_position_m + c.model_velocity_m_per_s * 1e-3
    assert abs(x[-1] - model) < 2e-6
    assert node.rejoin != REJOIN_DECAYING or abs(node.rejoin_offset_m) < 1e-6


def test_no_rest_no_rejoin():
    x, node = _run(rest_at=10**9, resume_at=10**9)
    assert node.rejoin == REJOIN_NONE


def test_the_virtual_slave_is_the_model_plus_the_decaying_offset():
    """While re-joining, x_vir = q_n + e, e stepped as e[k+1] = e + T e' + T^2 e''/2, e'[k+1] = e' + T e'',
    e'' = -2 w e' - w^2 e (the nominal step carries q_n + e forward by T (q'_n + e'); the offset's own
    acceleration is what the re-join step adds, not its velocity a second time), which stays within a few %
    of the continuous e(t) = (e0 + (e0' + w e0) t) exp(-w t)."""
    s = scenario("paper-free-sine")
    node, drive = SlaveNode(s.run.period_s, s.plant, s.nominal, s.dob, s.smc, s.link, s.safety), slave_motor(s)
    T, w, v_m = s.run.period_s, node.rejoin_rad_s, 0.02  # the model moves at 20 mm/s
    node.sense(drive.read(0.0).position_m)
    node.stop()  # rest with the virtual slave at 0, v 0; the model is at 2 mm, moving
    e, de = -(0.002 + v_m * T), -v_m  # the offset taken at the first command played (tick 1)
    e0, de0 = e, de
    exact, cont = [], []
    for k in range(1, 400):
        node.receive(k, Command(k, k * T, 0.0, 0.002 + v_m * k * T, v_m, 0.0, 0.0))
        node.sense(drive.read(k * T).position_m)
        drive.write(k * T, node.control(k))
        a = -2.0 * w * de - w * w * e
        e, de = e + T * de + 0.5 * T * T * a, de + T * a
        q_n = 0.002 + v_m * (k + 1) * T  # control(k) leaves the virtual slave at tick k + 1
        exact.append(node.virtual.position_m - (q_n + e))
        t = k * T
        cont.append(e - (e0 + (de0 + w * e0) * t) * np.exp(-w * t))
    assert np.max(np.abs(exact)) < 1e-12
    assert np.max(np.abs(cont)) < 0.05 * abs(e0)


def _contact_peak(name: str, *overrides: str) -> float:
    from common.lab.lockstep import simulate

    r = simulate(scenario(name, *overrides))
    t = r.series["time_s"]
    return float(np.nanmax(np.asarray(r.series["f_env"])[t >= 4.0]))


def test_a_rejoin_goes_no_further_than_where_it_began_and_the_model():
    """Bilateral, the operator pressing the wall: a 100 ms stall of the slave and one of the device master, each
    followed by a re-join toward a model that moves toward the slave. The offset added on top of the model's motion
    took the slave past both, into the wall: 23.5 N (slave stall) and 45.0 N (master stall, its model run on
    ballistically over the gap as well) against the task's 5.6 N. Now the virtual slave waits where the re-join
    began until the model passes it, and a master not run for longer than the slave's watchdog re-anchors."""
    task = _contact_peak("bilateral-stiff-wall")
    for fault in ("slave_stall", "master_stall"):
        peak = _contact_peak("bilateral-stiff-wall", f"faults.events=[{{kind='{fault}', start_s=4.5, duration_s=0.1}}]")
        assert peak < 1.1 * task, (fault, peak, task)


def test_a_held_commands_reference_is_carried_forward_no_longer_than_the_watchdog():
    """The tracking error's master position is the held command's reference carried forward at its velocity over
    the ticks it is held; with the due tick far ahead of it (a starved real-time run) that carried it metres (a
    40.8 mm tracking error on a run whose positions stayed within 16 mm). At most the watchdog's bridge now."""
    s = scenario("paper-free-sine")
    node, drive = SlaveNode(s.run.period_s, s.plant, s.nominal, s.dob, s.smc, s.link, s.safety), slave_motor(s)
    T = s.run.period_s
    node.receive(100, Command(0, 0.0, 0.0, 0.0, 0.1, 0.002, 0.1))  # the only command: reference 2 mm at 0.1 m/s
    for k in range(100, 600):
        node.sense(drive.read(k * T).position_m)
        drive.write(k * T, node.control(k))
    hold = node.reference_hold_ticks
    assert hold == round(s.safety.command_watchdog_s / T)
    assert node.command_reference_m == 0.002 + 0.1 * hold * T  # not 0.002 + 0.1 * 0.499 s


def test_a_master_stall_re_anchors_exactly_when_the_slave_has_rested():
    """The slave rests once no command came for its watchdog (50 ms); a device master not run that long must
    re-anchor, not run its model on over the gap: the two agree at the boundary (at 50 ms the slave rested and the
    master did not re-anchor before)."""
    from common.lab.lockstep import simulate

    for d, rested in ((0.049, False), (0.050, True), (0.051, True)):
        r = simulate(scenario("bilateral-contact-sine", f"faults.events=[{{kind='master_stall', start_s=4.5, duration_s={d}}}]"))
        assert ("watchdog" in r.slave["counters"]["rests"]) == rested, (d, r.slave["counters"]["rests"])
        assert r.master["counters"]["stall_relinks"] == (1 if rested else 0), d
