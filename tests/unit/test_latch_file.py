"""slave/latch_file.py with slave/latch.py: a latch change acts at once and is reported to the other
stations once the file holds it, so that an e-stop a station saw engaged survives a kill of the slave; a
store that cannot keep the state (a write that fails, a path that is not a regular file of ours) blocks
the slave, says "NOT persisted" and never arms."""

from __future__ import annotations

import json
import threading
import time

import pytest

from slave.latch import LatchState, SafetyLatch
from slave.latch_file import FileLatchStore, read_state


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
    assert latch.reported.estop is False  # not reported before it is stored
    assert json.loads(path.read_text())["estop"] is False  # (the state it came up with, written at start)
    gate.set()
    _wait(lambda: latch.reported.estop)
    assert json.loads(path.read_text())["estop"] is True
    store.close()  # the process killed (its lock goes with it)
    restarted = SafetyLatch(FileLatchStore(path))  # what it comes up as
    assert restarted.load_error is None and restarted.blocked and restarted.reported.estop and restarted.restored
    restarted.store.close()


def test_a_store_whose_directory_cannot_be_made_never_arms(tmp_path):
    from common.messages import LATCH_ESTOP_UNSTORED
    from common.scenarios import load_scenario
    from slave.supervisor import SlaveSupervisor

    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    said: list[str] = []
    store = FileLatchStore(blocker / "latch.json", on_error=said.append)  # its directory cannot be made
    latch = SafetyLatch(store)
    assert store.error is not None and said and latch.blocked and not latch.arm("master")
    latch.engage("master")
    sup = SlaveSupervisor(load_scenario("paper-contact-sine"), latch)
    assert store.stored() is None and latch.reported.estop and sup.latch_code == LATCH_ESTOP_UNSTORED
    store.close()


# ----------------------------------------------------------------------------- the latch keeps its word


def _engaged_unstored(tmp_path, plant) -> None:
    """An engage whose write fails is NOT persisted: error at once (on_error), the slave blocked, the states'
    latch 3; and a slave restarted on the same path does not arm."""
    from common.messages import LATCH_ESTOP_UNSTORED, LATCH_UNSTORED
    from common.scenarios import load_scenario
    from slave.supervisor import SlaveSupervisor

    path = tmp_path / "latch.json"
    said: list[str] = []
    store = FileLatchStore(path, on_error=said.append)
    sup = SlaveSupervisor(load_scenario("paper-contact-sine"), SafetyLatch(store))
    assert sup.latch.persisted and not sup.latch.blocked
    plant(path.with_name(path.name + ".tmp"))
    sup.latch.engage("viz")
    _wait(lambda: store.error is not None)
    assert said and str(path) in said[0], said
    assert sup.latch.blocked and not sup.latch.persisted and sup.latch_code == LATCH_ESTOP_UNSTORED
    assert json.loads(path.read_text())["estop"] is False  # what a restart would read: armed
    store.close()
    again = FileLatchStore(path, on_error=said.append)  # killed and restarted: the store is proved at start
    latch = SafetyLatch(again)
    assert again.error is not None and latch.blocked
    assert not latch.arm("master") and latch.blocked  # refuses to arm
    sup2 = SlaveSupervisor(load_scenario("paper-contact-sine"), latch)
    assert sup2.resting and sup2.latch_code == LATCH_UNSTORED
    again.close()


def test_an_engage_with_the_tmp_path_a_directory_is_not_persisted(tmp_path):
    _engaged_unstored(tmp_path, lambda tmp: tmp.mkdir())


def test_an_engage_with_the_tmp_path_a_symlink_is_not_persisted(tmp_path):
    _engaged_unstored(tmp_path, lambda tmp: tmp.symlink_to(tmp_path / "elsewhere"))


def test_a_store_that_recovers_is_armed_at_the_next_request_after_one_refusal(tmp_path):
    path = tmp_path / "latch.json"
    tmp = path.with_name(path.name + ".tmp")
    store = FileLatchStore(path, on_error=lambda m: None)
    latch = SafetyLatch(store)
    tmp.mkdir()
    latch.trip("force")
    _wait(lambda: store.error is not None)
    tmp.rmdir()
    assert not latch.arm("master") and latch.refused_unstored == 1  # refused, and the store asked to write again
    _wait(lambda: store.error is None and latch.persisted)
    assert latch.arm("master") and not latch.blocked
    _wait(lambda: latch.persisted)
    store.close()


def test_a_flood_of_arms_on_a_broken_store_says_the_failure_once_and_keeps_a_bounded_record(tmp_path):
    """Each arm refused on a store that cannot write asks it to write again (a store that recovers is armed at
    the next request); 12 000 of them (anyone can put arm/master in open mode) retry as many writes, and each
    fails the same way: the failure is said once on stderr (on_error) and counted, its record bounded; a new
    failure after a recovery is said again."""
    from slave.latch_file import MAX_KEPT_ERRORS

    path = tmp_path / "latch.json"
    tmp = path.with_name(path.name + ".tmp")
    said: list[str] = []
    store = FileLatchStore(path, on_error=said.append)
    latch = SafetyLatch(store)
    tmp.mkdir()
    latch.trip("force")
    _wait(lambda: store.error is not None)
    latch.release("master")
    for _ in range(12_000):
        assert not latch.arm("master")
        time.sleep(0) if _ % 100 else time.sleep(0.001)  # the writer retries meanwhile
    _wait(lambda: store.failures >= 2)
    assert latch.refused_unstored == 12_000
    assert len(said) == 1 and str(tmp) in said[0], said[:3]
    assert len(store.errors) == 1 and len(store.errors) <= MAX_KEPT_ERRORS
    tmp.rmdir()
    assert not latch.arm("master")  # refused once more; the write it asks for succeeds
    _wait(lambda: store.error is None and latch.persisted and store.idle)  # a flood's write may follow it
    tmp.symlink_to(tmp_path / "elsewhere")
    latch.engage("viz")  # a change to store: it fails again, and is said again
    _wait(lambda: store.error is not None)
    assert len(said) == 2 and str(tmp) in said[1], said
    store.close()


def _load_refused(path, within_s: float = 2.0) -> tuple[SafetyLatch, list[str]]:
    said: list[str] = []
    box: list = []
    t = threading.Thread(target=lambda: box.append(SafetyLatch(FileLatchStore(path, on_error=said.append))),
                         daemon=True)
    t.start()
    t.join(within_s)
    assert box, f"the slave's latch did not come up within {within_s} s on {path}"
    latch = box[0]
    assert latch.blocked and latch.state.estop and latch.store_error is not None
    assert not latch.arm("master")
    assert said and str(path) in said[0], said
    latch.store.close()
    return latch, said


def test_a_symlink_at_the_latch_path_refuses_dangling_or_not(tmp_path):
    (tmp_path / "dangling.json").symlink_to(tmp_path / "nowhere.json")
    _, said = _load_refused(tmp_path / "dangling.json")
    assert "symbolic link" in said[0]
    target = tmp_path / "someone-elses.json"
    target.write_text(json.dumps({"estop": False, "armed": True, "fault": "", "by": ""}))
    (tmp_path / "link.json").symlink_to(target)
    _, said = _load_refused(tmp_path / "link.json")
    assert "symbolic link" in said[0]


def test_a_fifo_at_the_latch_path_refuses_without_hanging(tmp_path):
    import os

    os.mkfifo(tmp_path / "fifo.json")
    _, said = _load_refused(tmp_path / "fifo.json")
    assert "not a regular file" in said[0]


def test_a_latch_file_owned_by_another_user_refuses(tmp_path):
    import os

    import pytest

    if os.geteuid() != 0:
        pytest.skip("needs root to give a file to another uid")
    path = tmp_path / "foreign.json"
    path.write_text(json.dumps({"estop": False, "armed": True, "fault": "", "by": ""}))
    os.chown(path, 65534, 65534)
    _, said = _load_refused(path)
    assert "owned by uid 65534" in said[0]


@pytest.mark.parametrize("kind", ["dangling symlink", "symlink to a file", "fifo", "foreign-owned",
                                  "directory others write"])
def test_the_real_slave_refuses_an_unsafe_latch_path_at_start_naming_it(tmp_path, kind):
    """``teleop slave --latch-file P`` on each unsafe kind of path: the line naming P and why comes at start,
    before any zenoh session (none can open here: nothing listens on the port), and the process ends instead of
    blocking on a FIFO's open."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from common.lab.harness.processes import free_port

    path = tmp_path / "latch.json"
    if kind == "dangling symlink":
        path.symlink_to(tmp_path / "nowhere.json")
    elif kind == "symlink to a file":
        (tmp_path / "theirs.json").write_text(json.dumps({"estop": False, "armed": True, "fault": None, "by": None}))
        path.symlink_to(tmp_path / "theirs.json")
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "directory others write":
        path = tmp_path / "shared" / "latch.json"
        path.parent.mkdir()
        os.chmod(path.parent, 0o777)
    else:
        if os.geteuid() != 0:
            pytest.skip("needs root to give a file to another uid")
        path.write_text(json.dumps({"estop": False, "armed": True, "fault": None, "by": None}))
        os.chown(path, 65534, 65534)
    why = {"dangling symlink": "is a symbolic link", "symlink to a file": "is a symbolic link",
           "fifo": "is not a regular file", "foreign-owned": "owned by uid 65534",
           "directory others write": "writable by its group and others"}[kind]
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root), "TELEOP_PURE_PYTHON": "1"}
    r = subprocess.run([sys.executable, "-m", "common.lab.cli", "slave", "paper-contact-sine", "--experiment",
                        "latch-path-test", "--connect", f"tcp/127.0.0.1:{free_port()}", "--duration", "1",
                        "--latch-file", str(path)], capture_output=True, text=True, timeout=120, env=env,
                       cwd=tmp_path)
    lines = r.stderr.splitlines()
    said = [i for i, x in enumerate(lines) if x.startswith(f"teleop slave: the latch store {path} cannot keep")]
    assert said and why in lines[said[0]] and "refuses to arm" in lines[said[0]], r.stderr
    session = [i for i, x in enumerate(lines) if "no zenoh session" in x]
    assert r.returncode == 2 and session and said[0] < session[0], (r.returncode, r.stderr)  # said before the network
    assert "Traceback" not in r.stderr, r.stderr


def test_a_stored_fault_an_unknown_field_or_a_bad_type_comes_up_engaged(tmp_path):
    cases = {
        "fault": {"estop": False, "armed": True, "fault": "stop_failed", "by": ""},
        "fault-disarmed": {"estop": False, "armed": False, "fault": "force", "by": "master"},
        "unknown": {"estop": False, "armed": True, "fault": "", "by": "", "override": True},
        "bad-type": {"estop": 0, "armed": True, "fault": "", "by": ""},
        "missing": {"armed": True, "fault": "stop_failed"},
    }
    for name, content in cases.items():
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(content))
        store = FileLatchStore(path, on_error=lambda m: None)
        latch = SafetyLatch(store)
        assert latch.blocked and latch.state.estop, (name, latch.counts())
        assert not latch.arm("master"), name  # the e-stop holds: a release first
        store.close()
    restored = SafetyLatch(FileLatchStore(tmp_path / "fault.json"))
    assert restored.state.fault == "stop_failed" and restored.state.estop  # the cause is kept, and now stored
    assert json.loads((tmp_path / "fault.json").read_text())["estop"] is True
    restored.store.close()


def test_a_slave_following_when_its_store_fails_stops_and_says_so():
    from common.messages import LATCH_UNSTORED
    from common.scenarios import load_scenario
    from slave.supervisor import SlaveSupervisor

    class FailingStore:
        def __init__(self):
            self.error = None
            self.state = None

        def load(self):
            return None

        def save(self, state):
            self.state = state

        def stored(self):
            return None if self.error else self.state

    store = FailingStore()
    sup = SlaveSupervisor(load_scenario("paper-contact-sine"), SafetyLatch(store))
    sup.update(0, 0.0, None, True)
    assert not sup.resting
    store.error = "disk gone"
    sup.update(1, 0.0, None, True)
    assert sup.resting and sup.reason == "latch_store" and sup.latch_code == LATCH_UNSTORED
    assert any(e.kind == "rest" and e.detail == "latch_store" for e in sup.events)


# ----------------------------------------------------------------------------- teleop estop's judgement


def test_estop_confirms_only_what_holds():
    from common.lab.commands.latch_request import CONFIRMED, CONTRADICTED, LatchWatch

    w = LatchWatch("engage", 10.0, 1.0, t_listen_s=9.9)
    w.state(9.95, 0, 1, 1)  # before the puts ended: not counted
    assert w.verdict(10.0) is None
    for i in range(11):
        w.state(10.1 + 0.1 * i, 1, 1, 2 + i)
    assert w.verdict(11.0) is None  # held 0.9 s so far
    assert w.verdict(11.15)[0] == CONFIRMED

    w = LatchWatch("engage", 10.0, 1.0, t_listen_s=9.9)
    w.state(10.1, 1, 1, 30)
    w.latch_put(10.3, "release", "master")
    w.latch_put(10.31, "arm", "master")
    w.state(10.4, 2, 1, 40)
    code, message = w.verdict(10.5)
    assert code == CONTRADICTED and "release from master" in message and "arm from master" in message, message

    w = LatchWatch("engage", 10.0, 1.0)
    w.state(10.1, 3, 1, 5)
    code, message = w.verdict(10.2)
    assert code == CONTRADICTED and "NOT persisted" in message

    w = LatchWatch("engage", 10.0, 1.0)
    w.state(10.1, 1, 1, 6)  # then the states stop
    assert w.verdict(11.2)[0] == CONTRADICTED

    w = LatchWatch("engage", 10.0, 1.0)
    w.state(10.1, 1, 7, 100)
    w.state(10.15, 0, 7, 20)  # the relay's delayed copy of an older state: not news
    for i in range(11):
        w.state(10.2 + 0.1 * i, 1, 7, 101 + i)
    assert w.verdict(11.25)[0] == CONFIRMED

    w = LatchWatch("release", 10.0, 1.0)  # no hold but for an engage
    w.state(10.05, 1, 1, 7)  # not yet released
    w.state(10.1, 2, 1, 8)
    w.state(10.2, 2, 1, 9)
    assert w.verdict(10.2)[0] == CONFIRMED


def test_a_latch_directory_others_can_write_refuses_unless_sticky(tmp_path):
    """Another user who can write the latch's directory could rename a state of theirs over the latch file: such
    a directory (or ancestor) is refused, naming it; a sticky one (as /tmp) is not, since nobody else can then
    rename or remove a file of ours in it."""
    import os

    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)
    _, said = _load_refused(shared / "latch.json")
    assert f"its directory {shared} is writable by its group and others (mode 0777, not sticky)" in said[0]
    os.chmod(shared, 0o775)
    _, said = _load_refused(shared / "sub" / "latch.json")  # an ancestor counts too
    assert f"its directory {shared} is writable by its group" in said[0]
    os.chmod(shared, 0o1777)
    store = FileLatchStore(shared / "latch.json")
    try:
        store.load()
        assert store.error is None and store.stored() == LatchState()
    finally:
        store.close()


def test_a_latch_directory_owned_by_another_user_is_said_at_load(tmp_path):
    """Root keeping its latch in a user's directory (a container's volume): that user can remove the file, and a
    slave then comes up as a fresh one; said once at load, the store works."""
    import os

    if os.geteuid() != 0:
        pytest.skip("needs root to give a directory to another uid")
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    os.chown(theirs, 65534, 65534)
    warned: list[str] = []
    store = FileLatchStore(theirs / "latch.json", on_warning=warned.append)
    try:
        store.load()
        assert store.error is None and store.stored() == LatchState()
        assert len(warned) == 1 and f"its directory {theirs} is owned by uid 65534" in warned[0], warned
    finally:
        store.close()


def test_a_request_that_changes_nothing_is_not_called_confirmed():
    """An engage of a slave already engaged: the states say 1 before and after, which a request the router's access
    control dropped would give too; the verdict says the slave was already so, not that the request was confirmed."""
    from common.lab.commands.latch_request import CONFIRMED, LatchWatch

    w = LatchWatch("arm", 10.0, 0.0, t_listen_s=9.9)
    w.state(9.95, 0, 1, 1)  # armed before the puts
    w.state(10.1, 0, 1, 2)
    code, message = w.verdict(10.2)
    assert code == CONFIRMED and "already armed" in message and "not confirmed" in message, message
    w = LatchWatch("arm", 10.0, 0.0, t_listen_s=9.9)
    w.state(9.95, 2, 1, 1)  # waiting to be re-armed before: the arm changed it
    w.state(10.1, 0, 1, 2)
    code, message = w.verdict(10.2)
    assert code == CONFIRMED and message == "confirmed by the slave", message


def test_a_latch_file_removed_or_changed_while_running_is_written_again(tmp_path):
    """E-stopped, then the file removed (a restart would come up armed: no file is a fresh slave) and then edited
    to armed: each time the writer thread's watch writes the state stored again, says so and counts it, so a
    restart still comes up e-stopped."""
    path = tmp_path / "latch.json"
    said: list[str] = []
    store = FileLatchStore(path, on_warning=said.append, watch_s=0.02)
    latch = SafetyLatch(store)
    latch.engage("viz")
    _wait(lambda: latch.reported.estop)
    path.unlink()
    _wait(lambda: path.exists() and store.restores == 1)
    assert json.loads(path.read_text())["estop"] is True and "was removed while the slave runs" in said[-1]
    edited = path.with_name("edited.json")  # in one step: a write in place can be read half done (empty), which
    edited.write_text(json.dumps({"estop": False, "armed": True, "fault": None, "by": None}))  # is restored too
    edited.replace(path)
    _wait(lambda: store.restores == 2 and json.loads(path.read_text())["estop"] is True)
    assert "was changed to" in said[-1] and store.error is None
    assert read_state(path) == latch.reported and latch.reported.estop  # what a restart would come up as
    time.sleep(0.1)
    assert store.restores == 2  # nothing more to restore: the file holds the state
    store.close()
    restarted = SafetyLatch(FileLatchStore(path))
    assert restarted.load_error is None and restarted.blocked and restarted.reported.estop
    restarted.store.close()


def test_a_second_slave_on_the_same_latch_file_is_refused_and_never_writes(tmp_path):
    """Two slaves on one file would each write their state over the other's (one e-stopped, one armed: the file
    keeps the last, and a restart comes up in it). The second store finds the lock held: refused, naming the
    holder's pid; its latch comes up engaged and never writes; once the first closes, a new one takes it."""
    import os

    from slave.latch_file import LatchStoreInUse

    path = tmp_path / "latch.json"
    first = FileLatchStore(path)
    latch = SafetyLatch(first)
    latch.engage("viz")
    _wait(lambda: latch.reported.estop)
    second = FileLatchStore(path, on_error=lambda m: None)
    with pytest.raises(LatchStoreInUse, match=f"another slave \\(pid {os.getpid()}\\) holds this latch file"):
        second.acquire()
    other = SafetyLatch(second)
    assert other.load_error is not None and "another slave" in other.load_error and other.blocked
    other.release("viz")
    other.arm("master")
    second.save(LatchState())  # asked to write armed: refused, the file keeps the first's state
    _wait(lambda: second.idle)
    assert read_state(path).estop and second.writes == 0 and second.error is not None
    second.close()
    first.close()
    third = FileLatchStore(path)
    third.acquire()  # the first gone: free
    assert SafetyLatch(third).reported.estop
    third.close()


def test_a_lock_file_removed_under_a_running_slave_lets_the_new_holder_write_and_the_old_one_fail(tmp_path):
    """The lock file removed while slave A holds it: slave B takes a new one, and A's writes are refused (a store
    failure: A stops and refuses to arm) instead of both writing their states over each other's."""
    path = tmp_path / "latch.json"
    said: list[str] = []
    a = FileLatchStore(path, on_error=said.append)
    latch_a = SafetyLatch(a)
    latch_a.engage("viz")
    _wait(lambda: latch_a.reported.estop)
    a.lock_path.unlink()
    b = FileLatchStore(path)
    latch_b = SafetyLatch(b)
    assert latch_b.load_error is None and latch_b.reported.estop  # what the file holds
    latch_a.release("master")  # A's change: refused by its store
    _wait(lambda: a.error is not None)
    assert "removed or replaced" in a.error and latch_a.blocked and read_state(path).estop
    b.close()
    a.close()


def test_a_lock_path_hard_linked_to_a_file_is_refused_and_the_file_left_alone(tmp_path):
    import os

    from slave.latch_file import LatchStoreUnsafe

    path = tmp_path / "latch.json"
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    os.link(notes, tmp_path / "latch.json.lock")
    store = FileLatchStore(path, on_error=lambda m: None)
    with pytest.raises(LatchStoreUnsafe, match="2 links"):
        store.acquire()
    assert notes.read_text() == "my notes\n" and SafetyLatch(store).blocked
    store.close()
