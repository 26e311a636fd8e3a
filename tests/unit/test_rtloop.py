"""common.rtloop: absolute deadlines (no drift), lateness/compute accounting, the skip policy."""

import os
import time

import pytest

from common.rtloop import RealTimeLoop, wait_until


class FakeClock:
    """A clock that moves when slept on, when the body says so, and 1 ns per reading (so spins end)."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        self.t += 1e-9
        return self.t

    def sleep(self, dt):
        self.t += dt


def test_wait_until_returns_at_or_after_deadline():
    c = FakeClock()
    assert wait_until(1.0, 0.0003, c, c.sleep) >= 1.0
    t = time.perf_counter() + 0.002
    assert wait_until(t) >= t


def test_absolute_deadlines_do_not_drift():
    c = FakeClock()
    starts = []

    def body(k):
        starts.append(c.t)
        c.t += 0.0004  # compute

    loop = RealTimeLoop(0.001, t0_s=0.0, spin_s=0.0, clock=c, sleep=c.sleep)
    s = loop.run(body, ticks=1000)
    assert s.ticks == 1000 and s.overruns == 0 and s.skipped == 0
    assert abs(starts[-1] - 0.999) < 1e-5  # tick N starts at N T
    assert s.drift_max_s < 1e-6


def test_overrun_is_counted_without_skip():
    c = FakeClock()

    def body(k):
        c.t += 0.0015 if k == 3 else 0.0001  # tick 3 runs into tick 4's period

    s = RealTimeLoop(0.001, t0_s=0.0, spin_s=0.0, clock=c, sleep=c.sleep).run(body, ticks=10)
    assert s.overruns == 1 and s.skipped == 0 and s.ticks == 10


def test_stall_skips_missed_ticks_never_bursts():
    c = FakeClock()
    ran, skipped = [], []

    def body(k):
        ran.append(k)
        c.t += 0.0035 if k == 5 else 0.0001  # a 3.5 ms stall

    s = RealTimeLoop(0.001, t0_s=0.0, spin_s=0.0, clock=c, sleep=c.sleep).run(body, ticks=20, skipped=skipped.append)
    assert ran[:6] == [0, 1, 2, 3, 4, 5]
    # Tick 5 ends at 8.5 ms: ticks 6 and 7 are skipped (handed to the handler), 8 runs at once.
    assert skipped == [6, 7] and ran[6] == 8 and s.skipped == 2
    assert sorted(ran + skipped) == list(range(20))  # every tick either run or handed to the skip handler
    assert s.ticks + s.skipped == 20


def test_real_clock_short_run():
    s = RealTimeLoop(0.001).run(lambda k: None, ticks=200)
    assert s.ticks + s.skipped == 200
    # How late the ticks are is the machine's, not the code's: benchmarks/platform_floor.py and realtime_timing.py
    # measure it (targets there); here only that the loop measured it.
    assert 0.0 <= s.lateness_p50_s <= s.lateness_p99_s <= s.lateness_max_s < float("inf")
    assert 0 <= s.cpu_percent <= 100.0 * 2


def test_cpu_latency_request_writes_a_32_bit_value_and_holds_the_file(tmp_path, monkeypatch):
    import common.rtloop as rt

    monkeypatch.setattr(rt, "_pm_qos_fd", None)
    f = tmp_path / "cpu_dma_latency"
    f.write_bytes(b"")
    assert rt.hold_cpu_latency(0, str(f)) is True
    assert rt.cpu_latency_held()
    assert f.read_bytes() == (0).to_bytes(4, "little", signed=True)
    os_fd = rt._pm_qos_fd
    import os

    os.close(os_fd)
    monkeypatch.setattr(rt, "_pm_qos_fd", None)
    assert rt.hold_cpu_latency(0, str(tmp_path / "missing" / "file")) is False
    assert rt.hold_cpu_latency(None, str(f)) is False
    assert not rt.cpu_latency_held()


def test_environment_settings_are_validated(monkeypatch):
    import pytest

    import common.rtloop as rt

    monkeypatch.setenv("TELEOP_CPU_LATENCY_US", "off")
    assert rt.pm_qos_latency_us() is None
    monkeypatch.setenv("TELEOP_CPU_LATENCY_US", "10")
    assert rt.pm_qos_latency_us() == 10
    monkeypatch.setenv("TELEOP_CPU_LATENCY_US", "fast")
    with pytest.raises(SystemExit, match="TELEOP_CPU_LATENCY_US"):
        rt.pm_qos_latency_us()
    monkeypatch.setenv("TELEOP_RT_PRIORITY", "0")
    assert rt.rt_priority_from_env() == 0
    assert rt.set_thread_fifo(0) is None
    monkeypatch.setenv("TELEOP_RT_PRIORITY", "120")
    with pytest.raises(SystemExit, match="0-99"):
        rt.rt_priority_from_env()


def test_fifo_policy_is_restored_when_the_loop_ends():
    import os

    c = FakeClock()
    before = os.sched_getscheduler(0)
    loop = RealTimeLoop(1e-3, t0_s=0.0, clock=c, sleep=c.sleep, rt_priority=50)
    loop.run(lambda k: None, ticks=5)
    assert os.sched_getscheduler(0) == before  # FIFO (if it was granted) ends with the loop
    assert loop.stats().sched_fifo == loop.rt_applied


def test_skip_events_count_stalls_not_ticks():
    c = FakeClock()

    def body(k):
        if k == 3:
            c.t += 5.5e-3  # one stall of 5.5 periods

    loop = RealTimeLoop(1e-3, t0_s=0.0, clock=c, sleep=c.sleep, rt_priority=0)
    st = loop.run(body, ticks=20)
    assert st.skip_events == 1
    assert st.longest_skip == st.skipped >= 4


def test_send_stamp_is_the_deadline_for_late_ticks_and_never_goes_back():
    from common.send_stamp import SendStamp

    c = FakeClock()
    loop = RealTimeLoop(1e-3, t0_s=0.0, clock=c, sleep=c.sleep, rt_priority=0)
    stamp = SendStamp(loop)
    c.t = 0.0042  # tick 3 ran late: sent at 4.2 ms
    assert abs(stamp.at(3, True) - 0.0042) < 1e-8
    assert abs(stamp.at(4, False) - 0.0042) < 1e-8  # its deadline (4 ms) would go back: held at the last stamp
    assert stamp.at(5, False) == 0.005  # the deadline of a tick computed late
    c.t = 0.0061
    assert abs(stamp.at(6, True) - 0.0061) < 1e-8


def test_peer_watch_revives_only_roles_a_newer_event_does_not_contradict():
    """The liveliness re-check: a role marked gone and found by a later query is back; a query older than the
    last event of that role changes nothing; roles never seen are not added."""
    import zenoh

    from common.transport.keys import Keys
    from common.transport.liveliness import PeerWatch

    class Sample:
        def __init__(self, role, kind):
            self.key_expr = f"teleop/x/alive/{role}"
            self.kind = kind

    w = PeerWatch(Keys("x"))
    w.on_sample(Sample("netem", zenoh.SampleKind.PUT))
    w.on_sample(Sample("netem", zenoh.SampleKind.DELETE))
    assert w.missing() and not w.alive("netem")
    w.on_present(["netem", "stranger"], asked_at=w.changed_at["netem"] - 1.0)  # asked before the delete
    assert not w.alive("netem")
    w.on_present(["netem", "stranger"], asked_at=time.perf_counter())
    assert w.alive("netem") and not w.missing()
    assert w.events[-1][1:] == ("netem", True)
    assert "stranger" not in w._alive


def test_the_processes_spin_by_default_as_the_loop_does():
    """The master's and slave's --spin-us default is the loop's own (the floors of teleop bench cpu use the loop's)."""
    import math

    from common.rtloop import DEFAULT_SPIN_S
    from common.transport.args import DEFAULT_SPIN_US

    assert math.isclose(DEFAULT_SPIN_US * 1e-6, DEFAULT_SPIN_S, rel_tol=1e-12)


_HELPER_PROBE = """
import io, json, os, time
from common.event_log import EventLog
from common.event_reporter import EventReporter
from common.rtloop import tune_process
tune_process()
log = EventLog(1e-3)
log.safety(0, "rest", "link")
r = EventReporter("slave", log, 1e-3, stream=io.StringIO())
r.start()
t_end = time.monotonic() + 30.0
while r.printed == 0:  # it printed the event: its thread is past setting its policy (first thing it does)
    assert time.monotonic() < t_end, "the reporter printed nothing in 30 s"
    time.sleep(0.01)
tid = r._thread.native_id
print(json.dumps({"helper": [os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority],
                  "main": os.sched_getscheduler(0)}))
r.stop()
"""


@pytest.mark.parametrize("rt_priority, fifo", [("50", True), ("0", False)])
def test_helper_threads_run_under_sched_fifo_below_the_loops(rt_priority, fifo):
    """The fix of the slave's missed ticks after a master restart (a priority inversion on the GIL): a helper
    thread that takes the GIL beside a SCHED_FIFO loop (here the event reporter) runs under SCHED_FIFO at
    HELPER_RT_PRIORITY once tune_process has run with TELEOP_RT_PRIORITY above it, and stays at normal
    scheduling when the loops do (TELEOP_RT_PRIORITY=0). In a fresh interpreter: tune_process is per process."""
    import json
    import subprocess
    import sys

    from common.rtloop import HELPER_RT_PRIORITY

    if fifo and not _can_fifo():
        pytest.skip("SCHED_FIFO not permitted here (no CAP_SYS_NICE, or no RT runtime for this group)")
    env = {**os.environ, "TELEOP_RT_PRIORITY": rt_priority, "PYTHONPATH": os.pathsep.join(sys.path)}
    r = subprocess.run([sys.executable, "-c", _HELPER_PROBE], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.splitlines()[-1])
    assert got["main"] == os.SCHED_OTHER  # tune_process leaves the calling thread alone (the loop sets its own)
    if fifo:
        assert got["helper"] == [os.SCHED_FIFO, HELPER_RT_PRIORITY], got
    else:
        assert got["helper"][0] == os.SCHED_OTHER, got


def _can_fifo() -> bool:
    """Whether this process may put a thread under SCHED_FIFO (a short-lived thread tries and says)."""
    import threading

    ok: list[bool] = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            ok.append(True)
        except OSError:
            ok.append(False)

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return ok[0]


def test_relay_runs_below_the_loops_and_above_the_helpers():
    """Three threads wake on the senders' ticks on one host (master loop, slave loop, relay scheduler): the relay
    is the one that waits for a core. Below the loops, not below the helpers; loops without SCHED_FIFO or at the
    helpers' priority (whose helpers then run normally): normal scheduling."""
    from common.rtloop import DEFAULT_RT_PRIORITY, HELPER_RT_PRIORITY, relay_rt_priority

    assert HELPER_RT_PRIORITY < relay_rt_priority(DEFAULT_RT_PRIORITY) == DEFAULT_RT_PRIORITY - 1
    assert relay_rt_priority(99) == 98 and relay_rt_priority(HELPER_RT_PRIORITY + 2) == HELPER_RT_PRIORITY + 1
    assert relay_rt_priority(HELPER_RT_PRIORITY + 1) == HELPER_RT_PRIORITY  # loops just above the helpers
    for p in (0, HELPER_RT_PRIORITY):
        assert relay_rt_priority(p) == 0
