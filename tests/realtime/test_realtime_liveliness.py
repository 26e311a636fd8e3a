"""Real processes over loopback: a killed master or slave is noticed by its peer within 100 ms
(liveliness tokens), the slave rests while the master is gone and resumes when a new one comes."""

import json
import signal
import subprocess
import time

import msgpack
import pytest

from common.lab.harness.processes import launch, stop_all, teleop_cmd
from state_probe import StateProbe

pytestmark = pytest.mark.realtime


def _first_loss(events, role, after):
    for t, r, alive in events:
        if r == role and not alive and t >= after:
            return t
    return None


def test_kill_is_detected_and_slave_rests_then_resumes(tmp_path):
    forever = {"slave": ["--forever"], "master": ["--forever"]}
    run = launch("paper-contact-sine", [], tmp_path, startup_s=2.0, extra=forever, open_mode=True)
    procs = run["procs"]
    master2 = None
    probe = StateProbe(run)
    try:
        # readiness, not fixed sleeps: 1.5 s of commanding, the slave holding, the new master commanding
        probe.wait(lambda m: m.state.command_seq > 1500, 30.0, "1.5 s of commands in force at the slave")
        assert all(p.poll() is None for p in procs.values()), "a process died early"
        t_kill = time.perf_counter()  # CLOCK_MONOTONIC, the processes' clock too
        procs["master"].send_signal(signal.SIGKILL)
        procs["master"].wait(5)
        probe.wait(lambda m: m.mode == 2, 10.0, "the slave holding")
        master2 = subprocess.Popen(teleop_cmd("master", "paper-contact-sine", "--experiment", run["experiment"],
                                              "--connect", run["hub"], "--forever", "--out", str(tmp_path), "--open"),
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        # the new master (its ticks from 0) seen, anchored on and followed for 1.2 s of its commands
        probe.wait(lambda m: m.mode == 0 and 1200 < m.state.command_seq < 100_000, 60.0,
                   "the slave following the new master")
        t_kill_slave = time.perf_counter()
        procs["slave"].send_signal(signal.SIGKILL)
        procs["slave"].wait(5)
        time.sleep(0.5)
    finally:
        probe.close()
        if master2 is not None:
            master2.send_signal(signal.SIGTERM)
            master2.wait(10)
        stop_all(run)
    assert master2.returncode == 0
    # The slave was SIGKILLed: its report is not there, so the slave side is checked by a second
    # look below; the new master's report says when it saw the slave go.
    m = json.loads((tmp_path / "master.json").read_text())
    t_seen = _first_loss(m["peer_events"], "slave", t_kill_slave)
    assert t_seen is not None and t_seen - t_kill_slave < 0.100, (t_seen, t_kill_slave)
    assert m["link"]["links_regained"] + (1 if m["commands_sent"] else 0) >= 1
    assert m["commands_sent"] > 1000  # the new master commanded the resting slave


def test_slave_detects_master_loss_and_rests(tmp_path):
    forever = {"slave": ["--forever"], "master": ["--forever"]}
    run = launch("paper-contact-sine", [], tmp_path, startup_s=2.0, extra=forever, open_mode=True)
    procs = run["procs"]
    from common.transport.config import make_config
    from common.transport.endpoint import Endpoint
    from common.transport.keys import Keys

    watch = StateProbe(run)
    try:
        watch.wait(lambda m: m.state.command_seq > 1500, 30.0, "1.5 s of commands in force at the slave")
        # Garbage on the slave's command key must be counted and dropped, never applied or fatal.
        keys = Keys(run["experiment"])
        probe = Endpoint("probe", keys, make_config("peer", None, [run["hub"]]), watch=False)
        try:
            pub = probe.publisher(keys.command)
            time.sleep(0.3)
            for i in range(50):
                pub.put(b"\xc1 not msgpack")
                pub.put(msgpack.packb({"v": 99, "k": "cmd"}))
                pub.put(msgpack.packb({"v": 2, "k": "cmd", "n": 1, "e": 5, "tick": 10, "t": 0.0, "ts": 1.0,
                                       "i": 1e9, "xn": 0.0, "vn": 0.0, "xr": 0.0, "vr": 0.0}))
                time.sleep(0.002)
            time.sleep(0.3)
        finally:
            probe.close()
        assert procs["slave"].poll() is None
        t_kill = time.perf_counter()
        procs["master"].send_signal(signal.SIGKILL)
        procs["master"].wait(5)
        watch.wait(lambda m: m.mode == 2, 10.0, "the slave resting")
        rested = watch.latest.state.seq  # then 0.7 s of rest (its stillness is checked below)
        watch.wait(lambda m: m.state.seq > rested + 700, 10.0, "0.7 s of rest")
    finally:
        watch.close()
        stop_all(run)
    assert procs["slave"].returncode == 0
    s = json.loads((tmp_path / "slave.json").read_text())
    t_seen = _first_loss(s["peer_events"], "master", t_kill)
    assert t_seen is not None and t_seen - t_kill < 0.100, (t_seen, t_kill)
    assert s["link"]["rests_link"] == 1
    dropped = s["decode"]["dropped"]
    assert dropped.get("malformed", 0) >= 50 and dropped.get("version", 0) >= 50 and dropped.get("out_of_range", 0) >= 50
    from common.timeseries import read_series

    series, _ = read_series(tmp_path / "slave.parquet")
    rest = series["resting"] > 0.5
    assert rest.any()
    # At rest: no command current, and the slave has stopped: over the last 0.3 s of rest it moves by
    # less than 20 um (it moves by millimetres per 0.3 s while commanded).
    import numpy as np

    i_rest = np.where(rest)[0]
    assert np.all(series["i_command"][i_rest] == 0.0)
    tail = series["x_slave"][i_rest[-300:]]
    assert i_rest.size > 600 and np.ptp(tail) < 20e-6, np.ptp(tail)
