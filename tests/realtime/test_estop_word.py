"""The e-stop keeps its word, on the real processes over loopback (issue: "The e-stop keeps its word"):

- ``teleop estop`` confirms what holds: a release by another station within its hold time makes it fail,
  naming the station;
- an engage the slave could not store (its latch's temporary path made a directory) is reported "NOT
  persisted" and ``teleop estop`` exits non-zero; the slave killed and restarted on that store says so at
  start, refuses to arm, and a fresh master does not move it.
"""

from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest

from common.lab.harness.processes import launch, stop_all, teleop_cmd
from common.messages import LATCH_ESTOP_UNSTORED, LATCH_UNSTORED
from common.timeseries import read_series

from tests.realtime.test_faults import SCEN, StateProbe, _extra, _latch, _report, _restart  # the fault harness

pytestmark = pytest.mark.realtime


def _following(m) -> bool:
    return m.latch == 0 and m.mode == 0 and m.state.command_seq > 0


def _wait_log(path, text: str, timeout_s: float) -> float:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if path.exists() and text in path.read_text(errors="replace"):
            return time.monotonic() - t0
        time.sleep(0.02)
    raise AssertionError(f"{path.name}: no line with {text!r} within {timeout_s} s:\n{path.read_text()[-2000:]}")


def test_estop_fails_on_a_release_in_its_hold_and_on_a_store_that_cannot_keep_it(tmp_path):
    run = launch(SCEN, [], tmp_path, startup_s=2.0, extra=_extra(tmp_path), open_mode=True)  # the probes are peers
    probe = StateProbe(run)
    try:
        probe.wait(lambda m: m.state.seq > 1500 and _following(m), 20.0, "the slave following")
        # 1. a release by another station while teleop estop holds
        estop = subprocess.Popen(teleop_cmd("estop", "--station", "viz", "--hold", "20", "--experiment",
                                            run["experiment"], "--connect", run["hub"], "--timeout", "5", "--open"),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        probe.wait(lambda m: m.latch == 1, 10.0, "the e-stop engaged")
        r = _latch(run, "estop", "--release")  # station master: allowed to release
        assert r.returncode == 0, r.stderr
        _, err = estop.communicate(timeout=30)
        assert estop.returncode == 2 and "release from master" in err, (estop.returncode, err)
        r = _latch(run, "arm")
        assert r.returncode == 0, r.stderr
        probe.wait(_following, 10.0, "re-armed and following")

        # 2. an engage that cannot be stored
        (tmp_path / "slave-latch.json.tmp").mkdir()
        r = _latch(run, "estop", "--station", "viz")
        assert r.returncode == 2 and "NOT persisted" in r.stderr, (r.returncode, r.stderr)
        probe.wait(lambda m: m.latch == LATCH_ESTOP_UNSTORED and m.mode == 2, 5.0, "stopped, NOT persisted")
        _wait_log(run["out"] / "slave.log", "LATCH NOT PERSISTED", 5.0)
        old = probe.latest.epoch
        run["procs"]["slave"].send_signal(signal.SIGKILL)
        run["procs"]["slave"].wait(5)
        _restart(run, "slave", "slave2.log")
        said_s = _wait_log(run["out"] / "slave2.log", "refuses to arm", 10.0)
        probe.wait(lambda m: m.epoch != old and m.state.seq > 300, 20.0, "the restarted slave running")
        assert probe.latest.latch == LATCH_UNSTORED and probe.latest.mode == 2, probe.latest
        r = _latch(run, "arm", timeout_s=1.5)
        assert r.returncode != 0, r.stderr  # refused: the store cannot keep it
        run["procs"]["master"].send_signal(signal.SIGKILL)  # a fresh master
        run["procs"]["master"].wait(5)
        _restart(run, "master", "master2.log")
        k_master = probe.latest.state.seq
        probe.wait(lambda m: m.state.seq > k_master + 3000, 30.0, "3 s of the slave beside the fresh master")
        assert probe.latest.latch == LATCH_UNSTORED and probe.latest.mode == 2, probe.latest
    finally:
        probe.close()
        stop_all(run)
    s = _report(tmp_path, "slave")  # the restarted slave's
    sv = s["supervisor"]
    assert sv["counters"]["commands"] == 0, sv["counters"]  # no command of the fresh master was taken
    assert sv["latch"]["store_error"] and sv["latch"]["refused_unstored"] >= 1, sv["latch"]
    series, _ = read_series(tmp_path / "slave.parquet")
    x = np.asarray(series["x_slave"])
    assert x.size > 2000 and np.ptp(x[300:]) < 5e-6, np.ptp(x[300:])  # held where it stopped
    print(f"e-stop: release in the hold named; not persisted: restarted slave said so {said_s:.2f} s after "
          f"start, held {x.size} rows (ptp {np.ptp(x[300:]) * 1e6:.2f} um) beside a fresh master")
