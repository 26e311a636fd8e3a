"""The relay's packet path: per-packet departure times from the active profile, a heap, republishing on time.

:class:`PacketScheduler` owns, per direction d (0 forward: raw/command -> command, 1 backward: raw/state ->
state), the active :class:`netem.profiles.LinkSchedule` with its profile number and FIFO floor, the packet
index, the latest intended departure, the counters, and one heap of held packets shared by both directions.
The packets come from zenoh ring channels (``add_source``: one per subscribed key) that the scheduler thread
polls itself, so no Python callback runs on zenoh's threads per packet (nor takes the GIL from them). The
scheduler's polls and the control thread change the directions under one lock (the control thread only for a
profile switch, a few statements).

    poll()                       the scheduler thread: every sample the rings hold, in order per ring, with the
                                 clock when it is taken as its receipt; a payload larger than ``max_payload`` is
                                 dropped and counted (``oversize``) before it is copied. A ring holds
                                 RING_CAPACITY samples: only a scheduler stalled for longer (a second of
                                 1 kHz) loses the oldest, uncounted.
    on_packet(d, data, t_recv)   one packet, from the poll: dropped and counted beyond ``max_held``
                                 held ones (``overflow``). Otherwise its link entry a_n (the sender's
                                 CLOCK_MONOTONIC stamp ``ts``, common.codec.send_stamp, if within the last
                                 50 ms, else the receipt) goes to
                                 the profile, whose departures t_n (none if lost, two if duplicated; with
                                 reorder off, t_n >= the last departure of the previous profile) go on the heap;
                                 a packet due at once with nothing of its direction held (zero delay) is
                                 published at once.
    run(stop, t_end)             the scheduler thread: poll, publish everything due, hand finished rows to the
                                 spool; then sleep until ``spin_s`` before the next departure and spin, or,
                                 if none is due sooner, sleep until the next poll (``poll_s`` after this one:
                                 a zero-delay packet waits for it, any packet whose departure is more than
                                 ``poll_s`` away is in the heap before it). When every active profile's delay
                                 is at least d_min = :func:`netem.profiles.min_delay_s` >= ``poll_max_s`` + LINK_SLACK_S, the
                                 poll comes ``poll_max_s`` after the last one instead: a packet that entered
                                 the link at a_n reaches the ring by a_n + LINK_SLACK_S, is polled by
                                 a_n + LINK_SLACK_S + poll_max_s <= a_n + d_min, and so is in the heap before
                                 its departure a_n + d_n. With the two loops in phase (one departure instant a
                                 period) the scheduler then wakes once a period, at the departure, and polls
                                 there.
    switch([(d, schedule, spec)])  the control thread: swap profiles in under the lock, i.e. between two packets.

Each packet (each copy) is one record row, a list of 8 floats (:data:`ROW_FIELDS`, indexed by :class:`Column`; the
fate as :class:`Fate`) while held, finished once
departed (``actual_departure_s`` = the clock right after the republishing put) or dropped; finished rows go,
in completion order, to ``sink(rows)`` (netem.spool.RecordSpool.add) from the scheduler thread every ``batch``
rows or 0.5 s.

Not express: the relay's publishers let zenoh's transmit thread write what is queued together. Packets due
at the same instant (jitter without reordering stretches departures into bunches of up to ~20 at 1 kHz) then
leave within tens of microseconds instead of one socket write apart, which keeps the departure error of a
jittered profile low (benchmarks/relay_accuracy.py).
"""

from __future__ import annotations

import heapq
import math
import threading
import time
from collections import deque
from enum import IntEnum

from common.codec import send_stamp
from netem.profiles import min_delay_s

ROW_FIELDS = ("direction", "index", "profile", "arrival_s", "delay_s", "intended_departure_s", "actual_departure_s",
              "fate")


class Column(IntEnum):
    """A record row's columns by name: ``row[Column.ARRIVAL]``, ``rows[:, Column.FATE]`` (the order of ROW_FIELDS)."""
    DIRECTION = 0
    INDEX = 1
    PROFILE = 2
    ARRIVAL = 3
    DELAY = 4
    INTENDED = 5
    ACTUAL = 6
    FATE = 7


class Fate(IntEnum):
    """The ``fate`` column's codes (the order of FATES): a row holds ``float(Fate.X)``."""
    DELIVERED = 0
    DROPPED = 1
    DUPLICATED = 2


assert len(Column) == len(ROW_FIELDS)
FATES = tuple(f.name.lower() for f in Fate)  # the names the record writes: "delivered", "dropped", "duplicated"
_FATE_CODE = {f.name.lower(): float(f) for f in Fate}
# plain ints for the packet path (an IntEnum member is looked up on every use)
_INT, _ACT, _FATE = int(Column.INTENDED), int(Column.ACTUAL), int(Column.FATE)
_DROPPED, _DUPLICATED = float(Fate.DROPPED), float(Fate.DUPLICATED)
NAN = float("nan")
DIRECTIONS = ("forward", "backward")
#: packets held at once per direction (10 s of 1 kHz): beyond, a packet is refused (``overflow``)
MAX_HELD = 10_000
#: the longest wait between two polls when no departure is due sooner (s)
POLL_S = 500e-6
#: the same when every active profile's delay is at least POLL_MAX_S + LINK_SLACK_S (s)
POLL_MAX_S = 1.5e-3
#: the way from a packet's sender to the relay's ring that the longer poll allows for (s)
LINK_SLACK_S = 2e-3
#: samples a subscriber's ring holds until the next poll (1 s of 1 kHz)
RING_CAPACITY = 1024


class Direction:
    """One direction's state: changed under the lock, except popped, sent and copies_sent (the scheduler
    thread's alone, counted after each departure's put)."""

    __slots__ = ("schedule", "profile", "floor", "spec", "index", "last_dep", "pushed", "popped", "received",
                 "dropped", "fast_sent", "sent", "copies_sent", "fallbacks", "oversize", "overflow", "history")

    def __init__(self, schedule, spec: str, t0: float):
        self.schedule, self.profile, self.floor, self.spec = schedule, 0, -math.inf, spec
        self.index = 0
        self.last_dep = -math.inf
        self.pushed = 0  # held entries pushed (under the lock)
        self.popped = 0  # held entries departed (the scheduler alone, after the put)
        self.received = self.dropped = self.fast_sent = self.sent = self.copies_sent = 0
        self.fallbacks = self.oversize = self.overflow = 0
        self.history = [{"profile": 0, "spec": spec, "applied_at_s": t0, "first_index": 0}]

    @property
    def pending(self) -> int:
        """Entries held and not yet departed (a departing one counts until its put has returned)."""
        return self.pushed - self.popped


class PacketScheduler:
    def __init__(self, schedules, specs, puts, sink, *, link_start: str = "send", spin_s: float = 30e-6,
                 batch: int = 200, max_payload: int = 1024, max_held: int = MAX_HELD, poll_s: float = POLL_S,
                 poll_max_s: float = POLL_MAX_S, clock=time.perf_counter, sleep=time.sleep, cpu=time.process_time):
        self.clock = clock
        t0 = clock()
        self.t_launch = t0
        self.dirs = (Direction(schedules[0], specs[0], t0), Direction(schedules[1], specs[1], t0))
        self.puts = tuple(puts)
        self.sink = sink
        self.use_send_clock = link_start == "send"
        self.spin_s = spin_s
        self.batch = batch
        self.max_payload = max_payload
        self.max_held = max_held
        self.poll_s = poll_s
        self.poll_max_s = poll_max_s
        self.poll_now_s = self._poll_interval()  # the wait between polls for the active profiles
        self.sleep = sleep
        self.lock = threading.Lock()
        self.heap: list = []
        self._seq = 0
        self.sources: list[tuple] = []  # (direction, try_recv, put) of each subscriber's ring
        self.done: deque = deque()  # finished rows (the scheduler thread's)
        self.cpu = cpu
        self.measure_from: tuple[float, float] | None = None  # (clock, cpu) at the scheduler's first packet

    # ------------------------------------------------------------------ packets in (the scheduler thread)

    def add_source(self, d: int, try_recv, put=None) -> None:
        """A subscriber's ring (``try_recv``: a sample or None) feeding direction ``d``, leaving through ``put``
        (default the direction's own key; the backward direction also carries the bilateral environment model,
        on its own key)."""
        self.sources.append((d, try_recv, self.puts[d] if put is None else put))

    def poll(self) -> int:
        """Every sample the rings hold, to :meth:`on_packet`; returns how many were taken. A sample's receipt is
        the clock when it is taken (never before its sender's stamp, which the link-entry check relies on)."""
        clock, limit, on_packet, taken = self.clock, self.max_payload, self.on_packet, 0
        for d, try_recv, put in self.sources:
            while True:
                sample = try_recv()
                if sample is None:
                    break
                t_recv = clock()
                taken += 1
                payload = sample.payload
                if len(payload) > limit:
                    with self.lock:
                        self.dirs[d].oversize += 1
                    continue
                on_packet(d, payload.to_bytes(), t_recv, put)
        return taken

    def on_packet(self, d: int, data: bytes, t_recv: float, put=None) -> None:
        """``put``: where the packet leaves (default the direction's own key). Every counter of the direction
        is changed under the lock (the control thread reads them)."""
        st = self.dirs[d]
        t_arr = t_recv
        fallback = False
        if self.use_send_clock:  # the link starts at the sender: ts is its CLOCK_MONOTONIC at encode
            ts = send_stamp(data)  # the stamp alone, read where the codec's layout puts it
            if ts is not None and t_recv - 0.05 <= ts <= t_recv:
                t_arr = ts
            else:
                fallback = True
        put = self.puts[d] if put is None else put
        fast = None
        with self.lock:
            st.received += 1
            st.fallbacks += fallback
            if st.pending >= self.max_held:
                st.overflow += 1
                return
            sched, prof, floor = st.schedule, st.profile, st.floor
            i = st.index
            st.index = i + 1
            sched.departures(t_arr)
            recs = sched.records
            rows = []
            for r in recs:
                if r.departure_s is None:
                    rows.append([d, i, prof, r.arrival_s, r.delay_s, NAN, NAN, 1.0])
                else:
                    dep = r.departure_s if r.departure_s >= floor else floor
                    rows.append([d, i, prof, r.arrival_s, r.delay_s, dep, NAN, _FATE_CODE[r.fate]])
            recs.clear()
            if rows[0][_FATE] == _DROPPED:
                st.dropped += 1
                self.done.append(rows[0])
                return
            for row in rows:
                if row[_INT] > st.last_dep:
                    st.last_dep = row[_INT]
            if st.pending == 0 and len(rows) == 1 and rows[0][_INT] <= t_recv:
                fast = rows[0]
            else:
                heap = self.heap
                for row in rows:
                    self._seq += 1
                    heapq.heappush(heap, (row[_INT], self._seq, d, row, data, put))
                    st.pushed += 1
        if fast is not None:
            put(data)
            fast[_ACT] = self.clock()
            with self.lock:
                st.fast_sent += 1
            self.done.append(fast)

    # ------------------------------------------------------------------ control thread

    def switch(self, changes) -> list[dict]:
        """Make ``[(d, schedule, spec)]`` the active profiles, between two packets. Returns what was applied."""
        applied = []
        with self.lock:
            t = self.clock()
            for d, sched, spec in changes:
                st = self.dirs[d]
                st.schedule, st.profile, st.spec = sched, st.profile + 1, spec
                st.floor = -math.inf if sched.params.reorder else st.last_dep
                h = {"profile": st.profile, "spec": spec, "applied_at_s": t, "first_index": st.index}
                st.history.append(h)
                applied.append({"direction": DIRECTIONS[d], **h})
            self.poll_now_s = self._poll_interval()
        return applied

    def _poll_interval(self) -> float:
        """``poll_max_s`` if every direction's profile delays each packet by at least ``poll_max_s`` +
        LINK_SLACK_S (see the module's docstring), else ``poll_s``."""
        d_min = min(min_delay_s(st.schedule.params) for st in self.dirs)
        return self.poll_max_s if self.poll_max_s > self.poll_s and d_min >= self.poll_max_s + LINK_SLACK_S \
            else self.poll_s

    def held_rows(self) -> list:
        with self.lock:
            return [entry[3] for entry in self.heap]

    # ------------------------------------------------------------------ scheduler thread

    def flush(self) -> None:
        done = self.done
        n = len(done)
        if n:
            self.sink([done.popleft() for _ in range(n)])

    def run(self, stop, t_end: float = math.inf) -> None:
        """Until ``stop()`` or ``t_end``: poll, publish everything due, hand finished rows over, wait."""
        clock, heap, dirs, done, sleep = self.clock, self.heap, self.dirs, self.done, self.sleep
        spin = self.spin_s
        t_flush = clock()
        while not stop():
            self.poll()
            now = clock()
            if self.measure_from is None and (dirs[0].received or dirs[1].received):  # CPU and wall from then on
                self.measure_from = (now, self.cpu())
            # Publish everything due, without the lock: a control thread preempted while holding it (normal
            # scheduling) would hold this one up (priority inversion). Only this thread pushes and pops the heap.
            while heap and heap[0][0] <= now:
                _dep, _c, d, row, data, put = heapq.heappop(heap)
                put(data)
                t_out = clock()
                row[_ACT] = t_out
                if row[_FATE] == _DUPLICATED:
                    dirs[d].copies_sent += 1
                else:
                    dirs[d].sent += 1
                dirs[d].popped += 1  # after the put: a zero-delay packet of this direction cannot overtake this one
                done.append(row)
                now = t_out
            if len(done) >= self.batch or (done and now - t_flush > 0.5):
                self.flush()
                t_flush = now
            if now >= t_end:
                break
            # Wait: for the next departure if it comes before the next poll (sleep until spin_s before it, poll
            # again, then spin), else until the next poll. A packet polled meanwhile that departs earlier still
            # is in the heap by then.
            nxt = heap[0][0] if heap else math.inf
            t_poll = now + self.poll_now_s  # a switch changes it (the control thread)
            if nxt <= t_poll:
                target = min(nxt, t_end)
                rem = target - clock()
                if rem > spin:
                    sleep(rem - spin)
                else:
                    while clock() < target:
                        pass
            else:
                rem = min(t_poll, t_end) - clock()
                if rem > 0:
                    sleep(rem)
        self.flush()

    # ------------------------------------------------------------------ reading

    def counters(self, d: int) -> dict:
        st = self.dirs[d]
        return {"received": st.received, "delivered": st.sent + st.fast_sent, "dropped": st.dropped,
                "duplicated": st.copies_sent, "held": st.pending, "oversize": st.oversize, "overflow": st.overflow,
                "link_start_fallbacks": st.fallbacks}
