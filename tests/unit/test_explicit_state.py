"""Explicit state (issue 21 item 5): the master's link state and e-stop latch, the slave node's sensing and re-join
offset, the feedback mode; no empty string meaning "none" for a trip reason, a drive fault or a latch field."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

from common.messages import StateMessage
from common.params import apply_overrides
from common.scenarios import load_scenario
from master.feedback import FeedbackMode, FeedbackRenderer
from common.latch_requests import LatchKind
from drives.simulated import slave_motor
from master.supervisor import (ESTOP_CLEAR, ESTOP_ENGAGED, ESTOP_NAMES, ESTOP_RELEASED, LINK_ANCHORING, LINK_DOWN,
                               LINK_UP, MasterSupervisor)
from slave.latch import LatchState, SafetyLatch
from slave.latch_file import encode_state, parse_state
from slave.node import REJOIN_DECAYING, REJOIN_NONE, REJOIN_PENDING, SENSING_AWAITING, SENSING_PRIMED, SlaveNode
from slave.supervisor import SlaveSupervisor

ROOT = Path(__file__).resolve().parents[2]
S = apply_overrides(load_scenario("paper-contact-sine"), ["run.duration_s=1.0", "run.metrics_start_s=0"])


def _state(sup: SlaveSupervisor, k: int, epoch: int) -> StateMessage:
    st = sup.update(k, S.plant.initial_position_m, None, True)
    return StateMessage(k, epoch, k * S.run.period_s, sup.node.mode, sup.latch_code, st)


def test_the_master_link_goes_down_anchors_and_comes_up_again():
    m, slave = MasterSupervisor(S, 5), SlaveSupervisor(S, epoch=1)
    assert m.link == LINK_DOWN
    assert m.update(0, True) is not None and m.link == LINK_UP and m.linked  # started with the slave
    m.state(_state(slave, 0, 1))
    assert m.update(1, False) is None and m.link == LINK_DOWN and m.counters.links_lost == 1
    assert m.update(2, True) is None and m.link == LINK_ANCHORING  # waits for a fresh state
    m.state(_state(slave, 1, 1))
    assert m.update(3, True) is not None and m.link == LINK_UP and m.counters.links_regained == 1
    m.engage("viz")
    assert m.update(4, True) is None and m.link == LINK_DOWN and m.estop
    m.arm("master")  # before a release: refused, as the slave's latch refuses it
    m.release("master")
    m.arm("master")
    assert m.update(5, True) is None and m.link == LINK_ANCHORING and not m.estop
    # another slave's state (a new epoch while the old one is not silent) is refused: still anchoring
    m.state(_state(SlaveSupervisor(S, epoch=2), 0, 2))
    assert m.update(6, True) is None and m.link == LINK_ANCHORING and m.gate.counts()["foreign_epoch"] == 1
    m.state(_state(slave, 2, 1))
    assert m.update(7, True) is not None and m.link == LINK_UP and m.counters.links_regained == 2


def test_a_master_joining_a_running_slave_anchors_first_and_has_regained_nothing():
    m, slave = MasterSupervisor(S, 5), SlaveSupervisor(S, epoch=1)
    m.state(_state(slave, 0, 1))
    assert m.update(0, True) is not None and m.link == LINK_UP and m.counters.links_regained == 0


def test_a_master_anchoring_on_a_backlog_anchors_on_its_newest_state():
    """A master back after a crash or a stall finds the states of the time it was away waiting, oldest first: it
    anchors on the newest, where the slave is now (on the oldest, the slave was 2.4 mm away from where it rested,
    and the re-join carried it that far past the device: 26 N on the stiff wall)."""
    from common.messages import SlaveState

    m = MasterSupervisor(S, 5)
    assert m.update(0, True) is not None and m.link == LINK_UP
    assert m.update(1, False) is None and m.link == LINK_DOWN
    for k in range(300):  # the slave went on from 1.9 mm to 4.35 mm meanwhile
        x = 1.9e-3 + 2.45e-3 * k / 299
        m.state(StateMessage(k, 1, k * S.run.period_s, 0, 0, SlaveState(k, k * S.run.period_s, -1, x, 0.0)))
    assert m.update(2, True) is not None and m.link == LINK_UP
    assert m.node.model.position_m == pytest.approx(4.35e-3, abs=5e-6)  # (the model stepped once since)


def test_the_rejoin_offset_is_pending_after_a_stop_and_none_before():
    node = SlaveNode(S.run.period_s, S.plant, S.nominal, S.dob, S.smc, S.link, S.safety)
    assert node.rejoin == REJOIN_NONE
    node.sense(S.plant.initial_position_m)
    node.stop()
    assert node.rejoin == REJOIN_PENDING
    assert {REJOIN_NONE, REJOIN_PENDING, REJOIN_DECAYING} == {0, 1, 2}


@pytest.mark.parametrize("label,mode", [("none", FeedbackMode.NONE), ("direct", FeedbackMode.DIRECT),
                                        ("model", FeedbackMode.MODEL)])
def test_the_feedback_mode_is_resolved_once(label, mode):
    s = apply_overrides(load_scenario("bilateral-contact-sine"), [f"feedback.mode='{label}'"])
    r = FeedbackRenderer(s.feedback, s.run.period_s)
    assert r.mode is mode and r.mode.label == label
    with pytest.raises(ValueError, match="'forces'"):
        FeedbackMode.parse("forces")


def test_a_stop_is_set_at_the_present_and_one_after_a_gap_is_anchored_again_on_time():
    from slave.node import SETPOINT_NOW, SETPOINT_NOW_REANCHOR, SETPOINT_REANCHOR, SETPOINT_TRACKING

    node = SlaveNode(S.run.period_s, S.plant, S.nominal, S.dob, S.smc, S.link, S.safety)
    x0 = S.plant.initial_position_m
    node.sense(x0)
    node.stop()
    assert node.setpoint_anchor == SETPOINT_NOW
    node.control(0)
    assert node.setpoint_anchor == SETPOINT_TRACKING
    node.sense(x0 + 1e-4, periods=5)  # a gap: the stop's velocity is the gap's mean
    node.stop()
    assert node.setpoint_anchor == SETPOINT_NOW_REANCHOR
    node.control(5)
    assert node.setpoint_anchor == SETPOINT_REANCHOR
    node.sense(x0 + 1e-4)
    node.control(6)  # the next on-time sample: anchored on the measured state
    assert node.setpoint_anchor == SETPOINT_TRACKING


def _latch(m: MasterSupervisor, tick: int, kind: LatchKind, station: str) -> None:
    {LatchKind.ENGAGE: m.engage, LatchKind.RELEASE: m.release, LatchKind.ARM: m.arm}[kind](station)
    m.update(tick, True)


def test_the_master_estop_latch_is_one_state_engaged_released_then_cleared_by_an_arm_station():
    """As the slave's latch: a release from a release station, then an arm from an arm station (neither from the
    others, nor an arm before the release)."""
    m = MasterSupervisor(S, 5)
    m.update(0, True)
    assert m.estop_state == ESTOP_CLEAR and not m.estop and m.linked
    _latch(m, 1, LatchKind.RELEASE, "master")  # a release without an e-stop changes nothing
    assert m.estop_state == ESTOP_CLEAR and m.counters.releases == 1
    _latch(m, 2, LatchKind.ENGAGE, "viz")
    assert m.estop_state == ESTOP_ENGAGED and m.estop and not m.linked and m.counters.engages == 1
    _latch(m, 3, LatchKind.ENGAGE, "viz")  # engaged again: counted once
    assert m.estop_state == ESTOP_ENGAGED and m.counters.engages == 1
    _latch(m, 4, LatchKind.RELEASE, "master")
    assert m.estop_state == ESTOP_RELEASED and m.estop and not m.linked  # a release alone does not restart
    _latch(m, 5, LatchKind.ENGAGE, "viz")  # engaged again after the release: the release must come again
    assert m.estop_state == ESTOP_ENGAGED and m.counters.engages == 1
    _latch(m, 6, LatchKind.ARM, "viz")  # not an arm station: refused
    assert m.estop_state == ESTOP_ENGAGED and m.counters.arms_refused == 1
    _latch(m, 7, LatchKind.ARM, "master")  # engaged, not released: refused, as the slave's latch refuses it
    assert m.estop_state == ESTOP_ENGAGED and m.counters.arms_refused == 2
    _latch(m, 8, LatchKind.RELEASE, "viz")  # not a release station: refused
    assert m.estop_state == ESTOP_ENGAGED and m.counters.releases_refused == 1
    _latch(m, 9, LatchKind.RELEASE, "master")
    _latch(m, 10, LatchKind.ARM, "master")
    assert m.estop_state == ESTOP_CLEAR and not m.estop and m.counters.arms == 1
    _latch(m, 11, LatchKind.ARM, "master")  # armed already: not counted
    assert m.counters.arms == 1
    assert m.summary()["estop_state"] == ESTOP_NAMES[ESTOP_CLEAR] == "clear"
    assert {ESTOP_CLEAR, ESTOP_ENGAGED, ESTOP_RELEASED} == {0, 1, 2}


def test_the_slave_node_is_awaiting_its_first_reading_then_primed_on_it():
    node = SlaveNode(S.run.period_s, S.plant, S.nominal, S.dob, S.smc, S.link, S.safety)
    assert node.sensing == SENSING_AWAITING
    node.sense(S.plant.initial_position_m + 1e-3)
    assert node.sensing == SENSING_PRIMED and node.velocity_m_per_s == 0.0  # no motion before the first reading
    node.sense(S.plant.initial_position_m + 2e-3)
    assert node.sensing == SENSING_PRIMED and node.velocity_m_per_s > 0.0


def test_no_fault_is_none_not_an_empty_string():
    drive = slave_motor(S)
    assert drive.read(0.0).fault is None and drive.fault is None
    latch = SafetyLatch()
    assert latch.state.fault is None and latch.state.by is None and latch.load_error is None
    latch.trip("following")
    assert latch.state.fault == "following"
    assert latch.arm("master") and latch.state.fault is None and latch.state.by == "master"
    counts = SafetyLatch().counts()
    assert counts["fault"] is None and counts["store_error"] is None and counts["load_error"] is None
    # the latch file says null for none; a file of an earlier version ("" for none) reads as none
    assert json.loads(encode_state(LatchState()))["fault"] is None
    old = parse_state(json.dumps({"estop": False, "armed": True, "fault": "", "by": ""}), Path("old.json"))
    assert old == LatchState()
    with pytest.raises(ValueError, match="strings or null"):
        parse_state(json.dumps({"estop": False, "armed": True, "fault": 0, "by": None}), Path("bad.json"))


_NONE_NAMES = ("fault", "trip", "reason", "by", "error")


def _empty_string_nones(path: Path) -> list[str]:
    """Places in ``path`` where "" stands for none: a name of _NONE_NAMES assigned, defaulted (a parameter, a
    keyword argument, a class field) or compared with the empty string."""
    tree = ast.parse(path.read_text())
    where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    found = []

    def named(node) -> str:
        if isinstance(node, ast.Name):
            return node.id
        if isinstance(node, ast.Attribute):
            return node.attr
        return ""

    def empty(node) -> bool:
        return isinstance(node, ast.Constant) and node.value == ""

    def hit(name: str) -> bool:
        return any(w in name.lower().split("_") or name.lower() == w for w in _NONE_NAMES)

    for node in ast.walk(tree):
        pairs = []
        if isinstance(node, ast.Assign):
            pairs = [(named(t), node.value) for t in node.targets]
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            pairs = [(named(node.target), node.value)]
        elif isinstance(node, ast.keyword):
            pairs = [(node.arg or "", node.value)]
        elif isinstance(node, ast.Compare):
            pairs = [(named(node.left), c) for c in node.comparators]
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            args = node.args.args[len(node.args.args) - len(node.args.defaults):]
            pairs = [(a.arg, d) for a, d in zip(args, node.args.defaults)]
        found += [f"{where}:{node.lineno}: {n}" for n, v in pairs if hit(n) and empty(v)]
    return found


def test_the_supervision_and_the_drives_have_no_empty_string_meaning_none():
    files = [p for d in ("master", "slave", "drives") for p in sorted((ROOT / d).glob("*.py"))]
    files += [ROOT / "common" / name for name in ("latch_requests.py", "messages.py", "event_log.py")]
    assert len(files) > 30
    assert [f for p in files for f in _empty_string_nones(p)] == []


def test_the_empty_string_scan_sees_one(tmp_path):
    p = tmp_path / "probe.py"
    p.write_text('fault = ""\n\ndef f(reason=""):\n    return reason == ""\n\nclass A:\n    by: str = ""\n')
    assert len(_empty_string_nones(p)) == 4
