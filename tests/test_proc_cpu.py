"""benchmarks.proc_cpu: CPU of a process and its threads from /proc, as teleop bench cpu reads it."""

import os
import threading
import time

import pytest

from benchmarks.proc_cpu import Snapshot, _stat, snapshot, usage


def test_stat_parses_a_comm_with_spaces_and_parentheses(tmp_path):
    f = tmp_path / "stat"
    # pid (comm) state ppid ... field 14 utime = 70, field 15 stime = 5
    f.write_text("1234 (a (b) c) S 1 2 3 4 5 6 7 8 9 10 70 5 0 0 20 0 3 0 100\n")
    assert _stat(str(f)) == ("a (b) c", 75)


def test_a_busy_thread_shows_under_its_name_and_in_the_process():
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            pass

    t = threading.Thread(target=spin, name="busy-bench")
    t.start()
    try:
        a = snapshot(os.getpid())
        deadline = time.monotonic() + 0.6
        while time.monotonic() < deadline:
            time.sleep(0.01)
        b = snapshot(os.getpid())
    finally:
        stop.set()
        t.join()
    u = usage(a, b)
    assert u["wall_s"] >= 0.6
    assert u["process_percent"] > 20.0  # the spinning thread, on a loaded machine still a good share of a core
    one_tick = 100.0 / (os.sysconf("SC_CLK_TCK") * u["wall_s"])  # the /proc resolution, in % of a core
    # the threads add up to the process (less what ended meanwhile), each to within a clock tick
    assert abs(sum(u["threads"].values()) - u["process_percent"]) <= one_tick * (len(b.threads) + 1)
    assert any(name.endswith("(main)") for name in u["threads"])


def test_usage_refuses_snapshots_of_two_processes():
    a = Snapshot(1, 0.0, 0)
    with pytest.raises(ValueError):
        usage(a, Snapshot(2, 1.0, 0))
    with pytest.raises(ValueError):
        usage(a, Snapshot(1, 0.0, 0))
