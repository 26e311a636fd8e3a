"""What a demo run leaves behind: the processes it launched that still run (common/lab/harness/processes.py
leftover_processes: the roles a run launches that name its experiment, not a recorder a user attached to it),
and a void run's spooled rows, which its warning names with the command that recovers them."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from common.lab.harness.processes import leftover_processes


def test_a_launched_role_left_is_counted_and_an_attached_recorder_is_not():
    exp = "leftover-test-7731"
    sleeper = "import time; time.sleep(30)"
    procs = {name: subprocess.Popen([sys.executable, "-c", sleeper, name, "--experiment", exp])
             for name in ("record", "slave")}
    try:
        t_end = time.monotonic() + 30.0
        while not all(exp.encode() in Path(f"/proc/{p.pid}/cmdline").read_bytes() for p in procs.values()):
            assert time.monotonic() < t_end, "the processes did not start"  # exec'd: readiness, not a sleep
            time.sleep(0.01)
        assert leftover_processes(exp) == [procs["slave"].pid]
    finally:
        for p in procs.values():
            p.kill()
            p.wait()
    assert leftover_processes(exp) == []


def test_a_void_demo_names_the_spooled_rows_and_teleop_recover(tmp_path):
    """A slave that died (its drive raising) leaves slave.rows and no series: the demo's void warning says how to
    get the run back."""
    from common.lab.harness.demo_run import summarize
    from common.scenarios import load_scenario

    (tmp_path / "slave.rows").write_bytes(b"")
    s = summarize(tmp_path, load_scenario("paper-free-sine"), "x", {"slave": 1, "master": 0}, "relay")
    (w,) = [w for w in s["warnings"] if w.startswith("void run: no slave series")]
    assert f"slave.rows kept what the processes recorded: teleop recover {tmp_path}" in w, w
