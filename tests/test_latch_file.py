"""slave/latch_file.py with slave/latch.py: a latch change acts at once and is reported to the other
stations once the file holds it, so that an e-stop a station saw engaged survives a kill of the slave
(seen in CI: a slave killed right after its state said "e-stop" came up armed, the write not yet done)."""

from __future__ import annotations

import json
import threading
import time

from slave.latch import LatchState, SafetyLatch
from slave.latch_file import FileLatchStore


def _wait(cond, timeout_s: float = 10.0) -> None:
    t_end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < t_end, "timed out"
        time.sleep(0.005)


def test_an_estop_is_reported_only_once_written_and_a_restart_comes_up_latched(tmp_path, monkeypatch):
    path = tmp_path / "latch.json"
    store = FileLatchStore(path)
    latch = SafetyLatch(store)
    assert latch.reported == LatchState() and not latch.blocked  # no file: a fresh slave, armed
    gate = threading.Event()
    real_write = store._write

    def slow_write(state):  # a disk that takes its time (fsync on a loaded machine)
        gate.wait(10.0)
        real_write(state)

    monkeypatch.setattr(store, "_write", slow_write)
    latch.engage("viz")
    assert latch.blocked  # the stop acts at once
    time.sleep(0.05)
    assert latch.reported.estop is False and not path.exists()  # not reported before it is stored
    gate.set()
    _wait(lambda: latch.reported.estop)
    assert json.loads(path.read_text())["estop"] is True
    restarted = SafetyLatch(FileLatchStore(path))  # what the process killed now would come up as
    assert restarted.blocked and restarted.reported.estop and restarted.restored
    store.close()


def test_a_failed_write_reports_the_state_itself(tmp_path):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    store = FileLatchStore(blocker / "latch.json")  # its directory cannot be made
    latch = SafetyLatch(store)
    latch.engage("master")
    _wait(lambda: store.errors)
    assert store.stored() is None and latch.reported.estop and latch.blocked
    store.close()
