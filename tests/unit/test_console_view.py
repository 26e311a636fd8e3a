"""common/console/bridge.view_of: the page's view from the last telemetry rows (no zenoh): the slave as it reaches
the master, its mode and latch come from the master's row (the state it plays), and the status says why not fine."""

from __future__ import annotations

from common.console.bridge import PEERS, view_of

FRESH = {"master": True, "slave": True}
SLAVE = {"x_slave": 0.0101, "x_virtual": 0.0102, "x_master_delayed": 0.0103, "x_wall": 0.02, "f_env": 0.5,
         "delay_forward": 0.1, "mode": 0.0, "latch": 0.0}


def master_row(**kw) -> dict[str, float]:
    row = {"x_master": 0.011, "x_model": 0.0111, "x_estimate": 0.0105, "delay_backward": 0.1, "estop": 0.0,
           "slave_mode": 0.0, "slave_latch": 0.0, "x_slave_played": 0.0099, "linked": 1.0}
    row.update(kw)
    return row


def test_a_played_state_gives_the_slave_as_it_reaches_the_master_and_a_fine_status():
    v = view_of(master_row(), SLAVE, FRESH, set(PEERS))
    assert v["values"]["slave_arrived"] == 0.0099 and v["values"]["slave"] == 0.0101
    assert v["values"]["target"] == 0.011 and v["values"]["master"] == 0.0111
    assert v["status"] == "link: fine; slave: following, armed; e-stop: released" and v["ok"]
    assert abs(v["values"]["tracking_error"] - 0.0002) < 1e-12


def test_before_the_first_state_the_arrived_slave_is_unknown_and_the_status_says_so():
    v = view_of(master_row(slave_latch=-1.0, slave_mode=-1.0), SLAVE, FRESH, set(PEERS))
    assert v["values"]["slave_arrived"] is None  # the master's row holds the anchor then, not a state
    assert "slave: no state yet" in v["status"] and not v["ok"]


def test_an_engaged_latch_of_the_played_state_is_an_e_stop():
    v = view_of(master_row(slave_latch=1.0, slave_mode=2.0), SLAVE, FRESH, set(PEERS))
    assert v["estop"] and not v["ok"]
    assert "slave: holding, e-stop engaged" in v["status"] and "e-stop: ENGAGED" in v["status"]


def test_a_missing_or_silent_peer_is_named():
    v = view_of(master_row(), SLAVE, FRESH, {"master", "slave"})
    assert v["status"].startswith("link: netem not seen") and not v["ok"]
    v = view_of(master_row(), SLAVE, {"master": True, "slave": False}, set(PEERS))
    assert v["status"].startswith("link: slave silent") and not v["ok"]


def test_no_telemetry_at_all_is_no_state_and_no_values():
    v = view_of({}, {}, {"master": False, "slave": False}, set())
    assert v["values"]["slave_arrived"] is None and v["values"]["slave"] is None
    assert "no state yet" in v["status"] and not v["ok"]


def test_the_status_says_why_the_slave_rests():
    """A force trip: the state the master plays says holding, waiting to be re-armed; the slave's own row says why."""
    from common.rest_causes import rest_code

    tripped = dict(SLAVE, mode=2.0, latch=2.0, resting=1.0, rest_cause=float(rest_code("force")))
    v = view_of(master_row(slave_latch=2.0, slave_mode=2.0), tripped, FRESH, set(PEERS))
    assert "slave: holding, waiting to be re-armed (tripped: force limit)" in v["status"] and not v["ok"]
    v = view_of(master_row(), dict(SLAVE, rest_cause=0.0), FRESH, set(PEERS))
    assert v["status"] == "link: fine; slave: following, armed; e-stop: released"


def test_under_an_e_stop_the_input_is_held_not_lost():
    """The master takes no samples while it does not command, so its filter counts them lost; the page is there."""
    v = view_of(master_row(slave_latch=1.0, slave_mode=2.0, estop=1.0, input_lost=1.0), SLAVE, FRESH, set(PEERS))
    assert "input: not taken, target held" in v["status"] and "lost" not in v["status"]
    v = view_of(master_row(input_lost=1.0), SLAVE, FRESH, set(PEERS))  # commanding, and no input: lost
    assert "input: lost, target stopped" in v["status"]
