"""The log keeps what matters (issue 22, item 5): safety events are never pushed out by a flood of refused
requests, which are rate-limited and summarised per second, and stderr is bounded the same way."""

from __future__ import annotations

import io
import re

import pytest

from common.event_log import KEYS, MAX_REPETITIVE, PER_KEY, EventLog
from common.event_reporter import EventReporter
from conftest import scenario
from master.supervisor import MasterSupervisor
from slave.latch import SafetyLatch
from slave.supervisor import SlaveSupervisor

FLOOD = 12_000


def _report(log: EventLog, period_s: float, role: str) -> list[str]:
    out = io.StringIO()
    r = EventReporter(role, log, period_s, stream=out)
    r.start()
    r.stop()
    return out.getvalue().splitlines()


def _slave():
    s = scenario("paper-contact-sine")
    latch = SafetyLatch(None, None, ("master",), ("master",))  # engage from anyone, release and arm the master's
    return s, SlaveSupervisor(s, latch)


@pytest.mark.parametrize("stations", ["one", "many"])
def test_slave_after_12000_refused_requests_a_genuine_engage_release_and_arm_are_logged(stations):
    s, sup = _slave()
    x0 = s.plant.initial_position_m
    k = 0
    for i in range(FLOOD):  # 12 a tick for 1 s: arm and release from a station not allowed to
        name = "intruder" if stations == "one" else f"intruder{i}"
        (sup.arm if i % 2 else sup.release)(name)
        if i % 12 == 11:
            sup.update(k, x0, None, True)
            k += 1
    for request in (sup.engage, sup.engage, sup.release, sup.arm):  # the second engage changes nothing
        request("master")
        sup.update(k, x0, None, True)
        k += 1
    sup.update(k, x0, None, True)
    summary = sup.summary()
    events = [tuple(e) for e in summary["events"]]
    kept = [(kind, detail) for _t, kind, detail in events if kind in ("engage", "release", "arm")]
    assert kept == [("engage", "master"), ("release", "master"), ("arm", "master")]
    assert ("unchanged", "engage from master") in [(kind, d) for _t, kind, d in events]
    assert sup.latch.refused == FLOOD
    refused = [e for e in events if e[1] == "refused"]
    assert len(refused) <= PER_KEY * KEYS, len(refused)
    totals = summary["event_log"]["totals"]["refused"]
    assert sum(totals.values()) == FLOOD
    repeated = [e[2] for e in events if e[1] == "repeated"]
    if stations == "one":
        assert len(refused) == 2 * PER_KEY
        assert "refused: arm from intruder: %d more in [0.000, 1.000) s" % (FLOOD // 2 - PER_KEY) in repeated
    else:
        assert len(totals) == 257 and totals["(others)"] == FLOOD - 256  # the totals' keys are bounded too
        assert any(r.startswith("refused: (others): %d more" % (FLOOD - KEYS)) for r in repeated), repeated
    lines = _report(sup.log, s.run.period_s, "slave")
    assert len(lines) == len(events) <= 3 * KEYS + 10  # stderr: what the log kept, no more
    assert any(re.fullmatch(r"teleop slave: t = 1\.00\d s  engage master", x) for x in lines), lines[-8:]
    assert any(x.endswith("  arm master") for x in lines)


def test_repetitive_events_are_bounded_over_a_long_flood_and_safety_events_are_not():
    log = EventLog(1e-3)
    for k in range(200_000):  # 200 s of floods from 40 stations, a safety event every second
        log.repetitive(k, "refused", f"arm from s{k % 40}")
        if k % 1000 == 500:
            log.safety(k, "rest", "link")
    log.finish()
    kinds = [e.kind for e in log.events]
    assert kinds.count("rest") == 200
    assert log.repetitive_appended == MAX_REPETITIVE and len(log.events) == MAX_REPETITIVE + 200
    assert sum(log.totals["refused"].values()) == 200_000


def test_master_logs_its_latch_changes_through_a_flood():
    s = scenario("paper-contact-sine")
    sup = MasterSupervisor(s, 9)
    for k in range(1000):
        for _ in range(12):
            sup.arm("intruder")
        sup.update(k, True)
    sup.engage("viz")
    sup.update(1000, True)
    for k in range(1001, 1100):  # released 99 times: one change
        sup.release("master")
        sup.update(k, True)
    sup.arm("master")
    sup.update(1100, True)
    summary = sup.summary()
    kept = [(e[1], e[2]) for e in summary["events"] if e[1] in ("engage", "release", "arm")]
    assert kept == [("engage", "viz"), ("release", "master"), ("arm", "master")]
    assert sup.counters.arms_refused == FLOOD and not sup.estop
    assert summary["event_log"]["totals"]["refused"] == {"arm from intruder": FLOOD}
    lines = _report(sup.log, s.run.period_s, "master")
    assert len(lines) < 20 and any(x.endswith("engage viz") for x in lines), lines


def test_master_takes_a_release_only_from_its_release_stations_as_the_slave_does():
    """A release from a station the slave refuses (not in --release-stations) leaves the master's e-stop engaged
    too: the master does not show released, nor command after an arm, while the slave still holds the e-stop."""
    s = scenario("paper-contact-sine")
    sup = MasterSupervisor(s, 9)
    sup.engage("console")
    sup.update(0, True)
    sup.release("nobody")
    sup.arm("master")
    sup.update(1, True)
    assert sup.estop and sup.counters.releases_refused == 1 and sup.counters.releases == 0
    assert sup.counters.arms_refused == 1  # an arm while engaged: refused, as the slave refuses it
    assert sup.summary()["estop_state"] == "engaged"
    console = MasterSupervisor(s, 9, arm_stations=("master", "console"), release_stations=("master", "console"))
    console.engage("console")
    console.update(0, True)
    console.release("console")
    console.arm("console")
    console.update(1, True)
    assert not console.estop and console.counters.releases_refused == 0
