"""A drive that fails, as the slave's supervision sees it through the drive's read and write (slave/monitor.py,
slave/supervisor.py): a reading that is not a number, a fault that a reset does not clear. Each ends in torque off,
latched, at once, and tells why; a fault a reset clears (the simulated drive's setpoint watchdog after a stall)
stays a rest."""

from __future__ import annotations

import math

import numpy as np

import pytest

from common.rest_causes import rest_code, rest_text
from conftest import scenario
from drives.simulated import slave_motor
from slave.node import OFF
from slave.supervisor import SlaveSupervisor


def _run(ticks: int, encoder=None, fault=None):
    """The slave's supervision on the simulated drive, no master (it holds where it starts): ``encoder(k, x)``
    gives the reading the supervisor gets (the drive's own by default), ``fault(k, f)`` its fault."""
    s = scenario("paper-contact-sine")
    T = s.run.period_s
    sup, drive = SlaveSupervisor(s), slave_motor(s)
    currents, modes = [], []
    for k in range(ticks):
        fb = drive.read(k * T)
        x = fb.position_m if encoder is None else encoder(k, fb.position_m)
        f = fb.fault if fault is None else fault(k, fb.fault)
        sup.update(k, x, f, True)
        if sup.reset_drive_fault:
            drive.reset_fault()
        drive.write(k * T, sup.current_a, sup.drive_enabled)
        currents.append(sup.current_a)
        modes.append(sup.node.mode)
    return sup, drive, currents, modes


def _events(sup, kinds=("trip", "rest", "torque_off")):
    return [e[:3] for e in sup.summary()["events"] if e[1] in kinds]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_reading_that_is_not_a_number_is_torque_off_at_once(bad):
    sup, _, currents, modes = _run(700, encoder=lambda k, x: bad if k >= 500 else x)
    assert _events(sup) == [[500, "torque_off", "encoder"]]
    assert modes[499] != OFF and all(m == OFF for m in modes[500:]) and all(c == 0.0 for c in currents[500:])
    assert sup.latch.state.fault == "encoder" and sup.latch.blocked
    assert math.isfinite(sup.node.position_encoder_m) and math.isfinite(sup.node.velocity_m_per_s)
    assert "encoder" in rest_text(rest_code("encoder"))


def test_a_fault_a_reset_does_not_clear_is_torque_off_latched_not_a_rest_a_millisecond():
    """Still there after its resets over DRIVE_FAULT_CLEAR_S (a real drive's reset takes a few cycles): torque off,
    latched; before that one rest, not one a tick."""
    from slave.supervisor import DRIVE_FAULT_CLEAR_S

    clear = round(DRIVE_FAULT_CLEAR_S / 1e-3)
    sup, _, currents, modes = _run(2500, fault=lambda k, f: "overcurrent" if k >= 500 else f)
    assert _events(sup) == [[500, "rest", "drive"], [500 + clear, "torque_off", "drive_fault"]]
    assert all(m == OFF for m in modes[500 + clear:]) and all(c == 0.0 for c in currents[500 + clear:])
    c = sup.summary()
    assert c["counters"]["drive_faults"] == 2000 and c["counters"]["drive_faults_persistent"] == 2000 - clear
    assert sup.latch.state.fault == "drive_fault" and len(c["events"]) < 20  # told once, the repeats summarised


def test_a_fault_that_takes_a_few_cycles_to_clear_stays_a_rest():
    """A real drive's reset: the fault still shows for a few periods after the reset edge, then clears."""
    sup, _, _, modes = _run(1500, fault=lambda k, f: "setpoint_timeout" if 500 <= k < 505 else f)
    assert _events(sup) == [[500, "rest", "drive"]] and OFF not in modes


def test_a_fault_a_reset_clears_stays_a_rest():
    """One fault (a stall's setpoint watchdog), cleared by the reset: a rest, no torque off."""
    sup, _, _, modes = _run(1000, fault=lambda k, f: "setpoint_timeout" if k == 500 else f)
    assert _events(sup) == [[500, "rest", "drive"]] and OFF not in modes
    assert sup.summary()["counters"]["drive_faults_persistent"] == 0




def test_an_axis_not_at_the_start_position_is_held_where_it_is_until_a_command_rejoins_it():
    """A real drive's axis 12 mm from [plant].initial_position_m at power-up (the simulated motor started there):
    no current before any command (the virtual slave starts at the first reading, not at the start position),
    then the first commands (at the start position) re-join it through the decaying offset, within the setpoint
    limits, and the axis follows, without a trip."""
    from common.messages import Command, CommandMessage

    s = scenario("paper-contact-sine")
    x0, T = s.plant.initial_position_m, s.run.period_s
    off = x0 - 0.012  # (away from the wall)
    sup, drive = SlaveSupervisor(s), slave_motor(scenario("paper-contact-sine", f"plant.initial_position_m={off}"))
    currents, v_virtual, x_virtual = [], [], []
    for k in range(2500):
        if k >= 200:  # the master's commands, from the start position, after 0.2 s
            n = k - 200
            sup.command(CommandMessage(n, 7, n * T, Command(n, n * T, 0.0, x0, 0.0, x0, 0.0)))
        fb = drive.read(k * T)
        sup.update(k, fb.position_m, fb.fault, True)
        drive.write(k * T, sup.current_a, sup.drive_enabled)
        currents.append(sup.current_a)
        v_virtual.append(sup.node.virtual.velocity_m_per_s)
        x_virtual.append(sup.node.virtual.position_m)
    assert max(abs(c) for c in currents[:200]) < 1e-9, max(abs(c) for c in currents[:200])
    assert all(abs(x - off) < 1e-6 for x in x_virtual[:201])  # held where the axis is, up to the first command
    assert max(abs(v) for v in v_virtual) <= s.safety.setpoint_speed_max_m_per_s + 1e-9
    assert abs(drive.read(2500 * T).position_m - x0) < 0.5e-3  # re-joined the model
    assert _events(sup) == [] and not sup.resting


def test_the_loop_ending_disables_the_drive_first(capsys):
    """slave/process.py: however the loop ends (a tick that raised, a real drive's read failing say; its duration;
    a stop signal) the drive gets current 0 and enable off at once, not left to its own setpoint watchdog; an
    exception is said, and so is a drive that cannot even be disabled."""
    from slave.process import _shut_down

    class Drive:
        def __init__(self, fails=False):
            self.writes, self.fails = [], fails

        def write(self, t, current, enabled):
            if self.fails:
                raise OSError("bus down")
            self.writes.append((t, current, enabled))

    class Station:
        def __init__(self, drive):
            self.drive = drive

        def shut_down(self, t):
            self.drive.write(t, 0.0, False)

    ok = Station(Drive())
    _shut_down(ok, 1.234, OSError("encoder read timed out"))
    assert ok.drive.writes == [(1.234, 0.0, False)]
    assert "the loop ended (OSError: encoder read timed out): drive disabled" in capsys.readouterr().err
    _shut_down(ok, 2.0, KeyboardInterrupt())
    _shut_down(ok, 3.0, None)  # its duration, or a stop signal: disabled all the same, nothing said
    assert ok.drive.writes[1:] == [(2.0, 0.0, False), (3.0, 0.0, False)] and capsys.readouterr().err == ""
    bad = Station(Drive(fails=True))
    _shut_down(bad, 4.0, None)
    assert "disabling the drive failed (OSError: bus down)" in capsys.readouterr().err


def test_the_slave_station_shuts_its_drive_down():
    from slave.station import slave_station

    s = scenario("paper-contact-sine")
    st = slave_station(s, SlaveSupervisor(s), None)
    st.drive.write(0.0, 2.0, True)
    assert st.drive._held == 2.0
    st.shut_down(0.001)
    assert st.drive._held == 0.0  # the current held from now on: none


def _stuck(name: str, at_s: float, *overrides: str, events: str = ""):
    """``name`` with the slave's encoder stuck from ``at_s`` on (an ``encoder_stuck`` fault of the simulator), and
    the fault events ``events`` (TOML inline tables) besides; returns (the scenario, its result, the true axis's
    largest excursion from where it was at ``at_s``)."""
    from common.lab.lockstep import simulate

    fault = f"{{kind='encoder_stuck', start_s={at_s}, duration_s=10.0}}" + (f", {events}" if events else "")
    s = scenario(name, f"faults.events=[{fault}]", *overrides)
    r = simulate(s)
    k0 = round(at_s / s.run.period_s)
    x = r.series["x_slave"][k0:]
    return s, r, float(np.max(np.abs(x - x[0])))


def _off(r) -> list:
    return [e for e in r.slave["events"] if e[1] == "torque_off"]


UNCHECKED = ("safety.encoder_stuck_force_n=1e9", "safety.standstill_hold_s=1e3")  # neither guard


@pytest.mark.parametrize("name", ["paper-free-sine", "paper-contact-sine", "paper-contact-triangle"])
def test_a_stuck_encoder_while_following_is_torque_off_within_a_few_periods(name):
    """Stuck from 3 s on while the slave follows: the SMC winds the force up on the still reading, so
    ``encoder_stuck`` goes torque off within ten periods, and the axis, left free, stays inside the soft limits.
    Without the guards (the plausibility check and the standstill hold) the same fault ends with the real axis
    beyond them: the force trip's stop and hold close their loop on the stuck reading."""
    from slave.node import OFF as OFF_CODE

    s, r, _ = _stuck(name, 3.0)
    off = _off(r)
    assert off and off[0][2] == "encoder_stuck" and 3000 < off[0][0] <= 3010, off
    k = off[0][0]
    assert all(m == OFF_CODE for m in r.series["mode"][k:]) and not r.series["current"][k + 1:].any()
    x = r.series["x_slave"][3000:]
    assert s.safety.soft_min_m < x.min() and x.max() < s.safety.soft_max_m, (x.min(), x.max())
    _, unchecked, excursion = _stuck(name, 3.0, *UNCHECKED)
    assert excursion > 1.0 and "encoder_stuck" not in [e[2] for e in unchecked.slave["events"]], excursion


HOLDS = {  # the slave stopped (a link outage from 2.3 s: the command watchdog's stop, then the hold) or e-stopped
    "stopping": (2.45, "{kind='link_outage', start_s=2.3, duration_s=20.0, direction='both'}"),
    "holding": (2.6, "{kind='link_outage', start_s=2.3, duration_s=20.0, direction='both'}"),
    "e-stopped early": (0.7, "{kind='estop', start_s=0.5, duration_s=0.0, station='viz'}"),
    "e-stopped": (1.2, "{kind='estop', start_s=0.5, duration_s=0.0, station='viz'}"),
}


@pytest.mark.parametrize("case", sorted(HOLDS))
def test_a_stuck_encoder_in_a_stop_or_a_hold_winds_no_force_on(case):
    """Stuck while the slave stops or holds: the force changes too slowly for the plausibility check (the DOB's
    integral action on a residual error of a few counts), so the standstill hold keeps the DOB's estimate where
    it was at the last count: the axis stays where it is. Without the hold, some of these ran away by metres."""
    at_s, events = HOLDS[case]
    _, r, excursion = _stuck("paper-free-sine", at_s, events=events)
    assert excursion < 0.1e-3 and _off(r) == [], (excursion, _off(r))


def test_without_the_standstill_hold_a_stuck_encoder_in_a_hold_runs_away():
    """The hazard the hold removes (the case above, the guard off)."""
    at_s, events = HOLDS["e-stopped"]
    _, _, excursion = _stuck("paper-free-sine", at_s, "safety.standstill_hold_s=1e3", events=events)
    assert excursion > 1.0, excursion


def test_a_stuck_encoder_is_caught_through_frequent_stalls():
    """1 ms stalls every 4 ms (the drive holds its current over each): the window goes on through them."""
    stalls = ", ".join(f"{{kind='slave_stall', start_s={2.9 + 0.004 * i:.3f}, duration_s=0.001}}" for i in range(300))
    _, r, _ = _stuck("paper-contact-sine", 3.0, events=stalls)
    off = _off(r)
    assert off and off[0][2] == "encoder_stuck" and off[0][0] <= 3015, off


@pytest.mark.parametrize("overrides", [("plant.encoder_resolution_m=1e-5",), ("plant.coulomb_n=4.0",)])
@pytest.mark.parametrize("name", ["paper-free-sine", "paper-contact-sine", "paper-contact-triangle"])
def test_a_coarse_encoder_or_a_stiff_friction_is_no_stuck_encoder(name, overrides):
    """A 10 um encoder (the controller chatters within a count) and a stage with 4 N of Coulomb friction (the
    force swings through 8 N at a reversal without a count) stay below the bound."""
    from common.lab.lockstep import simulate

    s = scenario(name, *overrides)
    r = simulate(s)
    assert _off(r) == [] and r.slave["feedback"]["still_force_peak_n"] < 0.9 * s.safety.encoder_stuck_force_n


def test_an_axis_the_encoder_follows_never_comes_near_the_bound():
    """On every built-in, the largest force range that stood without a count for the time is under half the bound."""
    from common.lab.lockstep import simulate
    from common.scenarios import builtin_names

    for name in builtin_names():
        s = scenario(name)
        peak = simulate(s).slave["feedback"]["still_force_peak_n"]
        assert peak < 0.5 * s.safety.encoder_stuck_force_n, (name, peak)
