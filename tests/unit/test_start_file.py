"""The readiness start of teleop demo: the loops wait for their tick-0 instant in --start-file, written once relay,
slave and master are set up (common/transport/args.py wait_for_start, common/lab/harness/processes.py start_when_ready),
so that a process slow to start on a loaded machine (calibration, connecting) is not a late start of its loop."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import pytest

from common.lab.harness.processes import READY_MARGIN_S, start_when_ready
from common.transport.args import START_SETTLE_S, grid_instant, ready_marker, wait_for_start

T = 1e-3


def _later(delay_s: float, fn) -> threading.Thread:
    th = threading.Thread(target=lambda: (time.sleep(delay_s), fn()), daemon=True)
    th.start()
    return th


def test_a_loop_says_ready_then_takes_its_instant_from_the_file(tmp_path):
    f = tmp_path / "start.json"
    marker = ready_marker(f, "slave")
    got = []
    th = threading.Thread(target=lambda: got.append(wait_for_start(f, "slave")), daemon=True)
    th.start()
    t_wait = time.monotonic() + 10.0
    while not marker.exists() and time.monotonic() < t_wait:  # readiness, not a fixed sleep
        time.sleep(0.005)
    assert marker.exists() and not got  # ready, and waiting
    f.write_text(json.dumps({"master": 1234.5, "slave": 1234.5005}))
    th.join(10.0)
    assert got == [1234.5005]


def test_a_file_caught_half_written_is_read_again_and_one_that_stays_empty_is_refused(tmp_path):
    """By hand (``echo ... > PATH``) the waiter may see the file truncated before its text is in."""
    f = tmp_path / "start.json"
    f.write_text("")
    th = _later(0.2, lambda: f.write_text(json.dumps({"slave": 7.25})))
    assert wait_for_start(f, "slave") == 7.25
    th.join()
    f.write_text('{"slave": 7.')
    t0 = time.monotonic()
    with pytest.raises(SystemExit, match="no start instant for slave"):
        wait_for_start(f, "slave")
    assert time.monotonic() - t0 >= START_SETTLE_S


def test_a_stop_signal_while_waiting_starts_now_and_a_bad_file_is_refused(tmp_path):
    f = tmp_path / "start.json"
    t0 = time.time()
    assert t0 <= wait_for_start(f, "master", stopped=lambda: True) <= time.time()
    f.write_text(json.dumps({"slave": 1.0}))
    with pytest.raises(SystemExit, match="no start instant for master"):
        wait_for_start(f, "master")
    f.write_text(json.dumps({"master": float("nan")}))
    with pytest.raises(SystemExit, match="not finite"):
        wait_for_start(f, "master")


def test_tick_0_waits_for_the_last_process_to_be_set_up(tmp_path):
    """The relay's line and the two loops' markers: tick 0 comes READY_MARGIN_S after the last (the slave, set
    up 1.5 s late here), not at the earliest instant asked, on the tick grid; the slave half a period later."""
    f = tmp_path / "start.json"
    sleeper = [sys.executable, "-c", "import time; time.sleep(30)"]
    procs = {r: subprocess.Popen(sleeper) for r in ("netem", "slave", "master")}
    try:
        (tmp_path / "netem.log").write_bytes(b"teleop netem: experiment x, forward: constant\n")
        ready_marker(f, "master").write_text("1")
        said = []
        _later(1.5, lambda: (said.append(time.time()), ready_marker(f, "slave").write_text("2")))
        earliest = time.time() + 0.2
        at = start_when_ready(procs, tmp_path, f, earliest, T, 0.5e-3)
        assert at >= said[0] + READY_MARGIN_S and at > earliest + 1.0
        assert at == grid_instant(at, T)
        assert json.loads(f.read_text()) == {"master": at, "slave": at + 0.5e-3}
        assert not ready_marker(f, "slave").exists() and not ready_marker(f, "master").exists()
    finally:
        for p in procs.values():
            p.kill()
            p.wait()


def test_a_process_that_exited_is_not_waited_for_and_a_quick_start_keeps_the_earliest_instant(tmp_path):
    f = tmp_path / "start.json"
    gone = subprocess.Popen([sys.executable, "-c", "raise SystemExit(2)"])
    gone.wait()
    ready_marker(f, "master").write_text("1")
    earliest = time.time() + 3.0
    t0 = time.monotonic()
    at = start_when_ready({"slave": gone}, tmp_path, f, earliest, T, 0.5e-3)
    assert time.monotonic() - t0 < 2.0 and at == grid_instant(earliest, T)
