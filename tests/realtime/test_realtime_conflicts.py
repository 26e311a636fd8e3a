"""Forged states and commands on the real processes (issue 22, item 4): the outsider of the issue, in open mode.

For each genuine state the slave publishes (raw/state, before the relay's 100 ms), an outsider puts a predicted
next one (same epoch, n + 1, e-stop latched, holding) straight on the delivered key (state): it reaches the
master about 100 ms before the genuine n + 1. The master must count the genuine copies as conflicts (not
duplicates), stop commanding, and never show or record the forged latch; the run's verdict says so. The same
on commands (raw/command -> command, the model and reference 3 mm off): the slave trips, latched, and rests.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from common.lab.harness.processes import launch, stop_all
from common.messages import LATCH_ESTOP
from common.timeseries import read_series

pytestmark = pytest.mark.realtime

SCEN = "paper-contact-sine"


class Forger:
    """Subscribes to a sender's output before the relay; while active, puts a forged next message on the key the
    relay delivers to."""

    def __init__(self, run: dict, what: str = "state"):
        import zenoh

        from common.codec import Decoder
        from common.transport.config import make_config
        from common.transport.keys import Keys

        self.keys = Keys(run["experiment"])
        self.what = what
        # connected to every loop's session at once (as a peer it receives only what a peer it is connected to
        # publishes; gossip would find the slave too, but not on a deadline)
        self.session = zenoh.open(make_config("peer", None, run["peers"]))
        self.pub = self.session.declare_publisher(self.keys.state if what == "state" else self.keys.command)
        self.dec = Decoder()
        self.active = threading.Event()
        self.seen = self.forged = 0
        self.latest_seq = -1
        self.sub = self.session.declare_subscriber(self.keys.raw_state if what == "state" else self.keys.raw_command,
                                                   self._on)

    def _on(self, sample) -> None:
        from common.codec import encode_command, encode_state

        data = sample.payload.to_bytes()
        m = self.dec.state(data) if self.what == "state" else self.dec.command(data)
        if m is None:
            return
        self.seen += 1
        if self.what == "state":
            self.latest_seq = m.state.seq
            if self.active.is_set():
                st = m.state._replace(seq=m.state.seq + 1)
                self.pub.put(encode_state(m.n + 1, st, m.ts, m.epoch, mode=2, latch=LATCH_ESTOP))
                self.forged += 1
        else:
            c = m.command
            self.latest_seq = c.seq
            if self.active.is_set():
                forged = c._replace(seq=c.seq + 1, model_position_m=c.model_position_m + 0.003,
                                    reference_position_m=c.reference_position_m + 0.003)
                self.pub.put(encode_command(m.n + 1, forged, m.ts, m.epoch))
                self.forged += 1

    def close(self) -> None:
        self.sub.undeclare()
        self.pub.undeclare()
        self.session.close()


def test_forged_states_with_a_genuine_epoch_and_number_are_conflicts_and_never_shown(tmp_path):
    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra={"slave": ["--forever"], "master": ["--forever"]},
                 open_mode=True)  # the outsider of open mode (authenticated by default, it has no route at all)
    forger = Forger(run)
    try:
        deadline = time.monotonic() + 30.0
        while (forger.latest_seq < 2000 or forger.seen < 500) and time.monotonic() < deadline:  # following
            time.sleep(0.01)
        assert forger.latest_seq >= 2000 and forger.seen >= 500, f"the slave's states did not come ({forger.seen})"
        forger.active.set()
        time.sleep(2.0)
        forger.active.clear()
        time.sleep(0.5)
    finally:
        forger.close()
        stop_all(run)
    m = json.loads((tmp_path / "master.json").read_text())
    gate, counters = m["supervisor"]["gate"], m["supervisor"]["counters"]
    assert forger.forged > 1000, forger.forged
    assert gate["conflict"] > 0.5 * forger.forged and gate["duplicate"] < 10, (gate, forger.forged)
    assert counters["conflicts"] == gate["conflict"] and counters["untrusted_ticks"] > 1500, counters
    assert any(e[1] == "conflict" for e in m["supervisor"]["events"])
    series, _ = read_series(tmp_path / "master.parquet")
    latch = np.asarray(series["slave_latch"])
    assert not np.any(latch == LATCH_ESTOP), f"{int(np.sum(latch == LATCH_ESTOP))} rows show the forged latch"
    assert np.any(latch == 0) and np.any(latch == -1)  # armed before the attack, unknown during it
    from common.lab.runs import load_run

    warnings = load_run(tmp_path).verdict().warnings
    assert any("conflicting slave states" in w for w in warnings), warnings


def test_forged_commands_with_a_genuine_epoch_and_number_trip_the_slave(tmp_path):
    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra={"slave": ["--forever"], "master": ["--forever"]},
                 open_mode=True)  # the outsider of open mode (authenticated by default, it has no route at all)
    forger = Forger(run, "command")
    try:
        deadline = time.monotonic() + 30.0
        while (forger.latest_seq < 2000 or forger.seen < 500) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert forger.latest_seq >= 2000 and forger.seen >= 500, f"the master's commands did not come ({forger.seen})"
        forger.active.set()
        time.sleep(1.0)
        forger.active.clear()
        time.sleep(1.0)
    finally:
        forger.close()
        stop_all(run)
    s = json.loads((tmp_path / "slave.json").read_text())
    sv = s["supervisor"]
    assert forger.forged > 300 and sv["gate"]["conflict"] >= 1 and sv["counters"]["conflicts"] >= 1, sv["gate"]
    assert sv["latch"]["fault"] == "command_conflict" and not sv["latch"]["armed"], sv["latch"]
    assert sv["counters"]["rests"].get("command_conflict") == 1, sv["counters"]["rests"]
    assert any(e[1] == "trip" and e[2] == "command_conflict" for e in sv["events"])
    series, _ = read_series(tmp_path / "slave.parquet")
    assert series["resting"][-1] == 1.0 and series["latch"][-1] == 2.0  # at rest, waiting for an arm
