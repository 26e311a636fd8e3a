"""A drive that fails, as the slave's supervision sees it through the drive's read and write (slave/monitor.py,
slave/supervisor.py): a reading that is not a number, a fault that a reset does not clear. Each ends in torque off,
latched, at once, and tells why; a fault a reset clears (the simulated drive's setpoint watchdog after a stall)
stays a rest."""

from __future__ import annotations

import math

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
    sup, _, currents, modes = _run(2500, fault=lambda k, f: "overcurrent" if k >= 500 else f)
    assert _events(sup) == [[500, "rest", "drive"], [501, "torque_off", "drive_fault"]]
    assert all(m == OFF for m in modes[501:]) and all(c == 0.0 for c in currents[501:])
    c = sup.summary()
    assert c["counters"]["drive_faults"] == 2000 and c["counters"]["drive_faults_persistent"] == 2000 - 1
    assert sup.latch.state.fault == "drive_fault" and len(c["events"]) < 20  # told once, the repeats summarised


def test_a_fault_a_reset_clears_stays_a_rest():
    """One fault (a stall's setpoint watchdog), cleared by the reset: a rest, no torque off."""
    sup, _, _, modes = _run(1000, fault=lambda k, f: "setpoint_timeout" if k == 500 else f)
    assert _events(sup) == [[500, "rest", "drive"]] and OFF not in modes
    assert sup.summary()["counters"]["drive_faults_persistent"] == 0

