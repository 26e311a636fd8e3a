"""common/rest_causes.py: why the slave rests, a code on its telemetry row; every reason the supervisor gives has a
code of its own, and the slave station's row carries it (0 while it follows, estop after an e-stop)."""

from __future__ import annotations

import ast
from pathlib import Path

from common.latch_requests import LatchKind, LatchRequest
from common.rest_causes import OTHER, REST_CAUSES, rest_code, rest_text
from common.scenarios import load_scenario
from drives.simulated import slave_motor
from master.station import MasterInputs, MasterStation
from master.supervisor import MasterSupervisor
from slave.monitor import TRIP_REASONS
from slave.station import ROW, SlaveInputs, SlaveStation
from slave.supervisor import SlaveSupervisor

ROOT = Path(__file__).resolve().parents[2]


def _supervisor_reasons() -> set[str]:
    """The string literals the supervisor passes as the reason of a rest or a torque off."""
    tree = ast.parse((ROOT / "slave" / "supervisor.py").read_text())
    out = set()
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr in ("_rest", "_torque_off") and len(node.args) >= 2
                and isinstance(node.args[1], ast.Constant)):
            out.add(node.args[1].value)
    return out


def test_every_reason_the_supervisor_gives_has_a_code_of_its_own():
    reasons = _supervisor_reasons() | set(TRIP_REASONS) | {"latched"}
    assert {"estop", "link", "watchdog", "drive", "latch_store"} <= reasons  # the parse found them
    codes = {r: rest_code(r) for r in reasons}
    assert all(c > 0 and c != OTHER for c in codes.values()), codes
    assert len(set(codes.values())) == len(codes)
    assert all(rest_text(c) and "see the slave's log" not in rest_text(c) for c in codes.values())


def test_following_is_zero_and_an_unknown_reason_is_still_a_rest():
    assert rest_code(None) == 0 and rest_text(0) == ""
    assert rest_code("a newer slave's reason") == OTHER and "see the slave's log" in rest_text(OTHER)
    assert "see the slave's log" in rest_text(len(REST_CAUSES) + 3)  # a code out of the table
    assert rest_text(rest_code("force")) == "tripped: force limit"


def test_the_slave_rows_rest_cause_is_zero_while_following_and_estop_after_an_engage():
    s = load_scenario("paper-free-sine")
    drive = slave_motor(s)
    master = MasterStation(s, MasterSupervisor(s))
    slave = SlaveStation(s, SlaveSupervisor(s), drive, drive)
    col = ROW.index("rest_cause")
    causes = []
    for k in range(400):
        msg, _ = master.tick(k, MasterInputs([], [], [], True))
        latch = [LatchRequest(LatchKind.ENGAGE, "console")] if k == 300 else []
        _, row = slave.tick(k, SlaveInputs([msg] if msg is not None else [], latch, True))
        causes.append(row[col])
    assert causes[250] == 0.0  # following (the master's commands played after the link's delay)
    assert causes[301:] == [float(rest_code("estop"))] * 99
