"""The stations (master/station.py, slave/station.py): one per role, stepped by the simulator, the processes and
the calibration alike; their rows named; the calibration a run on a drive, not through the simulator."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.lab.calibration import calibration_scenario, free_motion_run
from common.latch_requests import LatchKind, LatchRequest
from common.messages import SlaveState, StateMessage
from common.lab.lockstep import simulate
from common.params import apply_overrides
from common.scenarios import load_scenario
from common.sim_columns import BILATERAL_COLUMNS, COLUMNS, MASTER_RECORDED, SLAVE_RECORDED
from drives.simulated import slave_motor
from master.station import BILATERAL_ROW as MASTER_BILATERAL_ROW, ROW as MASTER_ROW, MasterInputs, MasterStation
from master.supervisor import MasterSupervisor
from slave.station import BILATERAL_ROW as SLAVE_BILATERAL_ROW, ROW as SLAVE_ROW, SlaveInputs, SlaveStation
from slave.supervisor import SlaveSupervisor

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("side", ["slave", "device"])
def test_free_motion_run_on_the_drive_gives_the_simulators_series_to_the_bit(side):
    s0 = load_scenario("bilateral-contact-sine")
    plant = s0.plant if side == "slave" else s0.master.device
    for payload in (0.0, s0.calibration.payload_kg):
        s = calibration_scenario(plant, s0.calibration, s0.run.period_s, payload)
        x_enc, current = free_motion_run(s, slave_motor(s))
        r = simulate(s)
        assert len(x_enc) == s.run.ticks > 1000
        assert np.array_equal(np.array(x_enc), r.series["x_encoder"])
        assert np.array_equal(np.array(current), r.series["current"])
        assert np.ptp(current) > 0.1  # the run moved the motor


def test_the_processes_and_the_calibration_do_not_import_the_simulator():
    code = ("import sys\n"
            "import master.process, slave.process\n"
            "from common.lab.calibration import device_force_model, slave_force_model\n"
            "from common.scenarios import load_scenario\n"
            "from common.params import apply_overrides\n"
            "s = apply_overrides(load_scenario('bilateral-contact-sine'), ['calibration.duration_s=1.0'])\n"
            "assert slave_force_model(s).mass_kg > 0 and device_force_model(s).mass_kg > 0\n"
            "bad = sorted(m for m in sys.modules if m in ('common.lab.lockstep', 'common.fault_schedule'))\n"
            "print('imported:', bad)\n"
            "sys.exit(1 if bad else 0)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize("name", ["paper-contact-sine", "bilateral-contact-sine"])
def test_station_rows_are_their_columns_and_the_simulator_records_them(name):
    s = apply_overrides(load_scenario(name), ["run.duration_s=0.2", "run.metrics_start_s=0"])
    bil = s.bilateral
    sup = SlaveSupervisor(s)
    drive = slave_motor(s)
    if bil:
        from common.lab.calibration import device_force_model, slave_force_model
        from master.haptic import device_drive

        device, operator = device_drive(s)
        master = MasterStation(s, MasterSupervisor(s), device, device, operator, device_force_model(s))
        slave = SlaveStation(s, sup, drive, drive, slave_force_model(s))
    else:
        master = MasterStation(s, MasterSupervisor(s))
        slave = SlaveStation(s, sup, drive, drive)
    assert master.columns() == MASTER_ROW + (MASTER_BILATERAL_ROW if bil else ())
    assert slave.columns() == SLAVE_ROW + (SLAVE_BILATERAL_ROW if bil else ())
    msg, mrow = master.tick(0, MasterInputs([], [], [], True))
    out, srow = slave.tick(0, SlaveInputs([msg], [], True))
    assert len(mrow) == len(master.columns()) and len(srow) == len(slave.columns())
    assert all(type(v) is float for v in mrow + srow)
    sim_cols = set(COLUMNS) | (set(BILATERAL_COLUMNS) if bil else set())
    for recorded, row in ((MASTER_RECORDED, master.columns()), (SLAVE_RECORDED, slave.columns())):
        names = [recorded[c] for c in row if c in recorded]
        assert len(names) == len(set(names)) and set(names) <= sim_cols
    # every column of the simulator but its own (time, which process ran) comes from a station's row
    from_rows = {recorded[c] for recorded, row in ((MASTER_RECORDED, master.columns()), (SLAVE_RECORDED, slave.columns()))
                 for c in row if c in recorded}
    assert sim_cols - from_rows == {"time_s", "master_ran", "slave_ran"}
    assert out.state.seq == 0 and out.mode == sup.node.mode
    # the state the master plays: its position in the master's row (the console's "slave as it reaches the master")
    i_played = MASTER_ROW.index("x_slave_played")
    for k in range(1, 400):
        st = out.state  # moved off the anchor by 0.5 mm: the column holds the state's position, not the anchor's
        moved = SlaveState(st.seq, st.send_time_s, st.command_seq, st.position_m + 5e-4, st.velocity_m_per_s)
        sent = [StateMessage(0, 1, 0.0, out.mode, 0, moved)] if k == 1 else []
        msg, mrow = master.tick(k, MasterInputs(sent, [], [], True))
        if master.supervisor.slave_latch >= 0:
            break
    assert master.supervisor.slave_latch >= 0, "the master never played the slave's state"
    assert mrow[i_played] == moved.position_m


def test_a_latch_request_in_the_inputs_reaches_both_supervisors():
    s = apply_overrides(load_scenario("paper-contact-sine"), ["run.duration_s=0.2", "run.metrics_start_s=0"])
    master = MasterStation(s, MasterSupervisor(s))
    sup = SlaveSupervisor(s)
    drive = slave_motor(s)
    slave = SlaveStation(s, sup, drive, drive)
    i_estop = SlaveStation.columns(slave).index("estop")
    msg, _ = master.tick(0, MasterInputs([], [], [], True))
    assert msg is not None
    _, srow = slave.tick(0, SlaveInputs([msg], [], True))
    assert srow[i_estop] == 0.0
    engage = [LatchRequest(LatchKind.ENGAGE, "viz")]
    msg, mrow = master.tick(1, MasterInputs([], [], engage, True))
    assert msg is None and mrow[MASTER_ROW.index("estop")] == 1.0 and mrow[MASTER_ROW.index("linked")] == 0.0
    _, srow = slave.tick(1, SlaveInputs([], engage, True))
    assert srow[i_estop] == 1.0 and sup.resting


def test_latch_kinds_parse_their_wire_names_only():
    assert [LatchKind.parse(n) for n in ("engage", "release", "arm")] == list(LatchKind)
    assert all(LatchKind.parse(k.label) is k for k in LatchKind)
    with pytest.raises(ValueError, match="'disarm'"):
        LatchKind.parse("disarm")


CONTROL_CALLS = {"update", "control", "sense", "read", "write", "reset_fault", "step", "state", "command", "model",
                 "engage", "release", "arm", "receive", "hold", "torque_off"}
CONTROL_ATTRIBUTES = {"node", "haptic", "renderer", "sensing", "counters", "gate", "reference_m", "current_a",
                      "latch_code", "drive_enabled", "resting", "estop", "linked"}


@pytest.mark.parametrize("role", ["master", "slave"])
def test_the_process_files_hold_no_control_supervision_or_row_code(role):
    """A process (<role>/process.py, and its per-tick data movement <role>/process_tick.py) moves data between
    its transport and its station: it calls no part of the control or the supervision, reads none of their
    signals, and builds no row but its own columns around the station's."""
    trees = [ast.parse((ROOT / role / name).read_text()) for name in ("process.py", "process_tick.py")]
    nodes = [n for tree in trees for n in ast.walk(tree)]
    calls = {n.func.attr for n in nodes if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)}
    assert not calls & CONTROL_CALLS, sorted(calls & CONTROL_CALLS)
    used = {n.attr for n in nodes if isinstance(n, ast.Attribute)}
    assert not used & CONTROL_ATTRIBUTES, sorted(used & CONTROL_ATTRIBUTES)
    ticks = [n for n in nodes if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
             and n.func.attr == "tick" and isinstance(n.func.value, ast.Attribute) and n.func.value.attr == "station"]
    assert len(ticks) == 1  # self.station.tick(k, inputs), once


def test_a_process_station_is_given_its_calibrated_force_model_and_refuses_a_bilateral_run_without_one():
    from common.lab.calibration import device_force_model, slave_force_model
    from master.station import master_station
    from slave.station import slave_station

    scripted = apply_overrides(load_scenario("paper-contact-sine"), ["run.duration_s=0.2", "run.metrics_start_s=0"])
    assert not master_station(scripted, MasterSupervisor(scripted), None).bilateral
    assert not slave_station(scripted, SlaveSupervisor(scripted), None).bilateral
    s = apply_overrides(load_scenario("bilateral-contact-sine"), ["calibration.duration_s=1.0"])
    with pytest.raises(ValueError, match="calibrated force model"):
        master_station(s, MasterSupervisor(s), None)
    with pytest.raises(ValueError, match="calibrated force model"):
        slave_station(s, SlaveSupervisor(s), None)
    m = master_station(s, MasterSupervisor(s), device_force_model(s))
    sl = slave_station(s, SlaveSupervisor(s), slave_force_model(s))
    assert m.bilateral and sl.bilateral
    assert m.haptic.model == device_force_model(s) and sl.sensing.force_model == slave_force_model(s)


@pytest.mark.parametrize("name", ["paper-contact-sine", "bilateral-contact-sine"])
def test_stations_without_their_status_entries_give_the_same_rows_without_them(name):
    """``status=False`` (the simulator's stations) leaves out the STATUS_ROW entries and changes nothing else;
    a simulated drive's sample is its read's position; the slave's outputs are one object, refilled."""
    from master.station import STATUS_ROW as MASTER_STATUS
    from slave.station import STATUS_ROW as SLAVE_STATUS

    s = apply_overrides(load_scenario(name), ["run.duration_s=0.2", "run.metrics_start_s=0"])
    pairs = []
    for status in (True, False):
        sup, drive = SlaveSupervisor(s), slave_motor(s)
        if s.bilateral:
            from common.lab.calibration import device_force_model, slave_force_model
            from master.haptic import device_drive

            device, operator = device_drive(s)
            master = MasterStation(s, MasterSupervisor(s), device, device, operator, device_force_model(s),
                                   status=status)
            slave = SlaveStation(s, sup, drive, drive, slave_force_model(s), status=status)
        else:
            master = MasterStation(s, MasterSupervisor(s), status=status)
            slave = SlaveStation(s, sup, drive, drive, status=status)
        pairs.append((master, slave, drive))
    (m1, s1, d1), (m0, s0, d0) = pairs
    assert m0.columns() == tuple(c for c in m1.columns() if c not in MASTER_STATUS)
    assert s0.columns() == tuple(c for c in s1.columns() if c not in SLAVE_STATUS)
    assert set(MASTER_STATUS) <= set(m1.columns()) and set(SLAVE_STATUS) <= set(s1.columns())
    outs = []
    for k in range(150):
        rows = []
        for master, slave, drive in pairs:
            msg, mrow = master.tick(k, MasterInputs([], [], [], True))
            out, srow = slave.tick(k, SlaveInputs([msg] if msg is not None else [], [], True))
            assert len(mrow) == len(master.columns()) and len(srow) == len(slave.columns())
            rows.append((mrow, srow, out.state.position_m, out.mode, out.latch))
            if master is m0:
                outs.append(out)
        (mr1, sr1, *o1), (mr0, sr0, *o0) = rows
        kept_m = [v for c, v in zip(m1.columns(), mr1) if c not in MASTER_STATUS]
        kept_s = [v for c, v in zip(s1.columns(), sr1) if c not in SLAVE_STATUS]
        assert np.array_equal(np.array(mr0), np.array(kept_m), equal_nan=True)
        assert np.array_equal(np.array(sr0), np.array(kept_s), equal_nan=True)
        assert o0 == o1
    assert all(o is outs[0] for o in outs)
    t = 150 * s.run.period_s
    assert d0.sample(t) == d0.read(t).position_m == d1.read(t).position_m
