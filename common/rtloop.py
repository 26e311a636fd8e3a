"""The one real-time loop: absolute deadlines, sleep-then-spin waits, timing statistics, overrun policy.

Tick k has the absolute deadline ``t0 + k T`` on CLOCK_MONOTONIC (``time.perf_counter``), so
errors never accumulate: there is no drift beyond the lateness of a single tick.

Wait: sleep until ``spin_s`` (20 us by default) before the deadline, then spin on the clock for
the rest: a tick starts max(0, L - spin_s) late and spins max(0, spin_s - L) for a wake-up latency L of
the sleep (``teleop bench spin_choice`` gives both for every spin from one no-spin run). What makes the wake-up punctual is set up by :func:`tune_process` and the loop:

- a CPU wake-up latency request of 0 us (PM QoS, ``/dev/cpu_dma_latency``, as cyclictest does;
  ``TELEOP_CPU_LATENCY_US``): idle CPUs poll instead of halting, so an expiring timer is served at
  once (in a VM a halted vCPU needs the host to reschedule it, which adds tenths of a millisecond to
  the loop's wake-up lateness);
- SCHED_FIFO for the loop's own thread (``TELEOP_RT_PRIORITY``, 50 by default as ros2_control's
  node asks for; 0 turns it off; refused without root or CAP_SYS_NICE, which the timing
  statistics report), restored when the loop ends so that writing the outputs does not starve
  the other processes;
- timer slack 1 ns (prctl), a short GIL switch interval so that Zenoh's threads are not held off
  by a spinning loop, and no cyclic garbage collector.

With all three processes on two cores the loops see a p99 lateness of ~20-60 us there. The
spin is short so that master, slave, relay and a viewer can share two cores. What is left is
the hypervisor's: a few times a second the whole VM is not run for 1-20 ms (a lone C loop sees
0.1-0.4 % of its ticks more than 1 ms late, ``teleop bench platform_floor``).

Per tick the loop records lateness (start minus deadline) and compute time (body duration).

Overrun policy: a tick whose body ends after the next deadline is an *overrun* (counted). When the
loop wakes more than one period after a tick's deadline, the ticks whose deadlines have fully
passed are *skipped* (counted) and the loop continues with the tick whose deadline is the latest
passed one. What a skipped tick means is the body's choice: ``run(body, skipped=None)`` just
leaves a gap in the tick indices; with ``skipped=fn`` the loop calls ``fn(tick)`` for each skipped
tick first, back to back, which the master and slave use to step their nodes (the simulated plant
and the models stay on the clock) and publish each skipped tick's message stamped with that tick's
deadline (``t0 + k T``), so that the relay can still deliver it on its schedule.
"""

from __future__ import annotations

import ctypes
import os
import resource
import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

PR_SET_TIMERSLACK = 29
DEFAULT_SPIN_S = 20e-6  # chosen from teleop bench spin_choice (benchmarks/spin_choice.py)
DEFAULT_RT_PRIORITY = 50


CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
_pm_qos_fd: int | None = None


def pm_qos_latency_us() -> int | None:
    """The CPU wake-up latency bound asked of the kernel, from ``TELEOP_CPU_LATENCY_US``.

    Unset: 0 (idle CPUs poll instead of halting). ``off``: no request. Anything else must be a
    non-negative integer number of microseconds."""
    v = os.environ.get("TELEOP_CPU_LATENCY_US", "0").strip().lower()
    if v in ("off", "none", ""):
        return None
    try:
        us = int(v)
    except ValueError:
        raise SystemExit(f"teleop: TELEOP_CPU_LATENCY_US must be a whole number of microseconds or 'off', "
                         f"not {v!r}") from None
    if us < 0:
        raise SystemExit(f"teleop: TELEOP_CPU_LATENCY_US must be >= 0, not {us}")
    return us


def hold_cpu_latency(us: int | None, path: str = CPU_DMA_LATENCY) -> bool:
    """Ask the kernel's PM QoS for a CPU wake-up latency of at most ``us`` microseconds, as cyclictest does.

    The request holds while the file stays open, so it is kept open for the life of the process and
    released by the kernel when the process exits, however it exits. With 0 the cpuidle governor only
    picks the polling idle state: a timer that expires on an idle CPU is served without a halt/wake
    round trip (in a VM, a VM exit and the host rescheduling the vCPU), which lowers the p99 wake-up
    lateness of a 1 kHz loop and the relay's departure error (``teleop bench realtime_timing``); the
    price is idle CPUs that spin (power, and host CPU in a VM) while a loop runs. Needs write access to ``path`` (root); returns False and
    changes nothing otherwise."""
    global _pm_qos_fd
    if us is None:
        return False
    if _pm_qos_fd is not None:
        return True
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError:
        return False
    try:
        os.write(fd, int(us).to_bytes(4, sys.byteorder, signed=True))
    except OSError:
        os.close(fd)
        return False
    _pm_qos_fd = fd
    return True


def cpu_latency_held() -> bool:
    return _pm_qos_fd is not None


HELPER_RT_PRIORITY = 1  # SCHED_FIFO priority of a real-time process's helper threads (below every loop's)
_helpers_rt = False  # set by tune_process: this process runs a loop under SCHED_FIFO if allowed


def helper_thread_priority() -> bool:
    """Called first thing by a thread that takes the GIL beside a SCHED_FIFO loop (the telemetry writer, the
    event reporter, the liveliness re-check, the relay's record spool): it runs under SCHED_FIFO at
    HELPER_RT_PRIORITY, in a process that called :func:`tune_process` with TELEOP_RT_PRIORITY > 0.

    Priority inversion otherwise: the loop thread waits for the GIL whenever a helper holds it, and a helper
    at normal priority can be preempted while holding it by any other process (another process starting up,
    such as a restarted master, or any load), for a scheduler slice of milliseconds: the loop misses ticks
    although it is SCHED_FIFO. Under SCHED_FIFO the helper is preempted only by the loops, finishes its
    switch interval and hands the GIL back. The helpers block on queues and events between their short
    pieces of work; the kernel's RT throttling still bounds them. Returns True if it was applied."""
    if not _helpers_rt:
        return False
    return set_thread_fifo(HELPER_RT_PRIORITY) is not None


def relay_rt_priority(loop_priority: int) -> int:
    """The relay scheduler's SCHED_FIFO priority beside loops at ``loop_priority``: one below them, not below
    the helpers (0, normal scheduling, when the loops have none or are at the helpers' priority).

    On one host the relay's departures fall on the senders' ticks, so the master's loop, the slave's and the
    relay's scheduler wake within tens of microseconds of each other: three threads for two cores. At one
    priority the third waits for a core until one of the others sleeps, and now and then that third is a loop;
    below them it is always the relay, whose packet is taken at the receiver's next tick anyway (it reaches
    the receiver after that receiver's tick started). ``teleop bench cpu`` prints the loops' lateness and the
    relay's departure error."""
    if loop_priority <= HELPER_RT_PRIORITY:
        return 0
    return max(loop_priority - 1, HELPER_RT_PRIORITY)


def tune_process(timer_slack_ns: int = 1, switch_interval_s: float = 1e-4, freeze_gc: bool = True) -> bool:
    """Timer slack to 1 ns (Linux), a short GIL switch interval, no cyclic garbage collector, and a
    CPU wake-up latency request (:func:`hold_cpu_latency`, ``TELEOP_CPU_LATENCY_US``); helper threads
    started afterwards run under SCHED_FIFO below the loop (:func:`helper_thread_priority`).

    The loops create no reference cycles; a full collection pass (tens of ms on this class of
    machine once a run's history has grown) would stall a tick, so everything allocated so far is
    frozen and the collector is switched off. Returns True if prctl worked."""
    global _helpers_rt
    sys.setswitchinterval(switch_interval_s)
    hold_cpu_latency(pm_qos_latency_us())
    _helpers_rt = rt_priority_from_env() > HELPER_RT_PRIORITY
    if freeze_gc:
        import gc

        gc.collect()
        gc.freeze()
        gc.disable()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_TIMERSLACK, int(timer_slack_ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def rt_priority_from_env() -> int:
    """``TELEOP_RT_PRIORITY``: the SCHED_FIFO priority (1-99) of the loop threads, 0 for normal scheduling."""
    v = os.environ.get("TELEOP_RT_PRIORITY", str(DEFAULT_RT_PRIORITY)).strip()
    try:
        p = int(v)
    except ValueError:
        raise SystemExit(f"teleop: TELEOP_RT_PRIORITY must be an integer 0-99, not {v!r}") from None
    if not 0 <= p <= 99:
        raise SystemExit(f"teleop: TELEOP_RT_PRIORITY must be 0-99, not {p}")
    return p


def set_thread_fifo(priority: int) -> tuple | None:
    """Put the calling thread (only it: threads started before keep their policy) under SCHED_FIFO.

    Returns the policy it had, for :func:`restore_thread_policy`, or None if nothing changed (priority
    0, not Linux, or no privilege: root or CAP_SYS_NICE is needed). The kernel's RT throttling
    (``sched_rt_runtime_us``, 95 % by default) still bounds what a runaway FIFO thread can take."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return None
    try:
        before = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return before
    except OSError:
        return None


def restore_thread_policy(before: tuple | None) -> None:
    """Back to the policy :func:`set_thread_fifo` replaced (after a loop: writing outputs under SCHED_FIFO
    would starve every other process on that core, the relay still delivering the run's last packets
    among them)."""
    if before is None:
        return
    try:
        os.sched_setscheduler(0, before[0], before[1])
    except OSError:
        pass


def open_at_helper_priority(open_session):
    """``open_session()`` called with this thread under SCHED_FIFO at HELPER_RT_PRIORITY, where
    TELEOP_RT_PRIORITY asks for real-time loops and the process may, then this thread back to its policy.

    For a zenoh session: the threads it starts inherit the policy, so that what it receives (a command, a
    state, an operator's sample, a packet the router forwards) waits for no ordinary process of the machine
    while the loop sleeps; below every loop, and between packets they block on their sockets. Returns what
    ``open_session`` returned and whether the policy was applied."""
    before = set_thread_fifo(HELPER_RT_PRIORITY) if rt_priority_from_env() > HELPER_RT_PRIORITY else None
    try:
        return open_session(), before is not None
    finally:
        restore_thread_policy(before)


def wait_until(deadline_s: float, spin_s: float = DEFAULT_SPIN_S, clock=time.perf_counter, sleep=time.sleep) -> float:
    """Sleep until ``spin_s`` before ``deadline_s`` then spin; returns the clock at return (>= deadline)."""
    now = clock()
    rem = deadline_s - now
    if rem > spin_s:
        sleep(rem - spin_s)
        now = clock()
    while now < deadline_s:
        now = clock()
    return now


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


@dataclass
class TimingStats:
    ticks: int  # ticks run
    skipped: int  # ticks not run (overrun policy)
    overruns: int  # ticks whose body ended after the next deadline
    lateness_p50_s: float
    lateness_p99_s: float
    lateness_max_s: float
    compute_p50_s: float
    compute_p99_s: float
    compute_max_s: float
    drift_max_s: float  # max |start of tick k - (t0 + k T)| over ticks run (lateness is >= 0)
    drift_last_s: float  # start of the last tick run - (t0 + k T): no accumulation, only its own lateness
    on_slot_percent: float  # % of all ticks (run or skipped) that started within 1 ms of t0 + k T
    cpu_percent: float  # process CPU time over the loop's wall time from tick 0, % of one core (all threads)
    wall_s: float
    skip_events: int = 0  # late wake-ups that skipped ticks (one stall of n ms skips about n ticks at once)
    longest_skip: int = 0  # most ticks skipped at once
    sched_fifo: bool = False  # the loop thread ran under SCHED_FIFO (TELEOP_RT_PRIORITY)
    rt_priority: int = 0  # ... at this priority (0: it did not)
    cpu_latency_held: bool = False  # the process held a CPU wake-up latency request (TELEOP_CPU_LATENCY_US)

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


class RealTimeLoop:
    """Runs ``body(tick)`` at ``t0 + tick * period`` until ``ticks`` are done or ``should_stop()``.

    Per-tick lateness and compute time are kept in a ring of ``history`` ticks (the statistics
    cover the last ``history`` ticks; counters cover the whole run).
    """

    def __init__(self, period_s: float, t0_s: float | None = None, spin_s: float = DEFAULT_SPIN_S,
                 history: int = 1 << 20, clock=time.perf_counter, sleep=time.sleep, rt_priority: int | None = None):
        self.period_s = float(period_s)
        self.t0_s = t0_s
        self.spin_s = spin_s
        self.clock = clock
        self.sleep = sleep
        # written now (np.full), not on first use: the ring's pages are resident from the start instead of
        # showing up as growth over the first ``history`` ticks
        self._late = np.full(history, np.nan)
        self._comp = np.full(history, np.nan)
        self._hist = history
        self.ticks_run = 0
        self.skipped = 0
        self.skip_events = 0
        self.longest_skip = 0
        self.overruns = 0
        self.tick = 0
        self.last_lateness_s = 0.0
        self.last_compute_s = 0.0
        self._wall0 = self._cpu0 = 0.0
        self._wall1 = self._cpu1 = 0.0
        # SCHED_FIFO priority of the loop's own thread (not of Zenoh's), from TELEOP_RT_PRIORITY when not
        # given; 0 = normal scheduling.
        self.rt_priority = rt_priority_from_env() if rt_priority is None else rt_priority
        self.rt_applied = False

    def t0_unix_s(self) -> float | None:
        """Tick 0 on the wall clock (CLOCK_REALTIME), for relating loops on other hosts; None before it is set."""
        if self.t0_s is None:
            return None
        return time.time() - (self.clock() - self.t0_s)

    def run(self, body: Callable[[int], None], ticks: int | None = None,
            should_stop: Callable[[], bool] = lambda: False,
            skipped: Callable[[int], None] | None = None) -> TimingStats:
        clock, T, spin, sleep = self.clock, self.period_s, self.spin_s, self.sleep
        policy_before = set_thread_fifo(self.rt_priority)
        self.rt_applied = policy_before is not None
        if self.t0_s is None:
            self.t0_s = clock() + T
        t0 = self.t0_s
        late, comp, hist = self._late, self._comp, self._hist
        self._wall0, self._cpu0 = clock(), cpu_seconds()
        k = 0
        try:
            while (ticks is None or k < ticks) and not should_stop():
                deadline = t0 + k * T
                start = wait_until(deadline, spin, clock, sleep)
                if k == 0:  # CPU and wall time are measured from tick 0 (not while waiting for a --start-at)
                    self._wall0, self._cpu0 = start, cpu_seconds()
                lateness = start - deadline
                if lateness > T:  # overrun policy: skip the ticks whose deadlines have all passed
                    k_now = int((start - t0) / T)
                    if ticks is not None:
                        k_now = min(k_now, ticks - 1)
                    if k_now > k:
                        self.skipped += k_now - k
                        self.skip_events += 1
                        if k_now - k > self.longest_skip:
                            self.longest_skip = k_now - k
                        if skipped is not None:
                            for j in range(k, k_now):
                                skipped(j)
                        k = k_now
                        deadline = t0 + k * T
                        lateness = start - deadline
                self.tick = k
                body(k)
                end = clock()
                c = end - start
                i = self.ticks_run % hist
                late[i] = lateness
                comp[i] = c
                self.last_lateness_s = lateness
                self.last_compute_s = c
                self.ticks_run += 1
                if end > deadline + T:
                    self.overruns += 1
                k += 1
        finally:
            restore_thread_policy(policy_before)
        self._wall1, self._cpu1 = clock(), cpu_seconds()
        return self.stats()

    def lateness_s(self) -> np.ndarray:
        """Per-tick lateness of the ticks run (the last ``history`` of them)."""
        return self._late[:min(self.ticks_run, self._hist)]

    def stats(self) -> TimingStats:
        n = min(self.ticks_run, self._hist)
        late, comp = self.lateness_s(), self._comp[:n]
        wall = max(self._wall1 - self._wall0, 1e-9)

        def pct(a, q):
            return float(np.percentile(a, q)) if a.size else float("nan")

        return TimingStats(
            ticks=self.ticks_run, skipped=self.skipped, overruns=self.overruns,
            lateness_p50_s=pct(late, 50), lateness_p99_s=pct(late, 99),
            lateness_max_s=float(late.max()) if n else float("nan"),
            compute_p50_s=pct(comp, 50), compute_p99_s=pct(comp, 99),
            compute_max_s=float(comp.max()) if n else float("nan"),
            drift_max_s=float(np.abs(late).max()) if n else float("nan"),
            drift_last_s=self.last_lateness_s,
            on_slot_percent=100.0 * float(np.sum(late <= 1e-3)) / max(n + self.skipped, 1),
            cpu_percent=100.0 * (self._cpu1 - self._cpu0) / wall, wall_s=wall,
            skip_events=self.skip_events, longest_skip=self.longest_skip, sched_fifo=self.rt_applied,
            rt_priority=self.rt_priority if self.rt_applied else 0, cpu_latency_held=cpu_latency_held(),
        )
