"""Explicit state (issue 21 item 5): the master's link state, the slave node's re-join offset, the feedback mode."""

from __future__ import annotations

import pytest

from common.messages import StateMessage
from common.params import apply_overrides
from common.scenarios import load_scenario
from master.feedback import FeedbackMode, FeedbackRenderer
from master.supervisor import LINK_ANCHORING, LINK_DOWN, LINK_UP, MasterSupervisor
from slave.node import REJOIN_DECAYING, REJOIN_NONE, REJOIN_PENDING, SlaveNode
from slave.supervisor import SlaveSupervisor

S = apply_overrides(load_scenario("paper-contact-sine"), ["run.duration_s=1.0", "run.metrics_start_s=0"])


def _state(sup: SlaveSupervisor, k: int, epoch: int) -> StateMessage:
    st = sup.update(k, S.plant.initial_position_m, "", True)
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


def test_the_rejoin_offset_is_pending_after_a_stop_and_none_before():
    node = SlaveNode(S)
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

    node = SlaveNode(S)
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
