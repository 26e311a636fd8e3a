"""teleop viz: the rerun feeder (offline, into an .rrd), the status line, and a real run saved as .rrd."""

import json
import math

import numpy as np
import pytest

from common.codec import decode_telemetry, encode_telemetry
from common.status import StatusTracker, format_status
from common.lab.rerun_sinks import rrd_ticks
from common.lab.viz import ENTITY_PATHS, VIEWS, ClockMap, RerunFeeder, blueprint

SLAVE_COLS = ("tick", "time_s", "x_master_delayed", "x_slave", "x_encoder", "x_virtual", "i_command", "u_smc",
              "dob_estimate", "current", "f_env", "delay_forward", "resting", "lateness_s", "compute_s", "skipped")
MASTER_COLS = ("tick", "time_s", "x_master", "x_estimate", "v_estimate", "x_model", "v_model", "i_command",
               "delay_backward", "linked", "lateness_s", "compute_s", "skipped")


def _batch(role, n, row0, cols, rows=50):
    t = np.arange(row0, row0 + rows)
    data = {}
    for c in cols:
        if c == "tick":
            data[c] = t.astype(float)
        elif c == "time_s":
            data[c] = t * 1e-3
        elif c == "x_slave":
            data[c] = np.sin(t * 1e-3) * 1e-3
        elif c == "x_virtual":
            data[c] = np.sin(t * 1e-3) * 1e-3 + 20e-6
        elif c == "x_master_delayed":
            data[c] = np.sin(t * 1e-3) * 1e-3 - 100e-6
        elif c == "lateness_s":
            data[c] = np.full(rows, 1e-4)
        elif c in ("delay_forward", "delay_backward"):
            data[c] = np.full(rows, 0.1)
        else:
            data[c] = np.zeros(rows)
    return decode_telemetry(encode_telemetry(role, n, row0, data))


def _relay_batch(n, arrival0, rows=200, lost_every=50):
    d = np.arange(rows) % 2
    arr = arrival0 + np.arange(rows) * 0.5e-3
    held = np.where(np.arange(rows) % lost_every == 7, np.nan, 0.1)
    cols = {"direction": d.astype(float), "arrival_s": arr, "intended_delay_s": np.full(rows, 0.1),
            "held_delay_s": held, "error_s": np.where(np.isnan(held), np.nan, 1e-5)}
    return decode_telemetry(encode_telemetry("netem", n, n * rows, cols))


def test_blueprint_has_every_view():
    bp = blueprint()
    assert bp is not None
    origins = {o for o, _ in VIEWS}
    assert {p.rsplit("/", 1)[0] for p in ENTITY_PATHS} == origins


def test_feeder_writes_every_tick_to_rrd(tmp_path):
    import rerun as rr

    path = tmp_path / "t.rrd"
    rec = rr.RecordingStream("teleop", recording_id="exp-test")
    rec.set_sinks(rr.FileSink(str(path)), default_blueprint=blueprint())
    f = RerunFeeder(rec)
    t0 = 1000.0  # receiver clock of tick 0; relay clock = receiver clock + 0 here
    for k in range(20):  # 1000 ticks in 20 batches of 50, relay batches every 5
        items = [(t0 + (50 * k + 50) * 1e-3 + 2e-4, _batch("slave", k, 50 * k, SLAVE_COLS)),
                 (t0 + (50 * k + 50) * 1e-3 + 2e-4, _batch("master", k, 50 * k, MASTER_COLS))]
        if k % 5 == 4:
            b = _relay_batch(k // 5, t0 + (k - 4) * 50e-3)
            last = b.columns["arrival_s"][-1] + 0.1
            items.append((last + 1e-4, b))
        f.consume(items)
    f.close()
    rec.flush()
    rec.disconnect()
    ticks = rrd_ticks(path)
    assert set(ENTITY_PATHS) <= set(ticks)
    from common.lab.viz import BILATERAL_PATHS

    assert not set(BILATERAL_PATHS) & set(ticks)  # a scripted master's run: no bilateral entities
    for p in ENTITY_PATHS:
        if not p.startswith(("/loss", "/delays/relay")):
            assert ticks[p].size == 1000 and ticks[p][0] == 0 and ticks[p][-1] == 999, p
    # relay rows on the run's time line (ns): first packet near t = 0, lost ones not drawn as delays
    assert abs(ticks["/delays/relay_forward"][0]) < 2e6
    assert ticks["/delays/relay_forward"].size == 400  # the lost packets are all odd rows: backward
    assert ticks["/delays/relay_backward"].size == 400 - 16
    assert f.packets == [400, 400] and f.lost == [0, 16]


def test_feeder_logs_the_bilateral_entities_when_the_columns_are_there(tmp_path):
    import rerun as rr

    from common.sim_columns import BILATERAL_MASTER_COLUMNS, BILATERAL_SLAVE_COLUMNS
    from common.lab.viz import BILATERAL_PATHS, BILATERAL_VIEWS

    assert {p.rsplit("/", 1)[0] for p in BILATERAL_PATHS} <= {o for o, _ in VIEWS + BILATERAL_VIEWS}
    path = tmp_path / "b.rrd"
    rec = rr.RecordingStream("teleop", recording_id="exp-bilateral")
    rec.set_sinks(rr.FileSink(str(path)), default_blueprint=blueprint())
    f = RerunFeeder(rec)
    for k in range(4):
        f.consume([(1000.0 + (50 * k + 50) * 1e-3, _batch("slave", k, 50 * k, SLAVE_COLS + BILATERAL_SLAVE_COLUMNS)),
                   (1000.0 + (50 * k + 50) * 1e-3, _batch("master", k, 50 * k, MASTER_COLS + BILATERAL_MASTER_COLUMNS))])
    f.close()
    rec.flush()
    rec.disconnect()
    ticks = rrd_ticks(path)
    for p in BILATERAL_PATHS:
        assert ticks[p].size == 200, p
    # a scripted master's run has none of them (test_feeder_writes_every_tick_to_rrd's run)


def test_clock_map_estimates_offsets():
    c = ClockMap()
    c.see_ticks(10.0 + 0.050 + 0.0003, np.arange(50) * 1e-3)  # tick 0 at receiver time 10.0
    c.see_ticks(10.0 + 0.100 + 0.0001, (50 + np.arange(50)) * 1e-3)
    cols = {"arrival_s": np.array([4.0, 4.01]), "held_delay_s": np.array([0.1, 0.1])}
    c.see_relay(10.0 - 4.0 + 4.11 + 0.0002, cols)  # relay clock = receiver clock - 6
    assert c.ready
    assert math.isclose(float(c.run_time(np.array([4.0]))[0]), 0.0, abs_tol=1e-3)  # relay 4.0 = receiver 10.0 = tick 0


def test_status_line_formatter():
    s = {"elapsed_s": 12.345, "rate_hz": {"master": 999.6, "slave": 1000.2},
         "lateness_p99_s": {"master": 0.00041, "slave": 0.00052}, "skipped": {"master": 0, "slave": 3},
         "delay_forward_s": 0.12, "delay_backward_s": 0.1, "relay_held_s": {"forward": 0.1201, "backward": 0.1},
         "relay_loss": {"forward": 0.01, "backward": 0.009}, "e_mf_max_m": 35e-6, "e_trk_max_m": 104e-6}
    line = format_status(s)
    assert line == ("t 12.3 s | rate m 1000 s 1000 Hz | late p99 m 0.41 s 0.52 ms | skip m 0 s 3 | "
                    "delay fwd 120.0 bwd 100.0 ms | relay 120.1/100.0 ms loss 1.0/0.9 % | e_mf 35 µm e_trk 104 µm")
    assert "\n" not in line and "\r" not in line
    empty = format_status({})
    assert empty.startswith("t - s | rate m - s - Hz") and "relay" not in empty
    assert len(format_status(s, width=40)) == 40


def test_status_tracker_from_batches():
    tr = StatusTracker(window_s=1.0)
    for k in range(10):
        tr.feed(_batch("slave", k, 50 * k, SLAVE_COLS), 100.0 + 0.05 * k)
        tr.feed(_batch("master", k, 50 * k, MASTER_COLS), 100.0 + 0.05 * k)
    tr.feed(_relay_batch(0, 5.0), 100.45)
    s = tr.snapshot(100.5)
    assert math.isclose(s["elapsed_s"], 0.499)
    assert 900 < s["rate_hz"]["slave"] < 1100
    assert math.isclose(s["lateness_p99_s"]["master"], 1e-4)
    assert math.isclose(s["e_mf_max_m"], 20e-6, rel_tol=1e-6) and math.isclose(s["e_trk_max_m"], 100e-6, rel_tol=1e-6)
    assert math.isclose(s["delay_forward_s"], 0.1) and s["relay_loss"] == {"forward": 0.0, "backward": 0.04}
    assert "e_mf 20 µm e_trk 100 µm" in format_status(s)


@pytest.mark.realtime
def test_demo_saves_rrd_with_every_tick(tmp_path):
    from common.lab.harness.demo_run import run_demo
    from common.timeseries import read_series

    summary = run_demo("paper-contact-sine", duration=3.0, out=tmp_path, startup_s=2.0, viz="none", compare_sim=False)
    assert summary["exit_codes"].get("viz") == 0, summary["exit_codes"]
    assert summary["rrd"] == str(tmp_path / "demo.rrd")
    ticks = rrd_ticks(tmp_path / "demo.rrd")
    missing = set(ENTITY_PATHS) - set(ticks)
    assert not missing, missing
    n_slave = read_series(tmp_path / "slave.parquet")[0]["tick"].size
    n_master = read_series(tmp_path / "master.parquet")[0]["tick"].size
    assert n_slave >= 2900
    for p in ENTITY_PATHS:
        if p.startswith(("/loss", "/delays/relay")):
            continue
        n = n_master if p in ("/positions/x_master", "/delays/backward", "/timing/master_lateness") else n_slave
        assert ticks[p].size >= 0.99 * n, (p, ticks[p].size, n)
    relay = read_series(tmp_path / "netem.parquet")[0]  # what the relay itself recorded, packet by packet
    for k, name in ((0, "forward"), (1, "backward")):
        sel = relay["direction"] == k
        delivered = int(np.isfinite(relay["held_delay_s"][sel]).sum())
        assert delivered > 0
        # the relay keeps its last partial telemetry batch (< 200 packets) out of the telemetry
        assert ticks[f"/delays/relay_{name}"].size >= delivered - 200, (name, ticks[f"/delays/relay_{name}"].size, delivered)
    viz = json.loads((tmp_path / "viz.json").read_text())
    assert viz["decode"]["dropped_total"] == 0 and not viz["errors"]
