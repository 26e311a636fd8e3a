"""One slave to a latch file, on the real processes (slave/latch_file.py's lock): a second ``teleop slave`` on the
latch file of one that runs is refused before it opens a session (exit 2, naming the holder's pid), and the one
that runs goes on; once it has exited, its lock is gone."""

from __future__ import annotations

import os
import subprocess
import time

import pytest

from common.lab.harness.processes import stop_process, teleop_cmd
from tests.realtime.test_faults import _zenoh_config

pytestmark = pytest.mark.realtime


def test_a_second_slave_on_the_latch_file_of_a_running_one_is_refused(tmp_path):
    from slave.latch_file import FileLatchStore

    latch = tmp_path / "latch.json"
    argv = [*teleop_cmd(), "slave", "paper-contact-sine", "--experiment", f"latch-lock-{os.getpid()}",
            "--open", "--zenoh-config", _zenoh_config(tmp_path), "--latch-file", str(latch), "--forever"]
    log = open(tmp_path / "first.log", "wb")
    first = subprocess.Popen([*argv, "--out", str(tmp_path / "first")], stdout=log, stderr=subprocess.STDOUT)
    try:
        lock = latch.with_name(latch.name + ".lock")
        t_end = time.monotonic() + 60.0
        while not (lock.exists() and lock.read_text().strip() == str(first.pid)):  # ready: it holds the lock
            assert first.poll() is None, (tmp_path / "first.log").read_text()
            assert time.monotonic() < t_end, "the first slave never took the latch file's lock"
            time.sleep(0.05)
        second = subprocess.run([*argv, "--out", str(tmp_path / "second")], capture_output=True, text=True,
                                timeout=120)
        assert second.returncode == 2, (second.returncode, second.stderr)
        assert f"another slave (pid {first.pid}) holds this latch file" in second.stderr, second.stderr
        assert first.poll() is None  # the first goes on
    finally:
        stop_process(first, timeout=30.0)
        log.close()
    store = FileLatchStore(latch)
    store.acquire()  # the first gone: free
    store.close()
