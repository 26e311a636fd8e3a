"""The log keeps what matters, on the real processes (issue 22, item 5): 12 000 release and arm requests from a
station not allowed to (open mode: anyone can put them) are refused, counted and summarised; the genuine e-stop,
release and arm that follow are each confirmed by ``teleop estop`` / ``teleop arm`` and each in the slave's and
the master's event logs; their stderr holds what the logs kept, not a line per refusal; every request is
accounted for (refused, or pushed out of the latch inbox and counted there).
"""

from __future__ import annotations

import json
import time

import pytest

from common.lab.harness.processes import launch, stop_all

from tests.realtime.test_faults import SCEN, _extra, _latch, _report  # the fault harness
from tests.state_probe import StateProbe

pytestmark = pytest.mark.realtime

FLOOD = 12_000


def _following(m) -> bool:
    return m.latch == 0 and m.mode == 0 and m.state.command_seq > 0


def _flood(run: dict, n: int) -> float:
    """``n`` puts, release and arm alternately, from station ``intruder``, straight to every loop's session;
    returns how long they took."""
    import zenoh

    from common.codec import encode_latch
    from common.transport.config import make_config
    from common.transport.keys import Keys

    keys = Keys(run["experiment"])
    session = zenoh.open(make_config("peer", None, run["peers"]))
    try:
        block = zenoh.CongestionControl.BLOCK  # every one of them sent: the count below is exact
        pubs = [session.declare_publisher(keys.estop_release("intruder"), congestion_control=block),
                session.declare_publisher(keys.arm("intruder"), congestion_control=block)]
        data = [encode_latch("release"), encode_latch("arm")]
        t0 = time.monotonic()
        for i in range(n):
            pubs[i % 2].put(data[i % 2])
        took = time.monotonic() - t0
        for p in pubs:
            p.undeclare()
        return took
    finally:
        session.close()


def _refused_seen(run: dict) -> int:
    """Refusals the slave has logged so far: the 'refused' lines on its stderr (at most PER_KEY per key and
    window) are enough to know the flood reached it; the exact count is in its summary at the end."""
    path = run["out"] / "slave.log"
    return path.read_text(errors="replace").count(" refused ") if path.exists() else 0


def test_after_12000_refused_requests_a_genuine_engage_release_and_arm_are_logged(tmp_path):
    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra=_extra(tmp_path), open_mode=True)
    probe = StateProbe(run)
    try:
        probe.wait(lambda m: m.state.seq > 1500 and _following(m), 20.0, "the slave following")
        took = _flood(run, FLOOD)
        t_end = time.monotonic() + 10.0
        while _refused_seen(run) == 0:  # the flood reached the slave's log
            assert time.monotonic() < t_end, (run["out"] / "slave.log").read_text()[-2000:]
            time.sleep(0.02)
        assert _following(probe.latest), probe.latest  # refused, every one: nothing changed
        for argv, want in ((["estop", "--station", "viz"], 1), (["estop", "--release"], 2), (["arm"], 0)):
            r = _latch(run, *argv)
            assert r.returncode == 0, (argv, r.stderr)
            probe.wait(lambda m: m.latch == want, 10.0, f"latch {want} after {argv}")
        probe.wait(_following, 10.0, "following again")
    finally:
        probe.close()
        stop_all(run)
    s = _report(tmp_path, "slave")
    sv = s["supervisor"]
    events = [(kind, detail) for _t, kind, detail in sv["events"]]
    kept = [e for e in events if e[0] in ("engage", "release", "arm")]
    assert kept == [("engage", "viz"), ("release", "master"), ("arm", "master")], kept
    refused = sum(sv["event_log"]["totals"]["refused"].values())
    inbox = next(c for k, c in s["transport"]["inboxes"].items() if "/arm/" in k)
    assert refused + inbox["overflow"] == FLOOD and refused > 0, (refused, inbox)
    log = (tmp_path / "slave.log").read_text(errors="replace").splitlines()
    said = [x for x in log if " refused " in x or " repeated " in x]
    assert 0 < len(said) <= sum(1 for e in events if e[0] in ("refused", "repeated")), said[:10]
    assert len(log) < 200, len(log)  # stderr: what the log kept, not a line a refusal
    m = _report(tmp_path, "master")["supervisor"]  # the master's latch took the same flood and the same requests
    assert [(k, d) for _t, k, d in m["events"] if k in ("engage", "release", "arm")] == kept
    totals = m["event_log"]["totals"]
    # both refused, as the slave refuses them (a release from a station not among the master's release stations)
    assert totals["refused"]["arm from intruder"] + totals["refused"]["release from intruder"] <= FLOOD
    assert "release from intruder" not in totals.get("unchanged", {})
    master_log = (tmp_path / "master.log").read_text(errors="replace").splitlines()
    assert len(master_log) < 200, len(master_log)
    print(json.dumps({"flood_s": round(took, 3), "refused": refused, "inbox_overflow": inbox["overflow"],
                      "events": len(events), "slave_log_lines": len(log), "refusal_lines": len(said),
                      "master_log_lines": len(master_log)}))
