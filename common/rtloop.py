"""The one real-time loop: absolute deadlines, sleep-then-spin waits, timing statistics, overrun policy.

Tick k has the absolute deadline ``t0 + k T`` on CLOCK_MONOTONIC (``time.perf_counter``), so
errors never accumulate: there is no drift beyond the lateness of a single tick.

Wait: sleep until ``spin_s`` (100 us by default) before the deadline, then spin on the clock for
the rest. On the 2-vCPU VM this was developed on a sleep overshoots by ~60 us at the median, but
its tail is set by the hypervisor (a lone loop with nothing else running sees 0.4-1.6 % of its
ticks more than 1 ms late, whatever the spin), so a longer spin buys little and costs CPU. The spin is short so that master, slave, relay and a viewer can share two cores; the
process' timer slack is set to 1 ns (prctl) so that sleeps end as close to their target as the
kernel allows, the GIL switch interval is shortened so that Zenoh callback threads are not
held off by a spinning loop, and the cyclic garbage collector is off (see :func:`tune_process`).

Per tick the loop records lateness (start minus deadline) and compute time (body duration).

Overrun policy: a tick whose body ends after the next deadline is an *overrun* (counted). When the
loop wakes more than one period after a tick's deadline, the ticks whose deadlines have fully
passed are *skipped* (counted) and the loop continues with the tick whose deadline is the latest
passed one: nothing is ever sent in a burst. What a skipped tick means is the body's choice:
``run(body, skipped=None)`` just leaves a gap in the tick indices; with ``skipped=fn`` the loop
calls ``fn(tick)`` for each skipped tick first, back to back, which the master and slave use to
step their nodes without any I/O (computation only: the simulated plant and the models stay on
the clock, no message of a skipped tick is ever published).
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
DEFAULT_SPIN_S = 100e-6


def tune_process(timer_slack_ns: int = 1, switch_interval_s: float = 1e-4, freeze_gc: bool = True) -> bool:
    """Timer slack to 1 ns (Linux), a short GIL switch interval, and no cyclic garbage collector.

    The loops create no reference cycles; a full collection pass (tens of ms on this class of
    machine once a run's history has grown) would stall a tick, so everything allocated so far is
    frozen and the collector is switched off. Returns True if prctl worked."""
    sys.setswitchinterval(switch_interval_s)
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
        self._late = np.zeros(history)
        self._comp = np.zeros(history)
        self._hist = history
        self.ticks_run = 0
        self.skipped = 0
        self.overruns = 0
        self.tick = 0
        self.last_lateness_s = 0.0
        self.last_compute_s = 0.0
        self._wall0 = self._cpu0 = 0.0
        self._wall1 = self._cpu1 = 0.0
        # SCHED_FIFO priority of the loop's own thread (not of Zenoh's), from TELEOP_RT_PRIORITY when not
        # given; 0 = normal scheduling. Needs root or CAP_SYS_NICE; refused silently otherwise.
        if rt_priority is None:
            try:
                rt_priority = int(os.environ.get("TELEOP_RT_PRIORITY", "0"))
            except ValueError:
                rt_priority = 0
        self.rt_priority = rt_priority
        self.rt_applied = False

    def run(self, body: Callable[[int], None], ticks: int | None = None,
            should_stop: Callable[[], bool] = lambda: False,
            skipped: Callable[[int], None] | None = None) -> TimingStats:
        clock, T, spin, sleep = self.clock, self.period_s, self.spin_s, self.sleep
        if self.rt_priority > 0 and hasattr(os, "sched_setscheduler"):
            try:  # pid 0: the calling thread only (threads started before keep their policy)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
                self.rt_applied = True
            except OSError:
                self.rt_applied = False
        if self.t0_s is None:
            self.t0_s = clock() + T
        t0 = self.t0_s
        late, comp, hist = self._late, self._comp, self._hist
        self._wall0, self._cpu0 = clock(), cpu_seconds()
        k = 0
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
        self._wall1, self._cpu1 = clock(), cpu_seconds()
        return self.stats()

    def stats(self) -> TimingStats:
        n = min(self.ticks_run, self._hist)
        late, comp = self._late[:n], self._comp[:n]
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
        )
