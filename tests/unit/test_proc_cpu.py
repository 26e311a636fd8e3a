"""benchmarks.proc_cpu: CPU of a process and its threads from /proc, as teleop bench cpu reads it."""

import json
import os
import subprocess
import sys

import pytest

from benchmarks.proc_cpu import Snapshot, _stat, snapshot, usage


def test_stat_parses_a_comm_with_spaces_and_parentheses(tmp_path):
    f = tmp_path / "stat"
    # pid (comm) state ppid ... field 14 utime = 70, field 15 stime = 5
    f.write_text("1234 (a (b) c) S 1 2 3 4 5 6 7 8 9 10 70 5 0 0 20 0 3 0 100\n")
    assert _stat(str(f)) == ("a (b) c", 75)


_BUSY_CHILD = """
import json, os, sys, threading, time
from benchmarks.proc_cpu import snapshot, usage
stop = threading.Event()
run = threading.Event()      # set: spin; clear: the spinner parks (no CPU) so that a snapshot is taken at rest
parked = threading.Event()
def spin():
    while not stop.is_set():
        if not run.is_set():
            parked.set()
            run.wait(0.05)
            continue
        parked.clear()
        while run.is_set() and not stop.is_set():
            pass
def at_rest():
    # a snapshot reads the process's stat, then each thread's: not at one instant. With the spinner parked,
    # nothing in the child runs but this thread, so the process and its threads are read at the same counts.
    run.clear()
    parked.wait(5)
    s = snapshot(os.getpid())
    run.set()
    return s
t = threading.Thread(target=spin, name="busy-bench")
t.start()
try:
    a = at_rest()
    deadline = time.monotonic() + 0.6
    while time.monotonic() < deadline:
        time.sleep(0.01)
    b = at_rest()
finally:
    stop.set()
    run.set()
    t.join()
json.dump({"usage": usage(a, b), "threads_at_b": len(b.threads)}, sys.stdout)
"""


def test_a_busy_thread_shows_under_its_name_and_in_the_process():
    # In a fresh interpreter: the test process itself holds threads of earlier tests (zenoh runtimes, writers) that
    # may end between the snapshots, and a thread that ended counts in the process's figure only.
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", _BUSY_CHILD], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    u = got["usage"]
    assert u["wall_s"] >= 0.6
    assert u["process_percent"] > 20.0  # the spinning thread, on a loaded machine still a good share of a core
    one_tick = 100.0 / (os.sysconf("SC_CLK_TCK") * u["wall_s"])  # the /proc resolution, in % of a core
    # the threads add up to the process, each to within a clock tick (no thread ends in the child meanwhile, and
    # both snapshots are taken with the spinner parked)
    assert abs(sum(u["threads"].values()) - u["process_percent"]) <= one_tick * (got["threads_at_b"] + 1)
    assert any(name.endswith("(main)") for name in u["threads"])
    busiest = max(u["threads"].values())
    assert busiest >= 0.8 * u["process_percent"] - one_tick  # the spinner is the busy one, not spread over others


def test_usage_refuses_snapshots_of_two_processes():
    a = Snapshot(1, 0.0, 0)
    with pytest.raises(ValueError):
        usage(a, Snapshot(2, 1.0, 0))
    with pytest.raises(ValueError):
        usage(a, Snapshot(1, 0.0, 0))
