"""Conflicting duplicates (issue 22, item 4): a message with the (epoch, tick) of one accepted but another payload.

The gate counts it as a conflict, not a duplicate; the master never shows a forged latch and stops commanding
while its slave's stream is untrusted; the slave trips (latched) on a conflicting command. Forged copies come
first (an outsider predicting the next message) and last (a replay with another payload).
"""

from __future__ import annotations

import numpy as np
import pytest

from common.messages import LATCH_ARMED, LATCH_ESTOP, Command, CommandMessage, SlaveState, StateMessage
from common.playout import NO_DUE
from common.stream_gate import StreamGate
from common.lab.verdict import assess
from common.lab.metrics import compute_metrics
from conftest import scenario
from master.supervisor import MasterSupervisor
from slave.supervisor import CONFLICT_TRIP, SlaveSupervisor
from slave.node import FOLLOW

SLAVE_EPOCH, MASTER_EPOCH = 777, 4242
DELAY = 5  # ticks: the link's delay in these tests


def test_gate_tells_a_conflict_from_a_genuine_duplicate():
    g = StreamGate(100, 50)
    a = StateMessage(0, 1, 0.1, 0, LATCH_ARMED, SlaveState(0, 0.0, -1, 0.01, 0.0))
    same = StateMessage(0, 1, 0.1, 0, LATCH_ARMED, SlaveState(0, 0.0, -1, 0.01, 0.0))  # decoded again
    forged = a._replace(latch=LATCH_ESTOP)
    assert g.offer(0, 1, 0, 0, NO_DUE, a) == ""
    assert g.offer(1, 1, 0, 0, NO_DUE, same) == "duplicate" and not g.conflicted
    assert g.offer(1, 1, 0, 0, NO_DUE, forged) == "conflict" and g.conflicted
    c = g.counts()
    assert (c["duplicate"], c["conflict"], c["accepted"]) == (1, 1, 1) and g.refused == 2
    nan_state = StateMessage(1, 1, 0.2, 0, 0, SlaveState(1, 0.001, -1, 0.01, 0.0))  # force NaN == NaN
    assert g.offer(2, 1, 1, 1, NO_DUE, nan_state) == ""
    assert g.offer(2, 1, 1, 1, NO_DUE, nan_state._replace()) == "duplicate"
    assert g.offer(3, 1, 1, 1, NO_DUE) == "duplicate"  # no payload given: no conflict check


def _state(n: int, latch: int = LATCH_ARMED, mode: int = FOLLOW, x: float = 0.0) -> StateMessage:
    return StateMessage(n, SLAVE_EPOCH, 1e-3 * n, mode, latch, SlaveState(n, 1e-3 * n, n - 10, x, 0.0))


def _master_run(forged_first: bool, attack_from: int, ticks: int = 3000):
    s = scenario("paper-contact-sine")
    sup = MasterSupervisor(s, MASTER_EPOCH)
    x0 = s.plant.initial_position_m
    shown, commanding = [], []
    for k in range(ticks):
        n = k - DELAY  # the genuine state of slave tick n arrives DELAY ticks later
        if n >= 0:
            genuine = _state(n, x=x0)
            sup.state(genuine)
            if k >= attack_from:
                if forged_first:  # the next one predicted: it arrives a tick before its genuine copy
                    sup.state(_state(n + 1, latch=LATCH_ESTOP, mode=2, x=x0 + 0.004))
                else:  # a copy of this one with another payload
                    sup.state(_state(n, latch=LATCH_ESTOP, mode=2, x=x0 + 0.004))
        cmd = sup.update(k, True)
        shown.append(sup.slave_latch)
        commanding.append(cmd is not None)
    return sup, shown, commanding


def test_master_never_shows_or_records_a_forged_latch_that_came_first():
    sup, shown, commanding = _master_run(forged_first=True, attack_from=1000)
    c, g = sup.counters, sup.gate.counts()
    assert LATCH_ESTOP not in shown, "a forged e-stop latch was shown"
    assert shown[1000] == LATCH_ARMED and set(shown[1001:]) == {-1}  # unknown once the stream conflicts
    assert g["conflict"] == 1999 and c.conflicts == g["conflict"] and g["duplicate"] == 0
    assert all(commanding[900:1001]) and not any(commanding[1001:]), "commanded on an untrusted stream"
    assert c.untrusted_ticks == 1998


def test_master_forged_copy_after_the_genuine_one_and_trust_regained():
    s = scenario("paper-contact-sine")
    silence = int(round(s.safety.command_watchdog_s / s.run.period_s))
    sup, shown, commanding = _master_run(forged_first=False, attack_from=1000, ticks=1001)
    assert sup.counters.conflicts == 1 and LATCH_ESTOP not in shown
    x0 = s.plant.initial_position_m
    resumed = None
    for k in range(1001, 1001 + silence + 200):
        sup.state(_state(k - DELAY, x=x0))
        if sup.update(k, True) is not None and resumed is None:
            resumed = k
        shown.append(sup.slave_latch)
    assert resumed is not None and resumed - 1000 >= silence, "trusted again before the quiet time"
    assert shown[-1] == LATCH_ARMED and sup.counters.links_regained >= 1


def _command(n: int, x0: float, offset_m: float = 0.0) -> CommandMessage:
    x = x0 + offset_m
    return CommandMessage(n, MASTER_EPOCH, 1e-3 * n, Command(n, 1e-3 * n, 0.0, x, 0.0, x, 0.0))


def test_slave_rests_latched_on_a_conflicting_command():
    s = scenario("paper-contact-sine")
    sup = SlaveSupervisor(s)
    x0 = s.plant.initial_position_m
    for k in range(600):
        n = k - DELAY
        if n >= 0:
            if k >= 500:
                sup.command(_command(n, x0, offset_m=0.003))  # forged first: 3 mm away
            sup.command(_command(n, x0))
        sup.update(k, x0, None, True)
        if k == 499:
            assert sup.node.mode == FOLLOW and not sup.resting
    c = sup.summary()
    assert c["gate"]["conflict"] == 1 and sup.counters.conflicts == 1 and c["gate"]["duplicate"] == 0
    assert sup.resting and sup.latch.blocked and sup.latch.state.fault == CONFLICT_TRIP
    assert sup.counters.rests.get(CONFLICT_TRIP) == 1 and sup.counters.discarded_blocked >= 90
    assert any(e[1] == "trip" and e[2] == CONFLICT_TRIP for e in c["events"])


def test_verdict_warns_of_conflicts():
    k = np.arange(3000, dtype=float)
    series = {"tick": k, "time_s": k * 1e-3, "x_master_delayed": np.zeros(3000), "x_slave": np.zeros(3000),
              "x_virtual": np.zeros(3000), "f_env": np.zeros(3000), "delay_forward": np.full(3000, 0.005),
              "resting": np.zeros(3000), "skipped": np.zeros(3000)}
    m = compute_metrics(series, 1.0, 1e-3)
    procs = {"slave": {"supervisor": {"gate": {"conflict": 3}}}, "master": {"supervisor": {"gate": {"conflict": 0}}}}
    v = assess(m, None, procs)
    assert not v.void and [w for w in v.warnings if "conflicting" in w] == [
        "doubtful run: the slave received 3 conflicting commands (the epoch and tick of one accepted, another "
        "payload): someone else published on that stream"]
    assert "slave.conflict" in dict(v.causes).values() and "master.conflict" not in dict(v.causes).values()
    assert not any("conflicting" in w for w in assess(m, None, {"slave": {"supervisor": {"gate": {}}}}).warnings)


def test_a_tick_of_arrivals_handed_over_at_once_is_taken_as_one_by_one_and_the_callers_list_left_alone():
    """MasterSupervisor.states / SlaveSupervisor.commands (the stations' hand-over) give what state() / command()
    per message give, never write into the caller's list, and bound a tick's arrivals as those do."""
    s = scenario("paper-contact-sine")
    x0 = s.plant.initial_position_m
    one, batch = MasterSupervisor(s, MASTER_EPOCH), MasterSupervisor(s, MASTER_EPOCH)
    for k in range(400):
        arrived = [_state(n, x=x0) for n in range(k - DELAY - 1, k - DELAY + 1) if n >= 0]  # with a duplicate
        for m in arrived:
            one.state(m)
        given = list(arrived)
        batch.states(given)
        if k % 7 == 0:  # one more after the hand-over: into the supervisor's own buffer, not the caller's list
            extra = _state(max(0, k - DELAY), x=x0)
            one.state(extra)
            batch.state(extra)
        assert given == arrived
        a, b = one.update(k, True), batch.update(k, True)
        assert (a is None) == (b is None) and (a is None or a.command == b.command)
        assert one.counters.to_dict() == batch.counters.to_dict() and one.gate.counts() == batch.gate.counts()
    assert one.counters.states > 300
    sup = MasterSupervisor(s, MASTER_EPOCH)
    sup.states([_state(n, x=x0) for n in range(5000)])  # beyond the bound: the first 4096 taken, one by one
    assert len(sup._arrived) == 4096

    slave_one, slave_batch = SlaveSupervisor(s), SlaveSupervisor(s)
    for k in range(300):
        cmds = [CommandMessage(n, MASTER_EPOCH, 1e-3 * n, Command(n, 1e-3 * n, 0.0, x0, 0.0, x0, 0.0))
                for n in range(k - DELAY - 1, k - DELAY + 1) if n >= 0]
        for c in cmds:
            slave_one.command(c)
        given = list(cmds)
        slave_batch.commands(given)
        assert given == cmds
        slave_one.update(k, x0, None, True)
        slave_batch.update(k, x0, None, True)
        assert slave_one.counters.to_dict() == slave_batch.counters.to_dict()
        assert slave_one.gate.counts() == slave_batch.gate.counts()
    assert slave_one.counters.commands > 250



def test_the_identity_is_the_tick_not_the_publish_number():
    """A forged copy of a delivered message with another publish number (far behind the newest, or after one
    message with a huge number that makes every later one look old) is a conflict, not a new message: the
    playout buffer keys on the tick, and a copy the gate took as new would replace the genuine one waiting."""
    g = StreamGate(10_000, 50)
    for k in range(1300):
        assert g.offer(k, MASTER_EPOCH, k, k, NO_DUE, _command(k, 0.0)) == ""
    forged = _command(1299, 0.0, offset_m=0.02)
    assert g.offer(1300, MASTER_EPOCH, 299, 1299, NO_DUE, forged._replace(n=299)) == "conflict" and g.conflicted
    g.conflicted = False
    huge = CommandMessage(2**53 - 1, MASTER_EPOCH, 1.3, Command(1300, 1.3, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert g.offer(1301, MASTER_EPOCH, 2**53 - 1, 1300, NO_DUE, huge) == ""
    genuine = _command(1301, 0.0)
    assert g.offer(1302, MASTER_EPOCH, 1301, 1301, NO_DUE, genuine) == ""  # not taken as old after the huge n
    assert g.offer(1303, MASTER_EPOCH, 1301, 1301, NO_DUE, _command(1301, 0.0, offset_m=0.02)) == "conflict"
    assert g.offer(1303, MASTER_EPOCH, 1301, 1301, NO_DUE, genuine) == "duplicate"
    assert g.counts()["conflict"] == 2 and g.reordered == 0 and g.accepted == 1302


# A link whose delay spreads over more than 256 ticks (a fixed 256-tick duplicate window missed these): messages
# 0-390 arrive together at local tick 400
# (the first 400 ticks after it was sent: the playout offset is 400 from then on), the others 10 ticks after they
# were sent; message 391 arrives at local tick 401 and waits until 791, while the newest accepted runs 299 ticks
# ahead of it by local tick 700.
def _spread_arrivals(k: int) -> list[int]:
    return list(range(391)) if k == 400 else ([k - 10] if k > 400 else [])


def test_a_forged_copy_of_a_waiting_tick_far_behind_the_newest_trips_the_slave():
    s = scenario("paper-contact-sine")
    x0 = s.plant.initial_position_m
    sup = SlaveSupervisor(s)
    for k in range(720):
        for n in _spread_arrivals(k):
            sup.command(_command(n, x0))
        if k == 700:
            sup.command(_command(391, x0, offset_m=0.003))
        sup.update(k, x0, None, True)
        if k == 699:
            assert sup.node.mode == FOLLOW and not sup.resting
    c = sup.summary()
    assert c["gate"]["conflict"] == 1 and sup.counters.conflicts == 1
    assert sup.resting and sup.latch.state.fault == CONFLICT_TRIP
    assert [e[:3] for e in c["events"] if e[1] == "trip"] == [[700, "trip", CONFLICT_TRIP]]


@pytest.mark.parametrize("moved", [True, False])
def test_a_forged_copy_of_a_waiting_state_far_behind_the_newest_untrusts_the_stream(moved):
    """Its state moved, or the same state with another mode and latch (what the master would show)."""
    s = scenario("paper-contact-sine")
    x0 = s.plant.initial_position_m
    sup = MasterSupervisor(s, MASTER_EPOCH)
    for k in range(720):
        for n in _spread_arrivals(k):
            sup.state(_state(n, x=x0))
        if k == 700:
            sup.state(_state(391, latch=LATCH_ESTOP, mode=2, x=x0 + (0.004 if moved else 0.0)))
        cmd = sup.update(k, True)
        if k == 699:
            assert cmd is not None and sup.slave_latch == LATCH_ARMED
    c = sup.summary()
    assert c["gate"]["conflict"] == 1 and sup.counters.conflicts == 1
    assert sup.slave_latch == -1 and cmd is None  # untrusted: nothing shown, not commanding


def test_a_receiver_started_on_a_replay_of_the_stream_reanchors_on_the_live_one_once_the_replay_ends():
    """A slave started while someone replays the master's past (its epoch, ticks 0-999 at 1 kHz) anchors on it and
    refuses the live stream (12 s ahead) as too far ahead; once nothing of the replay has come for the watchdog,
    the live stream is taken (re-anchored: the playout starts afresh, the replay's ticks stay stale) and
    followed, instead of the slave resting for good while the master commands."""
    s = scenario("paper-contact-sine")
    x0 = s.plant.initial_position_m
    sup = SlaveSupervisor(s)
    silence = round(s.safety.command_watchdog_s / s.run.period_s)
    for k in range(3000):
        if k < 1000:
            sup.command(_command(k, x0))  # the replay
        sup.command(_command(12_000 + k, x0))  # the live stream
        if 1200 <= k < 1300:
            sup.command(_command(k - 300, x0))  # the replay again, after the re-anchor: stale
        sup.update(k, x0, None, True)
    g = sup.gate.counts()
    assert g["reanchors"] == 1 and g["epochs_adopted"] == 1 and g["stale"] == 100, g
    assert 1000 <= g["ahead"] <= 1000 + silence + 5, g
    ev = [e[:3] for e in sup.summary()["events"] if e[1] in ("reanchor", "epoch")]
    assert [e[1] for e in ev] == ["epoch", "reanchor"] and 1000 + silence - 2 <= ev[1][0] <= 1000 + silence + 5, ev
    assert sup.node.command_seq >= 12_000 + 2990 and not sup.resting


def test_a_stream_far_ahead_is_refused_while_the_one_followed_flows():
    """The re-anchor needs the followed stream silent: while it flows, a stream far ahead stays refused."""
    g = StreamGate(5000, 50)
    for k in range(2000):
        assert g.offer(k, MASTER_EPOCH, k, k, k - 5, _command(k, 0.0)) == ""
        g.played(k - 5)
        assert g.offer(k, MASTER_EPOCH, 0, 20_000 + k, k - 5, _command(20_000 + k, 0.0)) == "ahead"
    assert g.reanchors == 0 and not g.rebased and g.ahead == 2000


def test_a_forged_message_far_ahead_of_a_silent_stream_conflicts_when_the_genuine_stream_returns():
    """The followed stream silent for the watchdog (a master that stopped commanding), a forger's message of its
    epoch far ahead re-anchors the gate; the genuine stream back again lands between the two: a conflict (the
    receiver's reaction follows), not a stale message dropped unseen while the forger holds the stream."""
    g = StreamGate(5000, 50)
    for k in range(1000):
        assert g.offer(k, MASTER_EPOCH, k, k, k - 5, _command(k, 0.0)) == ""
        g.played(k - 5)
    forged = 10**9
    assert g.offer(1100, MASTER_EPOCH, 0, forged, 1095, _command(forged, 0.02)) == "" and g.rebased
    g.played(forged)
    assert g.offer(1101, MASTER_EPOCH, 1000, 1100, 1096, _command(1100, 0.0)) == "conflict" and g.conflicted
    assert g.offer(1102, MASTER_EPOCH, 900, 900, 1097, _command(900, 0.0)) == "stale"  # the past stays stale
